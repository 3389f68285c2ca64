"""The misuse corpus: every fmi2 function in every state the plant FMU can reach, unknown and
wrongly typed value references, fixed parameters after initialization, an invalid parameter,
NaN inputs, communication points that are not the FMU's time, and repeated instantiation.
The cases run one after another in a few C host processes (tests/interop/fmi2_host.c; one
for each state of the matrix, one for the other cases), as a host that instantiates many
times runs them: none may end in a signal, each call gets the status FMI 2.0 gives it, and
fmi2Terminate and fmi2FreeInstance are safe after it, whatever happened."""
import itertools
import math

import pytest

pytestmark = pytest.mark.slow  # FMU processes of other hosts, many of them

T = 1e-3
START = ["instantiate", "setup:0", "enter"]
#: the calls that bring a new instance into each state
STATES = {
    "instantiated": ["instantiate"],
    "initializationMode": START,
    "stepComplete": [*START, "exit"],
    "stepFailed": [*START, "exit", "setreal:{F1}:1e200", "step:0:0.001"],  # the step blows up: fmi2Discard
    "terminated": [*START, "exit", "terminate"],
    "error": [*START, "exit", "step:5:0.001"],  # a communication point that is not the FMU's time
}
LIVE = set(STATES)
READABLE = {"initializationMode", "stepComplete", "stepFailed", "terminated", "error"}
WRITABLE = {"instantiated", "initializationMode", "stepComplete"}
STATUS_STATES = {"stepComplete", "stepFailed", "terminated"}
#: call -> (states where FMI 2.0 allows it, its status there); elsewhere fmi2Error
CALLS = {
    "platform": (LIVE, "default"),  # fmi2GetTypesPlatform and fmi2GetVersion: what they return
    "version": (LIVE, "2.0"),
    "setup:0": ({"instantiated"}, "OK"),
    "enter": ({"instantiated"}, "OK"),
    "exit": ({"initializationMode"}, "OK"),
    "terminate": ({"stepComplete", "stepFailed", "error"}, "OK"),
    "reset": (LIVE, "OK"),
    "debug:1": (LIVE, "OK"),
    "step:0:0.001": ({"stepComplete"}, "OK"),
    "getreal:{q1}": (READABLE, "OK"),
    "getinteger:{rigid}": (READABLE, "OK"),
    "getboolean": (READABLE, "OK"),
    "getstring": (READABLE, "OK"),
    "setreal:{F1}:1": (WRITABLE, "OK"),
    "setinteger:{rigid}:0": ({"instantiated", "initializationMode"}, "OK"),  # fixed parameter
    "setboolean": (WRITABLE, "OK"),
    "setstring": (WRITABLE, "OK"),
    "status": (STATUS_STATES, "Discard"),  # nothing is ever pending
    "realstatus": (STATUS_STATES, "OK"),  # fmi2LastSuccessfulTime
    "integerstatus": (STATUS_STATES, "Discard"),
    "booleanstatus": (STATUS_STATES, "OK"),  # fmi2Terminated
    "stringstatus": (STATUS_STATES, "Discard"),
    **{call: (set(), "") for call in ("getstate", "setstate", "freestate", "serializedsize", "serialize",
                                      "deserialize", "directional", "inputderivatives", "outputderivatives",
                                      "cancel")},  # capabilities the FMU does not declare
}


def spelled(call: str, plant) -> str:
    return call.format(F1=plant.vr["F[1]"], q1=plant.vr["q[1]"], rigid=plant.vr["rigid"], m0=plant.vr["m0"])


#: the cases beside the matrix, by name: their calls (each followed by terminate and free)
CASES: dict[str, list[str]] = {}


def case(name: str, calls: list[str]) -> str:
    """Register a case of the shared host process (see `other_cases`); -> its name."""
    CASES[name] = calls
    return name


def checked(runs, plant, name: str, calls: list[str]):
    """The case `name` of `runs` (its calls spelled): it ran to its end (terminate, free) and
    its process ended by itself. -> (its HostRun, the calls as spelled)."""
    done, calls = runs[name], [spelled(call, plant) for call in calls]
    assert done.returncode == 0, done.log  # a signal is a negative return code
    assert done.statuses[-1] == ("free", "done") and len(done.statuses) == len(calls) + 2, done.log
    return done, calls


