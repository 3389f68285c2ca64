"""What a flight engineer asks of the paper's final scheme (docking_case2), as sweeps
(fsr_cosim.sweep): how wrong the model may be, how long the gains may be held, what one sample
of computation delay does, how slowly the LQR may run, how much target-measurement noise the
loop takes. `run_studies` runs them into out/flight/<study>/; `studies_tables` reads them back
for docs/findings.md.
"""
from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from master.api import CouplingOption, Override, RunOptions
from master.plan import delay
from master.plotting import DPI, new_figure

from .cluster import dask_client
from .figures import read_run
from .metrics import DOCKING_DEADLINE_S, ORIENTATION_BOUND_RAD, POSITION_BOUND_M
from .names import END_EFFECTOR_COLUMNS, TIP_COLUMNS, TRUE_POSE_COLUMNS
from .runs import RunRequest, run_apart
from .search import BisectSpec
from .sweep import sweep_on
from .monte_carlo import monte_carlo_on, parse_sample
from .sweep_files import SWEEP_JSON, SWEEP_PNG
from .sweep_keys import apply
from .sweep_lines import Line
from .verdict import judge

EDGES, RUNS_PNG = "edges", "runs.png"
EDGE_COLUMNS = (*TRUE_POSE_COLUMNS, *END_EFFECTOR_COLUMNS, *TIP_COLUMNS)

SCENARIO = "docking_case2"
DELAY_TOLERANT = (Override("tracker", "delay_compensation", 1),)


@dataclass(frozen=True)
class Study:
    """One sweep of the flight studies: its folder name, what it asks, the options of every
    run (overrides, delays, rates; step in s), the varied keys and the bisection."""

    name: str
    what: str
    step: float | None = None
    overrides: tuple[Override, ...] = ()
    delays: tuple[CouplingOption, ...] = ()
    rates: tuple[CouplingOption, ...] = ()
    vary: tuple[tuple[str, tuple[int | float, ...]], ...] = ()
    bisect: BisectSpec | None = None

    def request(self, ssp: Path) -> RunRequest:
        return RunRequest(ssp / f"{SCENARIO}.ssp", RunOptions(step_size=self.step, overrides=self.overrides,
                                                              delays=self.delays, rates=self.rates))


EI = "plant.EI1+plant.EI2"
STEP_RANGE = (1e-4, 3e-3)
STUDIES = (
    Study("model_EI_softer", "plant arms softer than the design model (EI1 = EI2)", bisect=BisectSpec(EI, 1e4, 2e3)),
    Study("model_EI_stiffer", "plant arms stiffer than the design model (EI1 = EI2)", bisect=BisectSpec(EI, 1e4, 1e5)),
    Study("model_m3_lighter", "a lighter payload m3 than the design model's 2 kg", bisect=BisectSpec("plant.m3", 2.0, 0.1)),
    Study("model_m3_heavier", "a heavier payload m3 than the design model's 2 kg", bisect=BisectSpec("plant.m3", 2.0, 40.0)),
    Study("gain_hold", "LQR gains held for a period (s), T = 1 ms",
          bisect=BisectSpec("lqr.gain_update_period", 1e-3, 10.0)),
    Study("gain_hold_T1.25ms", "LQR gains held for a period (s), T = 1.25 ms (below the map's threshold)",
          step=1.25e-3, bisect=BisectSpec("lqr.gain_update_period", 1.25e-3, 10.0)),
    Study("delay_tracker", "one sample of computation delay on the tracker", delays=(delay("tracker", 1),),
          bisect=BisectSpec("step", *STEP_RANGE)),
    Study("delay_lqr", "one sample of computation delay on the LQR", delays=(delay("lqr", 1),),
          bisect=BisectSpec("step", *STEP_RANGE)),
    Study("delay_both", "one sample of computation delay on the tracker and the LQR",
          delays=(delay("tracker", 1), delay("lqr", 1)), bisect=BisectSpec("step", *STEP_RANGE)),
    Study("delay_tracker_tolerant", "one sample of delay on the tracker, the tracker predicting over it",
          delays=(delay("tracker", 1),), overrides=DELAY_TOLERANT, bisect=BisectSpec("step", *STEP_RANGE)),
    Study("lqr_rate", "the LQR every M-th sample of the tracker's T = 1 ms", vary=(("rate:lqr", (1, 2, 5, 10)),)),
    Study("target_noise", "measurement noise on the target pose (standard deviation, m and rad)",
          bisect=BisectSpec("target.noise_std", 1e-6, 1e-2)),
)


