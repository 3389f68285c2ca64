"""The LQR's compiled kernel (fsr.native.lqr) against the numpy reference (fsr.vibration) and
scipy: the same ZOH pair, gains that solve Eq. (57) as scipy's do, the same moments and FMU
outputs over the docking manoeuvre; a stale or missing library is not used, and a build
without a C compiler says so in one line."""
import shutil
import zipfile
from pathlib import Path
from dataclasses import replace

import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import quad_vec

from fsr.native import lqr as lqr_native
from fsr import vibration as vib
from fsr.partition import partition
from fsr.robot import Robot, RobotParameters, paper_initial_state
from fsr.vibration_model import DesignModel
from fsr_cosim.figures import read_run
from fsr_cosim.runs import RunRequest, run_apart
from master.api import RunOptions
from master.outcome import COMPLETED
from master.pack import pack_scenario
from tests.conftest import REPO
from tests.support.slaves import Loaded

T = 1e-3
#: two accepted solutions of the ill-conditioned Eq. (57) (Khat ~ 1e10, rho ~ 0.999) differ
#: by a few 1e-9 relative, their gains likewise (test_vibration.test_gain_equals_scipy)
SOLUTION_AGREEMENT = 1e-7
REPLAY_SECONDS = 0.3


def controller(robot, design, kernel, native=True, **settings):
    made = vib.VibrationController(robot, vib.LqrSettings(**settings), design=design, native=native,
                                   kernel_folder=kernel)
    assert (made.native is not None) == native
    return made


def moving_state(k):
    """The rigid state of sample k on a smooth path near Eq. (67), with rates and accelerations."""
    q0, _ = paper_initial_state()
    q = q0 + np.r_[1e-4 * k * np.array([0.0, 0.0, 1.0, 2.0, -1.0, 3.0]), np.zeros(10)]
    qd = np.r_[0.05, -0.02, 0.1, 0.2, -0.1, 0.3, np.zeros(10)]
    return q, qd, np.array([0.3, -0.1, 0.2, 0.4, -0.3, 0.1])


@pytest.mark.parametrize("design_model", [0, 1, 2])
@pytest.mark.parametrize("period", [1e-4, 1e-3, 2e-3])
def test_zero_order_hold_equals_scipy_expm(robot, design, kernel, design_model, period):
    native = controller(robot, design, kernel).native
    q, qd, qdd_r = moving_state(0)
    for rates in (qd[:6], 10 * qd[:6]):
        blocks = design.blocks(q[:6], rates, qdd_r)
        A, B = vib.state_space(*vib.design_matrices(blocks, design_model))
        Ahat, Bhat = vib.zero_order_hold(A, B, period)
        got_A, got_B = native.zero_order_hold(-A[10:, :10], -A[10:, 10:], B[10:], period)
        assert np.linalg.norm(got_A - Ahat) < 1e-13 * np.linalg.norm(Ahat)
        assert np.linalg.norm(got_B - Bhat) < 1e-13 * np.linalg.norm(Bhat)


def test_zero_order_hold_against_integral(robot, design, kernel):
    native = controller(robot, design, kernel).native
    q, qd, qdd_r = moving_state(0)
    A, B = vib.state_space(*vib.design_matrices(design.blocks(q[:6], qd[:6], qdd_r), 1))
    Ahat, Bhat = native.zero_order_hold(-A[10:, :10], -A[10:, 10:], B[10:], T)
    integral = quad_vec(lambda s: scipy.linalg.expm(A * s) @ B, 0.0, T, epsabs=0, epsrel=1e-13)[0]
    assert np.linalg.norm(Bhat - integral) < 1e-11 * np.linalg.norm(integral)
    lam, V = np.linalg.eig(A)
    assert np.linalg.norm(Ahat - ((V * np.exp(lam * T)) @ np.linalg.inv(V)).real) < 1e-10 * np.linalg.norm(Ahat)


def scipy_gain(Ahat, Bhat, Q, R):
    Khat = scipy.linalg.solve_discrete_are(Ahat, Bhat, Q, R)
    return Khat, np.linalg.solve(R + Bhat.T @ Khat @ Bhat, Bhat.T @ Khat @ Ahat)  # Eq. (56)


