"""A scenario in fmu-manipulation-toolbox's container: `master container` writes its FMUs and
the fmucontainer description (connections and parameter values), fmucontainer builds the
container FMU, FMPy runs it, and its plant q equals `master run --algorithm jacobi` (the
container's default, parallel mode steps every FMU on the values of the last exchange)."""
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fsr_cosim.runs import RunRequest, run_apart
from master.api import RunOptions
from master.outcome import COMPLETED

pytestmark = pytest.mark.slow  # builds a container FMU and runs two hosts

FMUCONTAINER = Path(sys.executable).parent / "fmucontainer"
Q = [f"plant.q[{i}]" for i in range(1, 17)]


@pytest.mark.skipif(not FMUCONTAINER.is_file(), reason="fmu-manipulation-toolbox is a test extra")
def test_bursting_in_the_container_equals_master_jacobi(archives, tmp_path):
    archive, stop, step = archives["bursting"], 0.1, 0.002
    folder = tmp_path / "container"
    done = subprocess.run([sys.executable, "-m", "master", "container", str(archive), "--out", str(folder),
                           *[f"--output={name}" for name in Q]], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    built = subprocess.run([str(FMUCONTAINER), "-container", "bursting.json", "-no-auto-link", "-no-auto-input",
                            "-no-auto-output"], cwd=folder, capture_output=True, text=True, timeout=300)
    assert built.returncode == 0 and (folder / "bursting.fmu").is_file(), built.stdout + built.stderr
    script = ("import sys, json; from fmpy import simulate_fmu\n"
              f"r = simulate_fmu(sys.argv[1], stop_time={stop}, step_size={step}, output_interval={step})\n"
              "print(json.dumps({n: r[n].tolist() for n in r.dtype.names}))")
    ran = subprocess.run([sys.executable, "-c", script, str(folder / "bursting.fmu")], capture_output=True,
                         text=True, timeout=300)
    assert ran.returncode == 0, ran.stderr
    theirs = __import__("json").loads(ran.stdout.strip().splitlines()[-1])
    options = RunOptions(algorithm="jacobi", stop_time=stop)
    result, = run_apart([RunRequest(archive, options, out=tmp_path / "master", columns=("plant.q",), metrics=False)])
    assert result.outcome.status == COMPLETED
    table = np.loadtxt(tmp_path / "master" / "results.csv", delimiter=",", skiprows=1)
    assert len(theirs["time"]) == len(table) == 51
    for column, name in enumerate(Q, start=1):
        exposed = name.replace(".", "_").replace("[", "_").replace("]", "")
        assert np.allclose(theirs[exposed], table[:, column], rtol=1e-12, atol=1e-15), name
    assert np.abs(table[-1, 4] - table[0, 4]) > 1e-3  # the arm moved: the parameters (rigid plant) applied
