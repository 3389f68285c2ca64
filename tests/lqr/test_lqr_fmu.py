"""The LQR FMU through FMPy: the FMU gives the numpy controller's moments for the same inputs,
samples and holds, computes rho only when it is read, and fails exitInitializationMode on a
bad parameter and refuses every step."""
import importlib.util
from pathlib import Path

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from fsr import vibration as vib
from fsr.robot import Robot, paper_initial_state
from fsr.vibration import LqrSettings, VibrationController
from tests.support.slaves import Loaded

T = 1e-3
LQR_SOURCE = Path(__file__).resolve().parents[2] / "fmus" / "lqr" / "fsr_lqr.py"


@pytest.fixture
def fmu(built_fmus, tmp_path_factory):
    """instantiate(parameters) -> the LQR FMU in initialization mode (tests.support.slaves),
    each instance extracted into a folder of its own."""
    return lambda parameters: Loaded(built_fmus["lqr"], parameters, instance="lqr",
                                     unzip_dir=tmp_path_factory.mktemp("lqr"))


def sample_inputs(robot, k):
    """Inputs of sample k: a moving, deflected robot near Eq. (67)."""
    rng = np.random.default_rng(k)
    q, qd = paper_initial_state()
    q = q + np.r_[rng.normal(0, 0.01, 6), rng.normal(0, 0.005, 10)]
    qd = qd + np.r_[rng.normal(0, 0.1, 6), rng.normal(0, 0.5, 10)]
    arm1, arm2 = robot.arms
    return {"q": q, "qd": qd, "qdd": rng.normal(0, 0.5, 6), "u_r": rng.normal(0, 0.5, 6),
            "M_joint": rng.normal(0, 50, 2),
            "w1": arm1.Phi_st @ q[6:11], "w2": arm2.Phi_st @ q[11:],
            "w1d": arm1.Phi_st @ qd[6:11], "w2d": arm2.Phi_st @ qd[11:]}


@pytest.mark.parametrize("parameters", [
    {},                                                   # Eq. (59) + Eq. (64), sensors
    {"compensation": 1, "design_model": 2, "state_source": 1},
    {"compensation": 0, "design_model": 0, "gain_update_period": 0.0015},
    {"enabled": 0},
])
def test_fmu_equals_the_controller_it_carries(fmu, kernel, parameters):
    """The FMU against fsr.vibration on the compiled kernel of the same sources, which the
    FMU carries (the kernel against numpy: test_lqr_native)."""
    robot = Robot()
    controller = VibrationController(robot, LqrSettings(**parameters), kernel_folder=kernel)
    lqr = fmu(parameters)
    lqr.fmu.exitInitializationMode()
    for k in range(3):
        inputs = sample_inputs(robot, k)
        set_sample(lqr, inputs)
        lqr.fmu.doStep(k * T, T)
        expected = controller.step(k * T, T, inputs["q"], inputs["qd"], inputs["qdd"],
                                   inputs["u_r"], inputs["M_joint"], inputs["w1"],
                                   inputs["w2"], inputs["w1d"], inputs["w2d"])
        for name in ("tau", "Q_er", "Q_ee"):
            got, want = lqr.get(name, 10), getattr(expected, name)
            assert np.allclose(got, want, rtol=1e-9, atol=1e-9 * (1 + np.abs(want).max())), name
        assert lqr.get("rho") == pytest.approx(expected.rho, rel=1e-12)
        if parameters.get("enabled", 1):
            assert np.abs(expected.tau).max() > 1.0 and 0.9 < expected.rho < 1.0
        else:
            assert not np.any(expected.tau)
    lqr.fmu.terminate()
    lqr.fmu.freeInstance()


def set_sample(lqr, inputs):
    for name in ("q", "qd", "qdd", "u_r", "w1", "w2", "w1d", "w2d"):
        lqr.set(name, inputs[name])
    lqr.set("M2", inputs["M_joint"][0])
    lqr.set("M3", inputs["M_joint"][1])


def test_rho_when_read(fmu):
    """rho, computed only when read, is that of the latest step whenever it is read: alone,
    after steps at which it was not read, and within a list of other variables."""
    robot = Robot()
    controller = VibrationController(robot, LqrSettings())
    lqr = fmu({})
    lqr.fmu.exitInitializationMode()
    rho = {}
    for k in range(4):
        inputs = sample_inputs(robot, k)
        set_sample(lqr, inputs)
        lqr.fmu.doStep(k * T, T)
        rho[k] = controller.step(k * T, T, inputs["q"], inputs["qd"], inputs["qdd"],
                                 inputs["u_r"], inputs["M_joint"], inputs["w1"], inputs["w2"],
                                 inputs["w1d"], inputs["w2d"]).rho
        if k == 2:
            assert lqr.get("rho") == pytest.approx(rho[k], rel=1e-12)
            assert lqr.get("rho") == pytest.approx(rho[k], rel=1e-12)  # read twice
        if k == 3:
            both = lqr.fmu.getReal([lqr.vr["tau[1]"], lqr.vr["rho"], lqr.vr["Q_ee[1]"]])
            assert both[1] == pytest.approx(rho[k], rel=1e-12)
    assert len({round(value, 12) for value in rho.values()}) == 4  # each step its own rho
    lqr.fmu.terminate()
    lqr.fmu.freeInstance()


def test_rho_computed_only_when_read(monkeypatch):
    """In process (the FMU class without FMPy): a step does not compute the spectral radius;
    the first read of rho after it does, once."""
    spec = importlib.util.spec_from_file_location("fsr_lqr_in_process", LQR_SOURCE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    calls = []
    radius = vib.spectral_radius
    monkeypatch.setattr(vib, "spectral_radius", lambda m: calls.append(1) or radius(m))
    slave = module.Lqr(instance_name="lqr")
    slave.exit_initialization_mode()
    vr = {variable.name: reference for reference, variable in slave.vars.items()}
    robot = Robot()
    for k in range(3):
        inputs = sample_inputs(robot, k)
        for name in ("q", "qd", "qdd", "u_r", "w1", "w2", "w1d", "w2d"):
            getattr(slave, name)[:] = inputs[name]
        slave.M2[0], slave.M3[0] = inputs["M_joint"]
        assert slave.do_step(k * T, T) is True
        slave.get_real([vr["tau[1]"], vr["Q_ee[3]"]])
        assert not calls
    rho = slave.get_real([vr["rho"]])[0]
    assert len(calls) == 1 and 0.9 < rho < 1.0
    assert slave.get_real([vr["tau[2]"], vr["rho"]])[1] == rho and len(calls) == 1


@pytest.mark.parametrize("name, value", [("r_weight", -1.0), ("design_model", 3),
                                         ("EI1", 0.0)])
def test_bad_parameter_rejected(fmu, fmu_messages, name, value):
    lqr = fmu({name: value})
    with pytest.raises(FMICallException) as raised:
        lqr.fmu.exitInitializationMode()
    assert raised.value.status == 3  # fmi2Error, see fsr.fmi_support
    with pytest.raises(FMICallException) as raised:
        lqr.fmu.doStep(0.0, T)
    assert raised.value.status == 3
    log = fmu_messages()
    assert f"{name} = " in log and "fmi2DoStep: not allowed in state error" in log and "Traceback" not in log
