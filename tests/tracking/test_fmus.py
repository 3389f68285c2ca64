"""The target and tracker FMUs as a user loads them with FMPy: the same numbers as the numpy
functions, the sample-and-hold timing, a clean validate_fmu, errors for bad parameters."""
import math

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from fsr.robot import Robot, paper_initial_state
from fsr.target import ConstantPose, Eq66Trajectory, PiecewiseAcceleration, measure
from fsr.tracking import Measurement, TrackerSettings, TrackingLaw
from tests.support.slaves import Loaded

T = 1e-3


def dependencies(path):
    md = read_model_description(str(path))
    inputs = {v for v in md.modelVariables if v.causality == "input"}
    return {u.variable.name: set(u.dependencies) for u in md.outputs}, inputs


def test_validate_fmu_clean_and_dependencies(built_fmus):
    for name in ("target", "tracker"):
        assert validate_fmu(str(built_fmus[name])) == []
    outputs, inputs = dependencies(built_fmus["target"])
    assert not inputs and set(outputs) == {f"{y}[{i}]" for y in ("yt", "ytd", "ytdd", "yt_true") for i in (1, 2, 3)}
    outputs, inputs = dependencies(built_fmus["tracker"])
    assert len(inputs) == 27 and {"F[6]", "u_r[6]", "e[3]", "ed[3]", "V"} <= set(outputs)
    assert all(deps == inputs for deps in outputs.values())


PIECEWISE = dict(kind=2, y0=[1.0, 2.0, 0.3], yd0=[0.1, -0.2, 0.05], n_segments=2,
                 duration=[0.004, 0.003] + [1.0] * 6, accel_x=[1.0, -2.0] + [0.0] * 6,
                 accel_y=[0.5, 0.0] + [0.0] * 6, accel_th=[0.0, 3.0] + [0.0] * 6)


@pytest.mark.parametrize("parameters, trajectory", [
    ({}, Eq66Trajectory()),
    (dict(kind=1, y0=[1.0, 9.5, 0.5]), ConstantPose(np.array([1.0, 9.5, 0.5]))),
    (PIECEWISE, PiecewiseAcceleration(np.array([1.0, 2.0, 0.3]), np.array([0.1, -0.2, 0.05]),
                                      np.array([0.004, 0.003]),
                                      np.array([[1.0, 0.5, 0.0], [-2.0, 0.0, 3.0]]))),
    (dict(noise_std=0.01, seed=7), Eq66Trajectory()),
])
def test_target_outputs_are_the_values_at_its_time(built_fmus, parameters, trajectory, tmp_path):
    t0 = 0.25
    target = Loaded(built_fmus["target"], parameters, start_time=t0, unzip_dir=tmp_path / "target")
    target.fmu.exitInitializationMode()
    noise = (parameters.get("noise_std", 0.0), parameters.get("seed", 0))
    outputs = lambda: np.concatenate([target.get(y, 3) for y in ("yt", "ytd", "ytdd")])  # noqa: E731
    expected = lambda t: np.concatenate(measure(trajectory, t, *noise))  # noqa: E731
    np.testing.assert_array_equal(outputs(), expected(t0))  # yt(t0) after initialisation
    seen = []
    for k in range(10):
        t_k = t0 + k * T
        target.fmu.doStep(currentCommunicationPoint=t_k, communicationStepSize=T)
        np.testing.assert_array_equal(outputs(), expected(t_k + T))  # the values at its new time
        np.testing.assert_array_equal(target.get("yt_true", 3), trajectory(t_k + T)[0])  # the pose, no noise
        if parameters.get("noise_std"):  # the noise of t_k+1 however the host rounds its time
            grid_time = t0 + (k + 1) * T
            drawn = outputs()[:3] - trajectory(t_k + T)[0]
            np.testing.assert_allclose(drawn, expected(grid_time)[:3] - trajectory(grid_time)[0], rtol=1e-9)
            assert np.abs(drawn).max() > 1e-4
        seen.append(outputs())
    assert not np.array_equal(seen[0], seen[-1]) or parameters.get("kind") == 1
    target.fmu.terminate()
    target.fmu.freeInstance()


def tracker_inputs(rng, robot):
    """Inputs of a flexible robot near Eq. (67): q_r, qd_r, tips and a target."""
    q0, _ = paper_initial_state()
    q, qd = q0.copy(), np.zeros(16)
    q[:6] += 0.05 * rng.standard_normal(6)
    qd[:6] = 0.2 * rng.standard_normal(6)
    q[6:] = 0.01 * rng.standard_normal(10)
    qd[6:] = 0.1 * rng.standard_normal(10)
    qbar, qbar_d = robot.qbar(q, qd)
    yt, ytd, ytdd = Eq66Trajectory()(0.3)
    return dict(yt=yt, ytd=ytd, ytdd=ytdd, q=q[:6], qd=qd[:6], u_tip=qbar[6:], u_tip_d=qbar_d[6:],
                u_tip_dd=rng.standard_normal(2))