def relative(a, b) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def test_gain_equals_scipy(robot, design, kernel):
    """As test_vibration.test_gain_equals_scipy for the numpy path: scipy at one design point,
    then one warm-started Newton step at another."""
    lqr = controller(robot, design, kernel, state_source=1)
    Q, R = vib.LqrSettings().weights()
    for k, shift in enumerate((20, 0)):  # moving_state(20) is shifted by 2e-3 as there
        q, qd, qdd_r = moving_state(shift)
        solution = lqr.step(k * T, T, q, qd, qdd_r, qdd_r, np.zeros(2)).solution
    assert not solution.used_scipy and solution.newton_steps >= 1
    Khat, gain = scipy_gain(lqr.native.AB[:, :20], lqr.native.AB[:, 20:], Q, R)
    assert relative(solution.gain, gain) < SOLUTION_AGREEMENT
    assert relative(solution.Khat, Khat) < SOLUTION_AGREEMENT


@pytest.mark.parametrize("settings", [{}, {"design_model": 0, "compensation": 0},
                                      {"design_model": 2, "compensation": 1}])
def test_gains_solve_eq_57_as_scipy_does(robot, design, kernel, settings):
    """Sample by sample on a moving design point (the first from scipy, then warm-started
    Newton or the extrapolation accepted as it stands): the kernel's [Ahat Bhat] is the numpy
    ZOH pair, its residual is below the tolerance there, its closed loop Schur stable, and
    its gain and Khat are as close to scipy's for that pair as the numpy path's (accepted
    extrapolations keep up to the tolerance: both paths drift from scipy alike, by 1.6e-7
    in Khat and 1e-7 in the gain on this path)."""
    lqr = controller(robot, design, kernel, state_source=1, **settings)
    reference = controller(robot, design, kernel, native=False, state_source=1, **settings)
    Q, R = vib.LqrSettings(**settings).weights()
    warm = 0
    for k in range(8):
        q, qd, qdd_r = moving_state(k)
        solution = lqr.step(k * T, T, q, qd, qdd_r, qdd_r, np.zeros(2)).solution
        numpy_solution = reference.step(k * T, T, q, qd, qdd_r, qdd_r, np.zeros(2)).solution
        blocks = design.blocks(q[:6], qd[:6], qdd_r)
        M, C, K_d = vib.design_matrices(blocks, lqr.settings.design_model)
        Ahat, Bhat = vib.zero_order_hold(*vib.state_space(M, C, K_d), T)
        # the blocks agree to rounding; M^-1 (Eq. 54) scales their rounding by cond(M) ~ 1e5
        agreement = 1e-14 * np.linalg.cond(M)
        assert np.linalg.norm(lqr.native.AB - np.hstack([Ahat, Bhat])) < agreement * np.linalg.norm(Ahat)
        Khat, gain = scipy_gain(Ahat, Bhat, Q, R)
        assert solution.used_scipy == numpy_solution.used_scipy == (k == 0)
        warm += solution.newton_steps == 0 and not solution.used_scipy
        for mine, theirs in ((solution.gain, numpy_solution.gain), (solution.Khat, numpy_solution.Khat)):
            scipys = gain if mine.shape == gain.shape else Khat
            assert relative(mine, scipys) <= relative(theirs, scipys) + 1e-8
            assert relative(mine, theirs) < SOLUTION_AGREEMENT
        residual, _ = vib.riccati_residual(np.hstack([Ahat, Bhat]), Q, R, solution.Khat)
        assert vib.relative_residual(residual, solution.Khat) < vib.RICCATI_TOLERANCE
        assert solution.residual < vib.RICCATI_TOLERANCE
        assert np.abs(np.linalg.eigvals(Ahat - Bhat @ solution.gain)).max() < 1.0
        closed = lqr.native.AB[:, :20] - lqr.native.AB[:, 20:] @ solution.gain  # of its own pair
        assert np.linalg.norm(solution.closed_loop - closed) < 1e-13 * np.linalg.norm(closed)
    assert warm >= 2  # extrapolations accepted as they stand


def test_reference_solution_is_sharpened_like_numpy(robot, design, kernel):
    """At the first sample both paths take scipy's Khat; where it misses the tolerance both
    sharpen it by Newton, to the same gain."""
    native, numpy_path = controller(robot, design, kernel), controller(robot, design, kernel, native=False)
    q, qd, qdd_r = moving_state(0)
    arm1, arm2 = robot.arms
    readings = (arm1.Phi_st @ q[6:11], arm2.Phi_st @ q[11:], arm1.Phi_st @ qd[6:11], arm2.Phi_st @ qd[11:])
    a = native.step(0.0, T, q, qd, qdd_r, qdd_r, np.array([10.0, -5.0]), *readings).solution
    b = numpy_path.step(0.0, T, q, qd, qdd_r, qdd_r, np.array([10.0, -5.0]), *readings).solution
    assert a.used_scipy and b.used_scipy and a.newton_steps == b.newton_steps
    assert a.residual < vib.RICCATI_TOLERANCE or a.newton_steps == 0
    assert np.linalg.norm(a.gain - b.gain) < SOLUTION_AGREEMENT * np.linalg.norm(b.gain)


