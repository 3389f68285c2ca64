"""Sweeps on Dask: a grid of runs over the values of some keys (--vary), each grid point
optionally a bisection on one more key (--bisect) for the boundary where docking stops.

A key is a parameter ``INSTANCE.PARAM`` (or several set to the same value, joined by ``+``:
``plant.EI1+plant.EI2``) or a coupling option: ``step`` (T, s), ``stop`` (s), ``algorithm``,
``delay:INSTANCE`` (samples), ``rate:INSTANCE`` (multiple of T). A run is a
RunRequest (fsr_cosim.runs) judged by its own tracking metrics (docs/metrics.md). Each line's
next run is submitted as soon as its last one returned, so the lines' searches run
concurrently. The stability map (fsr_cosim.stability_map) is one sweep: a line per variant,
bisection on ``step``. The runs go to the workers with the scenario as data and come back
as data (fsr_cosim.cluster): a cluster needs no disk in common with the client.

Output folder: sweep.csv (a row per run: the line's values, the bisected value, outcome,
docked and the metrics), sweep.json (the definition, every line with its runs and, for a
bisection, its bracket), sweep.png, and runs/<line>/<value>/ with each run's summary.json and
probe.json (the verdict).
"""
from __future__ import annotations

import csv
import itertools
import json
import math
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from master.errors import MasterError, Problem, SspError
from master.plotting import DPI, new_figure

from .cluster import RETRIES, ClusterError, dask_client, scenario_folder, scenarios_on_workers
from .runs import RunRequest, run_here
from .stability import PERIOD_DIGITS, Bisection, Bracket, StabilityError, describe, tracking_of_metrics

SWEEP_CSV, SWEEP_JSON, SWEEP_PNG = "sweep.csv", "sweep.json", "sweep.png"
COUPLING_KEYS = ("delay:", "rate:")
RUN_FIELDS = ("outcome", "docked", "settling_time_s", "error_at_1s_m", "error_at_1s_rad",
              "tip_peak_1_m", "tip_peak_2_m", "divergence_time_s", "wall_s")


# ---------------------------------------------------------------------- keys and values
def apply(request: RunRequest, key: str, value: str) -> RunRequest:
    """`request` with `key` (see the module docstring) set to the text `value`."""
    if key in ("step", "stop"):
        return replace(request, **{key: float(value)})
    if key == "algorithm":
        return replace(request, algorithm=value)
    for prefix in COUPLING_KEYS:
        if key.startswith(prefix):
            field_name = f"{prefix[:-1]}s"
            return replace(request, **{field_name: (*getattr(request, field_name), f"{key[len(prefix):]}={value}")})
    return replace(request, sets=(*request.sets, *(f"{name}={value}" for name in key.split("+"))))


def check_key(key: str, location: str) -> list[Problem]:
    """Problems with the shape of a key (the scenario checks the names when it runs)."""
    if key in ("step", "stop", "algorithm"):
        return []
    if key.startswith(COUPLING_KEYS):
        return [] if key.partition(":")[2] else [Problem(location, f"{key!r}: no instance after the colon")]
    if all(component and name for component, _, name in (part.partition(".") for part in key.split("+"))):
        return []
    return [Problem(location, f"{key!r} is not INSTANCE.PARAM[+INSTANCE.PARAM...], step, stop, algorithm, "
                              "delay:INSTANCE or rate:INSTANCE")]


def parse_vary(text: str) -> tuple[str, tuple[str, ...]]:
    """``KEY=V1,V2,...`` -> (key, values); SspError for another shape."""
    key, equals, values = text.partition("=")
    items = tuple(v.strip() for v in values.split(",")) if equals else ()
    problems = check_key(key, f"--vary {text}")
    if not items or not all(items):
        problems.append(Problem(f"--vary {text}", "expected KEY=V1,V2,..."))
    if len(set(items)) != len(items):
        problems.append(Problem(f"--vary {text}", "a value is given twice"))
    if problems:
        raise SspError(problems)
    return key, items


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


def parse_bisect(text: str, tolerance: float, grid_points: int) -> BisectSpec:
    """``KEY=DOCKING:FAILING`` (positive numbers) -> BisectSpec; SspError for another shape."""
    key, equals, ends = text.partition("=")
    first, colon, second = ends.partition(":")
    problems = check_key(key, f"--bisect {text}")
    try:
        docking, failing = float(first), float(second)
    except ValueError:
        docking = failing = math.nan
    if not (equals and colon) or not (0 < docking < math.inf and 0 < failing < math.inf) or docking == failing:
        problems.append(Problem(f"--bisect {text}", "expected KEY=DOCKING:FAILING, two different numbers > 0 "
                                                    "(the value that docks first)"))
    if problems:
        raise SspError(problems)
    return BisectSpec(key, docking, failing, tolerance, grid_points)


