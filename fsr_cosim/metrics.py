"""The run metrics of docs/metrics.md, as observers of the master: summary.json["metrics"].

`metric_observers()` gives the observers ``tracking``, ``tips``, ``commands``, ``bursts`` and
``divergence`` (plus the ``RunRecord`` they read, which reports nothing). Each works on the
project's instance names (tracker, lqr, plant) and reports nothing when its columns are absent,
so that the observers run on any scenario. Definitions (docs/metrics.md):

* Sample times. In a row at t_k+1 the tracker's and the LQR's outputs were computed at the
  sample t_k (they are held over [t_k, t_k+1)); the plant's are its state at t_k+1. So the
  controllers' series are rows 1..n paired with the times t_0..t_n-1; the plant's are rows
  0..n at their own times.
* tracking: position error |e[1..2]| (m) and orientation error |e[3]| (rad), judged on the
  truth: e = target.yt_true - plant.ye, the target's true pose (without its measurement noise)
  less the end effector's, at every row's own time, where the run records both ("judged_on":
  "true pose"); else the tracker's own e (its measured error: "tracker error"). settling_time
  is the last time at which either bound is exceeded.
* tips: |u_tip| of each arm (m): peak, final, and the largest over the last FINAL_WINDOW_S.
* commands: peak |value| of every tracker.F and lqr.tau column (N, N m).
* bursts: consecutive windows of BURST_WINDOW_S of command samples, see `burst_flags`.
* divergence: a tip deflection beyond TIP_BOUND_FRACTION of the shorter arm, a non-finite
  value in a row, or the plant stopping the run on a non-finite state (logged in its FMI log
  category DIVERGENCE_CATEGORY); the first two stop the run (exit code 4).
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from master.observers import Observer
from master.outcome import COMPLETED, Outcome
from master.plan import RunPlan

from .names import (COMMAND_PREFIXES, DIVERGENCE_CATEGORY, END_EFFECTOR_COLUMNS, ERROR_COLUMNS, PLANT, TIP_COLUMNS,
                    TRUE_POSE_COLUMNS)

POSITION_BOUND_M = 1e-3
ORIENTATION_BOUND_RAD = 1e-3
DOCKING_DEADLINE_S = 1.0
FINAL_WINDOW_S = 0.5
BURST_WINDOW_S = 0.1
# alternation dominates when its variance is more than half of the window's variance:
# a^2 > s^2 / 2 with a = RMS(second difference) / 4 (the amplitude of a (-1)^k component)
# and s = RMS(deviation from the window mean), i.e. RMS(d2) / s > 2 sqrt(2) = 2.83. White
# noise gives RMS(d2) / s = sqrt(6) = 2.45 and is not counted.
BURST_RATIO = 2.0 * math.sqrt(2.0)
# an alternation below this fraction of the channel's peak |command| over the run is not a
# burst: numerical noise of the controllers' ill-conditioned solves, no effect on the plant
BURST_FLOOR = 1e-3
MIN_WINDOW_SAMPLES = 5
# a tip deflection of a tenth of the shorter arm's length: with L1 = L2 = 10 m (Eq. 65), ten
# times the largest deflection of a docking run (0.098 m), and where the plant's
# small-deflection beam model (no foreshortening) stops being a model of the arm
TIP_BOUND_FRACTION = 0.1
ARM_LENGTHS = ("L1", "L2")  # the plant's parameters of the arms' lengths (m)
TIME_TOLERANCE = 1e-9  # relative to the step, for comparisons of sample times

PLANT_PREFIX = f"{PLANT}."
NO_ERROR = {"position": None, "orientation": None}
#: the columns of the true tracking error: the target's true pose, then the end effector's
TRUTH_COLUMNS = TRUE_POSE_COLUMNS + END_EFFECTOR_COLUMNS
JUDGED_ON_TRUTH, JUDGED_ON_TRACKER = "true pose", "tracker error"


class RunRecord(Observer):
    """Keeps the metric columns of every row in a preallocated array (rows x columns).

    `names` are the recorded columns present in the run, in value-vector order."""

    name = "record"

    def __init__(self):
        self.names: list[str] = []
        self._index = np.zeros(0, dtype=int)
        self._times = np.zeros(0)
        self._table = np.zeros((0, 0))
        self._count = 0

    def columns(self, variables):
        wanted = set(ERROR_COLUMNS) | set(TRUTH_COLUMNS) | set(TIP_COLUMNS)
        return [v for v in variables if v in wanted or v.startswith(COMMAND_PREFIXES)]

    def on_start(self, system, variables, experiment):
        wanted = set(self.columns(variables))
        self._index = np.array([i for i, v in enumerate(variables) if v in wanted], dtype=int)
        self.names = [variables[i] for i in self._index]
        self._times = np.zeros(experiment.steps + 1)
        self._table = np.zeros((experiment.steps + 1, len(self.names)))
        self._count = 0

    def on_step(self, time, values):
        if self._count < len(self._times):  # a grid rounded within 1e-9 never adds a row
            self._times[self._count] = time
            self._table[self._count] = values[self._index]
            self._count += 1
        return None

    def has(self, names: Sequence[str]) -> bool:
        """Whether every column of `names` was recorded."""
        return bool(names) and set(names) <= set(self.names)

    def state(self, names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
        """(times (n,), values (n, len(names))) of state columns (the plant's): each row at
        its own time."""
        return self._times[:self._count], self._columns(names)

    def sampled(self, names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
        """(times (n,), values (n, len(names))) of a sampled FMU's outputs: the row at t_k+1
        holds what was computed at t_k, so rows 1.. are paired with the times of rows ..n-1
        (none before the first step)."""
        times, table = self._times[:self._count], self._columns(names)
        return times[:-1], table[1:]

    def tracking_errors(self) -> tuple[np.ndarray, np.ndarray, str] | None:
        """(times (n,), errors (n, 3) [m, m, rad], what they are judged on) of the tracking
        error: the true one (target.yt_true - plant.ye, each row at its own time) where both
        poses are recorded, else the tracker's e (sampled); None with neither."""
        if self.has(TRUTH_COLUMNS):
            times, poses = self.state(TRUTH_COLUMNS)
            return times, poses[:, :3] - poses[:, 3:], JUDGED_ON_TRUTH
        if self.has(ERROR_COLUMNS):
            return (*self.sampled(ERROR_COLUMNS), JUDGED_ON_TRACKER)
        return None

    def commands(self) -> tuple[list[str], np.ndarray, np.ndarray]:
        """(names, times (n,), values (n, len(names))) of the recorded tracker.F and lqr.tau
        columns, as `sampled`."""
        names = [name for name in self.names if name.startswith(COMMAND_PREFIXES)]
        return (names, *self.sampled(names))

    def _columns(self, names: Sequence[str]) -> np.ndarray:
        position = {name: column for column, name in enumerate(self.names)}
        return self._table[:self._count, [position[name] for name in names]]


class _RecordView(Observer):
    """An observer that reads a RunRecord at the end and keeps the outcome."""

    def __init__(self, record: RunRecord):
        self.record = record
        self.outcome: Outcome | None = None
        self.step_size = 0.0

    def columns(self, variables):
        return ()  # the record reads them

    def on_start(self, system, variables, experiment):
        self.step_size = experiment.step_size

    def on_end(self, outcome):
        self.outcome = outcome


class TrackingMetrics(_RecordView):
    """summary["metrics"]["tracking"]: settling time, docked, errors at 1 s and at the end."""

    name = "tracking"

    def metrics(self):
        found = self.record.tracking_errors()
        if found is None:
            return {}
        times, errors, judged_on = found
        completed = self.outcome is not None and self.outcome.status == COMPLETED
        return tracking_metrics(times, errors, completed, self.step_size) | {"judged_on": judged_on}


class DockingDeadline(Observer):
    """Stops a run as soon as it can no longer dock: at the first time after
    DOCKING_DEADLINE_S at which the tracking error (the true one where the run has it, as
    TrackingMetrics judges) is above a bound (docking needs every sample from some t <= 1 s on
    within both). For searches (sweeps, the map), where only the verdict counts: a run it
    stops is "stopped by observer" with a reason that starts with CANNOT_DOCK."""

    name = "deadline"
    CANNOT_DOCK = "cannot dock"

    def __init__(self):
        self._index = np.zeros(0, dtype=int)
        self._truth = False
        self._step_size = 0.0
        self._previous: float | None = None  # the time of the last row

    def columns(self, variables):
        return [v for v in variables if v in ERROR_COLUMNS or v in TRUTH_COLUMNS]

    def on_start(self, system, variables, experiment):
        self._truth = set(TRUTH_COLUMNS) <= set(variables)
        watched = TRUTH_COLUMNS if self._truth else ERROR_COLUMNS
        self._index = np.array([variables.index(v) for v in watched], dtype=int) \
            if set(watched) <= set(variables) else np.zeros(0, dtype=int)
        self._step_size = experiment.step_size
        self._previous = None

    def on_step(self, time, values):
        # the true error is the row's own; the row at t_k+1 holds the tracker's sample of t_k
        sample_time, self._previous = (time if self._truth else self._previous), time
        if not len(self._index) or sample_time is None or \
                sample_time <= DOCKING_DEADLINE_S + TIME_TOLERANCE * self._step_size:
            return None
        watched = values[self._index]
        e1, e2, e3 = watched[:3] - watched[3:] if self._truth else watched
        position, orientation = math.hypot(e1, e2), abs(e3)
        if position > POSITION_BOUND_M or orientation > ORIENTATION_BOUND_RAD:
            return (f"{self.CANNOT_DOCK}: the error {position:.3g} m, {orientation:.3g} rad at "
                    f"t = {sample_time:.9g} s is above the bounds after the {DOCKING_DEADLINE_S:g} s deadline")
        return None


class TipMetrics(_RecordView):
    """summary["metrics"]["tips"]: peak, final and final-window tip deflections."""

    name = "tips"

    def metrics(self):
        if not self.record.has(TIP_COLUMNS):
            return {}
        return tip_metrics(*self.record.state(TIP_COLUMNS), self.step_size)


class CommandMetrics(_RecordView):
    """summary["metrics"]["commands"]: peak |command| per tracker.F and lqr.tau column."""

    name = "commands"

    def metrics(self):
        names, _, values = self.record.commands()
        return {"peak": dict(zip(names, peaks(values)))} if names else {}


class BurstMetrics(_RecordView):
    """summary["metrics"]["bursts"]: burst windows per command column and their total."""

    name = "bursts"

    def metrics(self):
        names, times, values = self.record.commands()
        return burst_metrics(names, times, values, self.step_size) if names else {}


class DivergenceDetector(Observer):
    """summary["metrics"]["divergence"]. Stops the run at the first row with a non-finite
    value or a tip deflection beyond `tip_bound` (m), and reports as divergence a run the
    plant stopped because its state stopped being finite."""

    name = "divergence"

    def __init__(self, tip_bound: float):
        self.tip_bound = tip_bound
        self.time: float | None = None
        self.reason: str | None = None
        self._variables: Sequence[str] = ()
        self._tips = np.zeros(0, dtype=int)
        self._watched = False
        self._step_size = 0.0

    def columns(self, variables):
        """The tips; a non-finite value is looked for in every column the run records (at
        least every output that feeds a connection)."""
        return [v for v in variables if v in TIP_COLUMNS]

    def on_start(self, system, variables, experiment):
        self._variables, self._step_size = variables, experiment.step_size
        self._tips = np.array([i for i, v in enumerate(variables) if v in TIP_COLUMNS], dtype=int)
        self._watched = any(v.startswith(PLANT_PREFIX) for v in variables)
        self.time = self.reason = None

    def on_step(self, time, values):
        if self.reason is None:
            self.reason = divergence_reason(values, self._variables, self._tips, self.tip_bound, time)
            if self.reason is not None:
                self.time = time
        return self.reason

    def on_end(self, outcome):
        if self.reason is None and plant_stopped_non_finite(outcome):
            self.time, self.reason = outcome.time + self._step_size, outcome.message

    def metrics(self):
        if not self._watched:
            return {}
        return {"detected": self.reason is not None, "time": self.time, "reason": self.reason,
                "tip_bound_m": self.tip_bound}


def study_observers(plan: RunPlan) -> list[Observer]:
    """The metric observers of a run of `plan` (metric_observers): they report nothing for
    a scenario without the project's instances. Divergence is a tip deflection beyond
    TIP_BOUND_FRACTION of the plant's shorter arm L1, L2 as the run sets them (the FMU's
    start values where it does not); no tip bound without such a plant."""
    plant = plan.fmus.get(PLANT)
    arms = [plant.variables.get(name) for name in ARM_LENGTHS] if plant else []
    if not arms or None in arms:
        return metric_observers(math.inf)
    lengths = {arm.name: float(arm.start) for arm in arms}
    lengths.update({p.name: float(p.value) for p in plan.parameters
                    if p.component == PLANT and p.name in lengths})
    return metric_observers(TIP_BOUND_FRACTION * min(lengths.values()))


def metric_observers(tip_bound: float) -> list[Observer]:
    """The metric observers of a run, in the order the engine must call them (the record
    first), divergence at a tip deflection beyond `tip_bound` (m); hand them to
    SummaryWriter as sources."""
    record = RunRecord()
    return [record, TrackingMetrics(record), TipMetrics(record), CommandMetrics(record),
            BurstMetrics(record), DivergenceDetector(tip_bound)]


def tracking_metrics(times: np.ndarray, errors: np.ndarray, completed: bool, step: float) -> dict:
    """The tracking metrics from the tracker's error samples.

    times (n,) s; errors (n, 3): e[1], e[2] (m), e[3] (rad); completed: the run reached its
    stop time; step: T (s). settling_time is the last sample time at which |e[1..2]| exceeds
    POSITION_BOUND_M or |e[3]| ORIENTATION_BOUND_RAD (the first sample time if it never
    does; None when the last sample exceeds a bound); errors as {position, orientation},
    both None where there is no sample (at 1 s of a shorter run); docked: the run completed and every
    sample from some t <= DOCKING_DEADLINE_S on is within both bounds."""
    if len(times) == 0:
        return {"settling_time": None, "docked": False, "error_at_1s": dict(NO_ERROR),
                "error_final": dict(NO_ERROR)}
    position, orientation = np.hypot(errors[:, 0], errors[:, 1]), np.abs(errors[:, 2])
    above = (position > POSITION_BOUND_M) | (orientation > ORIENTATION_BOUND_RAD)
    exceeded = np.flatnonzero(above)
    if above[-1]:
        settling_time, settled_from = None, None
    elif len(exceeded):
        settling_time, settled_from = float(times[exceeded[-1]]), float(times[exceeded[-1] + 1])
    else:
        settling_time = settled_from = float(times[0])
    docked = completed and settled_from is not None and \
        settled_from <= DOCKING_DEADLINE_S + TIME_TOLERANCE * step

    def error_at(index: int) -> dict:
        return {"position": float(position[index]), "orientation": float(orientation[index])}

    at_1s = int(np.argmin(np.abs(times - DOCKING_DEADLINE_S)))
    reached = abs(times[at_1s] - DOCKING_DEADLINE_S) <= step / 2
    return {"settling_time": settling_time, "docked": bool(docked),
            "error_at_1s": error_at(at_1s) if reached else dict(NO_ERROR),
            "error_final": error_at(len(times) - 1)}


def tip_metrics(times: np.ndarray, tips: np.ndarray, step: float) -> dict:
    """Tip deflections (m) from times (n,) s and u_tip (n, 2): peak and final |u_tip| per arm,
    and the largest |u_tip| over the last FINAL_WINDOW_S of the run (all of a shorter run)."""
    if len(times) == 0:
        return {}
    magnitude = np.abs(tips)
    last = times >= times[-1] - FINAL_WINDOW_S - TIME_TOLERANCE * step
    return {"peak": peaks(tips), "final": magnitude[-1].tolist(),
            "final_window_max": magnitude[last].max(axis=0).tolist()}


def peaks(values: np.ndarray) -> list[float]:
    """max |value| of each column of values (n, m); 0 for no rows."""
    if len(values) == 0:
        return [0.0] * values.shape[1]
    return np.abs(values).max(axis=0).tolist()


def window_samples(window: float, step: float) -> int:
    """Samples per burst window: round(window / step); 0 (no windows) when fewer than
    MIN_WINDOW_SAMPLES, where a second difference cannot tell alternation from variation."""
    count = int(round(window / step))
    return count if count >= MIN_WINDOW_SAMPLES else 0


def burst_metrics(names: Sequence[str], times: np.ndarray, values: np.ndarray, step: float) -> dict:
    """Burst windows of the commands `names`, from their sample times (n,) s and values
    (n, len(names)) at the step T (s): the count per column, the total, and the start
    times (s) of the burst windows of each column that has any."""
    per_window = window_samples(BURST_WINDOW_S, step)
    flags = {name: burst_flags(values[:, column], per_window) for column, name in enumerate(names)}
    starts = times[::per_window] if per_window else times[:0]
    return {"window_s": BURST_WINDOW_S, "window_samples": per_window,
            "windows": {name: int(flag.sum()) for name, flag in flags.items()},
            "total": int(sum(flag.sum() for flag in flags.values())),
            "starts": {name: np.round(starts[:len(flag)][flag], 9).tolist()
                       for name, flag in flags.items() if flag.any()}}


def burst_flags(samples: np.ndarray, per_window: int) -> np.ndarray:
    """Which windows of a command are burst windows (bool, one per complete window).

    samples (n,): the command at its sample times; windows are consecutive blocks of
    `per_window` samples from the first (an incomplete last block is dropped). A window
    bursts when RMS(second difference) > BURST_RATIO * RMS(deviation from the window mean)
    (the sample-to-sample alternation carries more than half of its variance) and the
    alternation amplitude RMS(second difference) / 4 exceeds BURST_FLOOR times the peak
    |command| of the whole series. A smooth command sampled at T has a second difference of
    about x'' T^2, far below its variation over the window, however sharp its peaks are."""
    count = len(samples) // per_window if per_window else 0
    if count == 0:
        return np.zeros(0, dtype=bool)
    windows = samples[:count * per_window].reshape(count, per_window)
    alternation = np.sqrt(np.mean(np.diff(windows, 2, axis=1) ** 2, axis=1))
    spread = np.sqrt(np.mean((windows - windows.mean(axis=1, keepdims=True)) ** 2, axis=1))
    floor = 4.0 * BURST_FLOOR * np.max(np.abs(samples))
    return (alternation > BURST_RATIO * spread) & (alternation > floor)


def divergence_reason(values: np.ndarray, variables: Sequence[str], tips: np.ndarray,
                      tip_bound: float, time: float) -> str | None:
    """Why the row `values` at `time` (s) shows divergence, or None: a non-finite value, or
    |u_tip| (columns `tips`) beyond `tip_bound` (m)."""
    finite = np.isfinite(values)
    if not finite.all():
        names = [variables[i] for i in np.flatnonzero(~finite)[:3]]
        return f"non-finite value of {', '.join(names)} at t = {time:.9g} s"
    beyond = [i for i in tips if abs(values[i]) > tip_bound]
    if beyond:
        i = beyond[0]
        return (f"tip deflection |{variables[i]}| = {abs(values[i]):.4g} m exceeds the bound "
                f"{tip_bound:g} m at t = {time:.9g} s")
    return None


def plant_stopped_non_finite(outcome: Outcome) -> bool:
    """Whether the plant stopped the run because its state or acceleration stopped being
    finite: it logged a message in DIVERGENCE_CATEGORY before its call failed."""
    failure = outcome.failure
    return failure is not None and failure.instance == PLANT and failure.logged(DIVERGENCE_CATEGORY)
