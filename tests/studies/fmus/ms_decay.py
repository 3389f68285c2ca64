"""Test FMU for the stability map: a sampled first-order decay whose docking depends on T.

Output e[1] = x_j (m) with x_0 = 1 and x_{j+1} = (1 - rate*T) x_j (forward Euler of
xdot = -rate x): the row at t_j = j*T holds (1 - rate*T)^j. e[2] = e[3] = 0. It decays for
T < 2/rate and falls below 1e-3 before t = 1 s only for T small enough (a known threshold).
"""
from pythonfmu import Fmi2Causality

from fsr.fmi_support import ArraySlave


class MsDecay(ArraySlave):
    FEEDTHROUGH = True

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.rate = self.real_scalar("rate", Fmi2Causality.parameter, "decay rate (1/s)", start=10.0)
        self.e = self.real_vector("e", 3, Fmi2Causality.output, "error (m, m, rad)")

    def initialise(self):
        self.e[:] = (1.0, 0.0, 0.0)

    def step(self, current_time, step_size):
        self.e[0] *= 1.0 - self.rate[0] * step_size
