"""The plant's compiled kernel (fsr.native) against the numpy model it is generated from."""
import _ctypes
import functools
import logging
import shutil

import numpy as np
import pytest

from fsr import native
from fsr.plant import NonFiniteStateError, PlantModel, StepControl
from fsr.robot import Robot, paper_initial_state

ROBOT = Robot()
LOAD = np.r_[50.0, -30.0, 200.0, 500.0, -300.0, 100.0, 20.0 * np.ones(10)]


def _plants(kernel_folder, **options):
    """(numpy model, the same model on the kernel of kernel_folder)."""
    compiled = PlantModel(ROBOT, compiled=False, **options)
    compiled.kernel = native.load(ROBOT, options.get("rigid", False), options.get("damping", 0.0), kernel_folder)
    assert compiled.kernel is not None
    return PlantModel(ROBOT, compiled=False, **options), compiled


def _physical_states(count: int, seed: int = 3):
    """Configurations around Eq. (67): angles anywhere, deflections and rates of the size
    the docking runs reach."""
    rng = np.random.default_rng(seed)
    q0, _ = paper_initial_state()
    q = q0 + np.r_[rng.normal(0, 1, (count, 6)).T, rng.normal(0, 0.05, (count, 10)).T].T
    qd = np.c_[rng.normal(0, 0.5, (count, 6)), rng.normal(0, 2.0, (count, 10))]
    F = rng.normal(0, 1, (count, 16)) * np.r_[100, 100, 1e3, 1e3, 1e3, 1e2, 10 * np.ones(10)]
    return q, qd, F


def test_the_traced_formulas_are_the_47_coefficients_of_robot_py():
    source = native.scalar_source()
    assert source.count("row[") == 47
    assert native.source_digest() in source


@pytest.mark.parametrize("options", [{}, {"rigid": True}, {"damping": 1e-3}], ids=["flexible", "rigid", "damped"])
def test_acceleration_equals_the_numpy_model(kernel_folder, options):
    """Compared as generalised forces M qdd, to the backward error of a Cholesky solve
    (|M| |qdd| times a few hundred roundings): M's condition number is about 3e7 (xi_4 and
    xi_5 are nearly alike), so two solves may differ by that much more in qdd itself. A
    wrong coefficient would differ by O(|M qdd|), 1e4 times more."""
    numpy_plant, compiled = _plants(kernel_folder, **options)
    for q, qd, F in zip(*_physical_states(50)):
        M = ROBOT.mass_matrix(q)
        expected = numpy_plant.acceleration(q, qd, F)
        difference = M @ (compiled.acceleration(q, qd, F) - expected)
        assert np.abs(difference).max() < 1e-13 * np.abs(M).max() * np.abs(expected).max()
        assert np.abs(difference).max() < 1e-8 * np.abs(M @ expected).max()


@pytest.mark.parametrize("control", [False, True], ids=["fixed", "controlled"])
@pytest.mark.parametrize("options", [{}, {"rigid": True}, {"damping": 1e-3}], ids=["flexible", "rigid", "damped"])
def test_steps_equal_the_numpy_model(kernel_folder, options, control):
    """0.2 s under a constant load at T = 1 ms: two fixed internal steps each, or steps of
    at most 1 ms chosen to a tolerance of 1e-12 (fsr_estimated_step and its error estimate)."""
    numpy_plant, compiled = _plants(kernel_folder, **options)
    controls, h_max = ((StepControl(1e-12), StepControl(1e-12)), 1e-3) if control else ((None, None), 5e-4)
    q, qd = numpy_plant.initial_state(*paper_initial_state())
    x_numpy, x_compiled = (q, qd), (q, qd)
    for _ in range(200):
        x_numpy = numpy_plant.advance(*x_numpy, LOAD, 1e-3, h_max, control=controls[0])
        x_compiled = compiled.advance(*x_compiled, LOAD, 1e-3, h_max, control=controls[1])
    if control and not options.get("rigid"):  # the elastic modes made the control shorten the steps
        assert controls[0].h < h_max and controls[1].h < h_max
    for got, expected in zip(x_compiled, x_numpy):  # rigid coordinates, deflections (as in numpy)
        got, expected = [np.r_[x[:6], numpy_plant.readings(x, x, x)[0]] for x in (got, expected)]
        assert np.allclose(got, expected, rtol=0, atol=1e-10 * np.abs(expected).max())
    if options.get("rigid"):
        assert np.all(x_compiled[0][6:] == 0.0) and np.all(x_compiled[1][6:] == 0.0)