def run_cases(plant, c_host, cases: dict[str, list[str]]):
    """{name: HostRun} of `cases` (name: calls, followed by terminate and free) in one process."""
    return plant.run_cases(c_host, {name: [*(spelled(call, plant) for call in calls), "terminate", "free"]
                                    for name, calls in cases.items()})


@pytest.fixture(scope="module")
def matrix(extracted, c_host):
    """{state/call: HostRun}: every call in every state, one C host process for each state."""
    plant = extracted["plant"]
    return {name: run for state in STATES
            for name, run in run_cases(plant, c_host, {f"{state}/{call}": [*STATES[state], call] for call in CALLS}).items()}


@pytest.fixture(scope="module")
def other_cases(extracted, c_host):
    """{name: HostRun} of every case in CASES, in one C host process."""
    return run_cases(extracted["plant"], c_host, CASES)


@pytest.mark.parametrize("state", STATES)
@pytest.mark.parametrize("call", CALLS)
def test_every_call_in_every_state(state, call, extracted, matrix):
    plant = extracted["plant"]
    done, calls = checked(matrix, plant, f"{state}/{call}", [*STATES[state], call])
    reached = [status for _, status in done.statuses[:len(STATES[state])]]
    expected = ["instance"] + ["OK"] * (len(reached) - 1)
    expected[-1] = {"stepFailed": "Discard", "error": "Error"}.get(state, expected[-1])
    assert reached == expected, done.log
    allowed, status = CALLS[call]
    expected = status if state in allowed else "Error"
    assert done.statuses[len(STATES[state])] == (calls[-1], expected), done.log
    if expected == "Error":
        reasons = ("not allowed in state", "not supported", "cannot be set in state stepComplete")
        assert any(reason in done.log for reason in reasons), done.log


RESET = case("reset", [*STATES["error"], "reset", "setup:0", "enter", "exit", f"run:3:0:{T}:{{q1}}"])


def test_after_an_error_reset_gives_a_working_instance(extracted, other_cases):
    plant = extracted["plant"]
    done, _ = checked(other_cases, plant, RESET, CASES[RESET])
    assert [s for _, s in done.statuses[4:9]] == ["Error", "OK", "OK", "OK", "OK"] and len(done.rows) == 3


REFERENCES = [
    ("getreal:99999", "value reference 99999 is not a Real variable"),
    ("getreal:{rigid}", "value reference {rigid} (rigid) is not a Real variable"),
    ("getinteger:{q1}", "value reference {q1} (q[1]) is not an Integer variable"),
    ("setreal:99999:1", "value reference 99999 is not a Real variable"),
    ("getboolean:0", "value reference 0 (m0) is not a Boolean variable"),
    ("getstring:99999", "value reference 99999 is not a String variable"),
    ("setreal:{q1}:1", "value reference {q1} (q[1]) cannot be set in state initializationMode"),
]
for _call, _ in REFERENCES:
    case(f"reference/{_call}", [*START, _call, "getreal:{q1}"])


@pytest.mark.parametrize("call, named", REFERENCES)
def test_unknown_or_wrongly_typed_references_are_errors_naming_them(call, named, extracted, other_cases):
    plant = extracted["plant"]
    done, calls = checked(other_cases, plant, f"reference/{call}", CASES[f"reference/{call}"])
    assert done.status(calls[-2]) == "Error" and spelled(named, plant) in done.log, done.log
    assert done.status(calls[-1]) == "OK"  # the getters still answer in the error state


FIXED = case("fixed", [*START, "exit", "setreal:{m0}:50", "getreal:{m0}"])


def test_a_fixed_parameter_set_after_initialization_is_an_error(extracted, other_cases):
    plant = extracted["plant"]
    done, calls = checked(other_cases, plant, FIXED, CASES[FIXED])
    assert done.status(calls[-2]) == "Error"
    assert "(m0) cannot be set in state stepComplete (only inputs and tunable parameters can)" in done.log
    assert done.values == [["40"]]  # unchanged


INVALID = case("invalid", [*START, "setreal:{m0}:-1", "exit", "step:0:0.001"])


def test_an_invalid_parameter_fails_exit_initialization_mode(extracted, other_cases):
    plant = extracted["plant"]
    done, calls = checked(other_cases, plant, INVALID, CASES[INVALID])
    assert [s for _, s in done.statuses[3:6]] == ["OK", "Error", "Error"]
    assert "fmi2ExitInitializationMode: ModelParameterError: robot parameter m0 = -1.0: must be" in done.log
    assert "fmi2DoStep: not allowed in state error" in done.log


