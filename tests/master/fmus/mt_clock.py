"""Test FMU: a clock, a source whose output is its own time (as FMI 2.0 has it: after
doStep(t_k, T) the values at t_k + T), and a check of the grid.

After doStep(t_k, T) it outputs t = t_k + T (s), the number of steps taken, and the number of
steps whose t_k differed, as a float, from start + k*h (h: the first step size, s).
"""
from pythonfmu import Fmi2Causality

from fsr.fmi_support import ArraySlave


class MtClock(ArraySlave):
    FEEDTHROUGH = False

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.t = self.real_scalar("t", Fmi2Causality.output, "its time: the end of the last step (s)")
        self.steps = self.real_scalar("steps", Fmi2Causality.output, "steps taken (1)")
        self.grid_errors = self.real_scalar(
            "grid_errors", Fmi2Causality.output, "steps off the grid start + k*h (1)")
        self._start = 0.0
        self._h = None
        self._k = 0

    def setup_experiment(self, start_time, stop_time, tolerance):
        self._start = start_time
        self.t[0] = start_time

    def do_step(self, current_time, step_size):
        if self._h is None:
            self._h = step_size
        if current_time != self._start + self._k * self._h or step_size != self._h:
            self.grid_errors[0] += 1
        self.t[0] = current_time + step_size
        self._k += 1
        self.steps[0] = self._k
        return True
