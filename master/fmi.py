"""The FMI calls of one co-simulation instance, for FMI 1.0, 2.0 and 3.0, on FMPy's classes.

The engine speaks one protocol (`Binary`) whatever the FMU's version; each class maps it to
its standard's call sequence:

=====================  ======================  ========================  =======================
protocol               FMI 1.0                 FMI 2.0                   FMI 3.0
=====================  ======================  ========================  =======================
instantiate            fmiInstantiateSlave     fmi2Instantiate           fmi3InstantiateCoSimulation
setup(t0, t_end)       (kept for initialize)   fmi2SetupExperiment       (kept for enter)
enter_initialization   fmiInitializeSlave      fmi2EnterInitialization…  fmi3EnterInitialization…
exit_initialization    (nothing)               fmi2ExitInitialization…   fmi3ExitInitialization…
set / get (Exchange)   fmiSet/GetReal,         fmi2Set/GetReal,          fmi3Set/GetFloat64,
                       Integer, Boolean        Integer, Boolean          Float32, Int8 ... UInt64,
                                                                         Boolean (Enumeration: Int64)
do_step                fmiDoStep               fmi2DoStep                fmi3DoStep
terminate, free        fmiTerminateSlave, …    fmi2Terminate, …          fmi3Terminate, …
=====================  ======================  ========================  =======================

FMI 1.0 has no initialization mode: its parameters are set before fmiInitializeSlave, and the
initial exchange of the master sets inputs after it (allowed between steps in FMI 1.0).
Every failing call raises FMPy's FMICallException naming the standard's function; free never
unloads the library (see engine.Instance.free).

An FMU may end the run: do_step returns the time it reached (its last successful time) when
fmi3DoStep sets terminateSimulation (with OK, Warning or Discard), or when fmi2DoStep (fmiDoStep)
returns Discard and fmi2GetBooleanStatus(fmi2Terminated) (fmiGetBooleanStatus, asked with the same
status kind 3: FMI 1.0 declares no fmiTerminated) says true; the time is
fmi2GetRealStatus(fmi2LastSuccessfulTime) (FMI 3.0: lastSuccessfulTime), t + h where the FMU
cannot say. A Discard without it stays a failure.
"""
from __future__ import annotations

import ctypes
import logging
from abc import ABC, abstractmethod
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache, cached_property

import numpy as np
from fmpy.fmi1 import (FMICallException, FMU1Slave, fmi1CallbackFunctions, fmi1CallbackLoggerTYPE,
                       fmi1Status)
from fmpy.fmi1 import defaultCallbacks as fmi1_default_callbacks
from fmpy.fmi2 import (FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE,
                       fmi2LastSuccessfulTime, fmi2Terminated, fmi2ValueReference)
from fmpy.fmi3 import FMU3Slave, fmi3Boolean, fmi3Float64, fmi3LogMessageCallback
from fmpy.logging import addLoggerProxy

from .fmus import FmuInterface, Variable

DISCARD, ERROR = 2, 3  # statuses of FMPy's FMICallException; ERROR also for a call that failed outright
STATUS_LABELS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")
FMU_LOGGER = logging.getLogger("master.fmu")
FMU_LOGGER.addHandler(logging.NullHandler())  # run_scenario adds <out>/fmu.log
# the FMI 1.0/2.0 type of each exchanged variable type -> (the calls' type name, its C type); an
# FMI 1.0 fmiBoolean is a char, held as an int8 so that numpy sees a number
FMI2_TYPES = {"Real": ("Real", ctypes.c_double), "Integer": ("Integer", ctypes.c_int),
              "Enumeration": ("Integer", ctypes.c_int), "Boolean": ("Boolean", ctypes.c_int)}
FMI1_TYPES = {**FMI2_TYPES, "Boolean": ("Boolean", ctypes.c_int8)}
FMI3_TYPES = {"Float64": ("Float64", ctypes.c_double), "Float32": ("Float32", ctypes.c_float),
              "Boolean": ("Boolean", ctypes.c_bool), "Enumeration": ("Int64", ctypes.c_int64),
              **{f"{sign}Int{bits}": (f"{sign}Int{bits}", getattr(ctypes, f"c_{sign.lower()}int{bits}"))
                 for sign in ("", "U") for bits in (8, 16, 32, 64)}}


