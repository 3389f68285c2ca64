"""The flight variant's LQR options (docs/flight-variant.md): the delay-augmented gain
(delay_samples) and the Eq. (59) compensation from the acceleration the tracker's command
gives (compensation = 3), by what the design guarantees, and through FMPy."""
import numpy as np
import pytest
import scipy.linalg

from fsr import vibration as vib
from fsr.partition import partition
from fsr.robot import Robot, paper_initial_state
from fsr.vibration import (LqrParameterError, LqrSettings, VibrationController, augmented_pair,
                           augmented_riccati_solution, predictor_gain, riccati_residual,
                           relative_residual, spectral_radius)
from tests.lqr.test_lqr_fmu import sample_inputs, set_sample
from tests.support.slaves import Loaded

T = 1e-3


def undelayed_design(robot, settings=LqrSettings()):
    """(Ahat, Bhat, Khat, Kgain, Q, R) of Eqs. (53)-(57) at Eq. (67) at rest (scipy)."""
    q, qd = paper_initial_state()
    blocks = partition(robot, q[:6], qd[:6])
    Ahat, Bhat = vib.zero_order_hold(*vib.state_space(*vib.design_matrices(blocks, settings.design_model)), T)
    Q, R = settings.weights()
    Khat = scipy.linalg.solve_discrete_are(Ahat, Bhat, Q, R)
    gain = np.linalg.solve(R + Bhat.T @ Khat @ Bhat, Bhat.T @ Khat @ Ahat)
    return Ahat, Bhat, Khat, gain, Q, R


@pytest.mark.parametrize("D", [1, 2])
@pytest.mark.parametrize("design_model", [1, 2])
def test_the_predictor_gain_solves_the_riccati_equation_of_the_delay_augmented_pair(robot, D, design_model):
    """augmented_riccati_solution solves Eq. (57) of augmented_pair with Qaug = diag(Q, 0) to
    rounding, its Eq. (56) gain is predictor_gain, and scipy's own solution of the augmented
    equation is the same; the closed loop decreases the Lyapunov function z^T Kaug_hat z by
    z^T (Qaug + Kaug^T R Kaug) z per sample (>= 0; > 0 for D = 1), and its spectral radius
    is below 1."""
    Ahat, Bhat, Khat, gain, Q, R = undelayed_design(robot, LqrSettings(design_model=design_model))
    Aaug, Baug = augmented_pair(Ahat, Bhat, D)
    Qaug = scipy.linalg.block_diag(Q, np.zeros((10 * D, 10 * D)))
    solution = augmented_riccati_solution(Khat, Q, Ahat, Bhat, D)
    residual, augmented_gain = riccati_residual(np.concatenate((Aaug, Baug), axis=1), Qaug, R, solution)
    assert relative_residual(residual, solution) < 1e-10
    Kaug = predictor_gain(gain, Ahat, Bhat, D)
    assert np.allclose(augmented_gain, Kaug, rtol=0, atol=1e-8 * np.abs(Kaug).max())
    reference = scipy.linalg.solve_discrete_are(Aaug, Baug, Qaug, R)
    assert np.allclose(reference, solution, rtol=0, atol=1e-8 * np.abs(solution).max())
    closed = Aaug - Baug @ Kaug
    decrease = solution - closed.T @ solution @ closed
    assert np.allclose(decrease, Qaug + Kaug.T @ R @ Kaug, rtol=0, atol=1e-7 * np.abs(solution).max())
    lowest = np.linalg.eigvalsh(0.5 * (decrease + decrease.T))
    assert lowest.min() > -1e-12 * lowest.max()  # >= 0: Qaug is singular
    if D == 1:  # Q on x and Kaug^T R Kaug on the force in flight: positive definite
        assert lowest.min() > 0.0
    assert spectral_radius(closed) < 1.0


def test_the_augmented_pair_moves_the_forces_in_flight_up_the_line(robot):
    """x(k+1) = Ahat x(k) + Bhat u(k-D): the augmented pair run on a sequence of forces gives
    the plain pair run on the same forces D samples later."""
    Ahat, Bhat, *_ = undelayed_design(robot)
    rng = np.random.default_rng(3)
    forces = rng.normal(size=(6, 10))
    D = 2
    Aaug, Baug = augmented_pair(Ahat, Bhat, D)
    z = np.concatenate([np.ones(20), np.zeros(10 * D)])
    x = np.ones(20)
    for k, u in enumerate(forces):
        z = Aaug @ z + Baug @ u
        x = Ahat @ x + (Bhat @ forces[k - D] if k >= D else 0.0)
        assert np.allclose(z[:20], x, rtol=1e-12, atol=1e-12)
    assert np.array_equal(z[20:], forces[-D:].ravel())


def test_the_delayed_controller_applies_the_gain_to_the_state_predicted_over_its_last_force(robot, design):
    """delay_samples = 1: Q_ee(k) = -Kgain (Ahat x(k) + Bhat Q_ee(k-1)), Q_ee(-1) = 0, with
    the pair and gain of the sample; it runs on numpy, D = 0 on the kernel when built."""
    settings = LqrSettings(delay_samples=1)
    controller = VibrationController(robot, settings, design=design, native=False)
    assert not VibrationController.kernel_computes(settings)
    assert VibrationController.kernel_computes(LqrSettings())
    last = np.zeros(10)
    for k in range(3):
        inputs = sample_inputs(robot, k)
        out = controller.step(k * T, T, inputs["q"], inputs["qd"], inputs["qdd"], inputs["u_r"],
                              inputs["M_joint"], inputs["w1"], inputs["w2"], inputs["w1d"], inputs["w2d"])
        blocks = design.blocks(inputs["q"][:6], inputs["qd"][:6], inputs["u_r"])
        Ahat, Bhat = vib.zero_order_hold(*vib.state_space(*vib.design_matrices(blocks, 1)), T)
        x = controller.elastic_state(inputs["q"], inputs["qd"], inputs["w1"], inputs["w2"],
                                     inputs["w1d"], inputs["w2d"])
        expected = -out.solution.gain @ (Ahat @ x + Bhat @ last)
        assert np.allclose(out.Q_ee, expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max())
        assert not np.allclose(out.Q_ee, -out.solution.gain @ x, rtol=1e-3)
        last = out.Q_ee


