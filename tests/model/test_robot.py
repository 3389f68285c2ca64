"""The robot model against what physics and the paper's checked equations guarantee."""
import numpy as np
import pytest

from fsr.modal import ArmIntegrals
from fsr.robot import N_Q, XI1, XI2, ModelParameterError, Robot, RobotParameters, paper_initial_state
from tests.model.common import paper_B1, random_states

ROBOT = Robot()


@pytest.fixture
def states():
    return random_states(np.random.default_rng(7), 8)


def test_mass_matrix_is_symmetric_positive_definite(states):
    q, _ = states
    M = ROBOT.mass_matrix(q)
    assert np.allclose(M, np.swapaxes(M, -1, -2), rtol=0, atol=1e-12 * np.abs(M).max())
    assert np.all(np.linalg.eigvalsh(M)[:, 0] > 0)


def test_kinetic_energy_equals_the_integral_over_every_particle(states):
    """qd^T M qd / 2 against sum over bodies of int rho |v|^2 / 2 by Gauss quadrature."""
    q, qd = states
    p = ROBOT.parameters
    direct = 0.5 * p.m0 * np.sum(qd[:, :2] ** 2, -1) + 0.5 * ROBOT.I0 * qd[:, 2] ** 2
    for body in ROBOT.body_points(q, qd, points=40):
        direct += 0.5 * np.einsum("p,npk,npk->n", body.mass_weights, body.velocities, body.velocities)
    assert np.allclose(ROBOT.kinetic_energy(q, qd), direct, rtol=1e-13)


def test_rigid_block_at_zero_deflection_equals_eq_B1(states):
    q, _ = states
    q[:, 6:] = 0.0
    M = ROBOT.mass_matrix(q)
    for k in range(len(q)):
        assert np.allclose(M[k, :6, :6], paper_B1(ROBOT, q[k]), rtol=0, atol=1e-12)


def test_velocity_term_is_the_christoffel_form_of_M(states):
    """h_i = sum_jk (dM_ij/dq_k - 1/2 dM_jk/dq_i) qd_j qd_k, M differentiated numerically."""
    q, qd = states[0][0], states[1][0]
    step = 1e-6
    dM = np.empty((N_Q, N_Q, N_Q))
    for k in range(N_Q):
        dq = np.zeros(N_Q)
        dq[k] = step
        dM[:, :, k] = (ROBOT.mass_matrix(q + dq) - ROBOT.mass_matrix(q - dq)) / (2 * step)
    christoffel = np.einsum("ijk,j,k->i", dM, qd, qd) - 0.5 * np.einsum("jki,j,k->i", dM, qd, qd)
    h = ROBOT.velocity_term(q, qd)
    assert np.allclose(h, christoffel, rtol=0, atol=1e-7 * np.abs(h).max())


def test_batched_evaluation_equals_one_by_one(states):
    q, qd = states
    M, h = ROBOT.dynamics(q, qd)
    for k in range(len(q)):
        assert np.array_equal(M[k], ROBOT.mass_matrix(q[k]))
        assert np.allclose(h[k], ROBOT.velocity_term(q[k], qd[k]), rtol=1e-14, atol=1e-12)


def test_input_matrix_is_eq_A7():
    a1, a2 = ROBOT.arms
    G = np.zeros((N_Q, N_Q))
    G[:6, :6] = np.eye(6) - np.eye(6, k=1) * np.r_[0, 0, 1, 1, 1, 0][:, None]
    G[XI1, 4] = -a1.dPhi_L
    G[XI2, 5] = -a2.dPhi_L
    G[XI1, XI1] = a1.ddPhi_st.T
    G[XI2, XI2] = a2.ddPhi_st.T
    assert np.array_equal(ROBOT.G, G)
    assert ROBOT.G[2, 3] == -1 and ROBOT.G[3, 4] == -1 and ROBOT.G[4, 5] == -1 and ROBOT.G[1, 2] == 0


def test_virtual_work_of_the_joint_torques_matches_eq_16():
    """M2 works on th2 - th1 - (slope of arm 1 at its tip): G^T dq = virtual rotations."""
    rng = np.random.default_rng(3)
    dq = rng.normal(size=N_Q)
    rotations = ROBOT.G.T @ dq
    slope1 = ROBOT.arms[0].dPhi_L @ dq[XI1]
    assert np.isclose(rotations[4], dq[4] - dq[3] - slope1)
    assert np.isclose(rotations[3], dq[3] - dq[2])


