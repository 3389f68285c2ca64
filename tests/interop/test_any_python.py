"""The FMUs as users share them: built once with this Python, then run under every other CPython
version of the machine (FMPy, in venvs with fmpy and numpy only), and in a C host without
Python in a private mount namespace where the build's venv and the build's Python are gone
(tmpfs over both), finding its Python through FSR_FMU_PYTHON, or failing cleanly."""
from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from fsr.robot import N_RIGID, Robot, paper_initial_state
from fsr.vibration import (RICCATI_TOLERANCE, LqrSettings, design_matrices, doubling_solution, reference_solution,
                           relative_residual, riccati_residual, state_space, zero_order_hold)
from fsr.vibration_model import DesignModel

from tests.interop.conftest import HERE, other_cpythons, parsed, split_cases

pytestmark = pytest.mark.slow  # FMU processes of other hosts and other Pythons

FMUS = ("plant", "target", "tracker", "lqr")
T, STEPS = 1e-3, 20
#: the LQR's sensor readings off zero (their default), so that its gain acts
START_VALUES = {"lqr": {**{f"w1[{j}]": 1e-3 * j for j in range(1, 6)}, **{f"w2[{j}]": -2e-3 * j for j in range(1, 6)}}}
#: the build's Python and its venv, which the namespace tests hide
BUILD_PYTHON, BUILD_VENV = Path(sys.base_prefix), Path(sys.prefix)


def fmpy_results(python: Path | str, built_fmus: dict[str, Path], out: Path) -> dict[str, np.ndarray]:
    """{stem: rows, stem.names: columns, numpy: version} of tests/interop/any_python_run.py in `python`."""
    subprocess.run([str(python), str(HERE / "any_python_run.py"), str(out), str(STEPS * T), str(T),
                    json.dumps(START_VALUES), *(str(built_fmus[name]) for name in FMUS)],
                   check=True, capture_output=True, env={**os.environ, "OPENBLAS_NUM_THREADS": "1"}, timeout=600)
    with np.load(out) as saved:
        return dict(saved)


@pytest.fixture(scope="session")
def build_results(built_fmus, tmp_path_factory):
    return fmpy_results(sys.executable, built_fmus, tmp_path_factory.mktemp("fmpy") / "build.npz")


@pytest.fixture(scope="session")
def other_results(other_pythons, built_fmus, tmp_path_factory):
    folder = tmp_path_factory.mktemp("fmpy")
    return {minor: fmpy_results(python, built_fmus, folder / f"{minor}.npz") for minor, python in other_pythons.items()}


def assert_same_numbers(theirs: np.ndarray, ours: np.ndarray, names, within: float) -> None:
    """Equal rows, bit for bit when `within` is 0, else to `within` of each column's largest magnitude."""
    assert theirs.shape == ours.shape
    for column, name in enumerate(names):
        scale = np.abs(ours[:, column]).max()
        np.testing.assert_allclose(theirs[:, column], ours[:, column], rtol=0, atol=within * scale, err_msg=name)
        assert within or np.array_equal(theirs[:, column], ours[:, column]), name


@pytest.mark.parametrize("name", FMUS)
def test_fmpy_under_every_other_cpython_gives_the_build_pythons_numbers(name, other_results, build_results):
    """Bit for bit where the other Python runs the build's numpy. Another numpy (3.10 has none
    later than 2.2) differs in the last bits of its math functions, which the mass matrix's
    conditioning lifts to about 4e-10. Without scipy the LQR solves the Riccati equation of
    its first sample by doubling instead of scipy's solver, both sharpened by Newton to the
    residual tolerance; at T = 1 ms (R + Bhat^T Khat Bhat has a condition number of 5e6) two
    such solutions give moments that differ by about 1e-8 of their size."""
    ours, names = build_results[name], list(build_results[f"{name}.names"])
    assert ours.shape == (STEPS + 1, len(names)) and np.isfinite(ours).all()
    for minor, results in other_results.items():
        within = 5e-8 if name == "lqr" else 0.0 if str(results["numpy"]) == str(build_results["numpy"]) else 1e-9
        assert list(results[f"{name}.names"]) == names, minor
        if name == "lqr":
            residual = names.index("riccati_residual")
            assert (results[name][1:, residual] < RICCATI_TOLERANCE).all(), minor
            names[residual] = "riccati_residual (a diagnostic of the solver: compared above)"
            ours, theirs = np.delete(ours, residual, axis=1), np.delete(results[name], residual, axis=1)
            del names[residual]
        else:
            theirs = results[name]
        assert_same_numbers(theirs, ours, names, within)
        ours, names = build_results[name], list(build_results[f"{name}.names"])