@pytest.fixture(scope="module")
def docking(built_fmus, tmp_path_factory):
    """The LQR's inputs over the first REPLAY_SECONDS of docking_case2 (the robot manoeuvring),
    from a master run of the FMUs: one row per sample t_k, the plant's state and readings at
    t_k and the tracker's commands computed at t_k (held in the row of t_k+1)."""
    folder = tmp_path_factory.mktemp("docking")
    archive = pack_scenario(REPO / "ssp" / "docking_case2", built_fmus["lqr"].parent, folder / "docking.ssp")
    result, = run_apart([RunRequest(archive, RunOptions(stop_time=REPLAY_SECONDS), out=folder / "run",
                                    columns=("plant.*", "tracker.u_r", "tracker.F"))])
    assert result.outcome.status == COMPLETED
    run = read_run(folder / "run")
    n = len(run.times) - 1
    inputs = {"q": run.vector("plant.q", 16)[:n], "qd": run.vector("plant.qd", 16)[:n],
              "qdd": run.vector("plant.qdd", 6)[:n], "u_r": run.vector("tracker.u_r", 6)[1:],
              "M_joint": run.vector("tracker.F", 6)[1:, 4:6]}
    for name in ("w1", "w2", "w1d", "w2d"):
        inputs[name] = run.vector(f"plant.{name}", 5)[:n]
    return run.times[:n], inputs


def sample(inputs, k):
    return (inputs["q"][k], inputs["qd"][k], inputs["qdd"][k], inputs["u_r"][k], inputs["M_joint"][k],
            inputs["w1"][k], inputs["w2"][k], inputs["w1d"][k], inputs["w2d"][k])


def assert_same_outputs(got, want, gain, collocation, x):
    """Q_er to rounding; Q_ee and tau within what two accepted gains may differ by
    (SOLUTION_AGREEMENT ||Kgain|| ||x||, mapped through the actuators for tau)."""
    assert np.linalg.norm(got.Q_er - want.Q_er) <= 1e-11 * (1.0 + np.linalg.norm(want.Q_er))
    allowed = SOLUTION_AGREEMENT * np.linalg.norm(gain) * np.linalg.norm(x) + 1e-9
    assert np.linalg.norm(got.Q_ee - want.Q_ee) <= allowed
    actuators = np.linalg.norm(collocation.actuator_inverse, 2)
    assert np.linalg.norm(got.tau - want.tau) <= actuators * (allowed + 1e-11 * (1.0 + np.linalg.norm(want.Q_er)))


def test_docking_replay_moments_equal_numpy(robot, design, kernel, docking):
    """Every sample of the manoeuvre: the kernel's outputs are the numpy path's (Newton steps
    at many samples, the extrapolation accepted at the others, both alike)."""
    times, inputs = docking
    native, numpy_path = controller(robot, design, kernel), controller(robot, design, kernel, native=False)
    steps = []
    for k, t in enumerate(times):
        got, want = native.step(t, T, *sample(inputs, k)), numpy_path.step(t, T, *sample(inputs, k))
        x = native.elastic_state(*sample(inputs, k)[:2], *sample(inputs, k)[5:])
        assert_same_outputs(got, want, want.solution.gain, native.collocation, x)
        assert got.residual < vib.RICCATI_TOLERANCE and want.residual < vib.RICCATI_TOLERANCE
        steps.append((got.solution.newton_steps, want.solution.newton_steps))
    steps = np.array(steps)
    assert 0.2 < np.mean(steps[:, 0] > 0) < 0.8 and abs(np.mean(steps[:, 0] > 0) - np.mean(steps[:, 1] > 0)) < 0.1


