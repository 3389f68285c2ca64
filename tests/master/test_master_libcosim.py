"""The same SSP run by libcosim (OSP, reads SSP itself) and by this master in Jacobi mode
gives the same values: the scenario files are standard and Jacobi means what libcosim means."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from master.plan import RunOptions

pytest.importorskip("libcosimpy", reason="libcosimpy (pip install libcosimpy==0.0.6) is not installed")

VARIABLES = ("clock.t", "gain.u", "gain.y", "integrator.u", "integrator.x")


def test_libcosim_and_master_jacobi_agree(kit, fmu_dir, tmp_path):
    steps = 50
    scenario = (kit.Scenario(stop=steps * 0.02, step=0.02, annotation="osp")
                .add("clock", "MtClock").add("gain", "MtGain", k=3.0).add("integrator", "MtIntegrator")
                .connect("clock.t", "gain.u", factor=2.0, offset=0.5).connect("gain.y", "integrator.u"))
    scenario.ssv["integrator"] = ("integrator.ssv", {"x0": 1.25})
    folder = scenario.write(tmp_path / "s", fmu_dir)
    done = subprocess.run([sys.executable, str(Path(__file__).with_name("libcosim_run.py")), str(folder),
                           str(steps), *VARIABLES], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    theirs = json.loads(done.stdout)
    outcome = kit.simulate(folder, tmp_path / "out", RunOptions(algorithm="jacobi"))
    assert outcome.status == "completed"
    header, rows = kit.read_results(tmp_path / "out" / "results.csv")
    ours = {round(row[0] * 1e9): row for row in rows}
    assert len(theirs["times_ns"]) >= steps
    for sample, time_ns in enumerate(theirs["times_ns"]):
        row = ours[time_ns]
        for name in VARIABLES:
            assert row[header.index(name)] == pytest.approx(theirs[name][sample], rel=1e-12, abs=1e-15), \
                (name, time_ns)
    assert theirs["integrator.x"][0] == 1.25 and theirs["gain.y"][-1] != 0.0