@dataclass(frozen=True)
class Exchange:
    """The variables (count >= 1) of one FMI type that one instance exchanges in one call: the
    calls' type name (`kind`: Real, Integer, Float32, Int64 ...), their value references, and a
    C buffer of that type with its numpy view (`values`, shape (count,)) and the pointer the
    call takes."""

    kind: str
    value_references: ctypes.Array
    count: int
    buffer: ctypes.Array
    values: np.ndarray
    pointer: object


class FmuLog:
    """The logger callbacks of every instance, of every FMI version: keeps what each FMU
    said since it was last asked, and forwards it to the ``master.fmu`` Python logger."""

    def __init__(self):
        self._pending: dict[str, list[tuple[str, str]]] = defaultdict(list)
        self._fmi3_callbacks: dict[bytes, fmi3LogMessageCallback] = {}
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self.callbacks.allocateMemory = defaultCallbacks.allocateMemory
        self.callbacks.freeMemory = defaultCallbacks.freeMemory
        addLoggerProxy(ctypes.byref(self.callbacks))  # formats the variadic message in C

    @cached_property
    def fmi1_callbacks(self) -> fmi1CallbackFunctions:
        """The FMI 1.0 callback structure (its logger is variadic too)."""
        callbacks = fmi1CallbackFunctions()
        callbacks.logger = fmi1CallbackLoggerTYPE(self._log)
        callbacks.allocateMemory = fmi1_default_callbacks.allocateMemory
        callbacks.freeMemory = fmi1_default_callbacks.freeMemory
        callbacks.stepFinished = None
        addLoggerProxy(ctypes.byref(callbacks))
        return callbacks

    def fmi3_callback(self, instance_name: str) -> fmi3LogMessageCallback:
        """An FMI 3.0 logMessage callback for one instance (FMI 3.0 passes no instance name,
        only the environment pointer, which FMPy leaves NULL); kept for the process's life."""
        name = instance_name.encode("utf-8")
        callback = fmi3LogMessageCallback(
            lambda _environment, status, category, message: self._log(None, name, status, category, message))
        self._fmi3_callbacks[name] = callback
        return callback

    def _log(self, _environment, instance: bytes, status: int, category: bytes, message: bytes) -> None:
        name = (instance or b"?").decode("utf-8", "replace")
        kind = (category or b"").decode("utf-8", "replace")
        text = " ".join((message or b"").decode("utf-8", "replace").split())
        label = STATUS_LABELS[status] if 0 <= status < len(STATUS_LABELS) else str(status)
        FMU_LOGGER.log(logging.WARNING if status > 0 else logging.INFO, "%s [%s] %s", name, label, text)
        if status > 0:
            self._pending[name].append((kind, text))

    def clear(self) -> None:
        """Forget what earlier runs left."""
        self._pending.clear()

    def take(self, instance: str) -> tuple[tuple[str, str], ...]:
        """The (category, message) of the warnings and errors `instance` logged since the
        last take."""
        return tuple(self._pending.pop(instance, []))


@cache
def shared_fmu_log() -> FmuLog:
    """The one FmuLog of the process: the C callbacks it hands to the FMUs must outlive every
    FMU library, which stays loaded until the process ends (see engine.Instance.free)."""
    return FmuLog()


