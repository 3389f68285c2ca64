"""Test FMU: spends `work` seconds of Python in every doStep (a busy wait), so that a signal
sent to the process lands inside FMU code unless the master defers it. Outputs the number of
steps taken."""
import time

from pythonfmu import Fmi2Causality

from fsr.fmi_support import ArraySlave


class MtBusy(ArraySlave):
    FEEDTHROUGH = False

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.work = self.real_scalar("work", Fmi2Causality.parameter, "Python time per step (s)", start=0.002)
        self.steps = self.real_scalar("steps", Fmi2Causality.output, "steps taken (1)")

    def do_step(self, current_time, step_size):
        until = time.perf_counter() + self.work[0]
        while time.perf_counter() < until:
            pass
        self.steps[0] += 1
        return True
