"""The speed table of the project, in one run, on this machine: the whole README scenario
command, the stepping loop at 1 ms and at 0.1 ms, the stability map, the cost of each FMU per
sample, the CSV writer per row and the process start.

usage: python benchmarks/speed_table.py [--ssp-dir build/ssp] [--repeat 3] [--no-map] [--no-fine]

Every run is a `master run` process, as a user starts it (BLAS on one thread, as the CLI
sets it); each figure is the minimum over --repeat runs (the map: one run). Run `master build`
first. Prints the machine (CPUs, model, load average before and after), then a markdown table.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
MASTER = [sys.executable, "-m", "master"]


def machine() -> str:
    """CPUs usable by this process, the CPU model (lscpu), the load average over 1 min."""
    model = platform.processor() or "unknown CPU"
    lscpu = subprocess.run(["lscpu"], capture_output=True, text=True, check=False).stdout
    for line in lscpu.splitlines():
        if line.startswith("Model name:"):
            model = line.split(":", 1)[1].strip()
    return f"{len(os.sched_getaffinity(0))} CPUs (nproc), {model}, load average {os.getloadavg()[0]:.2f}"


def master(*arguments: str) -> float:
    """Wall time (s) of one `master` process; SystemExit when it fails."""
    started = time.perf_counter()
    done = subprocess.run([*MASTER, *arguments], capture_output=True, text=True, cwd=REPO)
    wall = time.perf_counter() - started
    if done.returncode != 0:
        raise SystemExit(f"master {' '.join(arguments)} failed ({done.returncode}): {done.stderr.strip()}")
    return wall


def run(scenario: Path, out: Path, *options: str) -> tuple[float, dict]:
    """(process wall time (s), summary.json) of `master run scenario --out out options`."""
    wall = master("run", str(scenario), "--out", str(out), "--quiet", *options)
    return wall, json.loads((out / "summary.json").read_text(encoding="utf-8"))


def best(repeat: int, scenario: Path, folder: Path, *options: str) -> tuple[float, dict]:
    """The run with the shortest stepping loop of `repeat`, and the shortest process wall time."""
    runs = [run(scenario, folder / str(k), *options) for k in range(repeat)]
    summary = min((s for _, s in runs), key=lambda s: s["stepping_wall_time_s"])
    return min(w for w, _ in runs), summary


def per_sample(summary: dict) -> str:
    """Wall time inside each FMU per step (ms) and the master's own per step (µs)."""
    steps = max(summary["steps"], 1)
    inside = ", ".join(f"{name} {seconds / steps * 1e3:.3f}" for name, seconds in summary["fmu_time_s"].items())
    return f"{inside} ms; master {summary['overhead_per_step_s'] * 1e6:.0f} µs"


def csv_row_cost(results: Path) -> float:
    """µs per row of the CSV writer's formatting, on the rows of a real run (every column)."""
    from master.observers import csv_lines
    table = np.loadtxt(results, delimiter=",", skiprows=1)
    block = np.ascontiguousarray(table[:1024])
    timings = []
    for _ in range(5):
        started = time.perf_counter()
        csv_lines(block)
        timings.append(time.perf_counter() - started)
    return min(timings) / len(block) * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ssp-dir", type=Path, default=REPO / "build" / "ssp")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--no-map", action="store_true", help="leave the stability map out (minutes)")
    parser.add_argument("--no-fine", action="store_true", help="leave the 0.1 ms run out")
    arguments = parser.parse_args()
    docking = arguments.ssp_dir / "docking_case2.ssp"
    print(machine())
    rows = []
    with tempfile.TemporaryDirectory(prefix="speed-") as tmp:
        folder = Path(tmp)
        wall, full = best(arguments.repeat, docking, folder / "full")
        rows.append(("README scenario command (5 s at 1 ms, every column), whole process", f"{wall:.2f} s",
                     per_sample(full)))
        rows.append(("CSV writer, per row of the full run's columns", f"{csv_row_cost(folder / 'full' / '0' / 'results.csv'):.1f} µs",
                     f"{full['metrics']['csv']['columns']} columns"))
        _, at_1ms = best(arguments.repeat, docking, folder / "1ms", "--output", "tracker.e*")
        rows.append(("5 s at 1 ms, --output tracker.e*, stepping", f"{at_1ms['stepping_wall_time_s']:.2f} s",
                     per_sample(at_1ms)))
        if not arguments.no_fine:
            _, fine = best(arguments.repeat, docking, folder / "fine", "--output", "tracker.e*", "--every", "10",
                           "--step", "1e-4")
            rows.append(("5 s at 0.1 ms, --output tracker.e* --every 10, stepping",
                         f"{fine['stepping_wall_time_s']:.2f} s", per_sample(fine)))
        starts = [master("--version") for _ in range(arguments.repeat)]
        rows.append(("process start, `master --version`", f"{min(starts):.2f} s", ""))
        one_step, tiny = best(arguments.repeat, docking, folder / "tiny", "--stop", "0.001", "--output", "tracker.e*")
        rows.append(("one step of docking_case2, whole process (start, unpack, instantiate, initialise)",
                     f"{one_step:.2f} s", f"of which the run {tiny['wall_time_s']:.2f} s"))
        if not arguments.no_map:
            started = time.perf_counter()
            master("map", str(docking), "--workers", "2", "--out", str(folder / "map"), "--quiet")
            rows.append(("`master map docking_case2.ssp --workers 2`", f"{time.perf_counter() - started:.1f} s", ""))
    print()
    print("| run | figure | per sample |")
    print("|---|---|---|")
    for row in rows:
        print("| " + " | ".join(row) + " |")
    print()
    print(machine())


if __name__ == "__main__":
    main()
