"""The run metrics (fsr_cosim/metrics.py): the definitions on synthetic series, the observers
on hand-fed rows, and short runs of the project's scenarios through the master; and the
figures (fsr_cosim/figures.py) drawn from those runs."""
from __future__ import annotations

import json

import numpy as np
import pytest

from fsr_cosim.build import repository_root
from fsr_cosim.figures import plant_robot, read_run
from fsr_cosim.metrics import (BURST_FLOOR, DivergenceDetector, DockingDeadline, burst_flags, metric_observers,
                               tip_metrics, tracking_metrics)
from fsr_cosim.names import DIVERGENCE_CATEGORY
from fsr_cosim.runs import RunRequest, run_here
from master.api import run_scenario
from master.cli import main
from master.observers import Observer, SummaryWriter
from master.outcome import COMPLETED, STOPPED_BY_FMU, STOPPED_BY_OBSERVER, FmuFailure, Outcome
from master.pack import pack_scenario
from master.plan import Experiment, Override, RunOptions, prepare

REPO_SSP = repository_root() / "ssp"
T = 1e-3


TIP_BOUND = 1.0


def outcome(status=COMPLETED, time=1.0, message="done", failure=None) -> Outcome:
    return Outcome(status=status, time=time, message=message, steps=1, wall_time_s=0.0, failure=failure)


# --- burst windows -----------------------------------------------------------------------

def test_alternation_on_a_smooth_command_is_a_burst_window():
    t = np.arange(500) * T
    smooth = 5000.0 * np.sin(2 * np.pi * t)
    alternating = smooth.copy()
    alternating[200:300] += 800.0 * (-1.0) ** np.arange(100)
    assert burst_flags(smooth, 100).tolist() == [False] * 5
    assert burst_flags(alternating, 100).tolist() == [False, False, True, False, False]


def test_sharp_smooth_peaks_and_white_noise_are_not_bursts():
    t = np.arange(1000) * T
    peaks = sum(1e5 * np.exp(-((t - c) / 0.004) ** 2) for c in (0.05, 0.33, 0.61, 0.87))
    assert not burst_flags(peaks, 100).any()
    noise = np.random.default_rng(1).normal(0.0, 1.0, 100_000)
    assert burst_flags(noise + 10.0, 100).mean() < 0.02  # RMS(d2)/RMS = sqrt(6) < 2 sqrt(2)


def test_alternation_below_the_floor_of_the_peak_is_not_a_burst():
    samples = np.zeros(200)
    samples[0] = 1e4
    samples[100:] = 0.5 * BURST_FLOOR * 1e4 * (-1.0) ** np.arange(100)
    assert burst_flags(samples, 100).tolist() == [False, False]
    samples[100:] *= 4.0
    assert burst_flags(samples, 100).tolist() == [False, True]


def test_no_windows_when_too_few_samples():
    assert burst_flags(np.ones(3), 0).size == 0
    assert burst_flags(np.ones(50), 100).size == 0


# --- tracking and tips ---------------------------------------------------------------------

def errors_decaying(times, rate):
    e = 0.05 * np.exp(-rate * times)
    return np.column_stack([e, -e, 0.5 * e])


def test_settling_time_is_the_last_sample_above_a_bound_and_docking_needs_it_before_1s():
    times = np.arange(3001) * T
    errors = errors_decaying(times, 6.0)  # |e[1..2]| = 0.0707 exp(-6 t) reaches 1e-3 at 0.710 s
    result = tracking_metrics(times, errors, True, T)
    assert result["settling_time"] == pytest.approx(np.log(70.71) / 6.0, abs=T)
    assert result["docked"] and result["error_at_1s"]["position"] == pytest.approx(0.0707 * np.exp(-6), rel=1e-3)
    assert result["error_final"]["orientation"] == pytest.approx(0.025 * np.exp(-18), rel=1e-9)
    assert not tracking_metrics(times, errors, False, T)["docked"]  # the run did not complete
    slow = tracking_metrics(times, errors_decaying(times, 3.0), True, T)
    assert slow["settling_time"] == pytest.approx(1.420, abs=2 * T) and not slow["docked"]