def test_energy_equals_the_numpy_model_to_rounding(kernel_folder):
    """T + V summed in another order: equal to the rounding of the sum of |qd_i M_ij qd_j|."""
    _, compiled = _plants(kernel_folder)
    for q, qd, _ in zip(*_physical_states(50)):
        terms = 0.5 * np.abs(qd[:, None] * ROBOT.mass_matrix(q) * qd[None, :]).sum() + ROBOT.potential_energy(q)
        assert abs(compiled.energy(q, qd) - ROBOT.energy(q, qd)) < 1e-14 * terms


def test_free_motion_on_the_kernel_conserves_energy_to_1e_8(kernel_folder):
    """The plant FMU's own arithmetic: 2 s from Eq. (67) with a random velocity, F = 0."""
    _, compiled = _plants(kernel_folder)
    q, _ = paper_initial_state()
    qd = np.random.default_rng(2).normal(size=16) * np.r_[0.2 * np.ones(6), 0.5 * np.ones(10)]
    start = compiled.energy(q, qd)
    drift = 0.0
    for _ in range(20):
        q, qd = compiled.advance(q, qd, np.zeros(16), 0.1, 2.5e-5)
        drift = max(drift, abs(compiled.energy(q, qd) - start) / start)
    assert drift < 1e-8


def test_a_non_finite_state_is_reported_as_in_numpy(kernel_folder):
    _, compiled = _plants(kernel_folder)
    q, qd = paper_initial_state()
    with pytest.raises(NonFiniteStateError):
        compiled.advance(q, qd, np.full(16, 1e200), 1e-3)
    with pytest.raises(NonFiniteStateError):
        compiled.acceleration(q, qd * np.nan, LOAD)


def test_a_library_from_other_sources_is_not_used(kernel_folder, monkeypatch, caplog):
    monkeypatch.setattr(native, "source_digest", lambda: "another robot.py")
    native._open.cache_clear()
    try:
        assert native.load(ROBOT, folder=kernel_folder) is None
    finally:
        monkeypatch.undo()
        native._open.cache_clear()
    assert [r.levelno for r in caplog.records if r.name == "fsr.native"] == [logging.WARNING]
    assert "other sources" in caplog.text
    assert native.load(ROBOT, folder=kernel_folder) is not None


def _unusable_library(folder, kind: str):
    """A folder with a file named as the kernel that is not it: garbage bytes (ctypes.CDLL
    raises OSError), or another shared library, Python's own _ctypes (no fsr_kernel_digest)."""
    folder.mkdir()
    if kind == "garbage":
        (folder / native.LIBRARY).write_bytes(np.random.default_rng(0).bytes(4096))
    else:
        shutil.copyfile(_ctypes.__file__, folder / native.LIBRARY)
    return folder


@pytest.mark.parametrize("kind", ["garbage", "foreign"])
def test_an_unusable_library_falls_back_to_numpy_with_one_warning(tmp_path, caplog, monkeypatch, kind):
    folder = _unusable_library(tmp_path / kind, kind)
    caplog.set_level(logging.WARNING, logger="fsr.native")
    for _ in range(3):
        assert native.load(ROBOT, folder=folder) is None
    warnings = [r for r in caplog.records if r.name == "fsr.native"]
    assert len(warnings) == 1 and warnings[0].levelno == logging.WARNING
    assert str(folder / native.LIBRARY) in warnings[0].getMessage()
    monkeypatch.setattr(native, "load", functools.partial(native.load, folder=folder))
    assert PlantModel(ROBOT).kernel is None  # the plant itself, pointed at that library, runs on numpy


def test_asking_for_the_kernel_where_there_is_none_is_a_clear_error(tmp_path, monkeypatch):
    assert native.load(ROBOT, folder=tmp_path) is None
    monkeypatch.setattr(native, "load", lambda *arguments: None)
    with pytest.raises(ValueError, match="master build"):
        PlantModel(ROBOT, compiled=True)


def test_a_missing_compiler_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    with pytest.raises(native.KernelBuildError, match="no-such-cc"):
        native.build_kernel(tmp_path)


def test_inverse_dynamics_is_M_qdd_plus_h_plus_K_q(kernel_folder):
    """Eq. (19) from right to left: Q = M qdd + h + K q, for the tracker's Eq. (34)."""
    kernel = native.load(ROBOT, folder=kernel_folder)
    for q, qd, F in zip(*_physical_states(20)):
        qdd = F / 100.0
        M, h = ROBOT.dynamics(q, qd)
        expected = M @ qdd + h + ROBOT.K @ q
        Q, code = kernel.inverse_dynamics(q, qd, qdd)
        assert code == native.OK
        assert np.allclose(Q, expected, rtol=0, atol=1e-13 * np.abs(M).max() * max(1.0, np.abs(qdd).max()) * 16)
    assert kernel.inverse_dynamics(q, qd * np.nan, qdd)[1] == native.NOT_FINITE
