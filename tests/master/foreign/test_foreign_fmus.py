"""The foreign-style test FMUs give their known answers through FMPy, as a user loads them:
fmpy.simulate_fmu, and FMPy's FMU1Slave/FMU2Slave/FMU3Slave where a call is to be made by hand
(misuse, logging, the state machine)."""
from __future__ import annotations

import zipfile
from ctypes import c_char_p, c_double, c_int, c_uint
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi1 import (FMICallException, FMU1Slave, fmi1CallbackAllocateMemoryTYPE, fmi1CallbackFreeMemoryTYPE,
                       fmi1CallbackFunctions, fmi1CallbackLoggerTYPE)
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy.fmi3 import FMU3Slave

from tests.master.foreign.builders import C2_FMUS, F3_FMUS, PY3_SCRIPTS, STAIR_FMUS

NAMES = {"Fmi1Integrator", *(f.name for f in C2_FMUS), *F3_FMUS, *PY3_SCRIPTS, *STAIR_FMUS}
ERROR = 3

# FMPy 0.3.32's FMU1Slave declares these FMI 1.0 functions as returning a string (c_char_p), not a
# status: a status other than fmiOK is then read as a pointer (fmiError = 3 -> segmentation fault)
# and never raised. The tests give them the int restype they have in C.
FMI1_STATUS_FUNCTIONS = ("fmi1InitializeSlave", "fmi1DoStep", "fmi1CancelStep", "fmi1GetStatus",
                         "fmi1GetRealStatus", "fmi1GetIntegerStatus", "fmi1GetBooleanStatus",
                         "fmi1GetStringStatus", "fmi1SetRealInputDerivatives", "fmi1GetRealOutputDerivatives")


def held(**signals: float) -> np.ndarray:
    """Inputs held at constant values from t = 0, as FMPy's simulate_fmu takes them."""
    names = list(signals)
    return np.array([(0.0, *signals.values())], dtype=[("time", float)] + [(n, float) for n in names])


def simulate(path: Path, stop: float, step: float, start: float = 0.0, **kwargs):
    return fmpy.simulate_fmu(path, fmi_type="CoSimulation", start_time=start, stop_time=stop,
                             step_size=step, output_interval=step, **kwargs)


class Logs(list):
    """(status, category, message) of every message an FMU logs, through host callbacks."""

    def _log(self, status, category, message):
        self.append((status, (category or b"").decode(), (message or b"").decode()))

    def fmi1(self) -> fmi1CallbackFunctions:
        return self._callbacks(fmi1CallbackFunctions, fmi1CallbackLoggerTYPE, fmi1CallbackAllocateMemoryTYPE,
                               fmi1CallbackFreeMemoryTYPE)

    def fmi2(self) -> fmi2CallbackFunctions:
        return self._callbacks(fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2CallbackAllocateMemoryTYPE,
                               fmi2CallbackFreeMemoryTYPE)

    def _callbacks(self, structure, logger_type, allocate_type, free_type):
        """An FMI 1.0 or 2.0 callback structure (their loggers take the instance or environment,
        the instance name, status, category, message), kept alive with this list."""
        self._logger = logger_type(lambda _first, _name, status, category, message:
                                   self._log(status, category, message))
        callbacks = structure()
        callbacks.logger = self._logger
        callbacks.allocateMemory = allocate_type(calloc)
        callbacks.freeMemory = free_type(free)
        self._callbacks_kept = callbacks
        return callbacks

    def fmi3(self, env, status, category, message):
        self._log(status, category, message)

    def errors(self) -> list[str]:
        return [message for status, category, message in self if status == ERROR]

    def assert_error(self, *words: str) -> None:
        """The last message is an error of category logStatusError that names every word."""
        assert self, "no message logged"
        status, category, message = self[-1]
        assert (status, category) == (ERROR, "logStatusError"), self[-1]
        for word in words:
            assert word in message, (word, message)


