"""The packed scenarios in OSP's libcosim and in ecos against `master run --algorithm jacobi`:
the wall time of each tool's run and how far its plant q is from the master's.

usage: python benchmarks/interop_tools.py [--ssp-dir build/ssp] [--scenario bursting] [--stop S]

Runs `master build`'s archive of the scenario (default bursting: the rigid plant, which stays
bounded in Jacobi mode) to its stop time (default the scenario's 5 s) in each tool, in a
subprocess each (the runners of tests/interop and tests/master: libcosim is given the step,
ecos the .ssv parameters, as the interop tests do). Prints per tool the wall time of the
process (start-up and FMU loading included), the steps it recorded, and the largest difference
from the master on plant q[1..16], relative to each column's largest magnitude.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
from tests.interop.test_cosim_tools import Q, ssv_parameters  # noqa: E402

ENVIRONMENT = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
STEPS = {"bursting": 0.002, "docking_case2": 0.001, "docking_case1": 0.001}  # T (s) of the scenarios


def timed(command: list[str]) -> tuple[float, str]:
    start = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True, env=ENVIRONMENT, check=False)
    if done.returncode != 0:
        raise SystemExit(f"{command[1]} failed ({done.returncode}): {done.stderr[-500:]}")
    return time.perf_counter() - start, done.stdout


def difference(master: dict[int, dict[str, float]], times_s: list[float], theirs: dict) -> float:
    worst = 0.0
    for name in Q:
        scale = max(abs(row[name]) for row in master.values()) or 1.0
        for sample, t in enumerate(times_s):
            worst = max(worst, abs(theirs[name][sample] - master[round(t * 1e9)][name]) / scale)
    return worst


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ssp-dir", type=Path, default=REPO / "build" / "ssp")
    parser.add_argument("--scenario", default="bursting", choices=sorted(STEPS))
    parser.add_argument("--stop", type=float, default=5.0)
    arguments = parser.parse_args()
    archive = arguments.ssp_dir / f"{arguments.scenario}.ssp"
    step = STEPS[arguments.scenario]
    steps = round(arguments.stop / step)
    with tempfile.TemporaryDirectory(prefix="interop_tools_") as folder:
        wall, _ = timed([sys.executable, "-m", "master", "run", str(archive), "--algorithm", "jacobi", "--stop",
                         str(arguments.stop), "--out", folder, "--quiet", "--output", "plant.q*"])
        with open(Path(folder) / "results.csv", newline="") as stream:
            master = {round(float(r["time"]) * 1e9): {k: float(v) for k, v in r.items()} for r in csv.DictReader(stream)}
    rows = [("master run --algorithm jacobi", wall, len(master) - 1, 0.0)]
    wall, out = timed([sys.executable, str(REPO / "tests" / "master" / "libcosim_run.py"), str(archive), str(steps),
                       "--step-ns", str(round(step * 1e9)), *Q])
    libcosim = json.loads(out.splitlines()[-1])
    times = [t / 1e9 for t in libcosim["times_ns"]]
    rows.append(("libcosim (libcosimpy 0.0.6)", wall, len(times), difference(master, times, libcosim)))
    settings = [f"--set={name}={value}" for name, value in ssv_parameters(archive).items()]
    wall, out = timed([sys.executable, str(REPO / "tests" / "interop" / "ecos_run.py"), str(archive), str(steps),
                       str(step), *settings, *Q])
    ecos = json.loads(out.splitlines()[-1])
    rows.append(("ecos (ecospy 0.7.2)", wall, len(ecos["times"]), difference(master, ecos["times"], ecos)))
    print(f"{arguments.scenario}.ssp, {arguments.stop} s at T = {step} s, {len(os.sched_getaffinity(0))} CPUs, "
          f"load average {os.getloadavg()[0]:.2f}")
    print("| tool | wall (s) | samples compared | largest difference in plant q (relative) |")
    print("|---|---|---|---|")
    for tool, seconds, samples, worst in rows:
        print(f"| {tool} | {seconds:.2f} | {samples} | {worst:.1e} |")


if __name__ == "__main__":
    main()