def run_studies(ssp: Path, out: Path, workers: int, progress: bool = False,
                studies: Sequence[Study] = STUDIES) -> None:
    """Every study's sweep into out/<study name>/, on one local Dask cluster, then the runs
    at its edges again with their time series, and the study's figure (RUNS_PNG)."""
    with dask_client(workers, None) as client:
        for study in studies:
            base = study.request(ssp)
            lines = sweep_on(client, base, study.vary, study.bisect, out / study.name, progress)
            edges = edge_requests(study, base, lines, out / study.name / EDGES)
            results = run_apart([request for _, request in edges], workers)
            draw_edges(study, [(label, request.out, result) for (label, request), result in zip(edges, results)],
                       out / study.name / RUNS_PNG)


def edge_values(study: Study, lines: Sequence[Line]) -> list[tuple[str, object]]:
    """The (label, value) of the study's last docking and first failing run: the bracket's
    two edges of a bisection, or along a one-key grid the last value that docks before the
    first that fails (either may be missing: nothing docked, or nothing failed)."""
    if study.bisect is not None:
        line, = lines
        bracket = line.search.result()
        found = [("docks", bracket.largest_docking), ("fails", bracket.smallest_failing)]
    else:
        (key, _), = study.vary
        docked = [line.values[key] for line in lines if line.runs[0]["docked"]]
        failed = [line.values[key] for line in lines if not line.runs[0]["docked"]]
        found = [("docks", docked[-1] if docked else None), ("fails", failed[0] if failed else None)]
    return [(label, value) for label, value in found if value is not None]


def edge_requests(study: Study, base: RunRequest, lines: Sequence[Line],
                  folder: Path) -> list[tuple[str, RunRequest]]:
    """The edge runs of a finished study of `base`, each run to its end (no deadline) with the
    columns of its figure written into folder/<label>."""
    key = study.bisect.key if study.bisect is not None else study.vary[0][0]
    return [(f"{label} at {key}={value:.4g}" if isinstance(value, float) else f"{label} at {key}={value}",
             replace(apply(base, key, value), out=folder / label, columns=EDGE_COLUMNS))
            for label, value in edge_values(study, lines)]


def draw_edges(study: Study, runs: Sequence[tuple[str, Path, object]], path: Path) -> None:
    """The study's figure: the true position and orientation error and the tip deflections
    over time of its last docking and first failing run, the bounds dotted, so that the way a
    run fails is seen (where it stops, the divergence or the FMU that stopped it)."""
    figure = new_figure(height=7.5)
    position, orientation, tips = figure.subplots(3, 1, sharex=True)
    for (label, folder, result), color in zip(runs, ("tab:blue", "tab:red")):
        run = read_run(folder)
        error = run.vector("target.yt_true", 3) - run.vector("plant.ye", 3)
        shown = f"{label}: {judge(result).outcome}"
        position.semilogy(run.times, np.hypot(error[:, 0], error[:, 1]), color=color, label=shown)
        orientation.semilogy(run.times, np.abs(error[:, 2]), color=color)
        for arm, style in ((1, "-"), (2, "--")):
            tips.plot(run.times, run.columns[f"plant.u_tip[{arm}]"], color=color, linestyle=style,
                      label=f"arm {arm}" if color == "tab:blue" else None)
    for axes, bound in ((position, POSITION_BOUND_M), (orientation, ORIENTATION_BOUND_RAD)):
        axes.axhline(bound, color="black", linestyle=":", linewidth=1)
        axes.axvline(DOCKING_DEADLINE_S, color="0.6", linestyle=":", linewidth=1)
    position.set_ylabel("|position error| (m)")
    orientation.set_ylabel("|orientation error| (rad)")
    tips.set_ylabel("tip deflection u_tip (m)")
    tips.set_xlabel("time (s)")
    position.legend(fontsize="small")
    tips.legend(fontsize="small")
    position.set_title(f"{study.name}: {study.what}", fontsize="medium")
    for axes in (position, orientation, tips):
        axes.grid(alpha=0.3)
    figure.savefig(path, dpi=DPI)


# ---------------------------------------------------------------------- the Monte Carlo of the schemes
#: one sample of computation delay on both controllers or none; the flight variant is told
#: the delay it gets (docs/flight-variant.md), drawn with the same value
DELAY = "delay:tracker+delay:lqr"
DECLARED_DELAY = f"{DELAY}+tracker.delay_compensation+tracker.command_lead+lqr.delay_samples"
#: the flight engineer's uncertainty: arms 20 % softer to 3 times stiffer, payload 1-4 kg, the
#: delay, target noise up to 1e-3 (m, rad); {delay} is the scheme's delay key
MONTE_CARLO_SAMPLES = ("plant.EI1+plant.EI2=uniform:8000:30000", "plant.m3=uniform:1:4", "{delay}=choice:0,1",
                       "target.noise_std=uniform:0:0.001")
