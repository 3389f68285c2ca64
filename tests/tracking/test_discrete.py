"""The modified law (algorithm 2, delta_i = 20, eps_sat = 0.02) sampled at T = 1 ms on the
rigid plant: the end effector docks (position and orientation error below 1e-3) before 1 s
for the Eq. (66) target and stays docked to 5 s, and also docks on a target at rest and on a
piecewise constant-acceleration target."""
import numpy as np
import pytest

from fsr.robot import Robot
from fsr.target import ConstantPose, Eq66Trajectory, PiecewiseAcceleration
from fsr.tracking import Measurement, TrackerSettings, TrackingLaw, predicted
from tests.tracking.loops import run_discrete

T = 1e-3
T_END = 5.0
TOL = 1e-3
ROBOT = Robot()
AT_REST = ConstantPose(np.array([1.0, 9.5, 0.5]))
PIECEWISE = PiecewiseAcceleration(
    y0=np.array([-1.0, 11.0, 0.2]), yd0=np.array([0.5, -0.3, 0.1]),
    durations=np.array([1.0, 1.5, 1.0]),
    accelerations=np.array([[0.4, 0.2, -0.1], [-0.6, 0.3, 0.05], [0.0, 0.0, 0.2]]))


def chattering_samples(run) -> int:
    """Samples where a commanded acceleration kinks by more than 1 m/s^2 (or rad/s^2) from
    one sample to the next (second difference): a handful where z enters the boundary layer
    of Eq. (71) or the target's acceleration jumps; nearly every sample when sat is a sign."""
    return int(np.sum(np.abs(np.diff(run.u_r, 2, axis=0)).max(axis=1) > 1.0))


def docking_run(case, trajectory):
    law = TrackingLaw(ROBOT, TrackerSettings(algorithm=2, case=case, delta_i=(20.0,) * 3,
                                             eps_sat=0.02))
    return run_discrete(law, trajectory, T, T_END)


@pytest.mark.parametrize("case", [1, 2])
def test_eq66_target_docked_before_1s_and_after(case):
    run = docking_run(case, Eq66Trajectory())
    settle = run.settling_time(TOL)
    error = run.tracking_error()
    print(f"Eq. (66), case {case}: settles at {settle:.3f} s, error at 1 s {error[1000]:.2e}, "
          f"at 5 s {error[-1]:.2e}")
    assert settle < 1.0
    assert error[run.t >= 1.0].max() < TOL
    assert error[0] > 1.0  # it starts far from the target: the test is not vacuous
    assert chattering_samples(run) < 50  # of 5000: no chattering (ERRATA 14)


@pytest.mark.parametrize("case, trajectory, name", [(1, AT_REST, "at rest"),
                                                     (2, PIECEWISE, "piecewise")])
def test_other_targets_settle(case, trajectory, name):
    run = docking_run(case, trajectory)
    settle = run.settling_time(TOL)
    error = run.tracking_error()
    print(f"{name} target, case {case}: settles at {settle:.3f} s, error at 5 s {error[-1]:.2e}")
    assert settle < 2.5  # within t_s of Eq. (68)
    assert error[run.t >= settle].max() < TOL
    assert chattering_samples(run) < 50


def test_a_delayed_law_predicting_over_its_delay_tracks_as_the_undelayed_one():
    """Commands that reach the rigid plant 3 samples late: uncompensated the error after 1 s
    doubles and the force alternates 3 times as much; predicting the state over the commands
    in flight (fsr.tracking.predicted) brings both back to the undelayed law's."""
    runs = {key: run_discrete(TrackingLaw(ROBOT, TrackerSettings(algorithm=2, case=2, delta_i=(20.0,) * 3,
                                                                 eps_sat=0.02)),
                              Eq66Trajectory(), T, 2.0, delay=delay, compensated=compensated)
            for key, (delay, compensated) in {"none": (0, False), "late": (3, False), "predicted": (3, True)}.items()}
    error = {key: run.tracking_error()[run.t > 1.0].max() for key, run in runs.items()}
    alternation = {key: np.abs(np.diff(run.F[:, 0], 2)).max() for key, run in runs.items()}
    assert error["late"] > 2.0 * error["none"] and alternation["late"] > 1.5 * alternation["none"]
    assert error["predicted"] < 1.05 * error["none"] and alternation["predicted"] < alternation["none"]
    assert all(run.settling_time(TOL) < 1.0 for run in runs.values())


def test_the_prediction_is_exact_for_constant_accelerations_and_tip_rates():
    m = Measurement(np.array([1.0, 2.0, 0.1]), np.array([0.5, 0.0, 0.2]), np.array([0.1, -0.2, 0.0]),
                    np.arange(6.0), np.ones(6), np.array([0.01, 0.02]), np.array([0.1, 0.0]), np.array([1.0, 2.0]))
    u_r = np.linspace(-1.0, 1.0, 6)
    ahead = predicted(m, [u_r] * 4, 0.01)
    tau = 0.04
    np.testing.assert_allclose(ahead.q_r, m.q_r + tau * m.qd_r + 0.5 * tau ** 2 * u_r, rtol=1e-13)
    np.testing.assert_allclose(ahead.qd_r, m.qd_r + tau * u_r, rtol=1e-13)
    np.testing.assert_allclose(ahead.yt, m.yt + tau * m.ytd + 0.5 * tau ** 2 * m.ytdd, rtol=1e-13)
    np.testing.assert_allclose(ahead.u_tip, m.u_tip + tau * m.u_tip_d, rtol=1e-13)
    np.testing.assert_array_equal(ahead.u_tip_d, m.u_tip_d)
    assert all(np.array_equal(a, b) for a, b in zip(vars(predicted(m, [], 0.01)).values(), vars(m).values()))