def test_orientation_alone_or_an_error_above_at_the_end_keeps_it_unsettled():
    times = np.arange(2001) * T
    errors = np.zeros((2001, 3))
    errors[1500, 2] = 2e-3
    assert tracking_metrics(times, errors, True, T)["settling_time"] == pytest.approx(1.5)
    assert not tracking_metrics(times, errors, True, T)["docked"]
    errors[-1, 0] = 2e-3
    result = tracking_metrics(times, errors, True, T)
    assert result["settling_time"] is None and not result["docked"]
    assert tracking_metrics(times[:500], errors[:500], True, T)["error_at_1s"] == {"position": None,
                                                                                 "orientation": None}


def test_tip_metrics_peak_final_and_last_half_second():
    times = np.arange(2001) * T
    tips = np.column_stack([0.1 * np.exp(-times) * np.cos(30 * times), -0.05 * np.exp(-2 * times)])
    result = tip_metrics(times, tips, T)
    assert result["peak"] == pytest.approx([0.1, 0.05])
    assert result["final"] == pytest.approx(np.abs(tips[-1]))
    assert result["final_window_max"][1] == pytest.approx(0.05 * np.exp(-3.0), rel=1e-9)
    assert result["final_window_max"][0] < 0.1 * np.exp(-1.5)


# --- the observers on hand-fed rows ----------------------------------------------------------

VARIABLES = ["tracker.F[1]", "tracker.e[1]", "tracker.e[2]", "tracker.e[3]",
             "plant.u_tip[1]", "plant.u_tip[2]", "plant.F[1]"]


def feed(observers, rows, step=T):
    experiment = Experiment(0.0, step * (len(rows) - 1), step, len(rows) - 1, "gauss-seidel")
    for observer in observers:
        observer.on_start(None, VARIABLES, experiment)
    reasons = []
    for k, row in enumerate(rows):
        reasons += [r for o in observers if (r := o.on_step(k * step, np.asarray(row, float)))]
    return reasons


def test_controller_columns_are_read_one_sample_back_and_plant_columns_at_their_row():
    rows = [[0, 0, 0, 0, 0.01, 0, 0]] + [[k, 1e-3 * (k < 5) + 1e-4, 0, 0, 0.01 * k, 0, 0]
                                         for k in range(1, 11)]
    observers = metric_observers(TIP_BOUND)
    assert feed(observers, rows) == []
    for observer in observers:
        observer.on_end(outcome(time=0.01))
    metrics = {o.name: o.metrics() for o in observers}
    assert metrics["record"] == {}
    # e[1] > 1e-3 in rows 1..4, computed at samples t_0..t_3
    assert metrics["tracking"]["settling_time"] == pytest.approx(3 * T)
    assert metrics["tracking"]["docked"]
    assert metrics["commands"]["peak"] == {"tracker.F[1]": 10.0}
    assert metrics["tips"]["peak"] == [pytest.approx(0.1), 0.0]
    assert metrics["divergence"] == {"detected": False, "time": None, "reason": None, "tip_bound_m": 1.0}


def test_the_deadline_stops_a_run_at_its_first_sample_above_a_bound_after_1s():
    """Rows every 0.1 s; the row at t_k+1 holds the tracker's sample of t_k. An error above
    the bound up to the sample at 1 s is allowed; the sample at 1.1 s (row at 1.2 s) is not."""
    step = 0.1
    rows = [[0, 0.002 if k <= 12 else 0.0, 0, 0, 0, 0, 0] for k in range(20)]
    deadline = DockingDeadline()
    reasons = feed([deadline], rows, step)
    assert len(reasons) == 1 and reasons[0].startswith(DockingDeadline.CANNOT_DOCK)
    assert "at t = 1.1 s" in reasons[0]
    calm = [[0, 0.002 if k <= 11 else 0.0, 0, 0, 0, 0, 0] for k in range(20)]  # last above: the sample at 1 s
    assert feed([DockingDeadline()], calm, step) == []