def slave(kind, path: Path, folder: Path, guid: str | None = None, name: str = "instance"):
    """An FMPy slave of the FMU at `path`, unpacked into `folder`, not instantiated."""
    md = read_model_description(path)
    slave = kind(guid=guid or md.guid, unzipDirectory=extract(path, folder),
                 modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    if kind is FMU1Slave:
        for function in FMI1_STATUS_FUNCTIONS:
            slave._functions[function].restype = c_int
    return slave


def refs(path: Path) -> dict[str, int]:
    return {v.name: v.valueReference for v in read_model_description(path).modelVariables}


@pytest.fixture(scope="module")
def fmus(foreign_fmu_dir) -> dict[str, Path]:
    return {name: foreign_fmu_dir / f"{name}.fmu" for name in NAMES}


# ---- the builder -----------------------------------------------------------------------------

def test_every_fmu_is_built_valid_with_its_library_where_fmpy_looks(fmus):
    for name, path in fmus.items():
        md = read_model_description(path, validate=True, validate_model_structure=True)
        version = md.fmiVersion
        platform = fmpy.platform_tuple if version == "3.0" else fmpy.platform
        with zipfile.ZipFile(path) as archive:
            library = archive.read(f"binaries/{platform}/{md.coSimulation.modelIdentifier}.so")
        assert library[:4] == b"\x7fELF", name
        assert md.coSimulation.modelIdentifier == name
        if version == "1.0":  # FMPy 0.3.32 does not read FMI 1.0 Capabilities (False whatever they say)
            xml = zipfile.Path(path, "modelDescription.xml").read_bytes()
            assert b'canHandleVariableCommunicationStepSize="true"' in xml
        else:
            assert md.coSimulation.canHandleVariableCommunicationStepSize, name
        assert version == ("1.0" if name.startswith("Fmi1") else "2.0" if name.startswith("C2") else "3.0"), name
        reals = [v for v in md.modelVariables if v.type in ("Real", "Float64")]
        assert all(v.start is not None for v in reals if v.causality in ("input", "parameter")), name


def test_a_rebuild_gives_the_same_guids(fmus, tmp_path):
    from tests.master.foreign.builders import build_foreign_fmus
    again = build_foreign_fmus(tmp_path / "again")
    assert set(again) == NAMES
    for name in NAMES - set(PY3_SCRIPTS):  # pythonfmu3 draws a new instantiationToken each build
        assert read_model_description(again[name]).guid == read_model_description(fmus[name]).guid, name
    assert len({read_model_description(p).guid for p in fmus.values()}) == len(NAMES)


def test_declared_dependencies(fmus):
    def dependencies(name, output):
        md = read_model_description(fmus[name])
        unknown, = [u for u in md.outputs if u.variable.name == output]
        return None if unknown.dependencies is None else [v.name for v in unknown.dependencies]
    assert dependencies("C2Gain", "y") == ["u"]
    assert dependencies("C2GainNoDeps", "y") is None  # FMI 2.0: on every input
    assert dependencies("C2Integrator", "x") == []
    assert dependencies("C2Ramp", "y") == []
    assert dependencies("Py3Gain", "y") == ["u"]
    assert dependencies("Py3Integrator", "x") is None  # pythonfmu3's own: on every input


# ---- Fmi1Integrator --------------------------------------------------------------------------

def test_fmi1_integrator_integrates_a_held_input_exactly(fmus):
    result = simulate(fmus["Fmi1Integrator"], stop=1.0, step=0.1, input=held(u=3.0),
                      start_values={"k": 2.0, "x0": 1.0})
    assert len(result) == 11
    np.testing.assert_allclose(result["x"], 1.0 + 6.0 * result["time"], rtol=0, atol=1e-12)
    assert list(result["steps"]) == list(range(11))


def test_fmi1_integrator_functions_and_variable_steps(fmus, tmp_path):
    fmu = slave(FMU1Slave, fmus["Fmi1Integrator"], tmp_path)
    assert fmu.getTypesPlatform() == "standard32" and fmu.getVersion() == "1.0"
    logs = Logs()
    fmu.instantiate(functions=logs.fmi1())
    fmu.setReal([0, 2, 3], [0.5, 4.0, -1.0])
    fmu.initialize(tStart=2.0, stopTime=3.0)
    t, x = 2.0, -1.0
    for h in (0.1, 0.25, 0.05, 0.6):
        fmu.doStep(t, h)
        t, x = t + h, x + 4.0 * 0.5 * h
        assert fmu.getReal([1])[0] == pytest.approx(x, abs=1e-12)
    assert fmu.getInteger([4]) == [4]
    assert fmu.getRealStatus(2).value == pytest.approx(3.0, abs=1e-12)  # fmiLastSuccessfulTime
    fmu.setReal([0], [1.0])  # an input, after initialisation: fine
    assert logs == []
    fmu.terminate()
    fmu.reset()  # back to the start values, before initialisation
    assert fmu.getReal([0, 2, 3]) == [0.0, 1.0, 0.0]
    fmu.freeInstance()


def test_fmi1_integrator_refuses_misuse_and_says_so(fmus, tmp_path):
    fmu = slave(FMU1Slave, fmus["Fmi1Integrator"], tmp_path)
    logs = Logs()
    fmu.instantiate(functions=logs.fmi1())
    with pytest.raises(FMICallException) as refused:
        fmu.doStep(0.0, 0.1)
    assert refused.value.status == ERROR
    logs.assert_error("fmiDoStep", "not allowed", "instantiated")
    fmu.initialize(tStart=0.0)
    with pytest.raises(FMICallException):
        fmu.doStep(0.5, 0.1)  # the FMU is at 0
    logs.assert_error("fmiDoStep", "0.5", "time 0")
    fmu.doStep(1e-12, 0.1)  # within 1e-9*(1+|t|) of its time
    for parameter in (2, 3):
        with pytest.raises(FMICallException):
            fmu.setReal([parameter], [5.0])
        logs.assert_error("fmiSetReal", "parameter", "after fmiInitializeSlave")
    for call, words in ((lambda: fmu.getReal([9]), ("fmiGetReal", "value reference 9")),
                        (lambda: fmu.getInteger([0]), ("fmiGetInteger", "value reference 0")),
                        (lambda: fmu.getBoolean([0]), ("fmiGetBoolean",)),
                        (lambda: fmu.setReal([1], [0.0]), ("fmiSetReal", "output")),
                        (lambda: fmu.getRealOutputDerivatives([1], [1]), ("not supported",)),
                        (lambda: fmu.cancelStep(), ("fmiCancelStep",))):
        with pytest.raises(FMICallException):
            call()
        logs.assert_error(*words)
    # FMPy's setRealInputDerivatives calls fmiInitializeSlave (0.3.32): the function itself
    set_derivatives = getattr(fmu.dll, "Fmi1Integrator_fmiSetRealInputDerivatives")
    set_derivatives.restype = c_int
    assert set_derivatives(fmu.component, (c_uint * 1)(0), 1, (c_int * 1)(1), (c_double * 1)(1.0)) == ERROR
    logs.assert_error("fmiSetRealInputDerivatives", "not supported")
    assert fmu.getReal([1, 2]) == [pytest.approx(0.0), 1.0]  # nothing refused changed anything
    fmu.terminate()
    fmu.freeInstance()


def test_fmi1_integrator_refuses_another_guid(fmus, tmp_path):
    fmu = slave(FMU1Slave, fmus["Fmi1Integrator"], tmp_path, guid="{not-this-one}")
    logs = Logs()
    fmu.instantiate(functions=logs.fmi1())  # FMPy does not check the FMI 1.0 instance
    assert fmu.component is None
    logs.assert_error("fmiInstantiateSlave", "GUID", "{not-this-one}")
    fmu.freeInstance()  # of NULL: nothing


def test_fmpy_reads_fmi1_statuses_as_strings():
    """Why the tests above patch FMU1Slave (FMPy 0.3.32): remove the patch when this fails."""
    assert FMU1Slave.fmi1DoStep.__annotations__["return"] is c_char_p


# ---- the FMI 2.0 C FMUs ----------------------------------------------------------------------

@pytest.mark.parametrize("name", ["C2Gain", "C2GainNoDeps"])
def test_c2_gains_give_k_u_plus_b(fmus, name):
    result = simulate(fmus[name], stop=0.5, step=0.1, input=held(u=3.0), start_values={"k": -1.5, "b": 0.25})
    np.testing.assert_array_equal(result["y"], np.full(6, -1.5 * 3.0 + 0.25))
    result = simulate(fmus[name], stop=0.2, step=0.1, input=held(u=3.0))  # the start values: k 2, b 0
    np.testing.assert_array_equal(result["y"], np.full(3, 6.0))


def test_c2_gain_is_direct_feedthrough_at_every_call(fmus, tmp_path):
    fmu = slave(FMU2Slave, fmus["C2Gain"], tmp_path)
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.setReal([2, 3], [3.0, 1.0])
    fmu.enterInitializationMode()
    fmu.setReal([0], [2.0])
    assert fmu.getReal([1]) == [7.0]  # in initialization mode already
    fmu.exitInitializationMode()
    for u in (0.0, -4.0, 1e3, 0.125):
        fmu.setReal([0], [u])
        assert fmu.getReal([1]) == [3.0 * u + 1.0]  # no step needed
    fmu.doStep(0.0, 0.1)
    assert fmu.getReal([0, 1, 2, 3]) == [0.125, 1.375, 3.0, 1.0]
    fmu.terminate()
    fmu.freeInstance()


def test_two_c2_gains_in_one_process_keep_their_own_symbols(fmus, tmp_path):
    gain = slave(FMU2Slave, fmus["C2Gain"], tmp_path / "a", name="a")
    other = slave(FMU2Slave, fmus["C2GainNoDeps"], tmp_path / "b", name="b")
    for fmu, k in ((gain, 2.0), (other, 5.0)):
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.setReal([2, 0], [k, 1.0])
        fmu.exitInitializationMode()
    assert gain.getReal([1]) == [2.0] and other.getReal([1]) == [5.0]
    for fmu in (gain, other):
        fmu.terminate()
        fmu.freeInstance()


def test_c2_state_machine_refuses_each_call_out_of_place(fmus, tmp_path):
    fmu = slave(FMU2Slave, fmus["C2Gain"], tmp_path)
    logs = Logs()
    fmu.instantiate(callbacks=logs.fmi2())

    def refused(call, *words):
        with pytest.raises(FMICallException) as caught:
            call()
        assert caught.value.status == ERROR
        logs.assert_error(*words)

    refused(lambda: fmu.getReal([1]), "fmi2GetReal", "not allowed in state instantiated")
    refused(lambda: fmu.doStep(0.0, 0.1), "fmi2DoStep", "instantiated")
    refused(lambda: fmu.exitInitializationMode(), "fmi2ExitInitializationMode", "instantiated")
    refused(lambda: fmu.terminate(), "fmi2Terminate", "instantiated")
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    refused(lambda: fmu.setupExperiment(startTime=0.0), "fmi2SetupExperiment", "initializationMode")
    refused(lambda: fmu.enterInitializationMode(), "fmi2EnterInitializationMode", "initializationMode")
    refused(lambda: fmu.doStep(0.0, 0.1), "fmi2DoStep", "initializationMode")
    fmu.setReal([2], [4.0])  # a fixed parameter, in initialization mode: fine
    fmu.exitInitializationMode()
    refused(lambda: fmu.setReal([2], [9.0]), "fmi2SetReal", "k (value reference 2)", "fixed parameter",
            "after initialization")
    refused(lambda: fmu.setReal([0, 3], [1.0, 9.0]), "fmi2SetReal", "b (value reference 3)", "fixed parameter")
    refused(lambda: fmu.setReal([1], [9.0]), "fmi2SetReal", "y", "output")
    refused(lambda: fmu.getReal([4]), "fmi2GetReal", "no Real variable with value reference 4")
    refused(lambda: fmu.getInteger([0]), "fmi2GetInteger", "no Integer variable")
    refused(lambda: fmu.setBoolean([0], [True]), "fmi2SetBoolean", "no Boolean variable")
    refused(lambda: fmu.doStep(0.3, 0.1), "fmi2DoStep", "communication point 0.3", "time 0")
    refused(lambda: fmu.doStep(0.0, -0.1), "fmi2DoStep", "refused")
    refused(lambda: fmu.getFMUstate(), "fmi2GetFMUstate", "not supported")
    refused(lambda: fmu.cancelStep(), "fmi2CancelStep")
    refused(lambda: fmu.setDebugLogging(True, ["noSuchCategory"]), "fmi2SetDebugLogging", "noSuchCategory")
    assert fmu.getReal([0, 2, 3]) == [0.0, 4.0, 0.0]  # no refused call changed a value
    fmu.setReal([0], [1.0])
    fmu.doStep(0.0, 0.1)
    fmu.doStep(0.1 + 1e-12, 0.1)  # within 1e-9*(1+|t|) of its time
    assert fmu.getRealStatus(2) == pytest.approx(0.2)  # fmi2LastSuccessfulTime
    assert fmu.getReal([1]) == [4.0]
    fmu.terminate()
    refused(lambda: fmu.doStep(0.2, 0.1), "fmi2DoStep", "terminated")
    refused(lambda: fmu.setReal([0], [1.0]), "fmi2SetReal", "terminated")
    assert fmu.getReal([1]) == [4.0]  # readable when terminated
    fmu.reset()
    fmu.setReal([2], [7.0])  # instantiated again: parameters settable, start values back
    refused(lambda: fmu.getReal([1]), "fmi2GetReal", "instantiated")
    assert all(status == ERROR and category == "logStatusError" for status, category, _ in logs)
    fmu.freeInstance()


def test_c_fmus_refuse_a_null_instance_without_crashing(fmus, tmp_path):
    two = slave(FMU2Slave, fmus["C2Integrator"], tmp_path / "two")
    for function, arguments in (("fmi2DoStep", (c_double(0.0), c_double(0.1), 1)),
                                ("fmi2GetReal", ((c_uint * 1)(0), 1, (c_double * 1)())),
                                ("fmi2SetupExperiment", (0, c_double(0.0), c_double(0.0), 0, c_double(0.0))),
                                ("fmi2Terminate", ()), ("fmi2Reset", ()), ("fmi2GetFMUstate", (None,))):
        assert getattr(two.dll, function)(None, *arguments) == ERROR, function
    two.dll.fmi2FreeInstance(None)
    one = slave(FMU1Slave, fmus["Fmi1Integrator"], tmp_path / "one")
    for function, arguments in (("fmiDoStep", (c_double(0.0), c_double(0.1), 1)),
                                ("fmiInitializeSlave", (c_double(0.0), 0, c_double(0.0))),
                                ("fmiGetInteger", ((c_uint * 1)(4), 1, (c_int * 1)())),
                                ("fmiSetDebugLogging", (1,)), ("fmiCancelStep", ())):
        assert getattr(one.dll, f"Fmi1Integrator_{function}")(None, *arguments) == ERROR, function
    one.dll.Fmi1Integrator_fmiFreeSlaveInstance(None)


def test_c2_gain_refuses_another_guid(fmus, tmp_path):
    fmu = slave(FMU2Slave, fmus["C2Gain"], tmp_path, guid="{not-this-one}")
    logs = Logs()
    with pytest.raises(Exception, match="Failed to instantiate"):
        fmu.instantiate(callbacks=logs.fmi2())
    logs.assert_error("fmi2Instantiate", "GUID '{not-this-one}'", "C2Gain")


def test_c2_integrator_integrates_a_held_input_exactly(fmus):
    result = simulate(fmus["C2Integrator"], stop=1.0, step=0.1, input=held(u=3.0),
                      start_values={"k": 2.0, "x0": 1.0})
    assert len(result) == 11
    np.testing.assert_allclose(result["x"], 1.0 + 6.0 * result["time"], rtol=0, atol=1e-12)


def test_c2_integrator_takes_a_tunable_k_and_variable_steps(fmus, tmp_path):
    fmu = slave(FMU2Slave, fmus["C2Integrator"], tmp_path)
    logs = Logs()
    fmu.instantiate(callbacks=logs.fmi2())
    fmu.setupExperiment(startTime=10.0)
    fmu.enterInitializationMode()
    fmu.setReal([3, 0], [2.0, 1.0])
    assert fmu.getReal([1]) == [2.0]  # x = x0 in initialization mode
    fmu.exitInitializationMode()
    t, x = 10.0, 2.0
    for h, k in ((0.1, 1.0), (0.25, 1.0), (0.05, -3.0), (0.6, 0.5)):
        fmu.setReal([2], [k])  # tunable: fine after initialisation
        fmu.doStep(t, h)
        t, x = t + h, x + k * 1.0 * h
        assert fmu.getReal([1])[0] == pytest.approx(x, abs=1e-12)
    with pytest.raises(FMICallException):
        fmu.setReal([3], [0.0])
    logs.assert_error("fmi2SetReal", "x0", "fixed parameter")
    fmu.setDebugLogging(True, ["logCalls"])
    fmu.doStep(t, 0.5)
    assert logs[-1] == (0, "logCalls", "fmi2DoStep: stepped from 11 to 11.5")  # with debug logging on
    fmu.terminate()
    fmu.freeInstance()


def test_c2_ramp_follows_its_own_time_from_the_start_time(fmus):
    result = simulate(fmus["C2Ramp"], start=1.0, stop=2.0, step=0.25, start_values={"a": 1.0, "b": 2.0})
    np.testing.assert_allclose(result["time"], [1.0, 1.25, 1.5, 1.75, 2.0])
    np.testing.assert_allclose(result["y"], 1.0 + 2.0 * result["time"], rtol=0, atol=1e-12)
    result = simulate(fmus["C2Ramp"], stop=0.5, step=0.1)  # the start values: a 0, b 1
    np.testing.assert_allclose(result["y"], result["time"], rtol=0, atol=1e-12)


def test_c2_ramp_refuses_a_step_from_elsewhere(fmus, tmp_path):
    fmu = slave(FMU2Slave, fmus["C2Ramp"], tmp_path)
    logs = Logs()
    fmu.instantiate(callbacks=logs.fmi2())
    fmu.setupExperiment(startTime=5.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    assert fmu.getReal([0]) == [5.0]
    with pytest.raises(FMICallException):
        fmu.doStep(0.0, 1.0)
    logs.assert_error("fmi2DoStep", "communication point 0", "time 5")
    fmu.doStep(5.0, 1.0)
    assert fmu.getReal([0]) == [6.0]
    fmu.terminate()
    fmu.freeInstance()


# ---- the pythonfmu3 FMUs ---------------------------------------------------------------------

def test_py3_gain_gives_k_u_plus_b_plus_n_and_negates(fmus):
    for negate, sign in ((False, 1.0), (True, -1.0)):
        result = simulate(fmus["Py3Gain"], stop=0.3, step=0.1, input=held(u=2.0),
                          start_values={"k": 3.0, "b": 1.0, "n": 2, "negate": negate})
        np.testing.assert_array_equal(result["y"], np.full(4, sign * (3.0 * 2.0 + 1.0 + 2)))
    result = simulate(fmus["Py3Gain"], stop=0.1, step=0.1, input=held(u=2.0))  # k 2, b 0, n 0
    np.testing.assert_array_equal(result["y"], [4.0, 4.0])


def test_py3_gain_is_direct_feedthrough_and_refuses_a_step_from_elsewhere(fmus, tmp_path):
    path = fmus["Py3Gain"]
    vr = refs(path)
    fmu = slave(FMU3Slave, path, tmp_path)
    logs = Logs()
    fmu.instantiate(logMessage=logs.fmi3)
    fmu.enterInitializationMode(startTime=1.0)
    fmu.setFloat64([vr["k"], vr["b"]], [0.5, -1.0])
    fmu.setInt32([vr["n"]], [3])
    fmu.exitInitializationMode()
    for u in (0.0, 4.0, -2.0):
        fmu.setFloat64([vr["u"]], [u])
        assert fmu.getFloat64([vr["y"]]) == [0.5 * u - 1.0 + 3]
    # pythonfmu3 0.3.4 does not pass enterInitializationMode's startTime on: the first
    # communication point is the start
    fmu.doStep(1.0, 0.1)
    with pytest.raises(FMICallException) as refused:
        fmu.doStep(0.5, 0.1)  # the FMU is at 1.1
    assert refused.value.status == ERROR
    logs.assert_error("doStep", "communication point 0.5", "time 1.1")
    fmu.doStep(1.1, 0.1)
    assert fmu.getFloat64([vr["time"]]) == [pytest.approx(1.2)]
    fmu.terminate()
    fmu.freeInstance()


def test_py3_integrator_integrates_a_held_input_exactly(fmus):
    result = simulate(fmus["Py3Integrator"], stop=1.0, step=0.1, input=held(u=3.0),
                      start_values={"k": 2.0, "x0": 1.0})
    assert len(result) == 11
    np.testing.assert_allclose(result["x"], 1.0 + 6.0 * result["time"], rtol=0, atol=1e-12)
    assert list(result["steps"]) == list(range(11))


def test_a_pythonfmu_and_a_pythonfmu3_fmu_run_in_one_process(fmus, fmu_dir, tmp_path):
    """pythonfmu's FMI 2.0 MtGain (y = k*u in doStep) beside Py3Gain, interleaved, twice (the
    second time after both libraries were unloaded)."""
    mt = refs(fmu_dir / "MtGain.fmu")
    py3 = refs(fmus["Py3Gain"])
    for round_ in range(2):
        two = slave(FMU2Slave, fmu_dir / "MtGain.fmu", tmp_path / f"two{round_}")
        three = slave(FMU3Slave, fmus["Py3Gain"], tmp_path / f"three{round_}")
        two.instantiate()
        three.instantiate()
        two.setupExperiment(startTime=0.0)
        two.enterInitializationMode()
        three.enterInitializationMode(startTime=0.0)
        two.setReal([mt["k"]], [3.0])
        three.setFloat64([py3["k"]], [5.0])
        two.exitInitializationMode()
        three.exitInitializationMode()
        for step in range(3):
            two.setReal([mt["u"]], [step + 1.0])
            three.setFloat64([py3["u"]], [step + 1.0])
            two.doStep(0.1 * step, 0.1)
            three.doStep(0.1 * step, 0.1)
            assert two.getReal([mt["y"]]) == [3.0 * (step + 1)]
            assert three.getFloat64([py3["y"]]) == [5.0 * (step + 1)]
        for fmu in (two, three):
            fmu.terminate()
            fmu.freeInstance()


# ---- the refusal FMUs ------------------------------------------------------------------------

def test_f3_array_declares_a_dimension(fmus):
    md = read_model_description(fmus["F3Array"], validate=True)
    assert md.fmiVersion == "3.0" and md.coSimulation is not None
    v, = [v for v in md.modelVariables if v.name == "v"]
    assert (v.type, v.causality) == ("Float64", "output")
    assert [d.start for d in v.dimensions] == [3]
    u, = [v for v in md.modelVariables if v.name == "u"]
    assert (u.type, u.causality, u.dimensions) == ("Float64", "input", [])


def test_f3_clock_declares_an_input_clock(fmus):
    md = read_model_description(fmus["F3Clock"], validate=True)
    assert md.fmiVersion == "3.0" and md.coSimulation.hasEventMode
    tick, = [v for v in md.modelVariables if v.name == "tick"]
    assert (tick.type, tick.causality, tick.intervalVariability) == ("Clock", "input", "triggered")
    assert {v.name: v.type for v in md.modelVariables} == {"time": "Float64", "u": "Float64", "y": "Float64",
                                                           "tick": "Clock"}
