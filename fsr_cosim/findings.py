"""The findings writer: run every scenario and study of docs/findings.md and write the
document from their results: `master findings`.

What is computed and what is typed: every table, every figure and the margins of the
model-error paragraph (fsr_cosim.sensitivity, `elastic_margins`, `light_payload_rates`) are
written from the runs and analyses each time; the other numbers of the running text
(docs/findings.template.md) were read off those tables and figures when the text was written,
and are typed there.

Each run is a RunRequest in a process of its own (fsr_cosim.runs.run_apart), the stability
map a `make_map`; the figures are drawn from the runs' results. With run=False the document
is rewritten from the runs already in the output folder.
"""
from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from master.api import Override, RunOptions
from master.outcome import COMPLETED

from . import flight
from .flight import number_text
from .figures import bursting_figure, read_run, run_figures
from .runs import RunRequest, run_apart
from .stability import DEFAULT_VARIANTS
from .stability_map import MAP_JSON, MAP_PNG, MapSettings, make_map

XI0_ZERO = tuple(Override("plant", f"q0[{i}]", 0.0) for i in range(7, 17))
TIP_ACCELERATION_ON = Override("tracker", "tip_acceleration", 1)
MAP_SETTINGS = MapSettings(t_min=1e-4, t_max=1e-2, tolerance=0.05, grid_points=2, stop_time=None)


@dataclass(frozen=True)
class Run:
    """One run of the findings: a scenario, its stop time, parameter overrides, step, algorithm."""

    name: str
    scenario: str
    what: str
    stop: float | None = None
    overrides: tuple[Override, ...] = ()
    step: float | None = None
    algorithm: str | None = None

    def request(self, ssp: Path, out: Path) -> RunRequest:
        options = RunOptions(step_size=self.step, stop_time=self.stop, algorithm=self.algorithm,
                             overrides=self.overrides)
        return RunRequest(ssp / f"{self.scenario}.ssp", options, out=out / self.name)


SCENARIO_RUNS = [
    Run("docking_case1", "docking_case1", "final scheme, case 1, T = 1 ms"),
    Run("docking_case2", "docking_case2", "final scheme, case 2, T = 1 ms"),
    Run("docking_paper_T", "docking_paper_T", "docking_case2 at the paper's T = 1 ms"),
    Run("bursting", "bursting", "original law, rigid plant, T = 2 ms"),
    Run("bursting_1ms", "bursting", "original law, rigid plant, T = 1 ms", step=1e-3),
    Run("bursting_fine", "bursting", "original law, rigid plant, T = 0.1 ms", step=1e-4),
    Run("bursting_modified", "bursting", "modified law, eps_sat = 0.04 = delta_i T, rigid plant, T = 2 ms",
        overrides=(Override.at("tracker.algorithm", 2), Override.at("tracker.eps_sat", 0.04))),
    Run("bursting_modified_narrow", "bursting", "modified law, eps_sat = 0.02, rigid plant, T = 2 ms",
        overrides=(Override.at("tracker.algorithm", 2),)),
    Run("instability", "instability", "Eq. (50) compensation, T = 1 ms"),
    Run("instability_fine", "instability", "Eq. (50) compensation, T = 0.1 ms", step=1e-4, stop=0.5),
    Run("no_vibration_control", "no_vibration_control", "LQR disabled, T = 1 ms"),
]

STUDY_RUNS = [
    Run("tip_acceleration", "docking_paper_T", "J_u qdd_u term on (Eq. 38), T = 1 ms", stop=2.0,
        overrides=(TIP_ACCELERATION_ON,)),
    Run("tip_acceleration_xi0", "docking_paper_T", "term on, xi(0) = 0", stop=2.0,
        overrides=(TIP_ACCELERATION_ON, *XI0_ZERO)),
    Run("tip_acceleration_tau1ms", "docking_paper_T", "term on, low-pass tau = 1 ms", stop=2.0,
        overrides=(TIP_ACCELERATION_ON, Override.at("tracker.tip_acceleration_tau", 0.001))),
    Run("tip_acceleration_tau5ms", "docking_paper_T", "term on, low-pass tau = 5 ms", stop=2.0,
        overrides=(TIP_ACCELERATION_ON, Override.at("tracker.tip_acceleration_tau", 0.005))),
    Run("tip_acceleration_tau50ms", "docking_paper_T", "term on, low-pass tau = 50 ms", stop=2.0,
        overrides=(TIP_ACCELERATION_ON, Override.at("tracker.tip_acceleration_tau", 0.05))),
    Run("jacobi", "docking_paper_T", "Jacobi coupling (one sample of delay), T = 1 ms", stop=2.0,
        algorithm="jacobi"),
    Run("design_M_e", "docking_paper_T", "LQR designed on M_e (Eq. 51), T = 1 ms", stop=2.0,
        overrides=(Override.at("lqr.design_model", 0),)),
    Run("design_full_star", "docking_paper_T", "LQR on M_e*, C_e*, K_e* (Eqs. 62-63), T = 1 ms", stop=2.0,
        overrides=(Override.at("lqr.design_model", 2),)),
]