#: (folder, scenario, what, delay key) of each scheme, run on the same draws
SCHEMES = (("paper_scheme", SCENARIO, "the paper's final scheme (docking_case2)", DELAY),
           ("flight_variant", "docking_flight", "the flight variant (docking_flight)", DECLARED_DELAY))
MONTE_CARLO_RUNS, MONTE_CARLO_SEED = 200, 1
MONTE_CARLO = "monte_carlo"
#: how the failures are broken down: (label, key, the draws that fall on the first side)
FAILURE_SPLITS = (("delay", DELAY, lambda v: v == 0, "none", "one sample"),
                  ("arms", "plant.EI1+plant.EI2", lambda v: v < 1e4, "softer than designed", "stiffer"),
                  ("payload", "plant.m3", lambda v: v < 2.0, "below 2 kg", "2 kg or more"),
                  ("noise", "target.noise_std", lambda v: v < 5e-4, "below 5e-4", "5e-4 or more"))


def run_monte_carlo(ssp: Path, out: Path, workers: int, progress: bool = False,
                    runs: int = MONTE_CARLO_RUNS, seed: int = MONTE_CARLO_SEED) -> None:
    """Each scheme of SCHEMES on the same `runs` draws of MONTE_CARLO_SAMPLES into
    out/monte_carlo/<scheme>, on one local Dask cluster of `workers`."""
    with dask_client(workers, None) as client:
        for folder, scenario, _, delay_key in SCHEMES:
            samples = [parse_sample(text.format(delay=delay_key)) for text in MONTE_CARLO_SAMPLES]
            monte_carlo_on(client, RunRequest(ssp / f"{scenario}.ssp"), samples, runs, seed,
                           out / MONTE_CARLO / folder, progress)


def monte_carlo_table(out: Path) -> str:
    """A markdown table of the schemes' Monte Carlo: runs, docked, the probability with its
    95 % interval, and the docking rate on either side of each failure split."""
    header = ["scheme", "runs", "docked", "P(dock) [95 % interval]",
              *(f"{label}: {first} / {second}" for label, _, _, first, second in FAILURE_SPLITS)]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for folder, _, what, delay_key in SCHEMES:
        document = read_study(out / MONTE_CARLO, folder)
        if document is None:
            lines.append(f"| {what} | (not run) |" + " |" * (len(header) - 2))
            continue
        low, high = document["docking_probability_interval"]
        runs = [({DELAY if key == delay_key else key: value for key, value in line["values"].items()},
                 line["runs"][0]["docked"]) for line in document["lines"]]
        splits = [_split_rates(runs, key, first_side) for _, key, first_side, _, _ in FAILURE_SPLITS]
        lines.append(f"| {what} | {document['runs']} | {document['docked']} | "
                     f"{document['docking_probability']:.3f} [{low:.3f}, {high:.3f}] | " + " | ".join(splits) + " |")
    return "\n".join(lines)


def _split_rates(runs, key: str, first_side) -> str:
    """"docked/runs on the first side / on the other" of one split of the draws."""
    def rate(chosen):
        return f"{sum(docked for _, docked in chosen)}/{len(chosen)}"
    first = [(values, docked) for values, docked in runs if first_side(values[key])]
    other = [(values, docked) for values, docked in runs if not first_side(values[key])]
    return f"{rate(first)} / {rate(other)}"


def monte_carlo_figures(out: Path) -> dict[str, Path]:
    """{scheme folder: its sweep.png (the draws, docked and failed)} of the schemes run."""
    return {folder: out / MONTE_CARLO / folder / SWEEP_PNG for folder, _, _, _ in SCHEMES
            if (out / MONTE_CARLO / folder / SWEEP_PNG).is_file()}


def read_study(out: Path, name: str) -> dict | None:
    """The sweep.json of one study, None when it was not run."""
    path = out / name / SWEEP_JSON
    return json.loads(path.read_text(encoding="utf-8")) if path.is_file() else None


def edges(document: dict | None) -> dict:
    """The bracket of a one-line bisection: docking_edge, failing_edge, failing_run, and the
    stepping wall time (s) of the run at the docking edge and of the run at the start value."""
    if document is None:
        return {}
    line, = document["lines"]
    bracket = dict(line["bracket"])
    wall = {run["value"]: run["wall_s"] for run in line["runs"]}
    start = document["bisect"]["docking"]
    return bracket | {"runs": len(line["runs"]), "start": start, "wall_at_start_s": wall.get(start),
                      "wall_at_docking_edge_s": wall.get(bracket["docking_edge"])}


