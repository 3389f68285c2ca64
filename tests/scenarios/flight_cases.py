"""The cases of issue 25 for the paper's final scheme (docking_case2) and the flight variant
(docking_flight), each run judged on the true error to the target (Eq. 66 less the plant's
y_e, with the docking contract of docs/metrics.md), never on the tracker's measured one.

    python -m tests.scenarios.flight_cases SSP_FOLDER [OUT]

runs them (SSP_FOLDER: the packed scenarios of `master build`, build/ssp) and prints the
table of docs/flight-variant.md.
"""
from __future__ import annotations

import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fsr_cosim.figures import read_run
from fsr_cosim.names import END_EFFECTOR_COLUMNS, TRUE_POSE_COLUMNS
from fsr_cosim.runs import RunRequest, run_apart
from master.api import CouplingOption, Override, RunOptions, RunResult
from master.plan import delay, rate
from tests.scenarios.generator import make_scenarios

PAPER, FLIGHT = "docking_case2", "docking_flight"
DELAY = (delay("tracker", 1), delay("lqr", 1))
#: the flight variant's declaration of that delay (ssp/make_scenarios.py FLIGHT_DELAY)
FLIGHT_DELAY_SETS = tuple(Override(instance, name, value)
                          for instance, values in make_scenarios.FLIGHT_DELAY.items()
                          for name, value in values.items())
SOFTER = (Override("plant", "EI1", 8000.0), Override("plant", "EI2", 8000.0))
NOISE = (Override("target", "noise_std", 1e-3), Override("target", "seed", 7))


def payload(m3: float, instance: str = "plant") -> Override:
    return Override(instance, "m3", m3)


@dataclass(frozen=True)
class Case:
    """One case: its name and the overrides, delays and rates of every scheme; with a delay
    the flight variant also declares it (FLIGHT_DELAY_SETS)."""

    name: str
    overrides: tuple[Override, ...] = ()
    delays: tuple[CouplingOption, ...] = ()
    rates: tuple[CouplingOption, ...] = ()

    def request(self, archives: dict[str, Path], scenario: str, out: Path) -> RunRequest:
        declared = FLIGHT_DELAY_SETS if self.delays and scenario == FLIGHT else ()
        options = RunOptions(overrides=self.overrides + declared, delays=self.delays, rates=self.rates)
        return RunRequest(archives[scenario], options, out=out, columns=(*END_EFFECTOR_COLUMNS, *TRUE_POSE_COLUMNS))


CASES = (
    Case("nominal"),
    Case("one sample of delay on both controllers", delays=DELAY),
    Case("arms 20 % softer (EI 8000 N m^2)", overrides=SOFTER),
    Case("arms 3 times stiffer (EI 30000 N m^2)", overrides=(Override("plant", "EI1", 30000.0),
                                                           Override("plant", "EI2", 30000.0))),
    Case("payload m3 = 1 kg", overrides=(payload(1.0),)),
    Case("payload m3 = 4 kg", overrides=(payload(4.0),)),
    Case("LQR at half rate", rates=(rate("lqr", 2),)),
    Case("target noise 1e-3 m, rad", overrides=NOISE),
    Case("delay on both, arms 20 % softer, m3 = 4 kg", overrides=SOFTER + (payload(4.0),), delays=DELAY),
    Case("the same, the tracker's design m3 = 4 kg", overrides=SOFTER + (payload(4.0), payload(4.0, "tracker")),
         delays=DELAY),
)
#: the cases issue 25 asks for (the last of CASES is not one: it explains the one before)
ISSUE_CASES = CASES[:-1]


@dataclass(frozen=True)
class Ablation:
    """One means of the flight variant taken back (or, named "(added)", a setting added): its
    name, the overrides that revert it on docking_flight, the case (a name of CASES) that
    needs it, and whether it acts in the nominal case too (then its cost there is measured)."""

    name: str
    reverted: tuple[Override, ...]
    needed_by: str
    nominal: bool = True


CASE = {case.name: case for case in CASES}
ABLATIONS = (
    Ablation("LQR designed on EI = 8000 N m^2", (Override("lqr", "EI1", 10000.0), Override("lqr", "EI2", 10000.0)),
             CASES[2].name),
    Ablation("Eqs. (62)-(63) design model", (Override("lqr", "design_model", 1),), CASES[3].name),
    Ablation("Eq. (59) from the realised acceleration", (Override("lqr", "compensation", 2),), CASES[1].name),
    Ablation("tracker command every second sample", (Override("tracker", "command_period", 1),), CASES[6].name),
    Ablation("band eps_sat = 0.04", (Override("tracker", "eps_sat", 0.02),), CASES[8].name),
    Ablation("delay-augmented LQR gain", (Override("lqr", "delay_samples", 0),), CASES[1].name, nominal=False),
    Ablation("tracker command lead", (Override("tracker", "command_lead", 0),), CASES[1].name, nominal=False),
    Ablation("(added) the delay declared, the host adding none", FLIGHT_DELAY_SETS, CASES[0].name),
)