def test_docking_replay_fmu_equals_numpy(robot, design, kernel, built_fmus, docking, tmp_path):
    """The LQR FMU (which carries the kernel) replayed through FMPy on the manoeuvre's inputs
    gives the numpy path's outputs."""
    times, inputs = docking
    numpy_path = controller(robot, design, kernel, native=False)
    lqr = Loaded(built_fmus["lqr"], {}, instance="lqr", unzip_dir=tmp_path / "lqr")
    lqr.fmu.exitInitializationMode()
    for k, t in enumerate(times[:120]):
        values = sample(inputs, k)
        for name, value in zip(("q", "qd", "qdd", "u_r"), values[:4]):
            lqr.set(name, value)
        lqr.set("M2", values[4][0])
        lqr.set("M3", values[4][1])
        for name, value in zip(("w1", "w2", "w1d", "w2d"), values[5:]):
            lqr.set(name, value)
        lqr.fmu.doStep(t, T)
        want = numpy_path.step(t, T, *values)
        got = vib.LqrOutput(lqr.get("tau", 10), lqr.get("Q_er", 10), lqr.get("Q_ee", 10), 0.0)
        x = numpy_path.elastic_state(*values[:2], *values[5:])
        assert_same_outputs(got, want, want.solution.gain, numpy_path.collocation, x)
    lqr.fmu.terminate()
    lqr.fmu.freeInstance()


def test_gain_update_period_holds_the_kernels_gain(robot, design, kernel):
    """gain_update_period: the kernel recomputes the gain at the same samples as the numpy
    path and holds it in between (the compensation follows every sample)."""
    settings = {"gain_update_period": 0.0025, "state_source": 1}
    native = controller(robot, design, kernel, **settings)
    numpy_path = controller(robot, design, kernel, native=False, **settings)
    solutions = []
    for k in range(7):
        q, qd, qdd_r = moving_state(k)
        qd = qd + np.r_[np.zeros(6), 0.01 * np.ones(10)]
        got = native.step(k * T, T, q, qd, qdd_r, qdd_r, np.zeros(2))
        want = numpy_path.step(k * T, T, q, qd, qdd_r, qdd_r, np.zeros(2))
        assert_same_outputs(got, want, want.solution.gain, native.collocation, np.r_[q[6:], qd[6:]])
        solutions.append((got.solution, want.solution))
    for path in (0, 1):
        updated = [k for k in range(1, 7) if solutions[k][path] is not solutions[k - 1][path]]
        assert updated == [2, 4, 6]  # 2.5 ms after the last update, less half a sample


@pytest.mark.parametrize("native", [True, False])
def test_bound_vectors_give_the_outputs_of_step(robot, design, kernel, docking, native):
    """step_bound on vectors laid out as lqr_native.INPUTS / OUTPUTS (as the FMU's variables
    are) gives the bits of step, on the kernel and on numpy; other layouts are refused."""
    times, inputs = docking
    bound, plain = (controller(robot, design, kernel, native=native) for _ in range(2))
    vector_in, vector_out = np.zeros(66), np.zeros(30)
    bound.bind(vector_in, vector_out)
    for k, t in enumerate(times[:40]):
        q, qd, qdd, u_r, M_joint, w1, w2, w1d, w2d = sample(inputs, k)
        vector_in[:] = np.concatenate([w1, w2, w1d, w2d, q, qd, qdd, u_r, M_joint])
        bound.step_bound(t, T)
        want = plain.step(t, T, q, qd, qdd, u_r, M_joint, w1, w2, w1d, w2d)
        assert np.array_equal(vector_out, np.concatenate([want.tau, want.Q_er, want.Q_ee]))
        assert np.array_equal(bound.solution.gain, want.solution.gain)
    with pytest.raises(lqr_native.LqrKernelLimitError, match="inputs"):
        bound.bind(np.zeros(65), vector_out)
    with pytest.raises(lqr_native.LqrKernelLimitError, match="outputs"):
        bound.bind(vector_in, np.zeros((30, 2))[:, 0])  # not contiguous


def test_a_stale_or_missing_library_is_not_used(tmp_path, robot, design):
    assert lqr_native.library(tmp_path) is None
    source = tmp_path / "lqr_kernel.c"
    source.write_text(lqr_native.SOURCE.read_text() + "\n/* changed */\n")
    lqr_native.build_lqr_kernel(tmp_path, source)
    assert lqr_native.library(tmp_path) is None  # built from another source than fsr's
    Q, R = vib.LqrSettings().weights()
    assert lqr_native.load(design, vib.Collocation(robot), Q, R, folder=tmp_path, design_model=1,
                           compensation=2, state_source=0, tolerance=1e-10, truncation_share=1e-2,
                           newton_steps=4, doubling_steps=40, extrapolation_points=4) is None