TRUTH_VARIABLES = [*VARIABLES, "target.yt_true[1]", "target.yt_true[2]", "target.yt_true[3]",
                   "plant.ye[1]", "plant.ye[2]", "plant.ye[3]"]


def feed_truth(observers, rows, step=T):
    """feed() with the target's true pose and the end effector's pose after VARIABLES."""
    experiment = Experiment(0.0, step * (len(rows) - 1), step, len(rows) - 1, "gauss-seidel")
    for observer in observers:
        observer.on_start(None, TRUTH_VARIABLES, experiment)
    return [r for k, row in enumerate(rows) for o in observers if (r := o.on_step(k * step, np.asarray(row, float)))]


def test_docking_is_judged_on_the_true_pose_where_the_run_has_it_not_on_the_noisy_measurement():
    """The tracker's measured error is 5e-3 m throughout (noise), the true one yt_true - ye is
    above the bound only in the rows at 0 and 1 sample (state columns: each row at its own
    time): the run docks, settling at T, and the deadline lets it run."""
    rows = []
    for k in range(11):
        true_error = 2e-3 if k <= 1 else 1e-4
        rows.append([0, 5e-3, 0, 0, 0, 0, 0, 3.0 + true_error, -1.0, 0.5, 3.0, -1.0, 0.5 + 0.5 * true_error])
    observers = metric_observers(TIP_BOUND)
    assert feed_truth([*observers, DockingDeadline()], rows, 0.2) == []
    for observer in observers:
        observer.on_end(outcome(time=2.0))
    tracking = {o.name: o.metrics() for o in observers}["tracking"]
    assert tracking["judged_on"] == "true pose" and tracking["docked"]
    assert tracking["settling_time"] == pytest.approx(0.2)
    assert tracking["error_final"] == {"position": pytest.approx(1e-4), "orientation": pytest.approx(5e-5)}


def test_the_deadline_on_the_truth_reads_each_row_at_its_own_time():
    """With the true pose there is no sample lag: an error in the row at 1.1 s stops the run
    there, one in the row at 1 s does not."""
    def rows(last_above):
        return [[0, 0, 0, 0, 0, 0, 0, 1.0 + (2e-3 if k <= last_above else 0.0), 0, 0, 1.0, 0, 0] for k in range(20)]
    reasons = feed_truth([DockingDeadline()], rows(11), 0.1)
    assert len(reasons) == 1 and "at t = 1.1 s" in reasons[0]
    assert feed_truth([DockingDeadline()], rows(10), 0.1) == []


def test_divergence_stops_at_the_tip_bound_or_a_non_finite_value():
    tips = DivergenceDetector(tip_bound=0.05)
    reasons = feed([tips], [[0, 0, 0, 0, 0.01 * k, 0, 0] for k in range(10)])
    assert reasons[0].startswith("tip deflection |plant.u_tip[1]| = 0.06 m exceeds the bound 0.05 m at t = 0.006 s")
    assert tips.metrics()["time"] == pytest.approx(0.006)
    nan = DivergenceDetector(TIP_BOUND)
    assert feed([nan], [[0] * 7, [0, np.nan, 0, 0, 0, 0, 0]])[0] == "non-finite value of tracker.e[1] at t = 0.001 s"


