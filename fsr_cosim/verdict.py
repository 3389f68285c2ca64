"""Whether a run docked, and what it did in words: the one judgement every study makes of a
run (sweeps, the stability map, the flight studies, the findings).

"Docks" is the metrics contract's (fsr_cosim.metrics, docs/metrics.md): the run completed and
the true tracking error stays below 1e-3 m (norm of the position error) and 1e-3 rad at every
sample from some t <= 1 s to the end. A run that diverges, is stopped by an FMU or fails does
not dock.
"""
from __future__ import annotations

from dataclasses import dataclass

from master.api import RunResult
from master.errors import MasterError
from master.outcome import COMPLETED, STOPPED_BY_OBSERVER, Outcome

from .metrics import DOCKING_DEADLINE_S, DockingDeadline


class VerdictError(MasterError):
    """A run cannot be judged: it has no tracking metrics (no tracking error recorded)."""


@dataclass(frozen=True)
class Tracking:
    """Whether a run docked; `settling_time` (s) is the first row time after the last row
    with an error above tolerance (None if the last row is above), `final_error` the
    position (m) and orientation (rad) error of the last row."""

    docked: bool
    settling_time: float | None
    final_error: tuple[float, float] | None


@dataclass(frozen=True)
class Verdict:
    """A run judged: whether it docked, and what it did as one line for tables."""

    docks: bool
    outcome: str


def tracking_of_metrics(tracking: dict) -> Tracking:
    """Docking of one run from its tracking metrics (fsr_cosim.metrics.TrackingMetrics,
    docs/metrics.md: the project's one definition of "docks"); VerdictError when the run has
    none."""
    if not tracking:
        raise VerdictError("the run has no tracking metrics (neither target.yt_true with plant.ye "
                           "nor tracker.e recorded)")
    final = tracking.get("error_final") or {}
    position, orientation = final.get("position"), final.get("orientation")
    return Tracking(docked=bool(tracking["docked"]), settling_time=tracking["settling_time"],
                    final_error=None if position is None else (position, orientation))


def judge(result: RunResult) -> Verdict:
    """The verdict of a finished run, from its outcome and its tracking metrics."""
    tracking = tracking_of_metrics(result.metrics.get("tracking", {}))
    return Verdict(tracking.docked, describe(result.outcome, tracking))


def describe(outcome: Outcome, tracking: Tracking | None) -> str:
    """What a run did, for the tables: "docked ...", "not settled ...", "not docked ..." (stopped
    once it could no longer dock: metrics.DockingDeadline), "diverged at t=...", or the
    outcome's status at its last time ("stopped by FMU at t=...")."""
    if outcome.status == COMPLETED and tracking is not None:
        if tracking.docked:
            return f"docked (settled at {tracking.settling_time:.4g} s)"
        if tracking.settling_time is not None:
            return f"not settled (settled at {tracking.settling_time:.4g} s, after the {DOCKING_DEADLINE_S:g} s deadline)"
        position, orientation = tracking.final_error
        return f"not settled (final error {position:.3g} m, {orientation:.3g} rad)"
    if outcome.status == STOPPED_BY_OBSERVER and outcome.message.startswith(DockingDeadline.CANNOT_DOCK):
        return f"not docked (above the bounds at t={outcome.time:.4g} s, after the {DOCKING_DEADLINE_S:g} s deadline)"
    if outcome.status == STOPPED_BY_OBSERVER:
        return f"diverged at t={outcome.time:.4g} s"
    return f"{outcome.status} at t={outcome.time:.4g} s"
