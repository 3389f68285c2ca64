"""Wall time of the robot's closed loop, with the time spent inside
each FMU and the master's own overhead per step, on this machine.

usage: python benchmarks/loop_speed.py [--ssp-dir build/ssp] [--fine] [--csv]

Runs, from the archives `master build` packs (run it first):
  docking_case2 at its scenario's T and stop time,
  docking_paper_T, 5 s at T = 1 ms,
  with --fine also docking_paper_T, 5 s at T = 1e-4 s (takes minutes).
Each run is what `master run` does without output (with --csv: the CSV of every column), BLAS
on one thread: numpy's OpenBLAS and scipy's own, which the LQR FMU uses and which threadpool_limits
covers only when it is loaded before (with 2 threads on this 2-core machine an LQR step takes
5.2 ms instead of about 0.4 ms). A run that ends early (an FMU or a divergence stops it) is
reported with its status and the time it reached.
"""
from __future__ import annotations

import argparse
import os
import platform
import subprocess
import tempfile
from pathlib import Path

import scipy.linalg  # noqa: F401 -- load scipy's own OpenBLAS now, so that threadpool_limits covers it
from threadpoolctl import threadpool_limits

from master.engine import run
from master.outcome import Outcome
from master.observers import CsvWriter
from master.plan import RunOptions, prepare

REPO = Path(__file__).resolve().parents[1]
FINE_STEP = 1e-4  # s
PAPER_STOP = 5.0  # s


def machine() -> str:
    """CPUs usable by this process, the CPU model (lscpu), the load average over 1 min."""
    model = platform.processor() or "unknown CPU"
    lscpu = subprocess.run(["lscpu"], capture_output=True, text=True, check=False).stdout
    for line in lscpu.splitlines():
        if line.startswith("Model name:"):
            model = line.split(":", 1)[1].strip()
    return (f"{len(os.sched_getaffinity(0))} CPUs (nproc), {model}, "
            f"load average {os.getloadavg()[0]:.2f}")


def timed_run(scenario: Path, options: RunOptions, workdir: Path, with_csv: bool) -> tuple[Outcome, float]:
    """One run of `scenario` in `workdir`: its Outcome (wall and per-FMU times in s) and T (s)."""
    plan = prepare(scenario, workdir / "work", options)
    observers = [CsvWriter(workdir / "results.csv")] if with_csv else []
    return run(plan, observers), plan.experiment.step_size


def report(label: str, outcome: Outcome, step_size: float) -> str:
    """Wall time (s) and its ratio to the simulated time, time inside each FMU (s, ms per
    step), the master's own time (s) and overhead per step of the stepping loop (µs)."""
    steps = max(outcome.steps, 1)
    inside = ", ".join(f"{name} {seconds:.2f} s ({seconds / steps * 1e3:.3f} ms/step)"
                       for name, seconds in outcome.fmu_time_s.items())
    return (f"{label}: {outcome.status} at t = {outcome.time:g} s after {outcome.steps} steps of {step_size:g} s; "
            f"wall {outcome.wall_time_s:.2f} s ({outcome.wall_time_s / (steps * step_size):.2f} x real time); "
            f"inside FMUs: {inside}; master {outcome.master_time_s:.2f} s in all, "
            f"{outcome.overhead_per_step_s * 1e6:.1f} µs/step in the stepping loop")


def cases(ssp_dir: Path, fine: bool) -> list[tuple[str, Path, RunOptions]]:
    """(label, archive, options) of the runs to time."""
    paper = ssp_dir / "docking_paper_T.ssp"
    chosen = [("docking_case2 at its T", ssp_dir / "docking_case2.ssp", RunOptions()),
              ("docking_paper_T, 5 s at T = 1 ms", paper, RunOptions(step_size=1e-3, stop_time=PAPER_STOP))]
    if fine:
        chosen.append(("docking_paper_T, 5 s at T = 1e-4 s", paper,
                       RunOptions(step_size=FINE_STEP, stop_time=PAPER_STOP)))
    return chosen


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ssp-dir", type=Path, default=REPO / "build" / "ssp",
                        help="folder of the packed scenarios (default build/ssp)")
    parser.add_argument("--fine", action="store_true", help="also 5 s at T = 1e-4 s")
    parser.add_argument("--csv", action="store_true", help="write the CSV of every column, as master run")
    arguments = parser.parse_args()
    print(machine())
    with threadpool_limits(limits=1, user_api="blas"), tempfile.TemporaryDirectory(prefix="loop-speed-") as tmp:
        for number, (label, scenario, options) in enumerate(cases(arguments.ssp_dir, arguments.fine)):
            outcome, step_size = timed_run(scenario, options, Path(tmp) / str(number), arguments.csv)
            print(report(label, outcome, step_size), flush=True)


if __name__ == "__main__":
    main()
