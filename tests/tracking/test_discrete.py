"""The modified law (algorithm 2, delta_i = 20, eps_sat = 0.02) sampled at T = 1 ms on the
rigid plant: the end effector docks (position and orientation error below 1e-3) before 1 s
for the Eq. (66) target and stays docked to 5 s, and also docks on a target at rest and on a
piecewise constant-acceleration target."""
import numpy as np
import pytest

from fsr.robot import Robot
from fsr.target import ConstantPose, Eq66Trajectory, PiecewiseAcceleration
from fsr.tracking import TrackerSettings, TrackingLaw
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
