"""The packed scenarios in OSP's libcosim (libcosimpy) and in ecos (ecospy), against
`master run --algorithm jacobi` (both tools step every FMU on the values of the last exchange):
bursting.ssp (0.1 s at 2 ms) and docking_case2.ssp (3 ms at 1 ms), plant q equal to 1e-12.

Both take the archives as `master build` packs them: libcosim reads the step from the OSP
annotation and applies the .ssv files itself; ecos is given the step (its Python API asks for
one) and applies the one ParameterSet name every .ssv carries (`initialValues`) at init."""
import csv
import importlib.util
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from lxml import etree

from fsr_cosim.build import repository_root

pytestmark = pytest.mark.slow  # FMU processes of other hosts, many of them

pytest.importorskip("libcosimpy", reason="libcosimpy is a test extra (pip install -e '.[test]')")
if importlib.util.find_spec("ecospy") is None:  # not imported here: it needs libtbb loaded first
    pytest.skip("ecospy is a test extra (pip install -e '.[test]')", allow_module_level=True)

HERE = Path(__file__).resolve().parent
SSV = "{http://ssp-standard.org/SSP1/SystemStructureParameterValues}"
Q = [f"plant.q[{i}]" for i in range(1, 17)]
SCENARIOS = {"bursting": (0.002, 50), "docking_case2": (0.001, 3)}  # T (s), steps
PARAMETER_SET = "initialValues"  # the name of every .ssv ParameterSet (ssp/make_scenarios.py)
ENVIRONMENT = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}


def last_json(command: list[str], temporary: Path) -> dict:
    """The last line of `command`'s output as JSON; the tool's temporary files (ecos unpacks
    every archive into one) in `temporary`, a folder of the test's."""
    temporary.mkdir(parents=True, exist_ok=True)
    done = subprocess.run(command, capture_output=True, text=True, timeout=600,
                          env={**ENVIRONMENT, "TMPDIR": str(temporary)})
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.splitlines()[-1])


def master_jacobi(archive: Path, stop: float, out: Path) -> dict[int, dict[str, float]]:
    """{time (ns): row} of `master run --algorithm jacobi` to `stop` s."""
    done = subprocess.run([sys.executable, "-m", "master", "run", str(archive), "--algorithm", "jacobi", "--stop",
                           str(stop), "--out", str(out), "--quiet"], capture_output=True, text=True, timeout=600,
                          env=ENVIRONMENT)
    assert done.returncode == 0, done.stderr
    with open(out / "results.csv", newline="") as stream:
        return {round(float(row["time"]) * 1e9): {k: float(v) for k, v in row.items()} for row in csv.DictReader(stream)}


def ssv_parameters(archive: Path) -> dict[str, str]:
    """{instance.parameter: value} of every .ssv file the archive binds (by its component)."""
    found = {}
    with zipfile.ZipFile(archive) as ssp:
        ssd = etree.fromstring(ssp.read("SystemStructure.ssd"))
        for component in ssd.iter("{*}Component"):
            for binding in component.iter("{*}ParameterBinding"):
                if binding.get("source"):
                    for parameter in etree.fromstring(ssp.read(binding.get("source"))).iter(f"{SSV}Parameter"):
                        value = next(iter(parameter))
                        found[f"{component.get('name')}.{parameter.get('name')}"] = value.get("value")
    return found


def assert_equal_q(ours: dict[int, dict[str, float]], times_s: list[float], theirs: dict, tool: str):
    assert times_s
    for sample, t in enumerate(times_s):
        row = ours[round(t * 1e9)]
        for name in Q:
            assert theirs[name][sample] == pytest.approx(row[name], rel=1e-12, abs=1e-15), (tool, t, name)


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_libcosim_and_ecos_agree_with_master_jacobi(scenario, archives, tmp_path):
    step, steps = SCENARIOS[scenario]
    archive = archives[scenario]
    ours = master_jacobi(archive, steps * step, tmp_path / "master")
    parameters = ssv_parameters(archive)
    assert parameters  # the scenario sets some: they must reach the FMUs in both tools
    integers = [name for name, value in parameters.items() if value.lstrip("-").isdigit()]
    libcosim = last_json([sys.executable, str(repository_root() / "tests" / "master" / "libcosim_run.py"),
                          str(archive), str(steps), *integers, *Q], tmp_path / "libcosim")
    assert libcosim["completed"]
    for name in integers:  # libcosim applies the .ssv files itself
        assert libcosim[name][0] == int(parameters[name]), name
    assert_equal_q(ours, [t / 1e9 for t in libcosim["times_ns"]], libcosim, "libcosim")
    ecos = last_json([sys.executable, str(HERE / "ecos_run.py"), str(archive), str(steps), str(step),
                      "--parameter-set", PARAMETER_SET, *[f"--integer={name}" for name in integers], *integers, *Q],
                     tmp_path / "ecos")
    assert len(ecos["times"]) == steps
    for name in integers:  # ecos applied the ParameterSet
        assert ecos[name][0] == int(parameters[name]), name
    assert_equal_q(ours, ecos["times"], ecos, "ecos")


def test_ecos_runs_of_the_four_fmus_never_end_in_a_signal(archives, tmp_path):
    """With pythonfmu's binary about one such run in seven aborted at exit."""
    archive = archives["docking_case2"]
    for attempt in range(7):
        ecos = last_json([sys.executable, str(HERE / "ecos_run.py"), str(archive), "1", "0.001",
                          "--parameter-set", PARAMETER_SET, Q[0]], tmp_path / f"ecos{attempt}")
        assert ecos["times"] == [0.001]
