"""Test FMU: an integrator without feedthrough; after doStep(t_k, T) x = x(t_k) + T*u(t_k) and
h = T, the step it was given."""
from pythonfmu import Fmi2Causality

from fsr.fmi_support import ArraySlave


class MtIntegrator(ArraySlave):
    FEEDTHROUGH = False

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.x0 = self.real_scalar("x0", Fmi2Causality.parameter, "initial state (1)")
        self.u = self.real_scalar("u", Fmi2Causality.input, "rate (1/s)")
        self.x = self.real_scalar("x", Fmi2Causality.output, "state (1)")
        self.h = self.real_scalar("h", Fmi2Causality.output, "the step size of the last doStep (s)")

    def exit_initialization_mode(self):
        self.x[0] = self.x0[0]

    def do_step(self, current_time, step_size):
        self.x[0] += step_size * self.u[0]
        self.h[0] = step_size
        return True