def figure_paths(out: Path, studies: Sequence[Study] = STUDIES) -> dict[str, Path]:
    """{study name: its figure of the edge runs (RUNS_PNG)} of the studies that were run."""
    return {s.name: out / s.name / RUNS_PNG for s in studies if (out / s.name / RUNS_PNG).is_file()}


# ---------------------------------------------------------------------- tables for docs/findings.md
def number_text(value, digits: int = 3) -> str:
    """A value for a table of docs/findings.md: "-" for none, yes/no, `digits` significant."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    return f"{value:.{digits}g}" if isinstance(value, (int, float)) else str(value)


def bisection_table(out: Path, rows: Sequence[tuple[str, str]], unit: str, scale: float = 1.0) -> str:
    """A markdown table of one-line bisections: (study name, label) rows; the edges shown in
    `unit` (values times `scale`)."""
    lines = [f"| study | docks up to [{unit}] | fails from [{unit}] | the failing run | runs |",
             "|---|---|---|---|---|"]
    for name, label in rows:
        bracket = edges(read_study(out, name))
        if not bracket:
            lines.append(f"| {label} | (not run) | | | |")
            continue
        def shown(value):
            return number_text(None if value is None else value * scale, 4)
        lines.append(f"| {label} | {shown(bracket['docking_edge'])} | {shown(bracket['failing_edge'])} | "
                     f"{bracket['failing_run'] or '-'} | {bracket['runs']} |")
    return "\n".join(lines)


def grid_table(out: Path, name: str, key: str) -> str:
    """A markdown table of a one-key grid study: value, outcome, settling time, tip peaks."""
    document = read_study(out, name)
    if document is None:
        return "(not run)"
    lines = [f"| {key} | outcome | docked | settling [s] | tip peaks [m] | stepping wall [s] |",
             "|---|---|---|---|---|---|"]
    for line in document["lines"]:
        run, = line["runs"]
        lines.append(f"| {line['values'][key]} | {run['outcome']} | {number_text(run['docked'], 4)} | "
                     f"{number_text(run['settling_time_s'], 4)} | {number_text(run['tip_peak_1_m'], 3)} / "
                     f"{number_text(run['tip_peak_2_m'], 3)} | {number_text(run['wall_s'], 3)} |")
    return "\n".join(lines)


def gain_hold_speed(out: Path) -> str:
    """The stepping wall time of the run with gains every sample and of the run at the
    longest hold that docks, in words."""
    bracket = edges(read_study(out, "gain_hold"))
    if not bracket or bracket.get("wall_at_docking_edge_s") is None:
        return "(not run)"
    return (f"stepping wall time {number_text(bracket['wall_at_start_s'], 3)} s with the gains of every sample, "
            f"{number_text(bracket['wall_at_docking_edge_s'], 3)} s with the longest hold that docks "
            f"({number_text(bracket['docking_edge'], 4)} s)")


def tables(out: Path) -> dict[str, str]:
    """The placeholders of the flight section of docs/findings.template.md."""
    return {
        "{{FLIGHT_MODEL}}": bisection_table(out, [
            ("model_EI_softer", "plant arms softer, EI1 = EI2 (design 1e4 N m^2)"),
            ("model_EI_stiffer", "plant arms stiffer, EI1 = EI2 (design 1e4 N m^2)"),
            ("model_m3_lighter", "lighter payload m3 (design 2 kg)"),
            ("model_m3_heavier", "heavier payload m3 (design 2 kg)")], "N m^2 or kg"),
        "{{FLIGHT_GAINS}}": bisection_table(out, [("gain_hold", "LQR gains held, T = 1 ms"),
                                                  ("gain_hold_T1.25ms", "LQR gains held, T = 1.25 ms")], "s"),
        "{{FLIGHT_GAINS_SPEED}}": gain_hold_speed(out),
        "{{FLIGHT_DELAY}}": bisection_table(out, [
            ("delay_tracker", "one sample on the tracker"), ("delay_lqr", "one sample on the LQR"),
            ("delay_both", "one sample on both"),
            ("delay_tracker_tolerant", "one sample on the tracker, which predicts over it")], "ms", 1e3),
        "{{FLIGHT_RATE}}": grid_table(out, "lqr_rate", "rate:lqr"),
        "{{FLIGHT_NOISE}}": bisection_table(out, [("target_noise", "target pose noise, standard deviation")],
                                            "m, rad"),
        "{{FLIGHT_MONTE_CARLO}}": monte_carlo_table(out),
    }