class LogSearch:
    """A Bisection (fsr_cosim.stability: docking below the threshold) in the coordinate
    u = x (docking at the small end) or u = 1 / x (docking at the large end); take() and
    record() speak x, rounded to PERIOD_DIGITS significant digits."""

    def __init__(self, spec: BisectSpec):
        self.inverted = spec.docking > spec.failing
        lo, hi = (1 / spec.docking, 1 / spec.failing) if self.inverted else (spec.docking, spec.failing)
        self.bisection = Bisection(lo, hi, spec.tolerance, spec.grid_points)
        self._u_of: dict[float, float] = {}

    def _x(self, u: float) -> float:
        return float(f"{1 / u:.{PERIOD_DIGITS}g}") if self.inverted else u

    def take(self) -> list[float]:
        values = []
        for u in self.bisection.take():
            x = self._x(u)
            self._u_of[x] = u
            values.append(x)
        return values

    def record(self, value: float, docks: bool, outcome: str) -> None:
        self.bisection.record(self._u_of[value], docks, outcome)

    @property
    def done(self) -> bool:
        return self.bisection.done

    def expected_runs(self) -> int:
        return self.bisection.expected_runs()

    def bracket(self) -> dict:
        """The docking edge and the failing edge (x), and the runs, as JSON data."""
        result: Bracket = self.bisection.result()
        def x(u):
            return None if u is None else self._x(u)
        return {"docking_edge": x(result.largest_docking), "failing_edge": x(result.smallest_failing),
                "failing_run": result.failing_outcome,
                "violations": [self._x(p.period) for p in result.violations]}


class SingleRun:
    """The search of a grid point without bisection: one run."""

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

    def bracket(self) -> None:
        return None


# ---------------------------------------------------------------------- runs
@dataclass(frozen=True)
class ProbeResult:
    """What a run did: whether it docked, a one-line outcome and its summary (the document
    of summary.json; None when the scenario could not be run as asked, `error` then says why)."""

    docks: bool
    outcome: str
    summary: dict | None
    error: str | None = None


def run_probe(request: RunRequest) -> ProbeResult:
    """Run `request` in this (worker) process, recording only what the metrics read, and judge
    docking. Bad input is returned, not judged."""
    try:
        summary = run_here(request)
    except MasterError as error:
        return ProbeResult(False, "bad input", None, str(error))
    tracking = tracking_of_metrics(summary["metrics"].get("tracking", {}))
    return ProbeResult(tracking.docked, describe(summary["status"], summary["time"], tracking, summary["message"]),
                       summary)


def run_probe_on_worker(digest: str, request: RunRequest) -> ProbeResult:
    """run_probe on a Dask worker, of the scenario with this digest that the worker holds
    (fsr_cosim.cluster) in place of the client's path in `request`."""
    return run_probe(replace(request, scenario=scenario_folder(digest)))


@dataclass
class Line:
    """One line of a sweep: a name, the values of the varied keys (text), the request they
    make, the search along the bisected key (or a single run) and the runs so far."""

    name: str
    values: dict[str, str]
    request: RunRequest
    search: LogSearch | SingleRun
    runs: list[dict] = field(default_factory=list)

    def request_for(self, value, key: str | None) -> RunRequest:
        """The run of `value` of the bisected `key` (None: the line's one run). A bisection
        only needs the verdict: its runs stop as soon as they can no longer dock."""
        if value is None:
            return self.request
        return replace(apply(self.request, key, repr(value)), stop_when_undockable=True)


def grid_lines(base: RunRequest, vary: Sequence[tuple[str, tuple[str, ...]]],
               bisect: BisectSpec | None) -> list[Line]:
    """A line per combination of the --vary values (one line when nothing varies)."""
    keys = [key for key, _ in vary]
    lines = []
    for combination in itertools.product(*(values for _, values in vary)):
        request = base
        for key, value in zip(keys, combination):
            request = apply(request, key, value)
        name = "_".join(f"{key}={value}" for key, value in zip(keys, combination)) or "base"
        lines.append(Line(_safe(name), dict(zip(keys, combination)), request,
                          bisect.search() if bisect else SingleRun()))
    return lines