def test_a_plant_stopping_on_a_non_finite_state_is_a_divergence_another_stop_is_not():
    said = "plant: the step from t = 0.2 s to 0.201 s failed: the state is no longer finite"
    message = f"plant: fmi2DoStep returned Discard at t=0.2 s: {said}"
    failure = FmuFailure("plant", "fmi2DoStep", "Discard", 0.2, ((DIVERGENCE_CATEGORY, said),))
    detector = DivergenceDetector(TIP_BOUND)
    feed([detector], [[0] * 7])
    detector.on_end(outcome(STOPPED_BY_FMU, 0.2, message, failure))
    assert detector.metrics() | {"time": 0} == {"detected": True, "time": 0, "reason": message, "tip_bound_m": 1.0}
    assert detector.metrics()["time"] == pytest.approx(0.201)
    for other_failure in (FmuFailure("lqr", "fmi2DoStep", "Discard", 0.2, (("logStatusError", "Riccati"),)),
                          FmuFailure("plant", "fmi2DoStep", "Discard", 0.2, (("logStatusError", said),))):
        other = DivergenceDetector(TIP_BOUND)
        feed([other], [[0] * 7])
        other.on_end(outcome(STOPPED_BY_FMU, 0.2, "stopped", other_failure))
        assert not other.metrics()["detected"]


def test_metrics_of_absent_columns_are_left_out_of_the_summary(tmp_path):
    observers = metric_observers(TIP_BOUND)
    experiment = Experiment(0.0, 0.002, T, 2, "jacobi")
    summary = SummaryWriter(tmp_path / "summary.json", [Observer(), *observers])

    class System:
        name = "other"
    for observer in [*observers, summary]:
        observer.on_start(System(), ["a.y", "b.x"], experiment)
        for k in range(3):
            observer.on_step(k * T, np.zeros(2))
        observer.on_end(outcome(time=0.002))
    assert json.loads((tmp_path / "summary.json").read_text())["metrics"] == {}


# --- the project's scenarios through the master -------------------------------------------------

@pytest.fixture(scope="module")
def scenarios(built_fmus, tmp_path_factory):
    """{name: packed .ssp} of the scenarios these tests run."""
    out = tmp_path_factory.mktemp("ssp")
    fmu_dir = next(iter(built_fmus.values())).parent
    return {name: pack_scenario(REPO_SSP / name, fmu_dir, out / f"{name}.ssp")
            for name in ("bursting", "docking_case2")}


def test_an_observer_divergence_stops_the_run_cleanly(scenarios, tmp_path):
    plan = prepare(scenarios["docking_case2"], tmp_path, RunOptions(stop_time=0.05))
    observers = metric_observers(tip_bound=0.025)
    result = run_scenario(plan, None, observers)
    divergence = observers[-1].metrics()
    assert result.status == STOPPED_BY_OBSERVER and divergence["detected"]
    assert 0.0 < divergence["time"] == result.time < 0.05
    assert result.message == divergence["reason"] and "plant.u_tip[2]" in divergence["reason"]
    assert observers[1].metrics()["error_final"] is not None


# --- the figures (master/figures.py) from the same runs ------------------------------------------

def test_report_draws_the_paper_figures_from_run_folders(scenarios, tmp_path):
    docking, discrete, fine = tmp_path / "docking", tmp_path / "discrete", tmp_path / "fine"
    run_here(RunRequest(scenarios["docking_case2"], RunOptions(stop_time=0.02, overrides=(Override("plant", "L0", 3.0),)),
                        out=docking))
    for folder, step in ((discrete, 2e-3), (fine, 5e-4)):
        run_here(RunRequest(scenarios["bursting"], RunOptions(step_size=step, stop_time=0.1), out=folder,
                            columns=("tracker.F",)))
    assert plant_robot(read_run(docking)).parameters.L0 == 3.0  # the run's robot, not the default
    figures = tmp_path / "figures"
    assert main(["report", str(docking), str(discrete), "--bursting", str(discrete), str(fine),
                 "--out", str(figures)]) == 0
    drawn = sorted(path.name for path in figures.iterdir())
    assert drawn == sorted([f"docking_case2_fig{n}.png" for n in (
        "4_configuration", "5_orientation", "6_tip", "7_commands", "8_disturbance_rejection", "9_lqr")]
        + ["bursting_fig7_commands.png", "fig3_bursting.png"])  # the bursting runs kept tracker.F only
    assert all((figures / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for name in drawn)
    assert main(["report", str(tmp_path / "missing"), "--out", str(figures)]) == 2
