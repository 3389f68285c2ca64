"""The searches of the studies, with no knowledge of what is searched: the bisection for
the boundary where docking stops, on a log scale, and the single run of a grid point.

A search is a state machine behind one small interface: `take()` hands out the values to run
now (each once), `record(value, docks, outcome)` takes a run's verdict, `done` says when it
has its answer, `expected_runs()` a progress total and `result()` the answer (a Bracket, or
None for a single run). The sweeps (fsr_cosim.sweep) drive any of them; the stability map is
a sweep of Bisections on the step.

The bisection assumes that docking is monotonic in the searched value (docks below a
threshold, fails above). It probes a log-spaced grid between t_min and t_max (the two ends by
default), takes as bracket the smallest failing value and the largest docking value below it,
then bisects that bracket on a log scale, one probe at a time, until hi / lo <= 1 +
tolerance. A docking grid point above a failing one contradicts the assumption and is
reported (Bracket.violations), never hidden.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from master.errors import MasterError

DIGITS = 4  # significant digits of a probed value: readable folder names, still << 5 % apart


class SearchError(MasterError):
    """A search cannot be made as asked (bad bracket, tolerance or grid, a value not asked for)."""


@dataclass(frozen=True)
class Probe:
    """One run of the search: the value searched (the step T in s, a stiffness, ...),
    whether it docked, and what it did."""

    value: float
    docks: bool
    outcome: str


@dataclass(frozen=True)
class Bracket:
    """The search's answer: the largest value known to dock and the smallest known to fail
    (None when no probe docked / none failed), the docking probes above a failing one
    (monotonicity violations) and every probe in the order recorded."""

    largest_docking: float | None
    smallest_failing: float | None
    violations: tuple[Probe, ...]
    probes: tuple[Probe, ...]

    @property
    def failing_outcome(self) -> str | None:
        """What the run at smallest_failing did."""
        return next((p.outcome for p in self.probes if p.value == self.smallest_failing), None)

    def edges(self) -> dict:
        """The docking edge, the failing edge, the failing run and the violating values, as
        JSON data (sweep.json's "bracket")."""
        return {"docking_edge": self.largest_docking, "failing_edge": self.smallest_failing,
                "failing_run": self.failing_outcome, "violations": [p.value for p in self.violations]}


def log_grid(t_min: float, t_max: float, points: int) -> list[float]:
    """`points` >= 2 values log-evenly spaced from t_min to t_max, ends exact."""
    if not (0 < t_min < t_max and math.isfinite(t_max)):
        raise SearchError(f"need 0 < t_min < t_max, got t_min={t_min!r}, t_max={t_max!r}")
    if points < 2:
        raise SearchError(f"the grid needs at least its two ends, got {points} points")
    inner = [_rounded(t_min * (t_max / t_min) ** (i / (points - 1))) for i in range(1, points - 1)]
    return [t_min, *inner, t_max]


def _rounded(value: float) -> float:
    return float(f"{value:.{DIGITS - 1}e}")


@dataclass
class Bisection:
    """The search along one line, as a state machine: `take()` gives the values to run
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
            raise SearchError(f"relative tolerance must be in (0, 10), got {self.tolerance!r}")
        self._queued = log_grid(self.t_min, self.t_max, self.grid_points)

    def take(self) -> list[float]:
        """The values to start now; each is handed out once."""
        started, self._queued = self._queued, []
        self._running.update(started)
        return started

    def record(self, value: float, docks: bool, outcome: str) -> None:
        """The outcome of a value handed out by take()."""
        if value not in self._running:
            raise SearchError(f"{value!r} was not asked for")
        self._running.discard(value)
        self.probes.append(Probe(value, docks, outcome))
        if self._bracket is None:
            if not self._running:
                self._bracket_from_grid()
        else:
            lo, hi = self._bracket
            self._bracket = (value, hi) if docks else (lo, value)
        if self._bracket is not None and not self.done:
            self._next_point()

    def _bracket_from_grid(self) -> None:
        failing = [p.value for p in self.probes if not p.docks]
        docking = [p.value for p in self.probes if p.docks and (not failing or p.value < min(failing))]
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
        failing = [p.value for p in self.probes if not p.docks]
        hi = min(failing) if failing else None
        docking = [p.value for p in self.probes if p.docks and (hi is None or p.value < hi)]
        violations = tuple(p for p in self.probes if p.docks and hi is not None and p.value > hi)
        return Bracket(largest_docking=max(docking) if docking else None, smallest_failing=hi,
                       violations=violations, probes=tuple(self.probes))

    def expected_runs(self) -> int:
        """Runs of a search that needs the full bisection: the grid, then the halvings of the
        widest grid interval down to the tolerance (a progress total, not a promise)."""
        widest = (self.t_max / self.t_min) ** (1 / (self.grid_points - 1))
        halvings = math.ceil(math.log2(math.log(widest) / math.log1p(self.tolerance))) if \
            widest > 1 + self.tolerance else 0
        return self.grid_points + max(halvings, 0)


@dataclass(frozen=True)
class BisectSpec:
    """Bisection of `key` from `docking` (a value expected to dock) towards `failing` (one
    expected to fail), log scale, until the bracket is within `tolerance` (relative), after
    probing `grid_points` log-spaced values (2: the two ends)."""

    key: str
    docking: float
    failing: float
    tolerance: float = 0.05
    grid_points: int = 2

    def search(self) -> "LogSearch":
        return LogSearch(self)


class LogSearch:
    """A Bisection (docking below the threshold) in the coordinate u = x (docking at the small
    end) or u = 1 / x (docking at the large end); take(), record() and result() speak x,
    rounded to DIGITS significant digits."""

    def __init__(self, spec: BisectSpec):
        self.inverted = spec.docking > spec.failing
        lo, hi = (1 / spec.docking, 1 / spec.failing) if self.inverted else (spec.docking, spec.failing)
        self._bisection = Bisection(lo, hi, spec.tolerance, spec.grid_points)
        self._u_of: dict[float, float] = {}

    def _x(self, u: float) -> float:
        return float(f"{1 / u:.{DIGITS}g}") if self.inverted else u

    def take(self) -> list[float]:
        values = []
        for u in self._bisection.take():
            x = self._x(u)
            self._u_of[x] = u
            values.append(x)
        return values

    def record(self, value: float, docks: bool, outcome: str) -> None:
        self._bisection.record(self._u_of[value], docks, outcome)

    @property
    def done(self) -> bool:
        return self._bisection.done

    def expected_runs(self) -> int:
        return self._bisection.expected_runs()

    def result(self) -> Bracket:
        """The bracket in x: the docking edge is `largest_docking`, the failing edge
        `smallest_failing`, whichever end of the x axis docks."""
        found = self._bisection.result()
        def x(u):
            return None if u is None else self._x(u)
        def probes(chosen):
            return tuple(Probe(self._x(p.value), p.docks, p.outcome) for p in chosen)
        return Bracket(largest_docking=x(found.largest_docking), smallest_failing=x(found.smallest_failing),
                       violations=probes(found.violations), probes=probes(found.probes))


class SingleRun:
    """The search of a grid point without bisection: one run, with no bracket."""

    def __init__(self):
        self._taken = False
        self.done = False

    def take(self) -> list[None]:
        if self._taken:
            return []
        self._taken = True
        return [None]

    def record(self, value, docks: bool, outcome: str) -> None:
        self.done = True

    def expected_runs(self) -> int:
        return 1

    def result(self) -> None:
        return None
