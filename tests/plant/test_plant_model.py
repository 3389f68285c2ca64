"""Time integration of Eq. (19): invariants of free motion, work-energy balance, convergence."""
import numpy as np
import pytest

from fsr.plant import PlantModel, substeps
from fsr.robot import N_RIGID, Robot, paper_initial_state

ROBOT = Robot()
PLANT = PlantModel(ROBOT)


def _initial_states():
    """Eq. (67) and a random velocity from the same configuration, as one batch (2, 16)."""
    q0, qd0 = paper_initial_state()
    rng = np.random.default_rng(2)
    qd1 = rng.normal(size=16) * np.r_[0.2 * np.ones(6), 0.5 * np.ones(10)]
    return np.stack([q0, q0]), np.stack([qd0, qd1])


@pytest.fixture(scope="module")
def free_motion():
    """2 s of free motion (F = 0) at h = 2.5e-5 s, sampled every 0.1 s."""
    q, qd = _initial_states()
    samples = [(q, qd)]
    for _ in range(20):
        q, qd = PLANT.advance(q, qd, np.zeros(16), 0.1, 2.5e-5)
        samples.append((q, qd))
    return samples


def test_free_motion_conserves_energy_to_1e_8(free_motion):
    q0, qd0 = free_motion[0]
    E0 = ROBOT.energy(q0, qd0)
    drift = max(np.abs(ROBOT.energy(q, qd) / E0 - 1.0).max() for q, qd in free_motion)
    assert drift < 1e-8


def test_free_motion_conserves_linear_and_angular_momentum(free_motion):
    q0, qd0 = free_motion[0]
    p0, H0 = ROBOT.linear_momentum(q0, qd0), ROBOT.angular_momentum(q0, qd0)
    scale = np.abs(ROBOT.mass_matrix(q0) @ qd0[..., None]).max() + 1.0
    for q, qd in free_motion[1:]:
        assert np.allclose(ROBOT.linear_momentum(q, qd), p0, rtol=0, atol=1e-9 * scale)
        assert np.allclose(ROBOT.angular_momentum(q, qd), H0, rtol=0, atol=1e-9 * scale * 30)
    assert np.abs(free_motion[-1][0][1, :2] - q0[1, :2]).max() > 0.01  # the base really moved


def test_work_energy_balance_under_a_constant_load():
    """dE/dt = qd^T G F; with F constant, E(t) - E(0) = (G F)^T (q(t) - q(0))."""
    q0, qd0 = _initial_states()
    F = np.array([30.0, -20.0, 15.0, 10.0, -8.0, 4.0, *np.linspace(-1, 1, 5), *np.linspace(1, -1, 5)])
    q, qd = PLANT.advance(q0, qd0, F, 0.5, 5e-5)
    work = (q - q0) @ ROBOT.generalized_force(F)
    gained = ROBOT.energy(q, qd) - ROBOT.energy(q0, qd0)
    assert np.all(np.abs(work) > 0.5)  # the load really did work
    assert np.allclose(gained, work, rtol=1e-7, atol=1e-8 * ROBOT.energy(q0, qd0).max())


def test_rk4_converges_at_fourth_order():
    """Errors at t = 0.05 s against a fine reference fall 16x when the step halves."""
    q0, qd0 = paper_initial_state()
    F = np.r_[10.0, 5.0, 2.0, 1.0, 1.0, 0.5, np.zeros(10)]
    reference, _ = PLANT.advance(q0, qd0, F, 0.05, 2.5e-5)
    errors = [np.abs(PLANT.advance(q0, qd0, F, 0.05, h)[0] - reference).max() for h in (4e-4, 2e-4, 1e-4)]
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all((ratios > 12) & (ratios < 20)), ratios


def test_rigid_mode_freezes_the_elastic_coordinates_and_follows_M_r():
    rigid = PlantModel(ROBOT, rigid=True)
    q0, qd0 = rigid.initial_state(*paper_initial_state())
    assert np.all(q0[N_RIGID:] == 0)
    F = np.r_[10.0, 5.0, 2.0, 1.0, 1.0, 0.5, np.ones(10)]
    qdd = rigid.acceleration(q0, qd0, F)
    M = ROBOT.mass_matrix(q0)[:N_RIGID, :N_RIGID]
    assert np.allclose(M @ qdd[:N_RIGID], (ROBOT.G @ F)[:N_RIGID]) and np.all(qdd[N_RIGID:] == 0)
    q, qd = rigid.advance(q0, qd0, F, 0.1)
    assert np.all(q[N_RIGID:] == 0) and np.all(qd[N_RIGID:] == 0) and np.abs(q[:2] - q0[:2]).max() > 1e-3


def test_internal_step_divides_the_communication_step():
    assert substeps(1e-3, 2.5e-4) == 4
    assert substeps(1e-3, 3e-4) == 4
    assert substeps(1e-4, 2.5e-4) == 1
    with pytest.raises(ValueError):
        substeps(0.0, 1e-4)
