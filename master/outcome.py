"""How a run ended: the Outcome every observer sees and the CLI maps to an exit code."""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

COMPLETED, TERMINATED, STOPPED_BY_FMU, STOPPED_BY_OBSERVER, INTERRUPTED = (
    "completed", "terminated", "stopped by FMU", "stopped by observer", "interrupted")


@dataclass(frozen=True)
class FmuFailure:
    """The FMI call that stopped a run: the instance, the call, its status label, the
    communication point `time` (s) and what the FMU logged as (category, message) pairs."""

    instance: str
    call: str
    status: str
    time: float
    messages: tuple[tuple[str, str], ...] = ()

    def logged(self, category: str) -> bool:
        """Whether the FMU logged a message of this FMI log category before failing."""
        return any(logged == category for logged, _ in self.messages)


@dataclass(frozen=True)
class Outcome:
    """How a run ended. `time` (s) is the last time with a complete row; `wall_time_s` the
    run's wall time, `fmu_time_s` the wall time spent inside each instance's FMI calls;
    `failure` the call that stopped it (status STOPPED_BY_FMU); `ended_by` the instances that
    asked to end the simulation at `time` (status TERMINATED: a normal end); `signal` the name
    of the signal that interrupted it (status INTERRUPTED)."""

    status: str
    time: float
    message: str
    steps: int
    wall_time_s: float
    fmu_time_s: dict[str, float] = field(default_factory=dict)
    stepping_wall_time_s: float = 0.0
    stepping_fmu_time_s: float = 0.0
    failure: FmuFailure | None = None
    ended_by: tuple[str, ...] = ()
    signal: str | None = None

    @property
    def master_time_s(self) -> float:
        """Wall time not spent inside FMI calls (s): the master's own overhead."""
        return self.wall_time_s - sum(self.fmu_time_s.values())

    @property
    def overhead_per_step_s(self) -> float:
        """Wall time per step (s) of the stepping loop not spent inside FMI calls (observers
        included): the master's own cost of a step, without the one-off start and end."""
        return (self.stepping_wall_time_s - self.stepping_fmu_time_s) / max(self.steps, 1)

    def as_dict(self) -> dict:
        return asdict(self) | {"master_time_s": self.master_time_s,
                               "overhead_per_step_s": self.overhead_per_step_s}
