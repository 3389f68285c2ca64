"""Test FMU: a sampled gain, y = k*u computed in doStep(t_k) from u set at t_k (feedthrough)."""
from pythonfmu import Fmi2Causality

from fsr.fmi_support import ArraySlave


class MtGain(ArraySlave):
    FEEDTHROUGH = True

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.k = self.real_scalar("k", Fmi2Causality.parameter, "gain (1)", start=1.0)
        self.u = self.real_scalar("u", Fmi2Causality.input, "input (1)")
        self.y = self.real_scalar("y", Fmi2Causality.output, "k*u (1)")

    def exit_initialization_mode(self):
        self.y[0] = self.k[0] * self.u[0]

    def do_step(self, current_time, step_size):
        self.y[0] = self.k[0] * self.u[0]
        return True