def summary(out: Path, run: Run) -> dict:
    path = out / run.name / "summary.json"
    return json.loads(path.read_text()) if path.is_file() else {"status": "missing"}


def outcome(s: dict) -> str:
    """How the run ended, in words: completed, or what stopped it and when."""
    if s.get("status") == COMPLETED:
        return f"completed ({number_text(s.get('time'))} s)"
    divergence = s.get("metrics", {}).get("divergence", {})
    if divergence.get("detected"):
        return f"diverged at {number_text(divergence.get('time'))} s: {divergence.get('reason')}"
    return f"{s.get('status')} at {number_text(s.get('time'))} s: {s.get('message', '')}"


def row(run: Run, s: dict) -> list[str]:
    m = s.get("metrics", {})
    tracking, tips, bursts = m.get("tracking", {}), m.get("tips", {}), m.get("bursts", {})
    at_1s, final = tracking.get("error_at_1s", {}), tracking.get("error_final", {})
    return [f"`{run.name}`", run.what, outcome(s), number_text(tracking.get("docked")),
            number_text(tracking.get("settling_time")),
            f"{number_text(at_1s.get('position'))} / {number_text(at_1s.get('orientation'))}",
            f"{number_text(final.get('position'))} / {number_text(final.get('orientation'))}",
            " / ".join(number_text(v) for v in tips.get("peak", [])) or "-",
            " / ".join(number_text(v) for v in tips.get("final", [])) or "-",
            number_text(bursts.get("total")), number_text(s.get("wall_time_s"))]


HEADER = ["run", "what", "outcome", "docked", "settling [s]", "error at 1 s [m / rad]",
          "final error [m / rad]", "tip peak [m]", "tip final [m]", "burst windows", "wall [s]"]