def test_without_a_c_compiler_the_build_warns_in_one_line(tmp_path, monkeypatch):
    package = tmp_path / "fsr"  # a staged copy of the shared package, as `master build` makes it
    shutil.copytree(REPO / "fmus" / "fsr", package, ignore=shutil.ignore_patterns("__pycache__", "*.so", "*.npz"))
    monkeypatch.setenv("CC", str(tmp_path / "no-compiler"))
    alone = lqr_native.build_in(package, None)
    assert alone.startswith("the LQR's compiled kernel was not built (") and "no-compiler" in alone
    assert "numpy" in alone and "\n" not in alone
    both = lqr_native.build_in(package, "the plant's compiled kernel was not built (x); numpy")
    assert both.startswith("the plant's compiled kernel was not built (x)") and "LQR" in both and "\n" not in both
    assert not (package / "native" / lqr_native.LIBRARY).exists()
    assert (package / "native" / "design_model.npz").is_file()  # the fit needs no compiler
    monkeypatch.delenv("CC")
    assert lqr_native.build_in(package, None) is None and lqr_native.library(package / "native") is not None


def test_cached_design_model_is_the_fit_of_its_robot(tmp_path, robot, design):
    """The saved terms are taken for the robot they were fitted to and give its blocks; a robot
    with other parameters is fitted anew."""
    path = tmp_path / "design.npz"
    design.save(path)
    cached = DesignModel.cached(robot, path)
    assert cached.digest == design.digest
    for a, b in zip(cached.terms()[:3], design.terms()[:3]):
        assert np.array_equal(a, b)
    assert cached.terms()[3:] == design.terms()[3:]
    state = (np.r_[1.0, -2.0, 0.3, 1.2, 1.0, 0.5], np.linspace(-1, 1, 6), np.linspace(2, -1, 6))
    assert np.array_equal(cached.blocks(*state).M_e, design.blocks(*state).M_e)
    other = Robot(replace(RobotParameters(), EI1=2.0e4))
    refitted = DesignModel.cached(other, path)
    assert refitted.digest != design.digest
    exact = partition(other, *state)
    assert np.linalg.norm(refitted.blocks(*state).K - exact.K) <= 1e-10 * np.linalg.norm(exact.K)
    assert not np.allclose(refitted.blocks(*state).K, design.blocks(*state).K)


def test_the_lqr_fmu_carries_the_kernel_and_the_design_model(built_fmus):
    with zipfile.ZipFile(built_fmus["lqr"]) as fmu:
        members = set(fmu.namelist())
    packages = {name.split("/")[1] for name in members if name.endswith("/native/lqr_kernel.c")}
    assert len(packages) == 1  # the shared package, under the FMU's own name (fsr_<digest>)
    package, = packages
    assert package.startswith("fsr_") and {f"resources/{package}/native/libfsr_lqr.so",
                                           f"resources/{package}/native/design_model.npz"} <= members


def test_a_library_that_does_not_load_falls_back_to_numpy_with_one_warning(tmp_path, caplog):
    (tmp_path / lqr_native.LIBRARY).write_bytes(b"not a shared library" * 100)
    lqr_native._open.cache_clear()
    with caplog.at_level("WARNING", logger=lqr_native.LOG.name):
        assert lqr_native.library(tmp_path) is None
    assert len(caplog.records) == 1 and "cannot be used" in caplog.records[0].getMessage()


def test_a_library_whose_structures_are_laid_out_otherwise_is_refused(kernel, caplog):
    """The loader both kernels share (fsr.native.open_checked) compares each structure's size
    as the library reports it with its ctypes mirror: a mirror that lost a field is refused
    with one warning naming the function and both sizes; the real mirrors are accepted."""
    import ctypes

    from fsr.native import KernelIdentity, open_checked

    class Shorter(ctypes.Structure):
        _fields_ = [(name, kind) for name, kind in lqr_native._State._fields_[:-1]]

    path = kernel / lqr_native.LIBRARY
    def identity(state):
        return KernelIdentity("the LQR's compiled kernel", "the numpy controller", "fsr_lqr_digest",
                              lqr_native.source_digest(), {"fsr_lqr_model_size": lqr_native._Model,
                                                           "fsr_lqr_state_size": state})
    assert open_checked(path, identity(lqr_native._State), lqr_native.LOG) is not None
    with caplog.at_level("WARNING", logger=lqr_native.LOG.name):
        assert open_checked(path, identity(Shorter), lqr_native.LOG) is None
    message, = [record.getMessage() for record in caplog.records]
    assert "lays out its structures otherwise than Python" in message
    assert f"fsr_lqr_state_size() = {ctypes.sizeof(lqr_native._State)}, Shorter {ctypes.sizeof(Shorter)}" in message
