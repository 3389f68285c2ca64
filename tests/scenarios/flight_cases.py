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

from fsr.target import Eq66Trajectory
from fsr_cosim.figures import read_run
from fsr_cosim.metrics import tracking_metrics
from fsr_cosim.runs import RunRequest, run_apart
from tests.scenarios.generator import make_scenarios

PAPER, FLIGHT = "docking_case2", "docking_flight"
DELAY = ("tracker=1", "lqr=1")
#: the flight variant's declaration of that delay (ssp/make_scenarios.py FLIGHT_DELAY)
FLIGHT_DELAY_SETS = tuple(f"{instance}.{name}={value}"
                          for instance, values in make_scenarios.FLIGHT_DELAY.items()
                          for name, value in values.items())
SOFTER = ("plant.EI1=8000", "plant.EI2=8000")
NOISE = ("target.noise_std=1e-3", "target.seed=7")


@dataclass(frozen=True)
class Case:
    """One case: its name and the --set, --delay and --rate texts of every scheme; with a
    delay the flight variant also declares it (FLIGHT_DELAY_SETS)."""

    name: str
    sets: tuple[str, ...] = ()
    delays: tuple[str, ...] = ()
    rates: tuple[str, ...] = ()

    def request(self, archives: dict[str, Path], scenario: str, out: Path) -> RunRequest:
        declared = FLIGHT_DELAY_SETS if self.delays and scenario == FLIGHT else ()
        return RunRequest(archives[scenario], sets=self.sets + declared, delays=self.delays,
                          rates=self.rates, out=out, columns=("plant.ye*",))


CASES = (
    Case("nominal"),
    Case("one sample of delay on both controllers", delays=DELAY),
    Case("arms 20 % softer (EI 8000 N m^2)", sets=SOFTER),
    Case("arms 3 times stiffer (EI 30000 N m^2)", sets=("plant.EI1=30000", "plant.EI2=30000")),
    Case("payload m3 = 1 kg", sets=("plant.m3=1",)),
    Case("payload m3 = 4 kg", sets=("plant.m3=4",)),
    Case("LQR at half rate", rates=("lqr=2",)),
    Case("target noise 1e-3 m, rad", sets=NOISE),
    Case("delay on both, arms 20 % softer, m3 = 4 kg", sets=SOFTER + ("plant.m3=4",), delays=DELAY),
)


def true_tracking(out: Path) -> dict:
    """tracking_metrics of a run folder (results.csv with plant.ye[1..3]) on the true error
    Eq. (66) - y_e; its summary's status says whether it completed."""
    run = read_run(out)
    truth = Eq66Trajectory()
    target = np.array([truth(t)[0] for t in run.times])
    y_e = np.column_stack([run.columns[f"plant.ye[{i}]"] for i in (1, 2, 3)])
    return tracking_metrics(run.times, target - y_e, run.status == "completed", run.step_size)


def outcome(summary: dict, out: Path) -> dict:
    """One run's row: docked, settling_time [s] on the true error, the peaks of |F| (the
    tracker's six commands) and |tau| (the LQR's ten moments) [N, N m], the status text."""
    peaks = summary["metrics"]["commands"]["peak"]
    tracking = true_tracking(out)
    return {"docked": tracking["docked"], "settling_time": tracking["settling_time"],
            "F_peak": max(v for k, v in peaks.items() if k.startswith("tracker.F[")),
            "tau_peak": max(v for k, v in peaks.items() if k.startswith("lqr.tau[")),
            "status": summary.get("message") or summary["status"]}


def run_cases(archives: dict[str, Path], root: Path, scenarios=(PAPER, FLIGHT), cases=CASES,
              jobs: int = 2) -> dict[tuple[str, str], dict]:
    """{(case name, scenario): outcome} of every case on every scenario, runs in root."""
    keys = [(case, scenario) for case in cases for scenario in scenarios]
    outs = [root / f"{scenario}-{i}" for i, (_, scenario) in enumerate(keys)]
    requests = [case.request(archives, scenario, out) for (case, scenario), out in zip(keys, outs)]
    summaries = run_apart(requests, jobs=jobs)
    return {(case.name, scenario): outcome(summary, out)
            for (case, scenario), summary, out in zip(keys, summaries, outs)}


def _cell(row: dict) -> str:
    settled = "-" if row["settling_time"] is None else f"{row['settling_time']:.3f}"
    return (f"{'yes' if row['docked'] else 'no'} | {settled} | {row['F_peak']:.4g} | "
            f"{row['tau_peak']:.4g}")


def table(results: dict[tuple[str, str], dict], cases=CASES) -> str:
    """The markdown table of docs/flight-variant.md."""
    lines = ["| case | paper: docks | settling [s] | peak abs F [N, N m] | peak abs tau [N m] "
             "| flight: docks | settling [s] | peak abs F [N, N m] | peak abs tau [N m] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for case in cases:
        lines.append(f"| {case.name} | {_cell(results[case.name, PAPER])} | "
                     f"{_cell(results[case.name, FLIGHT])} |")
    return "\n".join(lines)


def main(argv: list[str]) -> None:
    ssp = Path(argv[0])
    archives = {path.stem: path for path in ssp.glob("*.ssp")}
    with tempfile.TemporaryDirectory(prefix="flight-cases-") as scratch:
        root = Path(argv[1]) if len(argv) > 1 else Path(scratch)
        results = run_cases(archives, root)
        print(table(results))
        for (name, scenario), row in results.items():
            if not row["docked"]:
                print(f"{scenario}, {name}: {row['status']}")


if __name__ == "__main__":
    main(sys.argv[1:])
