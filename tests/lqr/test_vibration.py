"""The vibration controller, numpy side: ZOH pair, Riccati solution and gain, sensor inversion, design models."""
from dataclasses import replace

import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import quad_vec

from fsr.modal import mode_shapes
from fsr.partition import partition
from fsr.robot import Robot, paper_initial_state
from fsr import vibration as vib
from fsr.vibration_model import DesignModel

T = 1e-3


@pytest.fixture(scope="module")
def weights():
    return vib.LqrSettings().weights()


def design_point(design, design_model=1, shift=0.0):
    """(Ahat, Bhat, A, B) at the Eq. (67) configuration, moving (rates nonzero)."""
    q0, _ = paper_initial_state()
    q_r = q0[:6] + shift * np.array([0.0, 0.0, 1.0, 2.0, -1.0, 3.0])
    qd_r = np.array([0.05, -0.02, 0.1, 0.2, -0.1, 0.3])
    qdd_r = np.array([0.3, -0.1, 0.2, 0.4, -0.3, 0.1])
    blocks = design.blocks(q_r, qd_r, qdd_r)
    A, B = vib.state_space(*vib.design_matrices(blocks, design_model))
    return (*vib.zero_order_hold(A, B, T), A, B)


def test_zero_order_hold_against_integral(design):
    Ahat, Bhat, A, B = design_point(design)
    integral = quad_vec(lambda s: scipy.linalg.expm(A * s) @ B, 0.0, T, epsabs=0, epsrel=1e-13)[0]
    assert np.linalg.norm(Bhat - integral) < 1e-11 * np.linalg.norm(integral)
    # e^{AT} from the eigen-decomposition of A (diagonalisable here), independent of expm
    lam, V = np.linalg.eig(A)
    Aeig = (V * np.exp(lam * T)) @ np.linalg.inv(V)
    assert np.linalg.norm(Ahat - Aeig.real) < 1e-10 * np.linalg.norm(Ahat)


@pytest.mark.parametrize("design_model", [0, 1, 2])
def test_riccati_residual_and_schur_stable(design, weights, design_model):
    Ahat, Bhat, _, _ = design_point(design, design_model)
    Q, R = weights
    solver = vib.RiccatiSolver(Q, R)
    solver.solve(*design_point(design, design_model, shift=1e-3)[:2], 0.0)  # warm start elsewhere
    solution = solver.solve(Ahat, Bhat, T)
    assert not solution.used_scipy  # the warm-started Newton path
    KA, KB = solution.Khat @ Ahat, solution.Khat @ Bhat
    residual = (Ahat.T @ KA - solution.Khat + Q
                - (Ahat.T @ KB) @ np.linalg.solve(R + Bhat.T @ KB, KB.T @ Ahat))
    assert np.linalg.norm(residual) < 1e-9 * np.linalg.norm(solution.Khat)
    closed = Ahat - Bhat @ solution.gain
    assert np.abs(np.linalg.eigvals(closed)).max() < 1.0
    assert solution.rho == pytest.approx(np.abs(np.linalg.eigvals(closed)).max(), rel=1e-12)


def test_lyapunov_identity(design, weights):
    """Khat - Acl^T Khat Acl = Q + G^T R G - Res(G) + (G^T r + r^T G) / 2 for any symmetric
    Khat and any gain G, Acl = Ahat - Bhat G, with Res(G) = Ahat^T Khat Ahat - Khat - Ahat^T
    Khat Bhat G + Q (symmetrised) and r = Bhat^T Khat Ahat - (R + Bhat^T Khat Bhat) G, zero
    for the exact gain of Eq. (56): why `lyapunov_certificate` succeeds at a solution.
    In long double (rounding 1e-19), for a Riccati solution perturbed by 1e-3 and its gain
    from `riccati_residual`, to 1e-18 of the terms that cancel (~ |G|^T |S| |G|; without
    the r term: 2e-17); at a solution, in double, without r, to 1e-9."""
    Ahat, Bhat, _, _ = design_point(design)
    Q, R = weights
    AB = np.concatenate((Ahat, Bhat), axis=1)
    solution = scipy.linalg.solve_discrete_are(Ahat, Bhat, Q, R)
    noise = np.random.default_rng(5).normal(0.0, 1e-3 * np.abs(solution).max(), solution.shape)
    Khat = solution + noise + noise.T
    _, gain = vib.riccati_residual(AB, Q, R, Khat)
    A, B, K, G, Ql, Rl = (m.astype(np.longdouble) for m in (Ahat, Bhat, Khat, gain, Q, R))
    res = A.T @ K @ A - K - (A.T @ K @ B) @ G + Ql
    r = B.T @ K @ A - (Rl + B.T @ K @ B) @ G
    closed = A - B @ G
    lhs = K - closed.T @ K @ closed
    rhs = Ql + G.T @ Rl @ G - 0.5 * (res + res.T) + 0.5 * (G.T @ r + r.T @ G)
    cancelled = np.abs(G).T @ np.abs(B.T @ K @ B) @ np.abs(G)
    assert np.linalg.norm(lhs - rhs) < 1e-18 * np.linalg.norm(cancelled)

    residual, gain = vib.riccati_residual(AB, Q, R, solution)
    closed = Ahat - Bhat @ gain
    W = Q + gain.T @ R @ gain - residual
    assert np.linalg.norm(solution - closed.T @ solution @ closed - W) < 1e-9 * np.linalg.norm(W)