def table(runs: list[Run], out: Path) -> str:
    lines = ["| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    lines += ["| " + " | ".join(row(run, summary(out, run))) + " |" for run in runs]
    return "\n".join(lines)


def burst_mean_table(out: Path) -> str:
    """In every burst window of the 2 ms run's Fx: the alternation's amplitude and the window
    mean against the fine-step run's mean over the same window (the paper: "its mean value is
    close to the results of the corresponding continuous-time system")."""
    bursting = next(run for run in SCENARIO_RUNS if run.name == "bursting")
    starts = summary(out, bursting)["metrics"]["bursts"]["starts"].get("tracker.F[1]", [])
    coarse, fine = read_run(out / "bursting"), read_run(out / "bursting_fine")
    lines = ["| window [s] | alternation amplitude [N] | mean at 2 ms [N] | mean at 0.1 ms [N] | difference / amplitude |",
             "|---|---|---|---|---|"]
    for start in starts:
        (tc, fc), (tf, ff) = (coarse.times, coarse.columns["tracker.F[1]"]), (fine.times, fine.columns["tracker.F[1]"])
        inside_c, inside_f = (tc > start) & (tc <= start + 0.1), (tf > start) & (tf <= start + 0.1)
        amplitude = np.abs(np.diff(fc[inside_c], 2)).max() / 4.0
        mean_c, mean_f = fc[inside_c].mean(), ff[inside_f].mean()
        lines.append(f"| {start:.1f}-{start + 0.1:.1f} | {amplitude:.3g} | {mean_c:.4g} | {mean_f:.4g} | "
                     f"{abs(mean_c - mean_f) / amplitude:.2g} |")
    return "\n".join(lines)


def loop_gain_table() -> str:
    """rho of the tip-acceleration loop at Eq. (67) against the initial deflection."""
    from .analysis import start_loop_gain
    lines = ["| xi(0) on every function | measured tip acceleration [m/s^2] | rho(L) per sample |",
             "|---|---|---|"]
    for xi0 in (0.0, 0.0025, 0.005, 0.01):
        gain, tip_acc = start_loop_gain(xi0)
        rho = float(np.abs(np.linalg.eigvals(gain)).max())
        lines.append(f"| {xi0} | {tip_acc[0]:.3g}, {tip_acc[1]:.3g} | {rho:.3g} |")
    return "\n".join(lines)


def elastic_margins() -> dict[str, str]:
    """The placeholders of the model-error paragraph, computed by fsr_cosim.sensitivity on the
    linearised sampled loop at Eq. (67) (T = 1 ms, the final scheme's LQR)."""
    from .sensitivity import critical_ei_factor, elastic_loop_radius, robot_with, stiffness_left
    design = robot_with(1.0)
    softer = ", ".join(f"{elastic_loop_radius(robot_with(1.0 - d), design):.5g} at {100 * d:g} % softer"
                       for d in (0.025, 0.1, 0.2))
    stiffer = ", ".join(f"{elastic_loop_radius(robot_with(f), design):.4g} at {f:g} times"
                        for f in (3.0, 10.0))
    mu = stiffness_left(design)
    return {"{{EI_RADIUS_DESIGN}}": f"{elastic_loop_radius(design, design):.5g}",
            "{{EI_CRITICAL}}": f"{critical_ei_factor(0.98, 1.0):.4g}",
            "{{STIFFNESS_LEFT}}": f"{100 * mu[0]:.2g} % and {100 * mu[1]:.2g} %",
            "{{EI_RADII_SOFTER}}": f"{softer} per sample",
            "{{EI_RADII_STIFFER}}": f"{stiffer} the stiffness"}


def flight_variant_margins() -> str:
    """A markdown table of what each means of the flight variant does to the linearised loop
    at Eq. (67) (fsr_cosim.sensitivity, T = 1 ms; radii per sample, below 1 is stable): the
    paper's scheme against the flight variant's choice, one row a means."""
    from fsr.robot import Robot
    from .sensitivity import (FLIGHT_LQR, delayed_elastic_radius, elastic_loop_radius, flight_design,
                              predictor_loop_radius, robot_with, scheduled_band_radius)
    paper, flight = Robot(), flight_design()
    def radius(value):
        return f"{value:.5g}"
    rows = [(f"elastic loop, arms {f:g} x the nominal EI",
             radius(elastic_loop_radius(robot_with(f), paper)),
             radius(elastic_loop_radius(robot_with(f), flight, settings=FLIGHT_LQR)),
             "the LQR designed on arms at 0.8 of the nominal EI, Eqs. (62)-(63)") for f in (0.8, 1.0, 3.0)]
    rows.append(("elastic loop, moments one sample late (nominal arms)",
                 radius(delayed_elastic_radius(Robot(), paper)),
                 radius(predictor_loop_radius(Robot(), flight, 1, settings=FLIGHT_LQR)),
                 "the delay-augmented gain (lqr.delay_samples = 1)"))
    rows.append(("the tracker's band, one command held over two samples",
                 radius(scheduled_band_radius(20.0, 0.02, 5.5, 1e-3, 2)),
                 radius(scheduled_band_radius(20.0, 0.04, 5.5, 1e-3, 2)),
                 "eps_sat = 0.04 with a command every second sample"))
    rows.append(("the tracker's band, one sample of delay on the tracker",
                 radius(scheduled_band_radius(20.0, 0.02, 5.5, 1e-3, 1, 1)),
                 radius(scheduled_band_radius(20.0, 0.04, 5.5, 1e-3, 2, 2, True)),
                 "the law predicting over the commands in flight"))
    lines = ["| loop | the paper's scheme | the flight variant | by |", "|---|---|---|---|"]
    lines += [f"| {loop} | {ours} | {theirs} | {means} |" for loop, ours, theirs, means in rows]
    return "\n".join(lines)


def light_payload_rates() -> str:
    """Eq. (64)'s spurious real eigenvalue [1/s] at 2.0 s of the linearised whole loop, with
    the payload m3 = 0.99 kg against the design's 2 kg (fsr_cosim.sensitivity.SampledLoop)."""
    from .sensitivity import SampledLoop, design_model_rate, robot_with
    rates = {}
    for m3 in (0.99, 2.0):
        loop = SampledLoop(plant=robot_with(1.0, m3))
        state = loop.run(loop.initial_state(), 2000)
        rates[m3] = design_model_rate(robot_with(1.0), state.q[:6], state.qd[:6], np.zeros(6), 1)
    return f"{rates[0.99]:.0f} /s with 0.99 kg against {rates[2.0]:.0f} /s with 2 kg"


def map_table(out: Path) -> str:
    """The stability map that `master map` wrote into out/map, as a table."""
    path = out / "map" / MAP_JSON
    if not path.is_file():
        return "(not run)"
    data = json.loads(path.read_text())
    lines = ["| variant | what | largest T that docks [ms] | smallest T that fails [ms] | the failing run | runs |",
             "|---|---|---|---|---|---|"]
    for entry in data["variants"]:
        lo, hi = entry.get("largest_docking_T_s"), entry.get("smallest_failing_T_s")
        lines.append(f"| `{entry['variant']}` | {entry.get('description', '')} | "
                     f"{number_text(lo * 1e3 if lo else None, 4)} | {number_text(hi * 1e3 if hi else None, 4)} | "
                     f"{entry.get('failing_run') or '-'} | {entry.get('runs')} |")
    return "\n".join(lines)


def draw_figures(repo: Path, out: Path) -> None:
    """The paper-like figures (as `master report`), the map's figure and the flight studies'
    sweep figures (flight_<study>.png), into docs/figures."""
    figures = repo / "docs" / "figures"
    for name in ("docking_case1", "docking_case2"):
        run_figures(read_run(out / name), figures)
    bursting_figure(read_run(out / "bursting"), read_run(out / "bursting_fine"), figures / "fig3_bursting.png")
    (figures / MAP_PNG).write_bytes((out / "map" / MAP_PNG).read_bytes())
    for name, path in flight.figure_paths(out / "flight").items():
        (figures / f"flight_{name}.png").write_bytes(path.read_bytes())
    for name, path in flight.monte_carlo_figures(out / "flight").items():
        (figures / f"monte_carlo_{name}.png").write_bytes(path.read_bytes())


def write_findings(repo: Path, out: Path, jobs: int = 2, run: bool = True) -> Path:
    """Run everything (unless not `run`) into `out` and write repo/docs/findings.md from
    repo/docs/findings.template.md; -> the document's path."""
    out.mkdir(parents=True, exist_ok=True)
    runs = SCENARIO_RUNS + STUDY_RUNS
    if run:
        ssp = repo / "build" / "ssp"
        print(f"{len(runs)} runs, {jobs} at a time", file=sys.stderr)
        run_apart([r.request(ssp, out) for r in runs], jobs)
        make_map(ssp / "docking_case2.ssp", DEFAULT_VARIANTS, MAP_SETTINGS, out / "map", workers=jobs,
                 progress=sys.stderr.isatty())
        flight.run_studies(ssp, out / "flight", jobs, progress=sys.stderr.isatty())
        flight.run_monte_carlo(ssp, out / "flight", jobs, progress=sys.stderr.isatty())
    draw_figures(repo, out)
    template = (repo / "docs" / "findings.template.md").read_text(encoding="utf-8")
    text = (template.replace("{{SCENARIOS}}", table(SCENARIO_RUNS, out))
            .replace("{{STUDIES}}", table(STUDY_RUNS, out))
            .replace("{{LOOP_GAIN}}", loop_gain_table())
            .replace("{{MAP}}", map_table(out))
            .replace("{{BURST_MEANS}}", burst_mean_table(out))
            .replace("{{LIGHT_PAYLOAD_RATES}}", light_payload_rates())
            .replace("{{FLIGHT_VARIANT_MARGINS}}", flight_variant_margins()))
    for placeholder, value in elastic_margins().items():
        text = text.replace(placeholder, value)
    for placeholder, rows in flight.tables(out / "flight").items():
        text = text.replace(placeholder, rows)
    document = repo / "docs" / "findings.md"
    document.write_text(text, encoding="utf-8")
    return document