def test_the_lqr_without_scipy_solves_the_riccati_equation_as_scipy_does():
    """doubling_solution, the reference where scipy is not installed, against scipy's, at the
    first sample of the paper's maneuver (design model Eq. 64, T = 1 ms): a solution whose
    residual is within a few times the tolerance (Newton then sharpens it, as it does scipy's),
    as close to scipy's as the equation's conditioning allows (cond(R + Bhat^T Khat Bhat) = 5e6)."""
    robot = Robot()
    q, qd = paper_initial_state()
    blocks = DesignModel.cached(robot).blocks(q[:N_RIGID], qd[:N_RIGID], np.zeros(N_RIGID))
    Ahat, Bhat = zero_order_hold(*state_space(*design_matrices(blocks, 1)), T)
    Q, R = LqrSettings().weights()
    scipys, doubled = reference_solution(Ahat, Bhat, Q, R), doubling_solution(Ahat, Bhat, Q, R)
    residual, _ = riccati_residual(np.hstack([Ahat, Bhat]), Q, R, doubled)
    assert relative_residual(residual, doubled) < 10 * RICCATI_TOLERANCE
    np.testing.assert_allclose(doubled, scipys, rtol=0, atol=1e-6 * np.abs(scipys).max())


def test_every_entry_of_an_fmu_is_readable_by_every_user(built_fmus):
    for name, fmu in built_fmus.items():
        with zipfile.ZipFile(fmu) as archive:
            modes = {info.filename: info.external_attr >> 16 for info in archive.infolist()}
        binaries = {entry for entry in modes if entry.startswith("binaries/")}
        assert binaries and all(modes[entry] == 0o100755 for entry in binaries), name
        assert all(mode == 0o100644 for entry, mode in modes.items() if entry not in binaries), name


def test_the_binarys_pyconfig_layouts_are_every_installed_versions(c_host, tmp_path):
    """fsr_fmi2.c knows where PyConfig (not in the stable ABI) keeps `home` in each version it
    starts; each CPython of the machine, compiled against its own headers, says the same."""
    table = dict(re.findall(r"\{(\d+), (\d+)\}", re.search(r"PYCONFIG_HOME\[\] = \{(.*)\};",
                                                              (HERE.parents[1] / "fmus/binary/fsr_fmi2.c").read_text())[1]))
    program = tmp_path / "home.c"
    program.write_text('#include <Python.h>\n#include <stdio.h>\n#include <stddef.h>\n'
                       'int main(void) { printf("%d %zu", PY_MINOR_VERSION, offsetof(PyConfig, home)); return 0; }\n')
    pythons = {"%d.%d" % sys.version_info[:2]: sys.executable, **other_cpythons()}
    compiler = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    for minor, python in pythons.items():
        include = subprocess.run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['include'])"],
                                 capture_output=True, text=True, check=True).stdout.strip()
        subprocess.run([compiler, "-I", include, "-o", str(tmp_path / "home"), str(program)], check=True)
        version, offset = subprocess.run([str(tmp_path / "home")], capture_output=True, text=True).stdout.split()
        assert table[version] == offset, minor


