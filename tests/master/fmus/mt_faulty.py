"""Test FMU: passes u to y (no feedthrough) and fails in the first step with t_k >= fail_at.

mode 1: returns Discard with a logged message; mode 2: raises (Fatal); mode 3: logs an
error and returns Error status from the step; mode 0: never fails.
"""
from pythonfmu import Fmi2Causality
from pythonfmu.enums import Fmi2Status

from fsr.fmi_support import ArraySlave


class MtFaultyError(RuntimeError):
    """Raised on purpose by the test FMU."""


class MtFaulty(ArraySlave):
    FEEDTHROUGH = False

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.fail_at = self.real_scalar("fail_at", Fmi2Causality.parameter, "failure time (s)",
                                        start=1e300)
        self.integer_parameter("mode", 0, "0 none, 1 discard, 2 raise, 3 error")
        self.u = self.real_scalar("u", Fmi2Causality.input, "input (1)")
        self.y = self.real_scalar("y", Fmi2Causality.output, "u of the last step (1)")

    def do_step(self, current_time, step_size):
        if current_time >= self.fail_at[0] and self.mode == 1:
            return self.fail(f"discarding at t={current_time!r}")
        if current_time >= self.fail_at[0] and self.mode == 2:
            raise MtFaultyError(f"raising at t={current_time!r}")
        if current_time >= self.fail_at[0] and self.mode == 3:
            self.log(f"error at t={current_time!r}", Fmi2Status.error)
            return Fmi2Status.error
        self.y[0] = self.u[0]
        return True
