"""The paper's findings, end to end: every scenario of ssp/ run through the master's
run_scenario (fsr_cosim.runs, each run in a process of its own, two at a time) and judged by
its summary (docs/metrics.md)."""
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fsr_cosim.figures import read_run
from fsr_cosim.runs import RunRequest, run_apart
from master.api import Override, RunOptions
from master.outcome import COMPLETED, STOPPED_BY_FMU, STOPPED_BY_OBSERVER

pytestmark = pytest.mark.slow

#: every run of this module: name -> (scenario, step, stop, overrides)
RUNS = {
    "docking_case1": ("docking_case1", None, None, ()),
    "docking_case2": ("docking_case2", None, None, ()),
    "docking_paper_T": ("docking_paper_T", None, None, ()),
    "bursting": ("bursting", None, None, ()),
    "bursting_fine": ("bursting", 1e-4, 1.5, ()),
    "bursting_modified": ("bursting", None, None, (Override("tracker", "algorithm", 2),
                                                   Override("tracker", "eps_sat", 0.04))),
    "instability": ("instability", None, None, ()),
    "noisy_target": ("docking_case2", None, 2.0, (Override("target", "noise_std", 1e-3),
                                                 Override("target", "seed", 7))),
}


@pytest.fixture(scope="module")
def run(archives, tmp_path_factory):
    """run(name) -> (summary, out folder) of RUNS[name]; all of them computed once, together."""
    root = tmp_path_factory.mktemp("runs")
    requests = [RunRequest(archives[scenario], RunOptions(step_size=step, stop_time=stop, overrides=overrides),
                           out=root / name)
                for name, (scenario, step, stop, overrides) in RUNS.items()]
    summaries = {name: result.summary for name, result in zip(RUNS, run_apart(requests, jobs=2))}
    return lambda name: (summaries[name], root / name)


def column(out: Path, name: str) -> tuple[np.ndarray, np.ndarray]:
    run = read_run(out)
    return run.times, run.columns[name]


@pytest.mark.parametrize("scenario", ["docking_case1", "docking_case2"])
def test_docking_within_one_second_without_bursts_and_the_tips_decay(run, scenario):
    summary, _ = run(scenario)
    assert summary["status"] == COMPLETED and summary["step_size"] == 1e-3
    metrics = summary["metrics"]
    tracking = metrics["tracking"]
    assert tracking["judged_on"] == "true pose"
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
    _, out = run("docking_case2")
    for index, delta in ((3, math.pi / 6), (4, math.pi / 4), (5, -math.pi / 6)):
        t, angle = column(out, f"plant.q[{index}]")
        change = angle[np.searchsorted(t, 4.0)] - angle[0]
        assert change == pytest.approx(delta, rel=0.05), index


def test_a_noisy_target_measurement_is_judged_on_the_true_pose(run):
    """With 1 mm / 1 mrad of noise on the target's measured pose the tracker's own error
    stays above the bounds (it is the noise), while the true error to the target's pose,
    yt_true - ye, docks before 1 s: docking is judged on the truth."""
    summary, out = run("noisy_target")
    tracking = summary["metrics"]["tracking"]
    assert tracking["judged_on"] == "true pose" and tracking["docked"] and tracking["settling_time"] < 1.0
    t, e1 = column(out, "tracker.e[1]")
    _, e2 = column(out, "tracker.e[2]")
    after = t > 1.0 + 1e-3  # the row at t_k+1 holds the sample of t_k
    assert np.max(np.hypot(e1, e2)[after]) > 1e-3  # the measured error: noise included
    truth = {name: column(out, name)[1] for name in ("target.yt_true[1]", "target.yt_true[2]", "plant.ye[1]",
                                                     "plant.ye[2]")}
    true_error = np.hypot(truth["target.yt_true[1]"] - truth["plant.ye[1]"],
                          truth["target.yt_true[2]"] - truth["plant.ye[2]"])
    assert np.max(true_error[t >= 1.0]) < 1e-3


def test_the_docking_twin_at_the_paper_T_says_how_it_ended(run):
    summary, _ = run("docking_paper_T")
    assert summary["step_size"] == 1e-3
    divergence = summary["metrics"]["divergence"]
    if summary["status"] == COMPLETED:
        assert not divergence["detected"]
    else:
        assert summary["status"] in (STOPPED_BY_OBSERVER, STOPPED_BY_FMU) and divergence["detected"]
        assert divergence["time"] is not None and divergence["reason"]


def test_the_original_law_bursts_at_2_ms_near_0_7_s_and_not_at_a_fine_step(run):
    coarse, coarse_out = run("bursting")
    fine, fine_out = run("bursting_fine")
    bursts = coarse["metrics"]["bursts"]
    assert coarse["step_size"] == 2e-3 and bursts["window_samples"] == 50
    assert bursts["windows"]["tracker.F[1]"] > 0 and 0.7 in bursts["starts"]["tracker.F[1]"]
    assert coarse["metrics"]["commands"]["peak"]["tracker.F[1]"] > 5000.0
    assert "tips" in coarse["metrics"] and "lqr.tau[1]" in bursts["windows"]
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
    summary, _ = run("bursting_modified")
    assert summary["status"] == COMPLETED and summary["metrics"]["bursts"]["total"] == 0


def test_eq_50_diverges_in_the_first_step_and_eq_59_does_not(run):
    """instability is docking_case2 with Eq. (50) in place of Eq. (59)."""
    summary, _ = run("instability")
    divergence = summary["metrics"]["divergence"]
    assert summary["status"] == STOPPED_BY_FMU and summary["failure"]["instance"] == "plant"
    assert divergence["detected"] and divergence["time"] == pytest.approx(1e-3)
    assert "no longer finite" in divergence["reason"]
    assert not summary["metrics"]["tracking"]["docked"]
    stable, _ = run("docking_case2")
    assert not stable["metrics"]["divergence"]["detected"]


def test_a_process_runs_a_scenario_again_after_the_first_runs_folder_is_gone(archives, tmp_path):
    """A worker of a sweep runs many scenarios; each run unpacks its FMUs into a folder that
    is deleted after it, while the FMUs' modules stay loaded. The second run must still find
    what the first loaded (the design model's fit, the kernels): it completes, docks, and its
    plant runs the compiled kernel (numpy would cost 20 times as much per step)."""
    script = (
        "import json, sys\nfrom pathlib import Path\nfrom fsr_cosim.runs import RunRequest, run_here\n"
        "from master.api import RunOptions\n"
        "for step in (1e-3, 1.25e-3):\n"
        "    r = run_here(RunRequest(Path(sys.argv[1]), RunOptions(step_size=step, stop_time=1.2)))\n"
        "    print(json.dumps([r.outcome.status, r.metrics['tracking']['docked'],\n"
        "                      r.outcome.fmu_time_s['plant'] / r.outcome.steps]))\n")
    done = subprocess.run([sys.executable, "-c", script, str(archives["docking_case2"])],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    (first_status, first_docked, first_plant), (second_status, second_docked, second_plant) = (
        json.loads(line) for line in done.stdout.splitlines())
    assert first_status == second_status == COMPLETED and first_docked and second_docked
    assert second_plant < 5 * first_plant
