"""The partition of Eqs. (20)-(22) against Appendix B and against the full model."""
import numpy as np
import pytest

from fsr.partition import partition
from fsr.robot import Robot
from tests.model.common import paper_B1, paper_elastic_blocks

ROBOT = Robot()


@pytest.fixture
def rigid_state():
    rng = np.random.default_rng(11)
    return rng.normal(size=6), rng.normal(size=6), rng.normal(size=6)


def test_blocks_agree_with_appendix_B(rigid_state):
    q_r, qd_r, qdd_r = rigid_state
    P = partition(ROBOT, q_r, qd_r, qdd_r)
    M_e, C_e, K_M, K_C = paper_elastic_blocks(ROBOT, q_r, qd_r, qdd_r)
    assert np.allclose(P.M_r, paper_B1(ROBOT, q_r), atol=1e-12)
    for name, ours, paper in (("M_e", P.M_e, M_e), ("C_e", P.C_e, C_e), ("K_M", P.K_M, K_M), ("K_C", P.K_C, K_C)):
        assert np.allclose(ours, paper, atol=1e-11 * max(1.0, np.abs(paper).max())), name
    assert np.allclose(P.K_e, P.K + K_M + K_C, atol=1e-10)


def test_linearised_equations_reproduce_the_full_model_to_second_order(rigid_state):
    """Eq. (20) minus (21)-(22) is O(|xi|^2): the residual shrinks 4x when xi halves."""
    q_r, qd_r, qdd_r = rigid_state
    P = partition(ROBOT, q_r, qd_r, qdd_r)
    rng = np.random.default_rng(5)
    direction = rng.normal(size=(3, 10))

    def residual(scale):
        xi, xi_d, xi_dd = scale * direction
        q, qd, qdd = np.r_[q_r, xi], np.r_[qd_r, xi_d], np.r_[qdd_r, xi_dd]
        M, h = ROBOT.dynamics(q, qd)
        full = M @ qdd + h + ROBOT.K @ q
        rigid = P.M_r @ qdd_r + P.Cqd_r + P.d_e(xi, xi_d, xi_dd)
        elastic = P.M_e @ xi_dd + P.C_e @ xi_d + P.K_e @ xi + P.d_r()
        return np.abs(full - np.r_[rigid, elastic]).max()

    r1, r2 = residual(1e-3), residual(5e-4)
    assert r1 < 1e-3 and r2 / r1 == pytest.approx(0.25, rel=0.02)


def test_modified_model_is_eq_63_and_reduces_to_M_e_without_coupling(rigid_state):
    P = partition(ROBOT, *rigid_state)
    M_star, C_star, K_star = P.modified()
    coupling = P.M_re.T @ np.linalg.inv(P.M_r)
    assert np.allclose(M_star, P.M_e - coupling @ P.M_re)
    assert np.allclose(M_star, M_star.T, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(M_star) > 0)
    from dataclasses import replace
    uncoupled = replace(P, M_re=np.zeros_like(P.M_re))
    assert np.array_equal(uncoupled.modified()[0], P.M_e)
    assert np.array_equal(uncoupled.modified()[2], P.K_e)


def test_d_r_with_u_r_is_eq_59(rigid_state):
    q_r, qd_r, qdd_r = rigid_state
    P = partition(ROBOT, q_r, qd_r, qdd_r)
    u_r = np.arange(6.0)
    assert np.allclose(P.d_r(u_r), P.M_re.T @ u_r + P.Cqd_er)
    assert np.allclose(P.d_r(), P.M_re.T @ qdd_r + P.Cqd_er)
