"""FMUs in one process never share Python code: the four FMUs, the plant and the LQR again, run by FMPy
in a Python that cannot import the project (the interpreter of this venv, whose libpython is
shared, and Debian's python3, which has it linked statically); and two builds of the plant
from different sources, each giving its own results. Also: two threads stepping their own
instances at once (each call takes the GIL) give the results of one thread."""
import json
import shutil
import subprocess
import sys
import sysconfig
import threading
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from fsr_cosim.build import Sources, build_fmus, repository_root

pytestmark = pytest.mark.slow  # FMU processes of other hosts, many of them

HERE = Path(__file__).resolve().parent
SITE = sysconfig.get_paths()["purelib"]
T = 1e-3
STOP = 0.02
DEBIAN_PYTHON = Path("/usr/bin/python3")


def project_less(python: str, fmus: list[Path]) -> dict:
    done = subprocess.run([python, "-I", "-S", str(HERE / "project_less_run.py"), SITE, str(STOP), str(T),
                           *map(str, fmus)], capture_output=True, text=True, timeout=600,
                          env={"PATH": "/usr/bin:/bin", "OPENBLAS_NUM_THREADS": "1"})
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.splitlines()[-1])


def interpreters():
    found = [sys.executable]
    if DEBIAN_PYTHON.is_file() and subprocess.run(
            [str(DEBIAN_PYTHON), "-c", "import sys; assert sys.version_info[:2] == (3, 11)"]).returncode == 0:
        found.append(str(DEBIAN_PYTHON))
    return found


@pytest.mark.parametrize("python", interpreters())
def test_the_four_fmus_and_the_plant_again_in_one_process_without_the_project(python, built_fmus):
    """FMPy removes each FMU's folder after its run: the plant and the LQR run again from new
    folders, with their compiled kernels, and give the same results."""
    order = ["plant", "target", "tracker", "lqr", "plant", "lqr"]
    out = project_less(python, [built_fmus[name] for name in order])
    assert out["missing"] == ["fsr", "master", "fsr_cosim"]  # the project is not importable there
    assert len(out["runs"]) == 6 and out["runs"][0] == out["runs"][4] and out["runs"][3] == out["runs"][5]
    assert all(r["time"] == pytest.approx(STOP) for r in out["runs"])
    assert "fsr" not in out["modules"] and "pythonfmu" not in out["modules"]
    assert len([m for m in out["modules"] if m.startswith("fsr_") and m.count("_") == 1]) == 4  # a package per FMU


def test_two_builds_of_the_plant_from_different_sources_keep_their_own_results(built_fmus, tmp_path):
    copy = tmp_path / "repo"
    shutil.copytree(repository_root() / "fmus", copy / "fmus", ignore=shutil.ignore_patterns("__pycache__", "*.so"))
    robot = copy / "fmus" / "fsr" / "robot.py"
    robot.write_text(robot.read_text().replace("q0[N_RIGID:] = 0.01", "q0[N_RIGID:] = 0.02"))
    other = build_fmus(Sources.of_repository(copy), tmp_path / "out", ["plant"])[0]
    ours = built_fmus["plant"]
    out = project_less(sys.executable, [ours, other, ours, other])
    first, second, first_again, second_again = out["runs"]
    assert first == first_again and second == second_again
    assert first["q[7]"] != second["q[7]"]
    alone = project_less(sys.executable, [other])["runs"][0]
    assert alone == second


def run_instance(unzipped: Path, md, instance: str, steps: int, out: dict) -> None:
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(unzipped), modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName=instance)
    vr = [v.valueReference for v in md.modelVariables if v.causality == "output"]
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    rows = []
    for k in range(steps):
        fmu.doStep(currentCommunicationPoint=k * T, communicationStepSize=T)
        rows.append(fmu.getReal(vr))
    fmu.terminate()
    fmu.freeInstance()
    out[instance] = np.array(rows)


def test_two_threads_stepping_their_own_instances(built_fmus, tmp_path):
    md = read_model_description(str(built_fmus["plant"]))
    unzipped = Path(extract(str(built_fmus["plant"]), unzipdir=str(tmp_path / "plant")))
    out: dict = {}
    run_instance(unzipped, md, "alone", 30, out)
    threads = [threading.Thread(target=run_instance, args=(unzipped, md, name, 30, out)) for name in ("a", "b")]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=300)
    assert np.array_equal(out["a"], out["alone"]) and np.array_equal(out["b"], out["alone"])