class Binary(ABC):
    """One instance of an FMU's shared library, driven through the standard's calls.
    `TYPES` maps each FMI type it exchanges to (the calls' type name, its C type); `PREFIX`
    names its calls (fmi1, fmi2, fmi3)."""

    TYPES: dict[str, tuple[str, type]]
    PREFIX: str

    def __init__(self, slave):
        self._slave = slave

    def exchange(self, fmi_type: str, value_references: Sequence[int]) -> Exchange:
        """An Exchange of these variables, all of `fmi_type` (a key of TYPES)."""
        kind, c_type = self.TYPES[fmi_type]
        count = len(value_references)
        buffer = (c_type * count)()
        argument = ctypes.c_char if kind == "Boolean" and c_type is ctypes.c_int8 else c_type
        return Exchange(kind=kind, value_references=(fmi2ValueReference * count)(*value_references),
                        count=count, buffer=buffer, values=np.ctypeslib.as_array(buffer),
                        pointer=ctypes.cast(buffer, ctypes.POINTER(argument)))

    def get(self, exchange: Exchange) -> None:
        """Read the exchange's variables into its buffer."""
        self._call_values("Get", exchange)

    def set(self, exchange: Exchange) -> None:
        """Set the exchange's variables from its buffer."""
        self._call_values("Set", exchange)

    def _call_values(self, direction: str, exchange: Exchange) -> None:
        getattr(self._slave, f"{self.PREFIX}{direction}{exchange.kind}")(
            self._slave.component, exchange.value_references, exchange.count, exchange.pointer)

    @abstractmethod
    def instantiate(self, log: FmuLog) -> None:
        """Create the instance, logging into `log`."""

    def setup(self, start_time: float, stop_time: float) -> None:
        """The experiment's start and stop time (s)."""
        self._start_time, self._stop_time = start_time, stop_time

    @abstractmethod
    def enter_initialization(self) -> None: ...

    @abstractmethod
    def exit_initialization(self) -> None: ...

    def set_value(self, variable: Variable, value) -> None:
        """Set one scalar of any supported type (a parameter's value)."""
        kind = variable.type if variable.type != "Enumeration" else "Integer"
        {"Real": self._slave.setReal, "Integer": self._slave.setInteger,
         "Boolean": self._slave.setBoolean, "String": self._slave.setString}[kind](
            [variable.value_reference], [float(value) if kind == "Real" else value])

    @abstractmethod
    def do_step(self, time: float, step_size: float) -> float | None:
        """Step from `time` over `step_size` (s); None, or the time (s) the FMU reached when it
        asks to end the run."""

    def _ended_at(self, error: FMICallException, time: float, step_size: float) -> float:
        """After a step that raised `error`: the time (s) the FMU reached if it returned
        Discard and says it ended the simulation (the FMI 1.0/2.0 terminated status, kind 3);
        `error` again otherwise."""
        if error.status != DISCARD:
            raise error
        try:
            terminated = _plain(self._slave.getBooleanStatus(fmi2Terminated))
        except FMICallException:
            terminated = False
        if not terminated:
            raise error
        try:
            reached = float(_plain(self._slave.getRealStatus(fmi2LastSuccessfulTime)))
        except FMICallException:
            reached = time + step_size
        return _within(reached, time, step_size)

    @abstractmethod
    def terminate(self) -> None: ...

    @abstractmethod
    def free(self) -> None:
        """Free the instance, leaving the library loaded."""


class Fmi1Binary(Binary):
    TYPES, PREFIX = FMI1_TYPES, "fmi1"
    # FMPy 0.3.32 declares these as returning a string: a failing status would be read as a
    # pointer (and crash the process); they return fmiStatus
    STATUS_FUNCTIONS = ("fmi1InitializeSlave", "fmi1DoStep", "fmi1GetBooleanStatus", "fmi1GetRealStatus")

    def __init__(self, slave):
        super().__init__(slave)
        for name in self.STATUS_FUNCTIONS:
            slave._functions[name].restype = fmi1Status

    def instantiate(self, log: FmuLog) -> None:
        self._slave.instantiate(functions=log.fmi1_callbacks, loggingOn=True)
        if not self._slave.component:  # FMPy does not check what fmiInstantiateSlave returned
            raise FMICallException("fmi1InstantiateSlave", ERROR)

    def enter_initialization(self) -> None:
        self._slave.fmi1InitializeSlave(self._slave.component, self._start_time, True, self._stop_time)

    def exit_initialization(self) -> None:
        pass

    def do_step(self, time, step_size) -> float | None:
        try:
            self._slave.fmi1DoStep(self._slave.component, time, step_size, True)
        except FMICallException as error:
            return self._ended_at(error, time, step_size)
        return None

    def terminate(self) -> None:
        self._slave.fmi1TerminateSlave(self._slave.component)

    def free(self) -> None:
        self._slave.fmi1FreeSlaveInstance(self._slave.component)


