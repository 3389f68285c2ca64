"""Run a scenario from Python, read its results and draw one figure.

    python examples/run_docking.py [SCENARIO.ssp] [OUT_DIR]

Defaults: build/ssp/docking_case2.ssp (made by `master build`), 1.2 s of it, into
results/example. Prints the settling time and the error at 1 s, and writes
OUT_DIR/tracking_error.png.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from fsr_cosim.metrics import study_observers
from fsr_cosim.runs import single_threaded_blas
from master.api import RunOptions, simulate
from master.observers import CsvWriter
from master.outcome import COMPLETED
from master.plotting import new_figure


def main(scenario: Path, out: Path) -> int:
    def observers(plan, out):
        return [CsvWriter(out / "results.csv", ["tracker.e", "plant.u_tip"]), *study_observers(plan)]
    with single_threaded_blas():
        result = simulate(scenario, RunOptions(stop_time=1.2), out=out, observers=observers)
    outcome, tracking = result.outcome, result.metrics["tracking"]
    print(f"{outcome.status}: {outcome.message}")
    print(f"settling time {tracking['settling_time']} s, error at 1 s {tracking['error_at_1s']['position']:.3g} m")

    names = np.genfromtxt(out / "results.csv", delimiter=",", max_rows=1, dtype=str)
    table = np.loadtxt(out / "results.csv", delimiter=",", skiprows=1)
    column = {name.strip('"'): table[:, i] for i, name in enumerate(names)}
    error = np.hypot(column["tracker.e[1]"], column["tracker.e[2]"])
    figure = new_figure(height=3.5)
    axes = figure.add_subplot()
    axes.semilogy(column["time"][1:], error[1:])
    axes.axhline(1e-3, color="black", linestyle=":")
    axes.set_xlabel("time (s)")
    axes.set_ylabel("position error (m)")
    figure.savefig(out / "tracking_error.png", dpi=110)
    print(out / "tracking_error.png")
    return 0 if outcome.status == COMPLETED else 1


if __name__ == "__main__":
    arguments = sys.argv[1:]
    sys.exit(main(Path(arguments[0]) if arguments else Path("build/ssp/docking_case2.ssp"),
                  Path(arguments[1]) if len(arguments) > 1 else Path("results/example")))
