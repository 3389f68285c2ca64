"""The tracker's per-sample arithmetic against independent forms of the same equations: the
end-effector kinematics of Eqs. (31)-(33) against finite differences and the array forms, and
the laws of Secs. III and IV against a direct numpy transcription of Eqs. (26)-(48) and (34)."""
import numpy as np
import pytest

from fsr.robot import N_RIGID, Robot
from fsr.tracking import PAPER_DTHETA, TrackerSettings, TrackingLaw, prescribed_accelerations
from tests.tracking.test_fmus import as_measurement, tracker_inputs

ROBOT = Robot()


def random_motion(rng, n=None):
    """qbar, qbar', qbar'' (8,) or (n, 8): angles anywhere, tips of a flexible robot."""
    shape = (8,) if n is None else (n, 8)
    scale = np.array([5.0, 5.0, 3.0, 3.0, 3.0, 3.0, 0.2, 0.2])
    return tuple(scale * rng.standard_normal(shape) for _ in range(3))


def test_end_effector_motion_is_the_array_kinematics():
    rng = np.random.default_rng(11)
    for _ in range(20):
        qbar, qbar_d, qbar_dd = random_motion(rng)
        y_e, J, J_dot = ROBOT.output_kinematics(qbar, qbar_d)
        for acceleration in (None, qbar_dd):
            pose, rate, acc, J_rows = ROBOT.end_effector_motion(qbar, qbar_d, acceleration)
            expected_acc = J_dot @ qbar_d + (0.0 if acceleration is None else J @ acceleration)
            np.testing.assert_array_equal(pose, y_e)
            np.testing.assert_array_equal(J_rows, J)
            np.testing.assert_allclose(rate, J @ qbar_d, rtol=1e-14, atol=1e-13)
            np.testing.assert_allclose(acc, expected_acc, rtol=1e-14, atol=1e-12)
        np.testing.assert_array_equal(ROBOT.end_effector(qbar), y_e)
        np.testing.assert_array_equal(ROBOT.jacobian_bar(qbar), J)
        np.testing.assert_array_equal(ROBOT.jacobian_bar_dot(qbar, qbar_d), J_dot)


def test_kinematics_are_the_derivatives_of_the_pose():
    """Jbar = d y_e / d qbar, Jbar' = d Jbar / dt and, along qbar(t) = qbar + t qbar' +
    t^2/2 qbar'', y_e' and y_e'' of `end_effector_motion` are the time derivatives of y_e."""
    rng = np.random.default_rng(12)
    for _ in range(10):
        qbar, qbar_d, qbar_dd = random_motion(rng)
        _, rate, acc, J = ROBOT.end_effector_motion(qbar, qbar_d, qbar_dd)
        step = 1e-6
        numeric_J = np.stack([(ROBOT.end_effector(qbar + step * e) - ROBOT.end_effector(qbar - step * e))
                              / (2 * step) for e in np.eye(8)], axis=-1)
        np.testing.assert_allclose(J, numeric_J, atol=1e-7)
        numeric_J_dot = (ROBOT.jacobian_bar(qbar + step * qbar_d)
                         - ROBOT.jacobian_bar(qbar - step * qbar_d)) / (2 * step)
        np.testing.assert_allclose(ROBOT.jacobian_bar_dot(qbar, qbar_d), numeric_J_dot, atol=1e-7)
        step = 1e-4
        pose = lambda t: ROBOT.end_effector(qbar + t * qbar_d + 0.5 * t * t * qbar_dd)  # noqa: E731
        np.testing.assert_allclose(rate, (pose(step) - pose(-step)) / (2 * step), atol=1e-6)
        np.testing.assert_allclose(acc, (pose(step) - 2 * pose(0.0) + pose(-step)) / step ** 2,
                                   atol=1e-5)
        assert np.abs(acc).max() > 1.0  # not vacuous


@pytest.mark.parametrize("n", [3, 40])
def test_batches_give_the_bits_of_one_configuration_at_a_time(n):
    """Below and above VECTORISED_BATCH, and qbar broadcast against a batch of rates."""
    rng = np.random.default_rng(13)
    qbar, qbar_d, _ = random_motion(rng, n)
    batch = ROBOT.output_kinematics(qbar.reshape(1, n, 8), qbar_d)
    single = [ROBOT.output_kinematics(a, b) for a, b in zip(qbar, qbar_d)]
    for k, shape in enumerate([(3,), (3, 8), (3, 8)]):
        assert batch[k].shape == (1, n) + shape
        np.testing.assert_array_equal(batch[k][0], [s[k] for s in single])
    broadcast = ROBOT.jacobian_bar_dot(qbar[0], qbar_d)
    np.testing.assert_array_equal(broadcast, [ROBOT.jacobian_bar_dot(qbar[0], b) for b in qbar_d])