def test_lyapunov_certificate(design, weights):
    """True for the Riccati solution's closed loop (Schur stable), False whenever Khat is
    not positive definite or the closed loop is not Schur stable."""
    Ahat, Bhat, _, _ = design_point(design)
    Q, R = weights
    Khat = scipy.linalg.solve_discrete_are(Ahat, Bhat, Q, R)
    closed = Ahat - Bhat @ np.linalg.solve(R + Bhat.T @ Khat @ Bhat, Bhat.T @ Khat @ Ahat)
    assert 0.99 < np.abs(np.linalg.eigvals(closed)).max() < 1.0
    assert vib.lyapunov_certificate(closed, Khat)
    assert not vib.lyapunov_certificate(closed, -Khat)
    # the same Khat with a loop that grows by 1e-3 per sample
    assert not vib.lyapunov_certificate(1.001 * closed, Khat)
    # and a loop that decays by 1e-3, certified by the same Khat
    assert vib.lyapunov_certificate(0.999 * closed, Khat)


def test_extrapolate_reproduces_a_cubic():
    times = (0.1, 0.1003, 0.1004, 0.1010)
    coefficients = np.random.default_rng(6).normal(size=(4, 3, 2))

    def cubic(t):
        return sum(c * (t - 0.1) ** k for k, c in enumerate(coefficients))

    got = vib.extrapolate(times, [cubic(t) for t in times], 0.1015)
    assert np.allclose(got, cubic(0.1015), rtol=0, atol=1e-9)


def test_warm_start_along_a_smooth_path(design, weights):
    """On design points moving smoothly with t, the cubic through the last Newton solutions
    is accepted as it stands: after four samples at most one Newton step in ten samples
    (extrapolating from every accepted solution needed one in every sample); every answer
    meets the tolerance and is Schur stable."""
    Q, R = weights
    solver = vib.RiccatiSolver(Q, R)
    steps = []
    for k in range(16):
        Ahat, Bhat, _, _ = design_point(design, shift=1e-4 * k)
        solution = solver.solve(Ahat, Bhat, k * T)
        assert solution.residual < vib.RICCATI_TOLERANCE
        assert np.abs(np.linalg.eigvals(Ahat - Bhat @ solution.gain)).max() < 1.0
        steps.append(solution.newton_steps)
    assert sum(steps[6:]) <= 1, steps


def test_rho_only_on_demand(design, weights, monkeypatch):
    """The Riccati solution's rho is computed when first read, once: the stability test
    of an accepted solution is the certificate."""
    Q, R = weights
    calls = []
    radius = vib.spectral_radius
    monkeypatch.setattr(vib, "spectral_radius", lambda m: calls.append(1) or radius(m))
    certificates = []
    certificate = vib.lyapunov_certificate
    monkeypatch.setattr(vib, "lyapunov_certificate",
                        lambda *a: certificates.append(1) or certificate(*a))
    solver = vib.RiccatiSolver(Q, R)
    solver.solve(*design_point(design, shift=1e-3)[:2], 0.0)
    calls.clear()
    Ahat, Bhat, _, _ = design_point(design)
    solution = solver.solve(Ahat, Bhat, T)
    assert not calls and certificates
    closed = Ahat - Bhat @ solution.gain
    assert solution.rho == pytest.approx(np.abs(np.linalg.eigvals(closed)).max(), rel=1e-12)
    assert solution.rho == solution.rho and len(calls) == 1


def test_gain_equals_scipy(design, weights):
    Ahat, Bhat, _, _ = design_point(design)
    Q, R = weights
    solver = vib.RiccatiSolver(Q, R)
    solver.solve(*design_point(design, shift=2e-3)[:2], 0.0)
    solution = solver.solve(Ahat, Bhat, T)
    Khat = scipy.linalg.solve_discrete_are(Ahat, Bhat, Q, R)
    gain = np.linalg.solve(R + Bhat.T @ Khat @ Bhat, Bhat.T @ Khat @ Ahat)  # Eq. (56)
    # Eq. (57) is ill-conditioned here (Khat ~ 1e10, rho ~ 0.999): two solutions with
    # residuals ~1e-12 differ by a few 1e-9, and the gain evaluated from the same Khat in two
    # orders of operations by ~1e-10; 1e-7 leaves room and still catches any real error
    assert np.linalg.norm(solution.gain - gain) < 1e-7 * np.linalg.norm(gain)
    assert np.linalg.norm(solution.Khat - Khat) < 1e-7 * np.linalg.norm(Khat)