NAN = case("nan", [*START, "exit", "setreal:{F1}:nan", "step:0:0.001", "getreal:{q1}"])


def test_a_nan_input_fails_the_step_and_is_never_an_output(extracted, other_cases):
    plant = extracted["plant"]
    done, calls = checked(other_cases, plant, NAN, CASES[NAN])
    assert done.status(calls[-2]) == "Discard" and "the input F is not finite" in done.log
    assert math.isfinite(float(done.values[0][0]))


TIMES = [
    (["step:0:0.001", "step:5:0.001"], "Error"),  # a jump ahead
    (["step:0:0.001", "step:0:0.001"], "Error"),  # the same point again
    (["step:0:0.001", "step:0.0009:0.001"], "Error"),  # back by a tenth of the step
    (["step:0:0.001", "step:0.001000000001:0.001"], "OK"),  # within 1e-6 of the step
    (["step:0:0"], "Error"), (["step:0:-0.001"], "Error"), (["step:0:nan"], "Error"), (["step:nan:0.001"], "Error"),
    # t0 + k T, a running sum and integer nanoseconds: rounding apart, the FMU's time
    ([f"step:{k * 0.1}:0.1" for k in range(10)] + ["step:1.0:0.1"], "OK"),
    ([f"step:{x}:0.1" for x in (0.0, 0.1, 0.2, 0.30000000000000004, 0.4, 0.5, 0.6, 0.7, 0.7999999999999999,
                                 0.8999999999999999, 0.9999999999999999)], "OK"),
    ([f"step:{n / 1e9}:{(m - n) / 1e9}" for n, m in itertools.pairwise((0, 333333, 666667, 1000000, 1333333))], "OK"),
]
for _steps, _ in TIMES:
    case(f"time/{','.join(_steps)}", [*START, "exit", *_steps])


@pytest.mark.parametrize("steps, status", TIMES)
def test_a_communication_point_must_be_the_fmus_time(steps, status, extracted, other_cases):
    plant = extracted["plant"]
    done, calls = checked(other_cases, plant, f"time/{','.join(steps)}", CASES[f"time/{','.join(steps)}"])
    assert [s for _, s in done.statuses[4:4 + len(steps)]] == ["OK"] * (len(steps) - 1) + [status], done.log
    if status == "Error" and "nan" not in steps[-1] and ":0:0" not in steps[-1] and "-" not in steps[-1]:
        assert "is not the FMU's time" in done.log


def test_a_hundred_instantiate_free_cycles_in_one_process(extracted, c_host):
    plant = extracted["plant"]
    cycle = ["instantiate", "setup:0", "enter", "exit", "step:0:0.001", "terminate", "free"]
    done = plant.run(c_host, *cycle * 50, *["instantiate", "free"] * 50)
    assert done.returncode == 0, done.log
    assert [s for _, s in done.statuses] == (["instance", "OK", "OK", "OK", "OK", "OK", "done"] * 50
                                              + ["instance", "done"] * 50)


def test_instantiate_refuses_a_wrong_guid_or_folder(extracted, c_host, tmp_path):
    plant = extracted["plant"]
    done = plant.run(c_host, "instantiate", "free", guid="{not-this-fmu}")
    assert done.returncode == 0 and done.statuses[0] == ("instantiate", "null")
    assert "GUID {not-this-fmu} is not this FMU's" in done.log
    done = plant.run(c_host, "instantiate", "free", resources=tmp_path.as_uri())
    assert done.returncode == 0 and done.statuses[0] == ("instantiate", "null")
    assert f"cannot read {tmp_path}/fsr_fmi2.txt" in done.log


BLOWN_UP = case("blown_up", STATES["stepFailed"])


def test_a_step_that_blows_up_is_logged_in_the_slaves_category(extracted, other_cases):
    """The plant logs a state that stopped being finite in its own FMI log category, which hosts
    (the master's divergence detection) read: the binary passes the slave's categories through."""
    plant = extracted["plant"]
    done, calls = checked(other_cases, plant, BLOWN_UP, CASES[BLOWN_UP])
    assert done.status(calls[-1]) == "Discard"
    assert "[i0] 3 divergence: i0: the step from t = 0 s" in done.log, done.log
