"""Ctrl-C (SIGINT), SIGTERM and SIGKILL sent to a real `master run` process.

The run's FMU spends its time in Python (tests/master/fmus/mt_busy.py), so a signal raised
where it arrives would land inside FMU code; the master defers it to the end of the step."""
from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

STEPS = 20_000  # 40 s of busy steps: far longer than any test waits


def start_run(kit, fmu_dir, folder: Path) -> tuple[subprocess.Popen, Path]:
    scenario = (kit.Scenario(stop=STEPS * 0.01, step=0.01).add("busy", "MtBusy")).write(folder / "s", fmu_dir)
    out, temporary = folder / "out", folder / "tmp"
    temporary.mkdir()
    # its temporary folder in the test's: a run killed by SIGKILL cannot remove its own
    process = subprocess.Popen([sys.executable, "-m", "master", "run", str(scenario), "--out", str(out),
                                "--quiet"], cwd=folder, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env={**os.environ, "TMPDIR": str(temporary)})
    return process, out


def wait_for_rows(path: Path, rows: int, timeout: float = 60.0) -> None:
    """Until `path` holds at least `rows` complete lines (the CSV flushes every 0.25 s)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.is_file() and path.read_bytes().count(b"\n") > rows:
            return
        time.sleep(0.05)
    raise AssertionError(f"{path}: fewer than {rows} rows after {timeout} s")


@pytest.mark.parametrize("number, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_stops_the_run_at_the_end_of_a_step_and_keeps_the_results(kit, fmu_dir, tmp_path, number, code):
    process, out = start_run(kit, fmu_dir, tmp_path)
    wait_for_rows(out / "results.csv", 50)
    process.send_signal(number)
    stdout, stderr = process.communicate(timeout=60)
    assert process.returncode == code, stderr
    assert "Traceback" not in stderr and stderr.count("\n") == 1
    assert f"interrupted by {number.name} at t=" in stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["signal"] == number.name
    assert 0 < summary["steps"] < STEPS and summary["time"] == pytest.approx(summary["steps"] * 0.01)
    header, rows = kit.read_results(out / "results.csv")
    assert rows[-1][0] == pytest.approx(summary["time"])  # the last complete step is kept
    assert rows[-1][header.index("busy.steps")] == summary["steps"]  # the FMU finished every step it began
    assert "fmi2DoStep" not in (out / "fmu.log").read_text()  # no FMU call failed


def test_after_sigkill_every_complete_row_parses(kit, fmu_dir, tmp_path):
    process, out = start_run(kit, fmu_dir, tmp_path)
    wait_for_rows(out / "results.csv", 50)
    process.kill()
    process.communicate(timeout=60)
    assert process.returncode == -signal.SIGKILL
    text = (out / "results.csv").read_text()
    complete = text[:text.rindex("\n") + 1]
    rows = list(csv.reader(complete.splitlines()))
    assert rows[0] == ["time", "busy.steps"] and len(rows) > 50
    for k, row in enumerate(rows[1:]):
        assert len(row) == 2 and float(row[0]) == pytest.approx(k * 0.01) and float(row[1]) == k