def test_sensor_inversion(robot):
    rng = np.random.default_rng(3)
    xi, xid = rng.normal(0, 0.01, 10), rng.normal(0, 0.1, 10)
    readings = []
    for rows in (xi, xid):
        for i, arm in enumerate(robot.arms):
            stations = arm.L * np.arange(1, 6) / 5
            readings.append(mode_shapes(stations, arm.L) @ rows[5 * i:5 * i + 5])  # u_i(x_ij)
    x = vib.Collocation(robot).modal_state(*readings)
    assert np.abs(x - np.concatenate([xi, xid])).max() < 1e-12


def test_actuator_moments_give_the_elastic_force(robot):
    rng = np.random.default_rng(4)
    Q_e, M_joint = rng.normal(0, 50, 10), rng.normal(0, 100, 2)
    F = np.zeros(16)
    F[4:6] = M_joint
    F[6:] = vib.Collocation(robot).moments(Q_e, M_joint)
    assert np.allclose(robot.generalized_force(F)[6:], Q_e, rtol=0, atol=1e-10)


def test_design_blocks_equal_partition(robot, design):
    rng = np.random.default_rng(7)
    for _ in range(5):
        state = (np.r_[rng.normal(0, 5, 2), rng.uniform(-4, 4, 4)], rng.normal(0, 1, 6),
                 rng.normal(0, 2, 6))
        exact, fast = partition(robot, *state), design.blocks(*state)
        for name in ("M_r", "M_re", "M_e", "C_re", "C_e", "Cqd_r", "Cqd_er", "K_C", "K_Ce",
                     "K_M", "K_Me"):
            a, b = getattr(exact, name), getattr(fast, name)
            assert np.linalg.norm(a - b) <= 1e-10 * np.linalg.norm(a) + 1e-12, name


def test_design_models_reduce(robot, design):
    q0, _ = paper_initial_state()
    blocks = design.blocks(q0[:6], [0, 0, 0.1, 0.2, -0.1, 0.3], [0.3, -0.1, 0.2, 0.4, -0.3, 0.1])
    M, C, K = vib.design_matrices(blocks, 0)
    assert (M is blocks.M_e) and (C is blocks.C_e)
    assert np.array_equal(K, blocks.K + blocks.K_M + blocks.K_C)
    # Eq. (63) against its definition; M_e* is also the Schur complement of the full M
    M_star, C_star, K_star = vib.design_matrices(blocks, 2)
    coupling = np.linalg.solve(blocks.M_r, blocks.M_re).T
    assert np.allclose(M_star, blocks.M_e - coupling @ blocks.M_re, rtol=1e-12, atol=1e-12)
    assert np.allclose(C_star, blocks.C_e - coupling @ blocks.C_re, rtol=1e-12, atol=1e-12)
    assert np.allclose(K_star, K - coupling @ (blocks.K_Me + blocks.K_Ce), rtol=1e-12, atol=1e-9)
    full = robot.mass_matrix(np.concatenate([q0[:6], np.zeros(10)]))
    assert np.allclose(np.linalg.inv(np.linalg.inv(full)[6:, 6:]), M_star, rtol=1e-8, atol=1e-8)
    M1, C1, K1 = vib.design_matrices(blocks, 1)
    assert np.array_equal(M1, M_star) and C1 is blocks.C_e and np.array_equal(K1, K)
    # with no rigid-elastic coupling every modified matrix is the unmodified one
    uncoupled = replace(blocks, M_re=np.zeros((6, 10)), C_re=np.zeros((6, 10)),
                        K_Me=np.zeros((6, 10)), K_Ce=np.zeros((6, 10)))
    for design_model in (1, 2):
        for a, b in zip(vib.design_matrices(uncoupled, design_model), (M, C, K)):
            assert np.allclose(a, b, rtol=0, atol=1e-12)


def test_natural_frequencies_of_the_design_masses(design):
    """ERRATA: at Eq. (67), clamped base 1.3..651 rad/s (M_e), free floating 11..805 (M_e*)."""
    q0, _ = paper_initial_state()
    blocks = design.blocks(q0[:6], np.zeros(6), np.zeros(6))
    for design_model, (low, high) in ((0, (1.33, 651)), (1, (11.4, 804))):
        M, _, K = vib.design_matrices(blocks, design_model)
        omega = np.sqrt(np.sort(np.linalg.eigvals(np.linalg.solve(M, K)).real))
        assert omega[0] == pytest.approx(low, rel=0.01) and omega[-1] == pytest.approx(high, rel=0.01)


@pytest.mark.parametrize("bad", [{"compensation": 4}, {"design_model": -1}, {"r_weight": 0.0},
                                 {"q_weight_xi1": float("nan")}, {"gain_update_period": -1.0},
                                 {"enabled": 2}, {"state_source": 2}])
def test_bad_settings_rejected(bad):
    with pytest.raises(vib.LqrParameterError, match=next(iter(bad))):
        vib.LqrSettings(**bad)
