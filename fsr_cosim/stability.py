"""The stability map's plain logic: variants, the bisection on the sampling period T, and
whether a run docks.

A map asks, for each variant of a scenario, for the largest communication step T (s) at
which the closed loop still docks. "Docks" is the metrics contract's: the run completed and
the tracking error stays below 1e-3 m (norm of the position error e[1..2]) and 1e-3 rad
(|e[3]|) at every sample from some t <= 1 s to the end. A run that diverges, is stopped by
an FMU or fails does not dock.

The search assumes that docking is monotonic in T (docks below a threshold, fails above).
It probes a log-spaced grid of T between t_min and t_max (the two ends by default), takes as
bracket the smallest failing T and the largest docking T below it, then bisects that bracket
on a log scale, one probe at a time, until hi / lo <= 1 + tolerance. A docking grid point
above a failing one contradicts the assumption and is reported, never hidden.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

from master.errors import MasterError

from .metrics import DOCKING_DEADLINE_S, DockingDeadline

PERIOD_DIGITS = 4  # significant digits of a probed T: readable folder names, still << 5 % apart


class StabilityError(MasterError):
    """The map cannot be made as asked (bad bracket, unknown variant, unreadable run)."""


@dataclass(frozen=True)
class Variant:
    """One line of the map: `overrides` are --set texts INSTANCE.PARAM=VALUE applied to the
    base scenario, `algorithm` the master's algorithm (None: the scenario's own)."""

    name: str
    description: str
    overrides: tuple[str, ...] = ()
    algorithm: str | None = None


# each variant changes one choice of the paper's final scheme (docking_case2: tracker
# algorithm 2, tip_acceleration 0, lqr compensation 2 (Eq. 59), design model 1 (M_e*),
# Gauss-Seidel). The original law (algorithm 1) exists for case 1 only.
DEFAULT_VARIANTS = (
    Variant("base", "the scenario as it is (docking_case2: the paper's final scheme)"),
    Variant("original_law", "tracker algorithm 1 (Sec. III law; needs case 1)",
            ("tracker.algorithm=1", "tracker.case=1")),
    Variant("tip_acceleration", "tracker tip_acceleration term on",
            ("tracker.tip_acceleration=1",)),
    Variant("tip_acceleration_filtered", "tip_acceleration term on, measured through a 50 ms low-pass "
            "started from rest (fsr.filters)", ("tracker.tip_acceleration=1", "tracker.tip_acceleration_tau=0.05")),
    Variant("compensation_eq50", "LQR compensation Eq. (50)", ("lqr.compensation=1",)),
    Variant("design_model_Me", "LQR design model M_e (Eq. 64 with M_e)", ("lqr.design_model=0",)),
    Variant("jacobi", "Jacobi coupling (one sample of delay on every connection)", algorithm="jacobi"),
)


def variants_named(names: Iterable[str], known: Sequence[Variant] = DEFAULT_VARIANTS) -> tuple[Variant, ...]:
    """The variants of `known` with these names, in the given order; StabilityError for an
    unknown or repeated name."""
    by_name = {variant.name: variant for variant in known}
    chosen = list(names)
    unknown = [name for name in chosen if name not in by_name]
    if unknown:
        raise StabilityError(f"unknown variant(s) {', '.join(unknown)}; known: {', '.join(by_name)}")
    if len(set(chosen)) != len(chosen):
        raise StabilityError(f"variant named twice in {', '.join(chosen)}")
    return tuple(by_name[name] for name in chosen)


# ---------------------------------------------------------------------- docking verdict
@dataclass(frozen=True)
class Tracking:
    """Whether a run docked; `settling_time` (s) is the first row time after the last row
    with an error above tolerance (None if the last row is above), `final_error` the
    position (m) and orientation (rad) error of the last row."""

    docked: bool
    settling_time: float | None
    final_error: tuple[float, float] | None


def tracking_of_metrics(tracking: dict) -> Tracking:
    """Docking of one run from its tracking metrics (fsr_cosim.metrics.TrackingMetrics,
    docs/metrics.md: the project's one definition of "docks"); StabilityError when the run
    has none (no tracker.e outputs)."""
    if not tracking:
        raise StabilityError("the run has no tracking metrics (no tracker.e outputs)")
    final = tracking.get("error_final") or {}
    position, orientation = final.get("position"), final.get("orientation")
    return Tracking(docked=bool(tracking["docked"]), settling_time=tracking["settling_time"],
                    final_error=None if position is None else (position, orientation))


# ---------------------------------------------------------------------- bisection
@dataclass(frozen=True)
class Probe:
    """One run of the search: the period T (s), whether it docked, and what it did."""

    period: float
    docks: bool
    outcome: str


@dataclass(frozen=True)
class Bracket:
    """The search's answer: the largest T known to dock and the smallest T known to fail
    (s; None when no probe docked / none failed), the docking probes above a failing one
    (monotonicity violations) and every probe in the order recorded."""

    largest_docking: float | None
    smallest_failing: float | None
    violations: tuple[Probe, ...]
    probes: tuple[Probe, ...]

    @property
    def failing_outcome(self) -> str | None:
        """What the run at smallest_failing did."""
        return next((p.outcome for p in self.probes if p.period == self.smallest_failing), None)


def log_grid(t_min: float, t_max: float, points: int) -> list[float]:
    """`points` >= 2 periods (s) log-evenly spaced from t_min to t_max, ends exact."""
    if not (0 < t_min < t_max and math.isfinite(t_max)):
        raise StabilityError(f"need 0 < t_min < t_max, got t_min={t_min!r}, t_max={t_max!r}")
    if points < 2:
        raise StabilityError(f"the grid needs at least its two ends, got {points} points")
    inner = [_rounded(t_min * (t_max / t_min) ** (i / (points - 1))) for i in range(1, points - 1)]
    return [t_min, *inner, t_max]


def _rounded(period: float) -> float:
    return float(f"{period:.{PERIOD_DIGITS - 1}e}")


@dataclass
class Bisection:
    """The search for one variant, as a state machine: `take()` gives the periods to run
    now (the grid first, then one bisection point at a time), `record()` their outcomes;
    `done` once the bracket is within `tolerance` (relative: hi / lo <= 1 + tolerance) or
    an end of the grid settles the answer."""

    t_min: float
    t_max: float
    tolerance: float = 0.05
    grid_points: int = 2
    probes: list[Probe] = field(default_factory=list)
    _queued: list[float] = field(default_factory=list)
    _running: set[float] = field(default_factory=set)
    _bracket: tuple[float, float] | None = None
    done: bool = False

    def __post_init__(self):
        if not 0 < self.tolerance < 10:
            raise StabilityError(f"relative tolerance must be in (0, 10), got {self.tolerance!r}")
        self._queued = log_grid(self.t_min, self.t_max, self.grid_points)

    def take(self) -> list[float]:
        """The periods (s) to start now; each is handed out once."""
        started, self._queued = self._queued, []
        self._running.update(started)
        return started

    def record(self, period: float, docks: bool, outcome: str) -> None:
        """The outcome of a period handed out by take()."""
        if period not in self._running:
            raise StabilityError(f"T={period!r} s was not asked for")
        self._running.discard(period)
        self.probes.append(Probe(period, docks, outcome))
        if self._bracket is None:
            if not self._running:
                self._bracket_from_grid()
        else:
            lo, hi = self._bracket
            self._bracket = (period, hi) if docks else (lo, period)
        if self._bracket is not None and not self.done:
            self._next_point()

    def _bracket_from_grid(self) -> None:
        failing = [p.period for p in self.probes if not p.docks]
        docking = [p.period for p in self.probes if p.docks and (not failing or p.period < min(failing))]
        if not failing or not docking:
            self.done = True
            return
        self._bracket = (max(docking), min(failing))

    def _next_point(self) -> None:
        lo, hi = self._bracket
        if hi / lo <= 1 + self.tolerance:
            self.done = True
            return
        middle = _rounded(math.sqrt(lo * hi))
        self._queued = [middle if lo < middle < hi else math.sqrt(lo * hi)]

    def result(self) -> Bracket:
        """The answer so far (final once `done`)."""
        failing = [p.period for p in self.probes if not p.docks]
        hi = min(failing) if failing else None
        docking = [p.period for p in self.probes if p.docks and (hi is None or p.period < hi)]
        violations = tuple(p for p in self.probes if p.docks and hi is not None and p.period > hi)
        return Bracket(largest_docking=max(docking) if docking else None, smallest_failing=hi,
                       violations=violations, probes=tuple(self.probes))

    def expected_runs(self) -> int:
        """Runs of a search that needs the full bisection: the grid, then the halvings of the
        widest grid interval down to the tolerance (a progress total, not a promise)."""
        widest = (self.t_max / self.t_min) ** (1 / (self.grid_points - 1))
        halvings = math.ceil(math.log2(math.log(widest) / math.log1p(self.tolerance))) if \
            widest > 1 + self.tolerance else 0
        return self.grid_points + max(halvings, 0)


def describe(status: str, time: float, tracking: Tracking | None, message: str = "") -> str:
    """What a run did, for the table: "docked ...", "not settled ...", "not docked ..." (stopped
    once it could no longer dock: `message` from metrics.DockingDeadline), "diverged at t=...",
    "stopped by FMU at t=..." or the run's `status` (engine labels) at its last time `time` (s)."""
    if status == "completed" and tracking is not None:
        if tracking.docked:
            return f"docked (settled at {tracking.settling_time:.4g} s)"
        if tracking.settling_time is not None:
            return f"not settled (settled at {tracking.settling_time:.4g} s, after the {DOCKING_DEADLINE_S:g} s deadline)"
        position, orientation = tracking.final_error
        return f"not settled (final error {position:.3g} m, {orientation:.3g} rad)"
    if status == "stopped by observer" and message.startswith(DockingDeadline.CANNOT_DOCK):
        return f"not docked (above the bounds at t={time:.4g} s, after the {DOCKING_DEADLINE_S:g} s deadline)"
    if status == "stopped by observer":
        return f"diverged at t={time:.4g} s"
    return f"{status} at t={time:.4g} s"