def _safe(name: str) -> str:
    """A folder name: the characters of a key and a value that a file system takes."""
    return "".join(c if c.isalnum() or c in "=._-+" else "_" for c in name)


def run_lines(client, lines: Sequence[Line], key: str | None, out: Path, label: str, progress: bool) -> None:
    """Run every line's search to its end on `client`, writing each run into out/runs. The
    workers are checked and given the scenarios first (fsr_cosim.cluster.scenarios_on_workers);
    a run on a worker that dies is run again on another."""
    with scenarios_on_workers(client, [(line.request.scenario, line.request.variant) for line in lines]) as digests:
        _search(client, digests, lines, key, out, label, progress)


def _search(client, digests: dict[Path, str], lines: Sequence[Line], key: str | None, out: Path, label: str,
            progress: bool) -> None:
    from distributed import KilledWorker, as_completed
    from tqdm import tqdm
    by_name = {line.name: line for line in lines}
    pending = as_completed(loop=client.loop)
    running = {}

    def submit(line: Line) -> None:
        for value in line.search.take():
            request = line.request_for(value, key)
            future = client.submit(run_probe_on_worker, digests[request.scenario], request, pure=False,
                                   key=f"probe-{line.name}-{value!r}", retries=RETRIES)
            running[future.key] = (line.name, value)
            pending.add(future)

    for line in lines:
        submit(line)
    total = sum(line.search.expected_runs() for line in lines)
    with tqdm(total=total, unit="run", desc=label, disable=not progress, file=sys.stderr) as bar:
        for future in pending:
            name, value = running.pop(future.key)
            at = f" at {key}={value!r}" if value is not None else ""
            try:
                result: ProbeResult = future.result()
            except KilledWorker as error:
                raise ClusterError(f"{name}{at}: lost: {error.allowed_failures + 1} worker(s) died running it, "
                                   f"the last {error.last_worker.address}") from error
            if result.error is not None:
                raise StabilityError(f"{name}{at}: {result.error}")
            line = by_name[name]
            _write_run(out / "runs" / name / ("run" if value is None else f"{key}_{value!r}"), result)
            line.search.record(value, result.docks, result.outcome)
            line.runs.append(_run_row(value, result))
            bar.update()
            bar.set_postfix_str(f"{name}{at}: {result.outcome}", refresh=False)
            if not line.search.done:
                submit(line)
            if bar.n >= bar.total and pending.count():
                bar.total = bar.n + pending.count()


def _run_row(value, result: ProbeResult) -> dict:
    """One run's figures for sweep.csv: outcome, docked, settling, error at 1 s, tip peaks,
    divergence time (None where the run has no such metric), the stepping loop's wall time."""
    summary = result.summary or {}
    metrics = summary.get("metrics", {})
    tracking, tips, divergence = metrics.get("tracking", {}), metrics.get("tips", {}), metrics.get("divergence", {})
    at_1s = tracking.get("error_at_1s") or {}
    peaks = (tips.get("peak") or [None, None]) + [None, None]
    return {"value": value, "outcome": result.outcome, "docked": result.docks,
            "settling_time_s": tracking.get("settling_time"), "error_at_1s_m": at_1s.get("position"),
            "error_at_1s_rad": at_1s.get("orientation"), "tip_peak_1_m": peaks[0], "tip_peak_2_m": peaks[1],
            "divergence_time_s": divergence.get("time"), "wall_s": summary.get("stepping_wall_time_s")}


def _write_run(folder: Path, result: ProbeResult) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    verdict = {"docks": result.docks, "outcome": result.outcome}
    (folder / "probe.json").write_text(json.dumps(verdict, indent=2) + "\n", encoding="utf-8")
    if result.summary is not None:
        (folder / "summary.json").write_text(json.dumps(result.summary, indent=2) + "\n", encoding="utf-8")


# ---------------------------------------------------------------------- the sweep command
def sweep(base: RunRequest, vary: Sequence[tuple[str, tuple[str, ...]]], bisect: BisectSpec | None,
          out: Path, workers: int | None = None, scheduler: str | None = None,
          progress: bool = True) -> list[Line]:
    """Run the sweep on a Dask client of its own and write sweep.csv, sweep.json and sweep.png
    into `out`."""
    if bisect is not None and bisect.key in dict(vary):
        raise SspError([Problem(f"--bisect {bisect.key}", "the bisected key is also varied")])
    with dask_client(workers, scheduler) as client:
        return sweep_on(client, base, vary, bisect, out, progress)