def as_measurement(inputs):
    return Measurement(*(np.asarray(inputs[k], dtype=float) for k in
                         ("yt", "ytd", "ytdd", "q", "qd", "u_tip", "u_tip_d", "u_tip_dd")))


TRACKER_OUTPUTS = (("F", 6), ("u_r", 6), ("e", 3), ("ed", 3), ("V_i", 3))


@pytest.mark.parametrize("settings", [dict(algorithm=1, case=1), dict(algorithm=2, case=2),
                                      dict(algorithm=2, case=1, tip_acceleration=0, eps_sat=0.5)])
def test_tracker_matches_numpy_and_holds(built_fmus, settings, tmp_path):
    rng = np.random.default_rng(3)
    robot = Robot()
    law = TrackingLaw(robot, TrackerSettings(**settings))
    tracker = Loaded(built_fmus["tracker"], settings, start_time=1.0, unzip_dir=tmp_path / "tracker")
    tracker.fmu.exitInitializationMode()
    assert np.all(tracker.get("F", 6) == 0.0)  # nothing is commanded before the first sample
    for k in range(4):
        t_k = 1.0 + k * T
        inputs = tracker_inputs(rng, robot)
        for name, value in inputs.items():
            tracker.set(name, value)
        tracker.fmu.doStep(currentCommunicationPoint=t_k, communicationStepSize=T)
        expected = law.step(t_k, as_measurement(inputs))
        held = {name: tracker.get(name, n) for name, n in TRACKER_OUTPUTS}
        for name, _ in TRACKER_OUTPUTS:
            np.testing.assert_allclose(held[name], getattr(expected, name), rtol=1e-12, atol=1e-9)
        assert tracker.get("V") == pytest.approx(expected.V, rel=1e-12)
        if settings.get("case") == 2:
            assert np.all(held["u_r"][2:5] != 0.0)  # Eq. (70) at t_k = 1 s
        # inputs set between steps change nothing until the next doStep: zero-order hold
        for name, value in tracker_inputs(rng, robot).items():
            tracker.set(name, value)
        for name, n in TRACKER_OUTPUTS:
            np.testing.assert_array_equal(tracker.get(name, n), held[name])
    tracker.fmu.terminate()
    tracker.fmu.freeInstance()


@pytest.mark.parametrize("fmu, parameters, message", [
    ("tracker", dict(algorithm=3), "algorithm = 3"),
    ("tracker", dict(eps_sat=0.0), "eps_sat = 0.0"),
    ("tracker", dict(beta=math.nan), "beta = nan"),
    ("tracker", dict(algorithm=1, case=2), "case = 2"),
    ("tracker", dict(L1=-1.0), "L1"),
    ("target", dict(kind=5), "kind = 5"),
    ("target", dict(kind=2, n_segments=0), "n_segments = 0"),
    ("target", dict(noise_std=-1.0), "noise_std"),
])
def test_bad_parameter_is_an_error_with_a_message(built_fmus, fmu_messages, fmu, parameters, message, tmp_path):
    """exitInitializationMode returns fmi2Error with the problem; every doStep is then refused."""
    loaded = Loaded(built_fmus[fmu], parameters, unzip_dir=tmp_path / fmu)
    with pytest.raises(FMICallException) as raised:
        loaded.fmu.exitInitializationMode()
    assert raised.value.status == 3
    with pytest.raises(FMICallException) as raised:
        loaded.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=T)
    assert raised.value.status == 3
    log = fmu_messages()
    assert message in log and "fmi2DoStep: not allowed in state error" in log and "Traceback" not in log


def test_non_finite_command_is_an_error_naming_the_time(built_fmus, fmu_messages, tmp_path):
    tracker = Loaded(built_fmus["tracker"], start_time=0.125, unzip_dir=tmp_path / "tracker")
    tracker.fmu.exitInitializationMode()
    inputs = tracker_inputs(np.random.default_rng(0), Robot())
    inputs["yt"] = [math.nan, 0.0, 0.0]
    for name, value in inputs.items():
        tracker.set(name, value)
    with pytest.raises(FMICallException) as raised:
        tracker.fmu.doStep(currentCommunicationPoint=0.125, communicationStepSize=T)
    assert raised.value.status in (2, 3)  # fmi2Discard / fmi2Error
    assert "non-finite command at t = 0.125 s" in fmu_messages()
