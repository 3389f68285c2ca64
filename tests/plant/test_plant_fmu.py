"""The plant FMU loaded through FMPy as a user would load it."""
import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from fsr import native
from fsr.plant import DEFAULT_H_MAX, PlantModel
from fsr.robot import XI1, XI2, Robot, paper_initial_state
from tests.support.slaves import Loaded, initialised

T = 1e-3
F_HELD = np.r_[20.0, -10.0, 5.0, 2.0, -1.0, 0.5, np.linspace(-0.2, 0.2, 10)]


def test_validates_and_declares_no_direct_feedthrough(built_fmus):
    assert validate_fmu(str(built_fmus["plant"])) == []
    description = read_model_description(str(built_fmus["plant"]))
    assert description.outputs and all(u.dependencies == [] for u in description.outputs)
    names = {v.name for v in description.modelVariables}
    for expected in ("q[16]", "qd[16]", "qdd[16]", "ye[3]", "yed[3]", "u_tip[2]", "u_tip_d[2]", "u_tip_dd[2]",
                     "w1[5]", "w2[5]", "w1d[5]", "w2d[5]", "energy", "F[16]", "q0[16]", "qd0[16]", "rigid",
                     "h_max", "m0", "EI2"):
        assert expected in names, expected


def test_follows_the_numpy_model_on_the_exact_time_grid(built_fmus, kernel_folder, tmp_path):
    """The FMU against fsr.plant on the compiled kernel of the same sources (the kernel
    against numpy: test_native_kernel)."""
    robot = Robot()
    model = PlantModel(robot, compiled=False)
    model.kernel = native.load(robot, folder=kernel_folder)
    q, qd = paper_initial_state()
    with initialised(built_fmus["plant"], tmp_path) as plant:
        assert np.array_equal(plant.get("q", 16), q)
        for k in range(200):
            plant.set("F", F_HELD)
            plant.fmu.doStep(currentCommunicationPoint=k * T, communicationStepSize=T)
            q, qd = model.advance(q, qd, F_HELD, T, DEFAULT_H_MAX)
        got_q, got_qd = np.array(plant.get("q", 16)), np.array(plant.get("qd", 16))
        assert np.allclose(got_q, q, rtol=0, atol=1e-9) and np.allclose(got_qd, qd, rtol=0, atol=1e-9)
        qbar, qbar_d = robot.qbar(q, qd)
        assert np.allclose(plant.get("ye", 3), robot.end_effector(qbar), atol=1e-9)
        assert np.allclose(plant.get("yed", 3), robot.jacobian_bar(qbar) @ qbar_d, atol=1e-9)
        assert np.allclose(plant.get("w1", 5), robot.arms[0].Phi_st @ q[XI1], atol=1e-12)
        assert np.allclose(plant.get("w2d", 5), robot.arms[1].Phi_st @ qd[XI2], atol=1e-9)
        assert np.allclose(plant.get("qdd", 16), model.acceleration(q, qd, F_HELD), rtol=1e-9, atol=1e-6)
        assert plant.get("energy") == pytest.approx(model.energy(q, qd), rel=1e-12)


def test_rigid_mode_keeps_every_elastic_output_at_zero(built_fmus, tmp_path):
    with initialised(built_fmus["plant"], tmp_path, start_values={"rigid": 1}) as plant:
        for k in range(20):
            plant.set("F", F_HELD)
            plant.fmu.doStep(currentCommunicationPoint=k * T, communicationStepSize=T)
        assert np.all(np.array(plant.get("q", 16)[6:]) == 0)
        assert np.all(np.array(plant.get("u_tip", 2)) == 0)
        assert np.abs(plant.get("q", 2)[0]) > 0


def test_a_blow_up_is_an_error_naming_the_time_and_never_nan(built_fmus, tmp_path, fmu_messages):
    with initialised(built_fmus["plant"], tmp_path) as plant:
        plant.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=T)
        before = np.array(plant.get("q", 16))
        plant.set("F", np.full(16, 1e200))
        with pytest.raises(FMICallException) as failure:
            plant.fmu.doStep(currentCommunicationPoint=T, communicationStepSize=T)
        assert failure.value.status >= 2  # discard or worse
        after = np.r_[plant.get("q", 16), plant.get("qdd", 16), plant.get("energy")]
        assert np.all(np.isfinite(after)) and np.array_equal(after[:16], before)
    assert "t = 0.001 s" in fmu_messages()


def test_a_bad_parameter_fails_initialisation_and_refuses_every_step(built_fmus, tmp_path, fmu_messages):
    plant = Loaded(built_fmus["plant"], {"EI1": -1.0}, unzip_dir=tmp_path / "plant")
    try:
        with pytest.raises(FMICallException) as failure:
            plant.fmu.exitInitializationMode()
        assert failure.value.status == 3  # fmi2Error
        assert "fmi2ExitInitializationMode: ModelParameterError: robot parameter EI1 = -1.0" in fmu_messages()
        with pytest.raises(FMICallException) as failure:
            plant.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=T)
        assert failure.value.status == 3
        assert "fmi2DoStep: not allowed in state error" in fmu_messages()
    finally:
        plant.fmu.terminate()
        plant.fmu.freeInstance()