def sweep_on(client, base: RunRequest, vary: Sequence[tuple[str, tuple[str, ...]]], bisect: BisectSpec | None,
             out: Path, progress: bool = True) -> list[Line]:
    """`sweep` on a given Dask client (several sweeps can share one cluster)."""
    lines = grid_lines(base, vary, bisect)
    out.mkdir(parents=True, exist_ok=True)
    run_lines(client, lines, bisect.key if bisect else None, out, "sweep", progress)
    write_sweep(lines, [key for key, _ in vary], bisect, base, out)
    return lines


def write_sweep(lines: Sequence[Line], keys: Sequence[str], bisect: BisectSpec | None,
                base: RunRequest, out: Path) -> None:
    """sweep.csv, sweep.json and sweep.png of finished lines."""
    bisected = [bisect.key] if bisect else []
    with open(out / SWEEP_CSV, "w", newline="", encoding="utf-8") as file:
        writer = csv.writer(file)
        writer.writerow(["line", *keys, *bisected, *RUN_FIELDS])
        for line in lines:
            for run in line.runs:
                writer.writerow([line.name, *(line.values[k] for k in keys), *([run["value"]] if bisect else []),
                                 *("" if run[f] is None else run[f] for f in RUN_FIELDS)])
    document = {"scenario": str(base.scenario.name), "base": _request_dict(base), "vary": list(keys),
                "bisect": asdict(bisect) if bisect else None,
                "lines": [{"name": line.name, "values": line.values, "bracket": line.search.bracket(),
                           "runs": line.runs} for line in lines]}
    (out / SWEEP_JSON).write_text(json.dumps(document, indent=2) + "\n", encoding="utf-8")
    _plot(lines, keys, bisect, base.scenario.stem, out / SWEEP_PNG)


def _request_dict(request: RunRequest) -> dict:
    return {"step": request.step, "stop": request.stop, "algorithm": request.algorithm,
            "sets": list(request.sets), "delays": list(request.delays), "rates": list(request.rates),
            "variant": request.variant}


def _plot(lines: Sequence[Line], keys: Sequence[str], bisect: BisectSpec | None, title: str, path: Path) -> None:
    """With a bisection: the docking and failing edge of each line; without: settling time
    (docked, blue) or the divergence/stop (red) against the first varied key, one series per
    combination of the others."""
    figure = new_figure(height=4.5)
    axes = figure.add_subplot()
    if bisect:
        brackets = [(line.name, line.search.bracket()) for line in lines]
        axes.set_yscale("log")
        for edge, marker, color, label in (("docking_edge", "o", "tab:blue", "docks"),
                                           ("failing_edge", "v", "tab:red", "fails")):
            found = [(name, bracket[edge]) for name, bracket in brackets if bracket[edge] is not None]
            axes.scatter([name for name, _ in found], [value for _, value in found], marker=marker, color=color,
                         label=label)  # a line whose edge is none (nothing failed) shows none
        axes.set_ylabel(bisect.key)
        axes.set_title(f"{title}: the boundary of docking in {bisect.key}", fontsize="medium")
        axes.tick_params(axis="x", labelrotation=20)
    else:
        key = keys[0] if keys else None
        axes.set_xlabel(key or "run")
        axes.set_ylabel("settling time (s); red: did not dock")
        groups: dict[tuple, list[Line]] = {}
        for line in lines:
            groups.setdefault(tuple(line.values[k] for k in keys[1:]), []).append(line)
        for group, members in groups.items():
            xs = [_number(line.values.get(key, line.name)) for line in members]
            ys = [line.runs[0]["settling_time_s"] if line.runs[0]["docked"] else math.nan for line in members]
            axes.plot(xs, ys, "o-", label=", ".join(f"{k}={v}" for k, v in zip(keys[1:], group)) or None)
            failed = [x for x, line in zip(xs, members) if not line.runs[0]["docked"]]
            axes.scatter(failed, [0.0] * len(failed), marker="x", color="tab:red", zorder=3)
        axes.axhline(1.0, color="black", linestyle=":", linewidth=1)
        axes.set_title(f"{title}: settling time over {key}", fontsize="medium")
        if len(keys) > 1:
            axes.legend(fontsize="small")
    axes.grid(alpha=0.3)
    figure.savefig(path, dpi=DPI)


def _number(text: str):
    try:
        return float(text)
    except ValueError:
        return text