def ablation_requests(archives: dict[str, Path], root: Path) -> list[tuple[str, str, RunRequest]]:
    """(ablation name, case name, request) of every ablation on the case that needs it and,
    where it acts there, on the nominal case; the reverted sets after the case's own."""
    out = []
    for i, ablation in enumerate(ABLATIONS):
        names = [ablation.needed_by] + ([CASES[0].name] if ablation.nominal and ablation.needed_by != CASES[0].name else [])
        for j, name in enumerate(names):
            request = CASE[name].request(archives, FLIGHT, root / f"ablation-{i}-{j}")
            out.append((ablation.name, name,
                        request.with_options(overrides=request.options.overrides + ablation.reverted)))
    return out


def run_ablations(archives: dict[str, Path], root: Path, jobs: int = 2) -> dict[tuple[str, str], dict]:
    """{(ablation name, case name): outcome} (see ablation_requests)."""
    requests = ablation_requests(archives, root)
    results = run_apart([request for *_, request in requests], jobs=jobs)
    return {(name, case): outcome(result, request.out)
            for (name, case, request), result in zip(requests, results)}


def last_second(out: Path) -> tuple[float, float]:
    """The largest true position [m] and orientation [rad] error, target.yt_true - plant.ye,
    over the last second of the run in `out` (its results.csv)."""
    run = read_run(out)
    error = run.vector("target.yt_true", 3) - run.vector("plant.ye", 3)
    last = run.times >= run.times[-1] - 1.0
    return float(np.hypot(error[last, 0], error[last, 1]).max()), float(np.abs(error[last, 2]).max())


def outcome(result: RunResult, out: Path) -> dict:
    """One run's row: docked and settling_time [s] as the metrics judge them (on the true
    error), the largest true error over the last second, the peaks of |F| (the tracker's six
    commands) and |tau| (the LQR's ten moments) [N, N m], the status text, and the LQR FMU's
    time per base step [ms]."""
    peaks, tracking = result.metrics["commands"]["peak"], result.metrics["tracking"]
    assert tracking["judged_on"] == "true pose"
    return {"docked": tracking["docked"], "settling_time": tracking["settling_time"],
            "last_second": last_second(out),
            "F_peak": max(v for k, v in peaks.items() if k.startswith("tracker.F[")),
            "tau_peak": max(v for k, v in peaks.items() if k.startswith("lqr.tau[")),
            "status": result.outcome.message or result.outcome.status,
            "lqr_ms": 1e3 * result.outcome.fmu_time_s["lqr"] / max(result.outcome.steps, 1)}


def run_cases(archives: dict[str, Path], root: Path, scenarios=(PAPER, FLIGHT), cases=CASES,
              jobs: int = 2) -> dict[tuple[str, str], dict]:
    """{(case name, scenario): outcome} of every case on every scenario, runs in root."""
    keys = [(case, scenario) for case in cases for scenario in scenarios]
    outs = [root / f"{scenario}-{i}" for i, (_, scenario) in enumerate(keys)]
    requests = [case.request(archives, scenario, out) for (case, scenario), out in zip(keys, outs)]
    results = run_apart(requests, jobs=jobs)
    return {(case.name, scenario): outcome(result, out)
            for (case, scenario), result, out in zip(keys, results, outs)}


def _cell(row: dict) -> str:
    settled = "-" if row["settling_time"] is None else f"{row['settling_time']:.3f}"
    return (f"{'yes' if row['docked'] else 'no'} | {settled} | {row['F_peak']:.4g} | "
            f"{row['tau_peak']:.4g}")


