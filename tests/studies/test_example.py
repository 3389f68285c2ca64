"""examples/run_docking.py, run as a user runs it: it docks, says so and draws its figure."""
import subprocess
import sys

import pytest

from tests.conftest import REPO

pytestmark = pytest.mark.slow


def test_the_python_api_example_runs_and_draws(archives, tmp_path):
    done = subprocess.run([sys.executable, str(REPO / "examples" / "run_docking.py"), str(archives["docking_case2"]),
                           str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "completed" in done.stdout and "settling time 0.87" in done.stdout
    assert (tmp_path / "tracking_error.png").read_bytes()[:4] == b"\x89PNG"
    assert (tmp_path / "summary.json").is_file() and (tmp_path / "results.csv").is_file()
