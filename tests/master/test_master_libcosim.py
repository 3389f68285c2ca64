"""The same SSP run by libcosim (OSP, reads SSP itself) and by this master in Jacobi mode
gives the same values: the scenario files are standard and Jacobi means what libcosim means.

First on the master's small test FMUs, then on the robot: docking_paper_T exactly as
`master build` packs it, and a variant of it with a rigid plant that stays bounded in Jacobi
mode. What libcosim 0.0.6 needs from our SSDs is in docs/master.md (section libcosim)."""
from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from fsr_cosim.build import repository_root
from fsr_cosim.runs import RunRequest, run_apart
from master.pack import pack_scenario
from master.plan import RunOptions

pytest.importorskip("libcosimpy", reason="libcosimpy (pip install libcosimpy==0.0.6) is not installed")

VARIABLES = ("clock.t", "gain.u", "gain.y", "integrator.u", "integrator.x")
ROBOT_SCENARIO = repository_root() / "ssp" / "docking_paper_T"
ROBOT_STEP_NS = 1_000_000  # docking_paper_T's T = 1 ms
# libcosim's time is integer ns, handed to doStep as ns / 1e9; ours is t0 + k*T (docs/master.md): at
# k = 9, 9 * 0.001 = 0.009000000000000001 against 0.009. The robot FMUs depend on t (target
# trajectory, tracker), so from there on the two runs differ by rounding (measured: <= 7e-14
# relative on every column over 30 steps). Two LQR diagnostics amplify it: the Riccati residual
# is itself rounding noise (~5e-12, compared absolutely) and the spectral radius comes from an
# eigen-solve (2e-12 relative measured).
ROBOT_TOLERANCE = {"lqr.riccati_residual": {"rel": 0.0, "abs": 1e-12}, "lqr.rho": {"rel": 1e-10}}
EXACT = {"rel": 1e-12, "abs": 1e-15}


def run_libcosim(scenario: Path, steps: int, names: list[str], step_ns: int | None = None) -> dict:
    """libcosim_run.py's JSON for `steps` steps of `scenario` (its last stdout line: libcosim
    prints the FMUs' error messages to stdout before it). BLAS on one thread, as in this
    process (tests/conftest.py): multi-threaded OpenBLAS rounds the LQR's Riccati differently."""
    step = ["--step-ns", str(step_ns)] if step_ns else []
    done = subprocess.run([sys.executable, str(Path(__file__).with_name("libcosim_run.py")), str(scenario),
                           str(steps), *step, *names], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.splitlines()[-1])


def assert_same_rows(header: list[str], rows: list[list[float]], theirs: dict, names,
                     tolerance: dict[str, dict[str, float]] | None = None) -> None:
    """Every libcosim sample equals our row at the same time (ns) in every column of `names`,
    to 1e-12 relative unless `tolerance` gives a column other pytest.approx arguments."""
    ours = {round(row[0] * 1e9): row for row in rows}
    for sample, time_ns in enumerate(theirs["times_ns"]):
        row = ours[time_ns]
        for name in names:
            approx = pytest.approx(theirs[name][sample], **(tolerance or {}).get(name, EXACT))
            assert row[header.index(name)] == approx, (name, time_ns)


def test_libcosim_and_master_jacobi_agree(kit, fmu_dir, tmp_path):
    steps = 50
    scenario = (kit.Scenario(stop=steps * 0.02, step=0.02, annotation="osp")
                .add("clock", "MtClock").add("gain", "MtGain", k=3.0).add("integrator", "MtIntegrator")
                .connect("clock.t", "gain.u", factor=2.0, offset=0.5).connect("gain.y", "integrator.u"))
    scenario.ssv["integrator"] = ("integrator.ssv", {"x0": 1.25})
    folder = scenario.write(tmp_path / "s", fmu_dir)
    theirs = run_libcosim(folder, steps, list(VARIABLES))
    outcome = kit.simulate(folder, tmp_path / "out", RunOptions(algorithm="jacobi"))
    assert outcome.status == "completed"
    header, rows = kit.read_results(tmp_path / "out" / "results.csv")
    assert len(theirs["times_ns"]) >= steps
    assert_same_rows(header, rows, theirs, VARIABLES)
    assert theirs["integrator.x"][0] == 1.25 and theirs["gain.y"][-1] != 0.0


def robot_run(kit, scenario: Path, out: Path, stop: float) -> tuple[str, list[str], list[list[float]], dict]:
    """This master (Jacobi, to `stop` s; in a process of its own, as libcosim's, so that
    both load the FMUs' own packages) and libcosim (as many 1 ms steps) on `scenario`, with
    libcosim sampling every column of our CSV and the Integer parameter tracker.case;
    -> (our run's status, our CSV header and rows, libcosim's samples)."""
    result, = run_apart([RunRequest(scenario, RunOptions(algorithm="jacobi", stop_time=stop), out=out, metrics=False)])
    header, rows = kit.read_results(out / "results.csv")
    theirs = run_libcosim(scenario, round(stop * 1e9 / ROBOT_STEP_NS), ["tracker.case", *header[1:]],
                          ROBOT_STEP_NS)
    return result.outcome.status, header, rows, theirs


def test_libcosim_robot_scenario_as_packed(kit, built_fmus, tmp_path):
    """docking_paper_T unchanged (its .ssv bindings, 253 columns, only the master's step
    annotation): both tools end the same way (measured: in Jacobi mode the flexible loop
    diverges at t = 3 ms and both stop on the same FMU failure) and agree on every column of
    every sample until then."""
    archive = pack_scenario(ROBOT_SCENARIO, next(iter(built_fmus.values())).parent, tmp_path / "paper.ssp")
    status, header, rows, theirs = robot_run(kit, archive, tmp_path / "out", stop=0.02)
    assert (status == "completed") == theirs["completed"]
    assert status in ("completed", "stopped by FMU")
    assert theirs["tracker.case"][0] == 2  # tracker.ssv applied by libcosim (the FMU's default is 1)
    assert len(theirs["times_ns"]) >= 3 and len(header) > 250
    assert_same_rows(header, rows, theirs, header[1:], ROBOT_TOLERANCE)


def test_libcosim_robot_rigid_variant_runs_to_the_end(kit, built_fmus, tmp_path):
    """docking_paper_T with plant.rigid = 1 added as an inline ssv:ParameterSet (a variant
    that stays bounded in Jacobi mode): 30 steps, every column equal in every sample."""
    folder = shutil.copytree(ROBOT_SCENARIO, tmp_path / "rigid")
    ssd = folder / "SystemStructure.ssd"
    text = ssd.read_text(encoding="utf-8")
    plant = text.index('<ssd:Component name="plant"')
    end = text.index("</ssd:Connectors>", plant) + len("</ssd:Connectors>")
    binding = ('<ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues><ssv:ParameterSet '
               f'version="1.0" name="rigid">{kit.parameter_set({"rigid": 1})}</ssv:ParameterSet>'
               "</ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings>")
    ssd.write_text(text[:end] + binding + text[end:], encoding="utf-8")
    archive = pack_scenario(folder, next(iter(built_fmus.values())).parent, tmp_path / "rigid.ssp")
    status, header, rows, theirs = robot_run(kit, archive, tmp_path / "out", stop=0.03)
    assert status == "completed" and theirs["completed"]
    # libcosim 0.0.6's time series holds t_0 .. t_(n-1) after n steps, not the sample at t_n
    assert len(rows) == 31 and len(theirs["times_ns"]) == 30
    assert all(math.isfinite(value) for value in rows[-1])
    assert_same_rows(header, rows, theirs, header[1:], ROBOT_TOLERANCE)
