"""What a sweep writes (fsr_cosim.sweep): sweep.csv (a row per run: the line's values, the
bisected value, outcome, docked and the metrics), sweep.json (the definition, every line with
its runs and, for a bisection, its bracket), sweep.png, and runs/<line>/<value>/ with each
run's summary.json and probe.json (the verdict).
"""
from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

from master.plotting import DPI, new_figure

from .runs import RunRequest
from .search import BisectSpec
from .sweep_lines import Line, ProbeResult

SWEEP_CSV, SWEEP_JSON, SWEEP_PNG = "sweep.csv", "sweep.json", "sweep.png"
RUN_FIELDS = ("outcome", "docked", "settling_time_s", "error_at_1s_m", "error_at_1s_rad",
              "tip_peak_1_m", "tip_peak_2_m", "divergence_time_s", "wall_s")


def run_row(value, probe: ProbeResult) -> dict:
    """One run's figures for sweep.csv: outcome, docked, settling, error at 1 s, tip peaks,
    divergence time (None where the run has no such metric), the stepping loop's wall time."""
    metrics = probe.result.metrics if probe.result else {}
    tracking, tips, divergence = metrics.get("tracking", {}), metrics.get("tips", {}), metrics.get("divergence", {})
    at_1s = tracking.get("error_at_1s") or {}
    peaks = (tips.get("peak") or [None, None]) + [None, None]
    wall = probe.result.outcome.stepping_wall_time_s if probe.result else None
    return {"value": value, "outcome": probe.outcome, "docked": probe.docks,
            "settling_time_s": tracking.get("settling_time"), "error_at_1s_m": at_1s.get("position"),
            "error_at_1s_rad": at_1s.get("orientation"), "tip_peak_1_m": peaks[0], "tip_peak_2_m": peaks[1],
            "divergence_time_s": divergence.get("time"), "wall_s": wall}


def write_run(folder: Path, probe: ProbeResult) -> None:
    """probe.json (the verdict) and, for a run that ran, its summary.json into `folder`."""
    folder.mkdir(parents=True, exist_ok=True)
    verdict = {"docks": probe.docks, "outcome": probe.outcome}
    (folder / "probe.json").write_text(json.dumps(verdict, indent=2) + "\n", encoding="utf-8")
    if probe.result is not None:
        (folder / "summary.json").write_text(json.dumps(probe.result.summary, indent=2) + "\n", encoding="utf-8")


def write_sweep(lines: Sequence[Line], keys: Sequence[str], bisect: BisectSpec | None,
                base: RunRequest, out: Path, plot: bool = True) -> None:
    """sweep.csv, sweep.json and (unless not `plot`: a study that draws its own) sweep.png of
    finished lines."""
    bisected = [bisect.key] if bisect else []
    with open(out / SWEEP_CSV, "w", newline="", encoding="utf-8") as file:
        writer = csv.writer(file)
        writer.writerow(["line", *keys, *bisected, *RUN_FIELDS])
        for line in lines:
            for run in line.runs:
                writer.writerow([line.name, *(line.values[k] for k in keys), *([run["value"]] if bisect else []),
                                 *("" if run[f] is None else run[f] for f in RUN_FIELDS)])
    document = {"scenario": str(base.scenario.name), "base": request_document(base), "vary": list(keys),
                "bisect": asdict(bisect) if bisect else None,
                "lines": [{"name": line.name, "values": line.values, "bracket": _bracket(line),
                           "runs": line.runs} for line in lines]}
    (out / SWEEP_JSON).write_text(json.dumps(document, indent=2) + "\n", encoding="utf-8")
    if plot:
        _plot(lines, keys, bisect, base.scenario.stem, out / SWEEP_PNG)


def _bracket(line: Line) -> dict | None:
    found = line.search.result()
    return None if found is None else found.edges()


def request_document(request: RunRequest) -> dict:
    """A request's options as JSON data (overrides as INSTANCE.PARAM=VALUE, couplings as
    INSTANCE=N)."""
    options = request.options
    return {"step": options.step_size, "stop": options.stop_time, "algorithm": options.algorithm,
            "sets": [str(o) for o in options.overrides],
            "delays": [f"{c.component}={c.value}" for c in options.delays],
            "rates": [f"{c.component}={c.value}" for c in options.rates], "variant": options.variant}


def _plot(lines: Sequence[Line], keys: Sequence[str], bisect: BisectSpec | None, title: str, path: Path) -> None:
    """With a bisection: the docking and failing edge of each line; without: settling time
    (docked, blue) or the divergence/stop (red) against the first varied key, one series per
    combination of the others."""
    figure = new_figure(height=4.5)
    axes = figure.add_subplot()
    if bisect:
        brackets = [(line.name, _bracket(line)) for line in lines]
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


def _number(value):
    try:
        return float(value)
    except (TypeError, ValueError):
        return value