def computed_torque(robot, q_r, qd_r, u_r):
    """F_r = G_r^-1 (M_r u_r + C_r qd_r), Eq. (34), at xi = 0."""
    blocks = partition(robot, q_r, qd_r, u_r)
    return np.linalg.solve(robot.G[:6, :6], blocks.M_r @ u_r + blocks.Cqd_r)


def test_compensation_3_is_eq_59_with_the_acceleration_the_command_gives(robot, design):
    """A command formed at the measured state realises u_r: compensation 3 is then the
    paper's Eq. (59); formed at other rates it realises another acceleration (M_r a + C_r qd_r
    = G_r F_r), on which compensation 3 is compensation 2, in d_r and K_M alike."""
    flight = VibrationController(robot, LqrSettings(compensation=3), design=design, native=False)
    paper = VibrationController(robot, LqrSettings(), design=design, native=False)
    inputs = sample_inputs(robot, 0)
    q_r, qd_r, u_r = inputs["q"][:6], inputs["qd"][:6], inputs["u_r"]
    step = lambda controller, u, F_r=None: controller.step(  # noqa: E731
        0.0, T, inputs["q"], inputs["qd"], inputs["qdd"], u, inputs["M_joint"], inputs["w1"],
        inputs["w2"], inputs["w1d"], inputs["w2d"], F_r)
    here = computed_torque(robot, q_r, qd_r, u_r)
    assert np.allclose(flight.command_acceleration(q_r, qd_r, u_r, here), u_r, rtol=1e-9, atol=1e-9)
    off = computed_torque(robot, q_r, qd_r + np.array([0, 0, 0.3, -0.2, 0.1, 0.4]), u_r)
    realised = flight.command_acceleration(q_r, qd_r, u_r, off)
    blocks = design.blocks(q_r, qd_r, u_r)
    assert np.allclose(blocks.M_r @ realised + blocks.Cqd_r, robot.G[:6, :6] @ off, rtol=1e-10, atol=1e-8)
    assert np.abs(realised - u_r).max() > 1e-3
    got, want = step(flight, u_r, off), step(paper, realised)
    assert np.allclose(got.tau, want.tau, rtol=1e-12, atol=1e-9) and np.allclose(got.Q_er, want.Q_er)
    with pytest.raises(LqrParameterError, match="F_r"):
        step(flight, u_r)


@pytest.mark.parametrize("value", [-1, vib.MAX_DELAY + 1, 1.0])
def test_delay_samples_out_of_range_is_refused(value):
    with pytest.raises(LqrParameterError, match="delay_samples"):
        LqrSettings(delay_samples=value)


@pytest.mark.parametrize("delay", [0, 1])
def test_the_fmu_with_the_flight_options_equals_the_controller(built_fmus, kernel, tmp_path, delay):
    """The LQR FMU with compensation = 3 (its input F_r), with and without delay_samples = 1,
    gives the controller's moments sample by sample: without delay on the compiled kernel of
    the same sources (as test_lqr_fmu), with it on numpy."""
    robot = Robot()
    parameters = {"delay_samples": delay, "compensation": 3, "design_model": 2}
    settings = LqrSettings(**parameters)
    controller = VibrationController(robot, settings, kernel_folder=kernel)
    assert (controller.native is None) == bool(delay)
    lqr = Loaded(built_fmus["lqr"], parameters, instance="lqr", unzip_dir=tmp_path / "lqr")
    lqr.fmu.exitInitializationMode()
    for k in range(3):
        inputs = sample_inputs(robot, k)
        F_r = computed_torque(robot, inputs["q"][:6], inputs["qd"][:6] + 0.1, inputs["u_r"])
        set_sample(lqr, inputs)
        lqr.set("F_r", F_r)
        lqr.fmu.doStep(k * T, T)
        expected = controller.step(k * T, T, inputs["q"], inputs["qd"], inputs["qdd"], inputs["u_r"],
                                   inputs["M_joint"], inputs["w1"], inputs["w2"], inputs["w1d"],
                                   inputs["w2d"], F_r)
        for name in ("tau", "Q_er", "Q_ee"):
            want = getattr(expected, name)
            assert np.allclose(lqr.get(name, 10), want, rtol=1e-9, atol=1e-9 * (1 + np.abs(want).max())), name
    lqr.fmu.terminate()
    lqr.fmu.freeInstance()


def test_the_fmu_refuses_a_negative_delay_at_exit_initialization(built_fmus, tmp_path, fmu_messages):
    lqr = Loaded(built_fmus["lqr"], {"delay_samples": -1}, instance="lqr", unzip_dir=tmp_path / "lqr")
    with pytest.raises(Exception):
        lqr.fmu.exitInitializationMode()
    assert "delay_samples" in fmu_messages()
    lqr.fmu.freeInstance()