def table(results: dict[tuple[str, str], dict], cases=CASES) -> str:
    """The markdown table of docs/flight-variant.md."""
    lines = ["| case | paper: docks | settling [s] | peak abs F [N, N m] | peak abs tau [N m] "
             "| flight: docks | settling [s] | peak abs F [N, N m] | peak abs tau [N m] "
             "| flight: largest error in the last second [m, rad] |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for case in cases:
        flight = results[case.name, FLIGHT]
        lines.append(f"| {case.name} | {_cell(results[case.name, PAPER])} | {_cell(flight)} | "
                     f"{flight['last_second'][0]:.2g}, {flight['last_second'][1]:.2g} |")
    return "\n".join(lines)


def ablation_table(results: dict[tuple[str, str], dict], flight: dict[tuple[str, str], dict]) -> str:
    """The markdown table of what each means buys and costs: docking_flight with the means
    taken back, against docking_flight, on the case that needs it and on the nominal case."""
    lines = ["| means taken back (or added) | case | docks | settling [s] | peak abs F | peak abs tau "
             "| flight variant: docks | settling [s] | peak abs F | peak abs tau |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for (name, case), row in results.items():
        lines.append(f"| {name} | {case} | {_cell(row)} | {_cell(flight[case, FLIGHT])} |")
    return "\n".join(lines)


def analysis() -> list[tuple[str, float]]:
    """The linearised-loop numbers of docs/flight-variant.md (fsr_cosim.sensitivity), named."""
    from fsr.robot import Robot
    from fsr_cosim import sensitivity as s
    paper, flight = Robot(), s.flight_design()
    alpha = 5.5  # [1/s] about alpha_i at Eq. (67)'s start
    moving = (np.array([4.950812715, -7.730397623, 0.2147657938, 1.882302578, 1.296289077, 0.8477588175]),
              np.array([5.034948452, 3.844047846, 0.2374217404, 0.3502089536, -0.2283418149, 0.471244558]),
              np.array([0.4225629764, 2.638310319, 0.1308996939, 0.1963495408, -0.1308996939, -0.005978782927]))
    off = np.array([0.0, 0.0, 0.0, 1e-3, 1e-3, 1e-3])
    rows = [(f"elastic radius, paper gain, plant EI x {f}", s.elastic_loop_radius(s.robot_with(f), paper))
            for f in (0.8, 1.0, 3.0)]
    rows += [(f"elastic radius, flight gain, plant EI x {f}{'' if m3 is None else f', m3 = {m3}'}"
              f"{'' if T == 1e-3 else ', T = 2 ms'}",
              s.elastic_loop_radius(s.robot_with(f, m3), flight, T=T, settings=s.FLIGHT_LQR))
             for f, m3, T in ((0.79, None, 1e-3), (0.795, None, 1e-3), (0.8, None, 1e-3), (1.0, None, 1e-3),
                              (3.0, None, 1e-3), (8.0, None, 1e-3), (10.0, None, 1e-3), (1.0, 1.0, 1e-3),
                              (1.0, 4.0, 1e-3), (0.8, None, 2e-3), (1.0, None, 2e-3), (3.0, None, 2e-3))]
    rows += [("stiffness left by the paper gain (two lowest)", s.stiffness_left(paper)[:2].tolist()),
             ("stiffness left by the flight gain (two lowest)", s.stiffness_left(flight, settings=s.FLIGHT_LQR)[:2].tolist()),
             ("moments 1 sample late, flight gain undelayed, nominal plant",
              s.delayed_elastic_radius(Robot(), flight, settings=s.FLIGHT_LQR))]
    rows += [(f"moments 1 sample late, delay-augmented flight gain, plant EI x {f}{'' if m3 is None else f', m3 = {m3}'}",
              s.predictor_loop_radius(s.robot_with(f, m3), flight, 1, settings=s.FLIGHT_LQR))
             for f, m3 in ((0.8, None), (1.0, None), (3.0, None), (1.0, 1.0), (0.8, 4.0))]
    rows += [("moments 1 sample late, delay-augmented paper gain, plant EI x 0.8",
              s.predictor_loop_radius(s.robot_with(0.8), paper, 1))]
    rows += [(f"band radius per sample, eps_sat {e}, period {P}, {D} in flight{', predicted' if pr else ''}",
              s.scheduled_band_radius(20.0, e, alpha, 1e-3, P, D, pr))
             for e, P, D, pr in ((0.02, 1, 0, False), (0.02, 2, 0, False), (0.04, 2, 0, False),
                                 (0.02, 1, 1, False), (0.04, 2, 2, False), (0.04, 2, 2, True),
                                 (0.04, 1, 2, True))]
    q_r, qd_r = s.start_point()
    rest, late = s.late_command_residuals(paper, q_r, qd_r, moving[2], off), s.late_command_residuals(paper, *moving, off)
    rows += [("Eq. 59 residual, command on rates off by 1e-3 rad/s, at rest, compensation 2", rest[2]),
             ("the same at t = 1.8 s of case 2, compensation 2", late[2]),
             ("the same at t = 1.8 s of case 2, compensation 3", late[3]),
             ("largest design-model rate at t = 1.8 s, Eq. (64) [1/s]", s.design_model_rate(flight, *moving, 1)),
             ("largest design-model rate at t = 1.8 s, Eqs. (62)-(63) [1/s]", s.design_model_rate(flight, *moving, 2))]
    return rows


def main(argv: list[str]) -> None:
    ssp = Path(argv[0])
    archives = {path.stem: path for path in ssp.glob("*.ssp")}
    with tempfile.TemporaryDirectory(prefix="flight-cases-") as scratch:
        root = Path(argv[1]) if len(argv) > 1 else Path(scratch)
        for name, value in analysis():
            print(f"{name}: {np.round(value, 5).tolist()}")
        print()
        results = run_cases(archives, root)
        print(table(results))
        ablations = run_ablations(archives, root)
        print()
        print(ablation_table(ablations, results))
        print()
        for key, row in [*results.items(), *ablations.items()]:
            if not row["docked"]:
                print(f"{', '.join(key)}: {row['status']}")
        print()
        for (name, scenario), row in results.items():
            print(f"- {scenario}, {name}: {row['lqr_ms']:.3g} ms")


if __name__ == "__main__":
    main(sys.argv[1:])