def reference_command(law: TrackingLaw, t, m):
    """(u_r, F, e, ed, z) by Eqs. (26b), (29), (31)-(38), (45)-(47), (70) and (34) with numpy
    matrix algebra (the redundant-free part of J_r u_r = s solved by np.linalg.solve)."""
    s = law.settings
    flexible = s.flexible_kinematics
    qbar = np.concatenate([m.q_r, m.u_tip if flexible else np.zeros(2)])
    qbar_d = np.concatenate([m.qd_r, m.u_tip_d if flexible else np.zeros(2)])
    y_e, J, J_dot = ROBOT.output_kinematics(qbar, qbar_d)
    J_r, J_u = J[:, :N_RIGID], J[:, N_RIGID:]
    e, ed = m.yt - y_e, m.ytd - J @ qbar_d
    z = ed + s.beta * e
    h = m.ytdd - J_dot @ qbar_d + s.beta * ed
    if s.tip_acceleration and flexible:
        h -= J_u @ m.u_tip_dd
    if s.algorithm == 1:
        w = J_r.T @ z
        u_r = (z @ h + law.rates * 0.5 * z @ z) / max(z @ J_r @ w, s.delta) * w
    else:
        target = h + 0.5 * law.rates * z + np.array(s.delta_i) * np.clip(z / s.eps_sat, -1, 1)
        u_r = np.zeros(N_RIGID)
        if s.case == 2:
            u_r[2:5] = prescribed_accelerations(t, s.t_f, s.dtheta)
        free = [0, 1, 5]
        u_r[free] = np.linalg.solve(J_r[:, free], target - J_r[:, 2:5] @ u_r[2:5])
    q, qd = np.zeros(16), np.zeros(16)
    q[:N_RIGID], qd[:N_RIGID] = m.q_r, m.qd_r
    M, Cqd = ROBOT.dynamics(q, qd)
    F = np.linalg.solve(ROBOT.G[:N_RIGID, :N_RIGID], M[:N_RIGID, :N_RIGID] @ u_r + Cqd[:N_RIGID])
    return u_r, F, e, ed, z


@pytest.mark.parametrize("settings", [
    dict(algorithm=1), dict(algorithm=2), dict(algorithm=2, case=2, tip_acceleration=0),
    dict(algorithm=2, case=2, eps_sat=1e3), dict(algorithm=2, flexible_kinematics=0),
    dict(algorithm=1, flexible_kinematics=0, tip_acceleration=0)])
def test_law_is_the_direct_transcription_of_the_equations(settings):
    rng = np.random.default_rng(14)
    law = TrackingLaw(ROBOT, TrackerSettings(**settings))
    for k in range(6):
        t = 0.7 * k  # both halves of Eq. (70) and after it
        m = as_measurement(tracker_inputs(rng, ROBOT))
        command = law.step(t, m)
        u_r, F, e, ed, z = reference_command(law, t, m)
        for name, expected in dict(u_r=u_r, F=F, e=e, ed=ed, z=z).items():
            np.testing.assert_allclose(getattr(command, name), expected, rtol=1e-12, atol=1e-9,
                                       err_msg=name)
        np.testing.assert_allclose(command.V_i, 0.5 * z * z, rtol=1e-14)
        assert command.V == pytest.approx(0.5 * z @ z, rel=1e-14)
        assert np.abs(u_r).max() > 1e-3  # not vacuous


def test_prescribed_accelerations_eq70():
    level = 4.0 * np.array(PAPER_DTHETA) / 16.0
    for t, expected in [(0.0, 0 * level), (1e-9, level), (2.0, level), (2.0 + 1e-9, -level),
                        (4.0, -level), (4.0 + 1e-9, 0 * level), (-1.0, 0 * level)]:
        np.testing.assert_array_equal(prescribed_accelerations(t, 4.0, PAPER_DTHETA), expected)