class Fmi2Binary(Binary):
    TYPES, PREFIX = FMI2_TYPES, "fmi2"

    def instantiate(self, log: FmuLog) -> None:
        try:
            self._slave.instantiate(callbacks=log.callbacks, loggingOn=True)
        except Exception as error:  # FMPy raises bare Exception when instantiation fails
            raise FMICallException("fmi2Instantiate", ERROR) from error

    def setup(self, start_time, stop_time) -> None:
        self._slave.setupExperiment(None, start_time, stop_time)

    def enter_initialization(self) -> None:
        self._slave.enterInitializationMode()

    def exit_initialization(self) -> None:
        self._slave.exitInitializationMode()

    def do_step(self, time, step_size) -> float | None:
        try:
            self._slave.fmi2DoStep(self._slave.component, time, step_size, True)
        except FMICallException as error:
            return self._ended_at(error, time, step_size)
        return None

    def terminate(self) -> None:
        self._slave.terminate()

    def free(self) -> None:
        self._slave.fmi2FreeInstance(self._slave.component)


class Fmi3Binary(Binary):
    """FMI 3.0 co-simulation without event mode and without early return: scalars of every
    numeric type and Boolean are exchanged; parameters of every scalar type are set through
    their own setter."""

    TYPES, PREFIX = FMI3_TYPES, "fmi3"

    def __init__(self, slave):
        super().__init__(slave)
        self._flags = [fmi3Boolean() for _ in range(3)]  # eventHandlingNeeded, terminate, earlyReturn
        self._last_time = fmi3Float64()
        self._step_outputs = [ctypes.byref(flag) for flag in self._flags] + [ctypes.byref(self._last_time)]

    def instantiate(self, log: FmuLog) -> None:
        try:
            self._slave.instantiate(loggingOn=True, logMessage=log.fmi3_callback(self._slave.instanceName))
        except Exception as error:  # FMPy raises bare Exception when instantiation fails
            raise FMICallException("fmi3InstantiateCoSimulation", ERROR) from error

    def enter_initialization(self) -> None:
        self._slave.enterInitializationMode(None, self._start_time, self._stop_time)

    def exit_initialization(self) -> None:
        self._slave.exitInitializationMode()

    def set_value(self, variable: Variable, value) -> None:
        kind = "Int64" if variable.fmi_type == "Enumeration" else variable.fmi_type
        getattr(self._slave, f"set{kind}")([variable.value_reference],
                                          [float(value) if variable.type == "Real" else value])

    def _call_values(self, direction: str, exchange: Exchange) -> None:
        getattr(self._slave, f"fmi3{direction}{exchange.kind}")(
            self._slave.component, exchange.value_references, exchange.count, exchange.pointer, exchange.count)

    def do_step(self, time, step_size) -> float | None:
        self._flags[1].value = False
        try:
            self._slave.fmi3DoStep(self._slave.component, time, step_size, True, *self._step_outputs)
        except FMICallException as error:
            if error.status != DISCARD or not self._flags[1].value:
                raise
        if not self._flags[1].value:
            return None
        return _within(self._last_time.value, time, step_size)

    def terminate(self) -> None:
        self._slave.terminate()

    def free(self) -> None:
        self._slave.fmi3FreeInstance(self._slave.component)


def _plain(value):
    """A status value FMPy returns, as Python's (FMU1Slave returns the ctypes object; an
    fmiBoolean is a char)."""
    value = getattr(value, "value", value)
    return value != b"\0" if isinstance(value, bytes) else value


def _within(reached: float, time: float, step_size: float) -> float:
    """The time an FMU says it reached (s), kept within its step [time, time + step_size]."""
    return min(max(reached, time), time + step_size)


BINARIES = {"1.0": (FMU1Slave, Fmi1Binary), "2.0": (FMU2Slave, Fmi2Binary), "3.0": (FMU3Slave, Fmi3Binary)}


def open_binary(fmu: FmuInterface, instance_name: str) -> Binary:
    """Load the FMU's library for one instance (ctypes' OSError, or FMPy's bare Exception for
    a missing function, when it cannot be loaded)."""
    slave_class, binary_class = BINARIES[fmu.fmi_version]
    return binary_class(slave_class(guid=fmu.guid, unzipDirectory=str(fmu.unzip_dir),
                                    modelIdentifier=fmu.model_identifier, instanceName=instance_name))