def test_end_effector_pose_is_eq_31(states):
    q, _ = states
    p = ROBOT.parameters
    u12, u23 = ROBOT.tip_deflections(q).T
    th0, th1, th2, th3 = q[:, 2:6].T
    s, c = np.sin, np.cos
    x_e = q[:, 0] - p.L0 * s(th0) + p.L1 * c(th1) + p.L2 * c(th2) + p.L3 * c(th3) - u12 * s(th1) - u23 * s(th2)
    y_e = q[:, 1] + p.L0 * c(th0) + p.L1 * s(th1) + p.L2 * s(th2) + p.L3 * s(th3) + u12 * c(th1) + u23 * c(th2)
    ye = ROBOT.end_effector(ROBOT.qbar(q))
    assert np.allclose(ye, np.stack([x_e, y_e, th3], -1), rtol=0, atol=1e-12)
    O3 = ROBOT.joint_positions(q)[:, 2]
    assert np.allclose(ye[:, :2], O3 + p.L3 * np.stack([c(th3), s(th3)], -1), atol=1e-12)


def test_jacobian_and_its_rate_agree_with_differentiation(states):
    q, qd = states
    qbar, qbar_d = ROBOT.qbar(q[0], qd[0])
    step = 1e-6
    J = ROBOT.jacobian_bar(qbar)
    numeric = np.stack([(ROBOT.end_effector(qbar + step * e) - ROBOT.end_effector(qbar - step * e)) / (2 * step)
                        for e in np.eye(8)], axis=-1)
    assert np.allclose(J, numeric, atol=1e-8)
    J_dot = (ROBOT.jacobian_bar(qbar + step * qbar_d) - ROBOT.jacobian_bar(qbar - step * qbar_d)) / (2 * step)
    assert np.allclose(ROBOT.jacobian_bar_dot(qbar, qbar_d), J_dot, atol=1e-8)


def test_linear_momentum_is_the_sum_over_particles(states):
    q, qd = states
    total = ROBOT.parameters.m0 * qd[:, :2]
    for body in ROBOT.body_points(q, qd, points=40):
        total = total + np.einsum("p,npk->nk", body.mass_weights, body.velocities)
    assert np.allclose(ROBOT.linear_momentum(q, qd), total, rtol=1e-13, atol=1e-10)


def _elastic_frequencies(M, K):
    return np.sqrt(np.sort(np.linalg.eigvals(np.linalg.solve(M, K)).real))


def test_natural_frequencies_of_a_bare_arm_are_the_cantilever_values():
    """A clamped-free beam's exact eigenfunctions are in the basis: Ritz gives them exactly."""
    arm = ArmIntegrals.of(10.0, 10.0, 1.0e4)
    omega = _elastic_frequencies(arm.Lam, arm.Kbar)
    beam = np.array([1.8751040687119611, 4.694091132974175, 7.854757438237613]) ** 2 * np.sqrt(
        1.0e4 / (1.0 * 10.0 ** 4))
    assert np.allclose(omega[:3], beam, rtol=1e-9)
    assert np.all(omega[3:] > beam[-1])  # Ritz values bound the higher ones from above


def test_frequencies_at_the_initial_configuration():
    """ERRATA: clamped base 1.3 to 651 rad/s, free-floating 11 to 805 rad/s."""
    q0, _ = paper_initial_state()
    q0[6:] = 0.0
    M = ROBOT.mass_matrix(q0)
    K = ROBOT.K[6:, 6:]
    clamped = _elastic_frequencies(M[6:, 6:], K)
    free = _elastic_frequencies(M[6:, 6:] - M[6:, :6] @ np.linalg.solve(M[:6, :6], M[:6, 6:]), K)
    assert clamped[0] == pytest.approx(1.3, abs=0.05) and clamped[-1] == pytest.approx(651, rel=0.01)
    assert free[0] == pytest.approx(11, rel=0.05) and free[-1] == pytest.approx(805, rel=0.01)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_robot_parameters_are_refused_with_their_name(bad):
    with pytest.raises(ModelParameterError, match="EI2"):
        RobotParameters(EI2=bad)
