"""The laws in continuous time on the rigid plant (design model = plant, xi frozen at 0):
the Lyapunov functions fall as designed (Eqs. 27, 42) and the redundancy is resolved as
Eqs. (69) and (70) prescribe."""
import numpy as np
import pytest

from fsr.robot import Robot
from fsr.target import Eq66Trajectory
from fsr.tracking import PAPER_DTHETA, TrackerSettings, TrackingLaw, prescribed_accelerations
from tests.tracking.loops import run_continuous

ROBOT = Robot()


def continuous(t_end, breaks=(), **settings):
    law = TrackingLaw(ROBOT, TrackerSettings(**settings))
    run = run_continuous(law, Eq66Trajectory(), np.linspace(0.0, t_end, int(t_end * 40) + 1), breaks)
    return law, run


def test_algorithm1_lnV_falls_at_minus_sigma():
    law, run = continuous(2.5, algorithm=1)
    V = 0.5 * np.sum(run.z ** 2, axis=1)
    sigma = float(law.rates)
    assert sigma == pytest.approx(np.log(V[0] / 1e-3) / 2.5)  # ERRATA 7
    slope = np.diff(np.log(V)) / np.diff(run.t)
    np.testing.assert_allclose(slope, -sigma, rtol=1e-4)
    assert V[-1] / 1e-3 == pytest.approx(1.0, rel=0.05)  # V(t_s) = eps


@pytest.mark.parametrize("delta_i", [(0.0, 0.0, 0.0), (20.0, 20.0, 20.0)])
def test_algorithm2_each_Vi_falls_at_least_at_alpha_i(delta_i):
    law, run = continuous(2.5, delta_i=delta_i)
    alpha = law.rates
    np.testing.assert_allclose(alpha, np.log(run.V_i[0] / 1e-3) / 2.5)  # ERRATA 13
    promised = run.V_i[0] * np.exp(-np.outer(run.t, alpha))
    assert np.all(run.V_i <= promised * (1.0 + 1e-6) + 1e-30)
    if not any(delta_i):  # without the delta_i term the bound is reached exactly: V_i(t_s) = eps
        np.testing.assert_allclose(run.V_i[-1], 1e-3, rtol=1e-5)
    else:  # the delta_i sat(z) term makes it strictly faster
        assert np.all(run.V_i[-1] < 1e-3 * 1e-6)


def test_case1_keeps_base_and_joint_accelerations_zero():
    _, run = continuous(1.0, case=1)
    assert np.all(run.u_r[:, 2:5] == 0.0)  # Eq. (69), exactly
    np.testing.assert_allclose(run.q[:, 2:5] - run.q[0, 2:5], 0.0, atol=1e-12)


def test_case2_follows_eq70_and_turns_the_angles_by_the_delta_thetas():
    law, run = continuous(4.0, breaks=(2.0,), case=2, delta_i=(0.0, 0.0, 0.0))
    expected = np.array([prescribed_accelerations(t, 4.0, PAPER_DTHETA) for t in run.t])
    np.testing.assert_array_equal(run.u_r[:, 2:5], expected)
    assert np.abs(expected).max() == pytest.approx(4 * np.pi / 4 / 16)
    # the plant follows the prescribed accelerations: the angles are the double integral
    t = run.t[:, None]
    a = 4.0 * np.array(PAPER_DTHETA) / 16.0
    ramp = np.where(t <= 2.0, 0.5 * a * t ** 2, np.array(PAPER_DTHETA) - 0.5 * a * (4.0 - t) ** 2)
    np.testing.assert_allclose(run.q[:, 2:5] - run.q[0, 2:5], ramp, atol=1e-8)
    np.testing.assert_allclose(run.q[-1, 2:5] - run.q[0, 2:5], PAPER_DTHETA, atol=1e-8)
    np.testing.assert_allclose(run.qd[-1, 2:5], 0.0, atol=1e-8)