# ---------------------------------------------------------------------------- a host without Python
def fake_python(folder: Path, name: str, answers: dict[str, str]) -> Path:
    """An executable that answers the binary's probe (fmi2_host.py) with `answers`."""
    script = folder / name
    lines = "".join(f"{key}={value}\n" for key, value in {**answers, "problem": "", "done": "1"}.items())
    script.write_text(f"#!/bin/sh\nprintf %s {shlex.quote(lines)}\n")
    script.chmod(0o755)
    return script


def probe_of(python: Path) -> dict[str, str]:
    """What the binary's probe says of `python`."""
    done = subprocess.run([str(python), "-I", str(HERE.parents[1] / "fmus/binary/fmi2_host.py")],
                          capture_output=True, text=True, check=True)
    return dict(line.split("=", 1) for line in done.stdout.splitlines())


def run_steps(fmu, inputs: dict[str, float]) -> list[str]:
    """The calls of one FMPy-like run of `fmu` (STEPS steps of T, every output recorded)."""
    setting = [f"setreal:{fmu.refs(*inputs)}:{','.join(map(repr, inputs.values()))}"] if inputs else []
    outputs = [v.name for v in fmu.md.modelVariables if v.causality == "output"]
    return ["instantiate", "setup:0", *setting, "enter", "exit", f"run:{STEPS}:0:{T}:{fmu.refs(*outputs)}",
            "terminate", "free"]


