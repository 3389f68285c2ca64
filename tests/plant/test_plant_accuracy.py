"""The plant FMU's accuracy at its defaults, and with a tolerance, against a reference.

The check: T = 1 ms over 0.5 s from Eq. (67) with non-zero initial rates, free (F = 0) and
under a constant load. Eq. (67) sets xi = 0.01 on every modal function, which puts station
rates of about 100 m/s into the 815 rad/s mode: the rates are the demanding quantity. The
reference is scipy's DOP853 at rtol = atol = 1e-12 on the numpy model (fsr.plant without
the kernel), read at every communication point.
"""
import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from scipy.integrate import solve_ivp

from fsr.plant import PlantModel
from fsr.robot import XI1, XI2, Robot, paper_initial_state

T = 1e-3
SAMPLES = 500
RIGID_RATES = np.r_[0.05, -0.05, 0.02, 0.1, -0.1, 0.2]  # [m/s, rad/s]
QD0 = np.r_[RIGID_RATES, 0.1 * np.ones(10)]
LOADS = {"free": np.zeros(16), "loaded": np.r_[20.0, -10.0, 5.0, 2.0, -1.0, 0.5, np.linspace(-0.2, 0.2, 10)]}
#: the largest errors allowed: rigid coordinates q[1..6] [m, rad], station deflections
#: w1, w2 [m], station rates w1d, w2d [m/s]
BOUNDS = {"q": 1e-5, "w": 1e-5, "wd": 1e-4}
ROBOT = Robot()


def _observed(q, qd) -> dict[str, np.ndarray]:
    """The checked quantities of states q, qd (..., 16), as the FMU's outputs define them."""
    arm1, arm2 = ROBOT.arms
    return {"q": q[..., :6],
            "w": np.concatenate([q[..., XI1] @ arm1.Phi_st.T, q[..., XI2] @ arm2.Phi_st.T], axis=-1),
            "wd": np.concatenate([qd[..., XI1] @ arm1.Phi_st.T, qd[..., XI2] @ arm2.Phi_st.T], axis=-1)}


@pytest.fixture(scope="module")
def reference():
    """{load: the checked quantities at t_k = k T, k = 1..SAMPLES} by DOP853 at 1e-12."""
    numpy_model = PlantModel(ROBOT, compiled=False)
    q0, _ = paper_initial_state()
    result = {}
    for name, F in LOADS.items():
        def rhs(_, x, F=F):
            return np.concatenate([x[16:], numpy_model.acceleration(x[:16], x[16:], F)])
        solution = solve_ivp(rhs, (0.0, SAMPLES * T), np.r_[q0, QD0], method="DOP853", rtol=1e-12,
                             atol=1e-12, t_eval=T * np.arange(1, SAMPLES + 1))
        assert solution.success, solution.message
        result[name] = _observed(solution.y[:16].T, solution.y[16:].T)
    return result


def _run_fmu(fmu_path, tmp_path, F, tolerance=None, parameters=None) -> dict[str, np.ndarray]:
    """The FMU through FMPy from q0 = Eq. (67), qd0 = QD0, under F held, setupExperiment with
    `tolerance` (None: none given): the checked outputs after each of SAMPLES steps."""
    description = read_model_description(str(fmu_path))
    refs = {v.name: v.valueReference for v in description.modelVariables}
    vector = lambda name, n: [refs[f"{name}[{i}]"] for i in range(1, n + 1)]  # noqa: E731
    fmu = FMU2Slave(guid=description.guid, unzipDirectory=extract(str(fmu_path), str(tmp_path / "fmu")),
                    modelIdentifier=description.coSimulation.modelIdentifier, instanceName="plant")
    fmu.instantiate(loggingOn=True)
    try:
        fmu.setupExperiment(tolerance=tolerance, startTime=0.0)
        fmu.enterInitializationMode()
        fmu.setReal(vector("qd0", 16), list(QD0))
        for name, value in (parameters or {}).items():
            fmu.setReal([refs[name]], [value])
        fmu.exitInitializationMode()
        fmu.setReal(vector("F", 16), list(F))
        outputs = vector("q", 6) + vector("w1", 5) + vector("w2", 5) + vector("w1d", 5) + vector("w2d", 5)
        rows = []
        for k in range(SAMPLES):
            fmu.doStep(currentCommunicationPoint=k * T, communicationStepSize=T)
            rows.append(fmu.getReal(outputs))
        fmu.terminate()
    finally:
        fmu.freeInstance()
    rows = np.array(rows)
    return {"q": rows[:, :6], "w": rows[:, 6:16], "wd": rows[:, 16:]}


def _errors(got, expected) -> dict[str, float]:
    return {key: float(np.abs(got[key] - expected[key]).max()) for key in BOUNDS}


@pytest.mark.parametrize("load", LOADS)
def test_at_its_defaults_the_fmu_meets_the_accuracy_bounds(built_fmus, tmp_path, reference, load):
    errors = _errors(_run_fmu(built_fmus["plant"], tmp_path, LOADS[load]), reference[load])
    assert all(errors[key] < BOUNDS[key] for key in BOUNDS), errors


@pytest.mark.parametrize("load", LOADS)
def test_a_tolerance_given_at_setup_is_honoured(built_fmus, tmp_path, reference, load):
    """With one fixed step per sample (h_max = T) the FMU misses the rates by about 1e-3 m/s;
    a tight tolerance makes the step-size control take shorter steps, which meet the bounds;
    a loose one accepts the whole sample as one step, the fixed-step result itself."""
    one_step = {"h_max": T}
    fixed = _run_fmu(built_fmus["plant"], tmp_path / "fixed", LOADS[load], None, one_step)
    loose = _run_fmu(built_fmus["plant"], tmp_path / "loose", LOADS[load], 1e-2, one_step)
    tight = _run_fmu(built_fmus["plant"], tmp_path / "tight", LOADS[load], 1e-10, one_step)
    assert _errors(fixed, reference[load])["wd"] > BOUNDS["wd"]
    assert all(np.array_equal(loose[key], fixed[key]) for key in BOUNDS)
    errors = _errors(tight, reference[load])
    assert all(errors[key] < BOUNDS[key] for key in BOUNDS), errors


def test_a_bad_tolerance_fails_initialisation(built_fmus, tmp_path, fmu_messages):
    with pytest.raises(FMICallException) as failure:
        _run_fmu(built_fmus["plant"], tmp_path, LOADS["free"], tolerance=-1e-6)
    assert failure.value.status == 3 and failure.value.function == "fmi2ExitInitializationMode"
    assert "tolerance = -1e-06: must be a finite number > 0" in fmu_messages()
