"""Matrices of the paper's appendices, typed from the text, as cross-checks of the model."""
import numpy as np


def paper_B1(robot, q_r):
    """M_r of Eq. (B1) at the rigid configuration q_r (6,)."""
    p, (a1, a2) = robot.parameters, robot.arms
    th0, th1, th2, th3 = q_r[2:6]
    s, c = np.sin, np.cos
    beyond0 = p.m1 + p.m2 + p.m3
    m_t = p.m0 + beyond0
    S_tx, S_ty = beyond0 * p.L0 * c(th0), beyond0 * p.L0 * s(th0)
    S_t1, S_t2, S3 = a1.S + (p.m2 + p.m3) * p.L1, a2.S + p.m3 * p.L2, robot.S3
    I_t0 = p.I0x + p.I0y + beyond0 * p.L0 ** 2
    I_t1, I_t2, I3 = a1.I + (p.m2 + p.m3) * p.L1 ** 2, a2.I + p.m3 * p.L2 ** 2, robot.I3
    s1, s2, s3, c1, c2, c3 = s(th1), s(th2), s(th3), c(th1), c(th2), c(th3)
    s10, s20, s30 = s(th1 - th0), s(th2 - th0), s(th3 - th0)
    c21, c31, c32 = c(th2 - th1), c(th3 - th1), c(th3 - th2)
    L0, L1, L2 = p.L0, p.L1, p.L2
    return np.array([
        [m_t, 0, -S_tx, -S_t1 * s1, -S_t2 * s2, -S3 * s3],
        [0, m_t, -S_ty, S_t1 * c1, S_t2 * c2, S3 * c3],
        [-S_tx, -S_ty, I_t0, S_t1 * L0 * s10, S_t2 * L0 * s20, S3 * L0 * s30],
        [-S_t1 * s1, S_t1 * c1, S_t1 * L0 * s10, I_t1, S_t2 * L1 * c21, S3 * L1 * c31],
        [-S_t2 * s2, S_t2 * c2, S_t2 * L0 * s20, S_t2 * L1 * c21, I_t2, S3 * L2 * c32],
        [-S3 * s3, S3 * c3, S3 * L0 * s30, S3 * L1 * c31, S3 * L2 * c32, I3]])


def paper_elastic_blocks(robot, q_r, qd_r, qdd_r):
    """(M_e of B10, C_e of B11, K_M of B14 with theta'' for theta', K_C of B15)."""
    p, (a1, a2) = robot.parameters, robot.arms
    th1, th2 = q_r[3], q_r[4]
    c21, s21 = np.cos(th2 - th1), np.sin(th2 - th1)
    P12, P23 = a1.Phi_L, a2.Phi_L
    Pt2 = a2.Phibar + p.m3 * P23   # Phibar_t2 of Eq. (A5), with Phibar = int rho Phi
    E11 = a1.Lam + (p.m2 + p.m3) * np.outer(P12, P12)
    E22 = a2.Lam + p.m3 * np.outer(P23, P23)
    X = np.outer(P12, Pt2)
    Z = np.zeros((5, 5))
    M_e = np.block([[E11, X * c21], [X.T * c21, E22]])
    C_e = np.block([[Z, -2 * X * s21 * qd_r[4]], [2 * X.T * s21 * qd_r[3], Z]])
    K_M = np.block([[Z, -X * s21 * qdd_r[4]], [X.T * s21 * qdd_r[3], Z]])
    K_C = np.block([[-E11 * qd_r[3] ** 2, -X * c21 * qd_r[4] ** 2],
                    [-X.T * c21 * qd_r[3] ** 2, -E22 * qd_r[4] ** 2]])
    return M_e, C_e, K_M, K_C


def random_states(rng, count, spread=1.0):
    """Random configurations (count, 16) and velocities around Eq. (67)."""
    from fsr.robot import paper_initial_state
    q0, _ = paper_initial_state()
    q = q0 + spread * rng.normal(size=(count, 16)) * np.r_[np.ones(6), 0.02 * np.ones(10)]
    qd = rng.normal(size=(count, 16)) * np.r_[np.ones(6), 0.5 * np.ones(10)]
    return q, qd