@pytest.fixture(scope="session")
def without_the_build(c_host, extracted, other_pythons, tmp_path_factory):
    """{case: (HostRun of each FMU or of the case)}: C host processes in a private mount
    namespace where the build's venv and Python are hidden under empty tmpfs, each case with
    its own environment (PATH: an empty folder unless it names one)."""
    if os.geteuid() != 0 or not shutil.which("unshare") or BUILD_PYTHON in (Path("/"), Path("/usr")) \
            or subprocess.run(["unshare", "-m", "true"], capture_output=True).returncode != 0:
        pytest.skip("needs root, unshare -m, and a build Python of its own prefix")
    folder = tmp_path_factory.mktemp("no_build")
    (folder / "empty").mkdir()
    (folder / "bin").mkdir()
    first, *others = sorted(other_pythons)
    real = probe_of(other_pythons[first])
    later = "3.%d" % (int(first.split(".")[1]) + 1)
    fakes = {"other prefix": fake_python(folder / "bin", "python-other-prefix", {**real, "home": str(folder / "empty")}),
             "wrong version": fake_python(folder / "bin", "python-wrong-version", {**real, "version": later})}
    plant, lqr = extracted["plant"], extracted["lqr"]
    every_fmu = [call for name in FMUS for call in (extracted[name].load(),
                                                    *run_steps(extracted[name], START_VALUES.get(name, {})))]
    cases = {**{f"venv {minor}": (str(python), str(folder / "empty"), every_fmu) for minor, python in other_pythons.items()},
             "no such file": ("/nonexistent/python", str(folder / "empty"), ["instantiate", "free"]),
             **{case: (str(fake), str(folder / "empty"), ["instantiate", "instantiate", "free"]) for case, fake in fakes.items()},
             "nothing to find": ("", str(folder / "empty"), ["instantiate", "free"]),
             "python3 on PATH": ("", str(other_pythons[first].parent), run_steps(plant, {})),
             "two FMUs at once": (str(other_pythons[first]), str(folder / "empty"), [lqr.load(), "together:5:0.001"])}
    script = [f"mount -t tmpfs none {shlex.quote(str(BUILD_VENV))} && mount -t tmpfs none "
              f"{shlex.quote(str(BUILD_PYTHON))} || exit 90"]
    for case, (named, path, calls) in cases.items():
        command = ["env", "-i", f"PATH={path}", f"HOME={Path.home()}", "OPENBLAS_NUM_THREADS=1",
                   *([f"FSR_FMU_PYTHON={named}"] if named else []), *plant.command(c_host, *calls)]
        marker = shlex.quote(f"case:{case.replace(' ', '_')}")
        script.append(f"echo {marker}; echo {marker} >&2; {shlex.join(command)}; echo \"exit $?\"")
    done = subprocess.run(["unshare", "-m", "sh", "-c", "\n".join(script)], capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr
    outputs, logs = split_cases(done.stdout), split_cases(done.stderr)
    return {case: parsed(int(outputs[key].rsplit("exit ", 1)[1]), outputs[key], logs[key])
            for case in cases for key in [case.replace(" ", "_")]}


def test_a_host_without_python_runs_each_fmu_in_another_versions_venv(without_the_build, extracted, other_results):
    """FSR_FMU_PYTHON names another version's venv: the FMUs run in it, with the numbers FMPy
    gets in that venv, bit for bit (the same Python, numpy and code paths)."""
    for minor, results in other_results.items():
        run = without_the_build[f"venv {minor}"]
        assert run.returncode == 0, run.log
        assert run.log.count(f"started Python {minor} of FSR_FMU_PYTHON") == 1, run.log
        assert [status for _, status in run.statuses].count("instance") == len(FMUS), run.log
        assert len(run.rows) == len(FMUS) * STEPS, run.log
        for index, name in enumerate(FMUS):
            assert_as_fmpy(run.rows[index * STEPS:(index + 1) * STEPS], results, name, extracted[name])


def assert_as_fmpy(rows: list[list[float]], results, name: str, fmu) -> None:
    """The C host's rows of `run_steps` (time, every output) equal FMPy's `results`, bit for bit."""
    outputs = [v.name for v in fmu.md.modelVariables if v.causality == "output"]
    columns = [0, *(list(results[f"{name}.names"]).index(output) for output in outputs)]
    assert np.array_equal(np.array(rows), results[name][1:, columns]), name


@pytest.mark.parametrize("case, messages", [
    ("no such file", ["FSR_FMU_PYTHON /nonexistent/python: No such file or directory",
                      f"the build's interpreter {BUILD_VENV}/bin/python",
                      "python3 on PATH: not found"]),
    ("nothing to find", ["fmi2Instantiate: no Python to start: the build's interpreter", "python3 on PATH: not found"]),
    ("wrong version", ["python-wrong-version: its libpython", ", not 3."]),
    ("other prefix", ["python-other-prefix: it could not start: init_fs_encoding: failed to get the Python codec",
                      "Python failed to start earlier in this process: FSR_FMU_PYTHON"]),
])
def test_a_python_that_cannot_start_gives_null_and_says_why(case, messages, without_the_build):
    run = without_the_build[case]
    assert run.returncode == 0, run.log  # the host ends by itself: no signal, no exit of the FMU's
    instantiations = [status for call, status in run.statuses if call == "instantiate"]
    assert instantiations and instantiations == ["null"] * len(instantiations), run.log
    errors = [line for line in run.log.splitlines() if " 3 logStatusError: fmi2Instantiate: " in line]
    assert len(errors) == len(instantiations), run.log
    assert all(message in run.log for message in messages), run.log


def test_without_fsr_fmu_python_a_host_takes_python3_on_path(without_the_build, other_pythons, other_results,
                                                             extracted):
    """The build's interpreter gone and FSR_FMU_PYTHON unset: python3 on PATH (a venv's bin)."""
    first = sorted(other_pythons)[0]
    run = without_the_build["python3 on PATH"]
    assert run.returncode == 0 and run.statuses[0] == ("instantiate", "instance"), run.log
    assert f"started Python {first} of python3 on PATH {other_pythons[first].parent}/python3" in run.log
    assert f"refused before it: the build's interpreter {BUILD_VENV}/bin/python" in run.log
    assert_as_fmpy(run.rows, other_results[first], "plant", extracted["plant"])


def test_two_fmus_instantiated_at_once_from_two_threads_start_one_interpreter(without_the_build, other_pythons):
    run = without_the_build["two FMUs at once"]
    assert run.returncode == 0 and run.statuses == [("together:5:0.001", "OK")], run.log
    assert run.log.count("started Python") == 1 and run.log.count("uses the process's Python") == 1, run.log
