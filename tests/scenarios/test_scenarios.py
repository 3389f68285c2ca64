"""The paper's findings, end to end: every scenario of SPEC section 5 run by `master run`
(a subprocess, as a user runs it) and judged by its summary.json (docs/metrics.md)."""
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from master.figures import read_run
EXIT_STOPPED_BY_OBSERVER, EXIT_STOPPED_BY_FMU = 4, 3


@pytest.fixture(scope="session")
def run(archives, tmp_path_factory):
    """run(scenario, *options) -> (exit code, summary, out folder); each result computed once."""
    cache = {}
    root = tmp_path_factory.mktemp("runs")

    def execute(scenario: str, *options: str):
        key = (scenario, options)
        if key not in cache:
            out = root / f"run{len(cache)}"
            done = subprocess.run([sys.executable, "-m", "master", "run", str(archives[scenario]),
                                   "--out", str(out), "--quiet", *options], capture_output=True, text=True)
            cache[key] = (done.returncode, json.loads((out / "summary.json").read_text()), out)
        return cache[key]
    return execute


def column(out: Path, name: str) -> tuple[np.ndarray, np.ndarray]:
    run = read_run(out)
    return run.times, run.columns[name]


@pytest.mark.parametrize("scenario", ["docking_case1", "docking_case2"])
def test_docking_within_one_second_without_bursts_and_the_tips_decay(run, scenario):
    code, summary, _ = run(scenario)
    assert code == 0 and summary["status"] == "completed" and summary["step_size"] == 1e-3
    metrics = summary["metrics"]
    tracking = metrics["tracking"]
    assert tracking["docked"] and tracking["settling_time"] < 1.0
    assert tracking["error_at_1s"]["position"] < 1e-3 and tracking["error_at_1s"]["orientation"] < 1e-3
    assert tracking["error_final"]["position"] < 1e-3 and tracking["error_final"]["orientation"] < 1e-3
    assert metrics["bursts"]["total"] == 0
    tips = metrics["tips"]
    assert all(last < 0.1 * peak for last, peak in zip(tips["final_window_max"], tips["peak"]))
    assert not metrics["divergence"]["detected"]


def test_case_2_base_and_arms_follow_the_bang_bang_maneuver_of_eq_70(run):
    """Eq. (70) prescribes accelerations of the rigid model; on the flexible plant the elastic
    disturbance d_e of Eq. (21) makes them approximate (the paper says as much): th1 changes
    by 2.1 % less than Delta-theta_1 by t_f. A 5 % band still separates it from case 1."""
    _, _, out = run("docking_case2")
    for index, delta in ((3, math.pi / 6), (4, math.pi / 4), (5, -math.pi / 6)):
        t, angle = column(out, f"plant.q[{index}]")
        change = angle[np.searchsorted(t, 4.0)] - angle[0]
        assert change == pytest.approx(delta, rel=0.05), index


def test_the_docking_twin_at_the_paper_T_says_how_it_ended(run):
    code, summary, _ = run("docking_paper_T")
    assert summary["step_size"] == 1e-3
    divergence = summary["metrics"]["divergence"]
    if summary["status"] == "completed":
        assert code == 0 and not divergence["detected"]
    else:
        assert code in (EXIT_STOPPED_BY_OBSERVER, EXIT_STOPPED_BY_FMU) and divergence["detected"]
        assert divergence["time"] is not None and divergence["reason"]


def test_the_original_law_bursts_at_2_ms_and_not_at_a_fine_step(run):
    _, coarse, coarse_out = run("bursting")
    _, fine, fine_out = run("bursting", "--step", "1e-4", "--stop", "1.5")
    assert coarse["step_size"] == 2e-3 and coarse["metrics"]["bursts"]["windows"]["tracker.F[1]"] > 0
    assert fine["metrics"]["bursts"]["total"] == 0
    # the bursting force alternates around the continuous-time force (the paper's Fig. 3)
    t2, F2 = column(coarse_out, "tracker.F[1]")
    t1, F1 = column(fine_out, "tracker.F[1]")
    window = (t2 > 0.7) & (t2 <= 0.8)
    amplitude = np.abs(np.diff(F2[window], 2)).max() / 4
    fine_window = (t1 > 0.7) & (t1 <= 0.8)
    assert amplitude > 1000.0
    assert abs(F2[window].mean() - F1[fine_window].mean()) < 0.1 * amplitude


def test_the_modified_law_does_not_burst_at_2_ms(run):
    _, summary, _ = run("bursting", "--set", "tracker.algorithm=2", "--set", "tracker.eps_sat=0.04")
    assert summary["status"] == "completed" and summary["metrics"]["bursts"]["total"] == 0


def test_eq_50_diverges_and_eq_59_does_not(run):
    code, summary, _ = run("instability")
    divergence = summary["metrics"]["divergence"]
    assert code in (EXIT_STOPPED_BY_OBSERVER, EXIT_STOPPED_BY_FMU)
    assert divergence["detected"] and divergence["time"] < 0.1 and divergence["reason"]
    _, stable, _ = run("docking_case2")
    assert not stable["metrics"]["divergence"]["detected"]
