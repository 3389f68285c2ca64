"""The fixed-step co-simulation of FMI 1.0, 2.0 and 3.0 co-simulation FMUs (master.fmi).

Call sequence per instance: instantiate, setup(t0, t_n), set parameters, enter
initialization, initial exchange of outputs (in stepping order), exit initialization, then
for k = 0 .. n-1 the algorithm's step from t_k = t0 + k*T, then terminate, and free always,
also after a failure (master.fmi maps these to each standard's calls). A call that returns
Discard, Error or Fatal ends the run cleanly: the instances that may still be terminated are,
all are freed, the observers see the outcome, and the FMU's own log messages are quoted in the
message. An FMU that asks to end the simulation in step k (master.fmi: FMI 3.0
terminateSimulation, FMI 1.0/2.0 Discard with the terminated status) ends the run normally
(TERMINATED): the step is completed by every instance, its row recorded at the earliest time
an asking FMU reached (its last successful time, t_k+1 when it completed the step; no row when
that is t_k, nothing of the step done), and the run ends there.

SIGINT and SIGTERM during a run (in the main thread) are deferred: the handler only notes
the signal, and the run stops at the end of the communication step under way, never inside
FMU code, with the status INTERRUPTED and the signal's name.
"""
from __future__ import annotations

import signal
import threading
import time as clock
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
from fmpy.fmi1 import FMICallException

from .algorithms import Algorithm, BaseStep, algorithm_named
from .errors import FmuStatusError
from .fmi import STATUS_LABELS, Exchange, FmuLog, open_binary, shared_fmu_log
from .fmus import Variable
from .observers import Observer
from .outcome import (COMPLETED, INTERRUPTED, STOPPED_BY_FMU, STOPPED_BY_OBSERVER, TERMINATED, FmuFailure,
                      Outcome)
from .plan import RunPlan

DEFERRED_SIGNALS = (signal.SIGINT, signal.SIGTERM)
DELAYED = "~"  # the prefix of a delayed copy's name in the value vector (never a variable name)


class Instance:
    """One FMU instance, with precomputed value-reference arrays for the exchange and the
    wall time (ns) spent inside its FMI calls.

    Coupling (plan.experiment): its `rate` M tells the algorithm to step it every M-th base step
    only (master.algorithms.BaseStep: inputs set, doStep over M base steps, outputs read; in
    between its outputs are held); with delay D its readers see, in the value vector's delayed
    slots (DELAYED), the outputs it had D base steps earlier (a FIFO primed with the initial
    outputs, moved on at every base step: `read`, or `hold` when it does not step)."""

    def __init__(self, name: str, plan: RunPlan, slot_of: dict[str, int], log: FmuLog):
        fmu = plan.fmus[name]
        self.name, self._log, self.fmu_ns = name, log, 0
        self.state = "created"  # created, instantiated, failed, fatal, terminated
        self.time = plan.experiment.start_time
        self.rate = plan.experiment.rates.get(name, 1)  # the algorithm steps it every rate-th base step
        self._delay = plan.experiment.delays.get(name, 0)
        feeding = sorted({c.connection.start for c in plan.couplings if c.connection.start_element == name})
        self._feeding = np.array([slot_of[v] for v in feeding], dtype=np.intp)
        self._delayed = np.array([slot_of.get(DELAYED + v, -1) for v in feeding], dtype=np.intp)
        self._fifo: deque[np.ndarray] | None = None
        try:
            self._binary = open_binary(fmu, name)
        except Exception as error:  # ctypes' OSError, or FMPy's bare Exception for a missing function
            raise FmuStatusError(FmuFailure(name, "loading its binary", "Error", self.time,
                                            (("", str(error)),))) from error
        inputs = [c for c in plan.couplings if c.connection.end_element == name]
        self._inputs = [_Inputs.of(self._binary, fmi_type, group, slot_of)
                        for fmi_type, group in _by_type(inputs, lambda c: c.end).items()]
        self._reads = [(self._binary.exchange(fmi_type, [v.value_reference for v in group]),
                        np.array([slot_of[f"{name}.{v.name}"] for v in group], dtype=np.intp))
                       for fmi_type, group in _by_type(plan.recorded[name], lambda v: v).items()]
        self.ended_at: float | None = None  # the time (s) it reached when it asked to end the run

    # ------------------------------------------------------------------ life cycle
    def instantiate(self) -> None:
        self._call(self._binary.instantiate, self._log)
        self.state = "instantiated"

    def setup(self, start_time: float, stop_time: float) -> None:
        self._call(self._binary.setup, start_time, stop_time)

    def set_parameter(self, variable: Variable, value) -> None:
        self._call(self._binary.set_value, variable, value)

    def enter_initialization(self) -> None:
        self._call(self._binary.enter_initialization)

    def exit_initialization(self) -> None:
        self._call(self._binary.exit_initialization)

    def terminate(self) -> None:
        self._call(self._binary.terminate)
        self.state = "terminated"

    def free(self) -> None:
        """Free the instance if it was instantiated and did not return Fatal (after which FMI
        allows no call, and pythonfmu crashes on one). The shared library stays loaded: a Python
        FMU (pythonfmu) leaves objects whose code lives in it for the garbage collector, and
        unloading it under them crashes the process."""
        if self.state not in ("created", "fatal"):
            started = clock.perf_counter_ns()
            self._binary.free()
            self.fmu_ns += clock.perf_counter_ns() - started

    # ------------------------------------------------------------------ coupling
    def prime(self, values: np.ndarray) -> None:
        """After initialization: the delay line starts full of the initial outputs."""
        if self._delay:
            self._fifo = deque(values[self._feeding].copy() for _ in range(self._delay))
            values[self._delayed] = values[self._feeding]

    # ------------------------------------------------------------------ exchange (Stepper)
    def set_inputs(self, values: np.ndarray) -> None:
        for inputs in self._inputs:
            inputs.take(values)
            self._call(self._binary.set, inputs.exchange)

    def do_step(self, time: float, step_size: float) -> None:
        """doStep from `time` over `step_size` (s): the base step, or the algorithm's span of
        it for an instance of another rate."""
        self.time = time
        self.ended_at = self._call(self._binary.do_step, time, step_size)

    def read(self, values: np.ndarray) -> None:
        for exchange, slots in self._reads:
            self._call(self._binary.get, exchange)
            values[slots] = exchange.values
        self.hold(values)

    def hold(self, values: np.ndarray) -> None:
        """The end of a base step for its readers: the delay line moves on by one (the outputs
        of D base steps ago into the delayed slots); an instance without delay has nothing to do."""
        if self._fifo is not None:
            self._fifo.append(values[self._feeding].copy())
            values[self._delayed] = self._fifo.popleft()

    def _call(self, function: Callable, *arguments):
        """function(*arguments), timed; a failing FMI call becomes an FmuStatusError naming
        the standard's function."""
        started = clock.perf_counter_ns()
        try:
            return function(*arguments)
        except FMICallException as error:
            self.state = {3: "failed", 4: "fatal"}.get(error.status, self.state)
            label = STATUS_LABELS[error.status] if 0 <= error.status < len(STATUS_LABELS) else str(error.status)
            raise FmuStatusError(FmuFailure(self.name, error.function, label, self.time,
                                            self._log.take(self.name))) from error
        finally:
            self.fmu_ns += clock.perf_counter_ns() - started


@dataclass(frozen=True)
class _Inputs:
    """An instance's inputs of one FMI type: their sources in the value vector, the linear
    transformations of their connections, and the Exchange that sets them. `scratch` (float64,
    (count,)) holds the transformed values: the exchange's own buffer when it is float64."""

    exchange: Exchange
    sources: np.ndarray
    factors: np.ndarray
    offsets: np.ndarray
    transformed: bool
    scratch: np.ndarray

    @classmethod
    def of(cls, binary, fmi_type: str, couplings: Sequence, slot_of: dict[str, int]) -> "_Inputs":
        exchange = binary.exchange(fmi_type, [c.end.value_reference for c in couplings])
        factors = np.array([c.connection.factor for c in couplings])
        offsets = np.array([c.connection.offset for c in couplings])
        return cls(exchange=exchange, factors=factors, offsets=offsets,
                   sources=np.array([slot_of.get(DELAYED + c.connection.start, slot_of[c.connection.start])
                                     for c in couplings], dtype=np.intp),
                   transformed=bool(np.any(factors != 1.0) or np.any(offsets != 0.0)),
                   scratch=exchange.values if exchange.values.dtype == np.float64 else np.zeros(exchange.count))

    def take(self, values: np.ndarray) -> None:
        """Fill the exchange's buffer from the value vector (an integer or Boolean input takes
        the integral value plan validation guarantees; Boolean: nonzero)."""
        np.take(values, self.sources, out=self.scratch)
        if self.transformed:
            np.multiply(self.scratch, self.factors, out=self.scratch)
            np.add(self.scratch, self.offsets, out=self.scratch)
        if self.scratch is not self.exchange.values:
            self.exchange.values[:] = self.scratch


def _by_type(items: Sequence, variable_of: Callable) -> dict[str, list]:
    """`items` grouped by the FMI type of variable_of(item), each group in their order."""
    groups: dict[str, list] = {}
    for item in items:
        groups.setdefault(variable_of(item).fmi_type, []).append(item)
    return groups


def slots(plan: RunPlan) -> dict[str, int]:
    """Index of each ``instance.variable`` in the value vector, then of the delayed copies
    (DELAYED + name) of the outputs that delayed instances feed to connections."""
    slot_of = {name: index for index, name in enumerate(plan.variables)}
    delayed = sorted({c.connection.start for c in plan.couplings if c.connection.start_element in plan.experiment.delays})
    slot_of.update({DELAYED + name: len(slot_of) + i for i, name in enumerate(delayed)})
    return slot_of


def _observed(variables: Sequence[str], observers: Sequence[Observer]) -> set[str] | None:
    """The variables some observer reads; None when one reads every one."""
    observed: set[str] = set()
    for observer in observers:
        columns = observer.columns(variables)
        if columns is None:
            return None
        observed.update(columns)
    return observed


def run(plan: RunPlan, observers: Sequence[Observer] = ()) -> Outcome:
    """Run the plan to its stop time (or until an FMU fails, an observer asks to stop, or
    a signal interrupts it) and return how it ended; every observer sees on_end. The value
    vector holds what the observers read and what the connections carry (Observer.columns)."""
    started = clock.perf_counter()
    experiment = plan.experiment
    plan = plan.recording(_observed(plan.variables, observers))
    for observer in observers:
        observer.on_types(plan.integral)
        observer.on_start(plan.description, plan.variables, experiment)
    log = shared_fmu_log()
    log.clear()
    slot_of = slots(plan)
    instances: list[Instance] = []
    values = np.zeros(len(slot_of))
    progress = _Progress(experiment.start_time)
    failure = None
    with _deferred_signals() as received:
        try:
            instances.extend(Instance(name, plan, slot_of, log) for name in plan.order)
            status, message = _simulate(plan, algorithm_named(experiment.algorithm), instances, values,
                                        observers, progress, received)
        except FmuStatusError as error:
            status, message, failure = STOPPED_BY_FMU, str(error), error.failure
        except KeyboardInterrupt:  # a SIGINT outside the handler's reach (not the main thread)
            received.append(signal.SIGINT)
            status, message = INTERRUPTED, _interrupted_message(signal.SIGINT, progress.time)
        finally:
            cleanup = _shut_down(instances)
    if cleanup is not None and status in (COMPLETED, TERMINATED):
        status, message, failure = STOPPED_BY_FMU, str(cleanup), cleanup.failure
    outcome = Outcome(status=status, time=progress.time, message=message, steps=progress.steps,
                      wall_time_s=clock.perf_counter() - started,
                      fmu_time_s={i.name: i.fmu_ns * 1e-9 for i in instances},
                      stepping_wall_time_s=progress.stepping_wall_s,
                      stepping_fmu_time_s=progress.stepping_fmu_ns * 1e-9, failure=failure,
                      ended_by=progress.ended_by if status == TERMINATED else (),
                      signal=signal.Signals(received[0]).name if status == INTERRUPTED else None)
    for observer in observers:
        observer.on_end(outcome)
    return outcome


@contextmanager
def _deferred_signals() -> Iterator[list[int]]:
    """While the block runs, SIGINT and SIGTERM only append their number to the yielded
    list (the run checks it between steps); the previous handlers come back afterwards.
    Outside the main thread (a Dask worker's task) handlers cannot be set: the list stays
    empty and the process's own handling applies."""
    received: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield received
        return
    previous = {number: signal.signal(number, lambda signum, _frame: received.append(signum))
                for number in DEFERRED_SIGNALS}
    try:
        yield received
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)


def _interrupted_message(number: int, time: float) -> str:
    return f"interrupted by {signal.Signals(number).name} at t={time!r} s"


@dataclass
class _Progress:
    """The last time (s) with a complete row, the number of steps taken, the wall and in-FMU
    time of the stepping loop so far, and the instances that asked to end the run (at `time`)."""

    time: float
    steps: int = 0
    stepping_wall_s: float = 0.0
    stepping_fmu_ns: int = 0
    ended_by: tuple[str, ...] = ()


def _simulate(plan: RunPlan, algorithm: Algorithm, instances: list[Instance], values: np.ndarray,
              observers: Sequence[Observer], progress: _Progress, received: list[int]) -> tuple[str, str]:
    experiment = plan.experiment
    _initialize(plan, algorithm, instances, values, experiment.time(experiment.steps))
    reason = _notify(observers, experiment.start_time, values)
    loop_started, fmu_ns_before = clock.perf_counter(), sum(i.fmu_ns for i in instances)
    try:
        for k in range(experiment.steps):
            if received:
                return INTERRUPTED, _interrupted_message(received[0], progress.time)
            if reason:
                return STOPPED_BY_OBSERVER, reason
            algorithm.step(instances, BaseStep(k, experiment.steps, experiment.time(k), experiment.step_size), values)
            ending = [instance for instance in instances if instance.ended_at is not None]
            if ending:
                return _ended(ending, k, experiment.time(k), experiment.time(k + 1), observers, values, progress)
            progress.time, progress.steps = experiment.time(k + 1), k + 1
            reason = _notify(observers, progress.time, values)
    finally:
        progress.stepping_wall_s = clock.perf_counter() - loop_started
        progress.stepping_fmu_ns = sum(i.fmu_ns for i in instances) - fmu_ns_before
    if received:
        return INTERRUPTED, _interrupted_message(received[0], progress.time)
    if reason:
        return STOPPED_BY_OBSERVER, reason
    return COMPLETED, f"reached t={progress.time!r} s after {progress.steps} steps"


def _ended(ending: list[Instance], k: int, start: float, end: float, observers: Sequence[Observer],
           values: np.ndarray, progress: _Progress) -> tuple[str, str]:
    """After step k (from `start` to `end`, s) in which the instances `ending` asked to end the
    run: its row, at the earliest time one of them reached, unless that is `start` (nothing of
    the step was completed: the run ends at the row before); (TERMINATED, message)."""
    reached = min(end, *(instance.ended_at for instance in ending))
    if reached > start:
        progress.time, progress.steps = reached, k + 1
        _notify(observers, reached, values)
    progress.ended_by = tuple(instance.name for instance in ending if instance.ended_at == reached)
    return TERMINATED, (f"{', '.join(progress.ended_by)} ended the simulation at t={progress.time!r} s "
                        f"after {progress.steps} steps")


def _initialize(plan: RunPlan, algorithm: Algorithm, instances: list[Instance], values: np.ndarray,
                end_time: float) -> None:
    by_name = {instance.name: instance for instance in instances}
    for instance in instances:
        instance.instantiate()
        instance.setup(plan.experiment.start_time, end_time)
    for parameter in plan.parameters:
        variable = plan.fmus[parameter.component].variables[parameter.name]
        by_name[parameter.component].set_parameter(variable, parameter.value)
    for instance in instances:
        instance.enter_initialization()
    for instance in instances:
        instance.read(values)
    algorithm.initial_exchange(instances, values)
    for instance in instances:
        instance.exit_initialization()
    for instance in instances:
        instance.read(values)
    for instance in instances:
        instance.prime(values)


def _notify(observers: Sequence[Observer], time: float, values: np.ndarray) -> str | None:
    """Hand the row to every observer; the first stop reason, if any, is returned."""
    reasons = [observer.on_step(time, values) for observer in observers]
    return next((reason for reason in reasons if reason), None)


def _shut_down(instances: list[Instance]) -> FmuStatusError | None:
    """Terminate what may still be terminated, free everything; the first failure."""
    problem = None
    for instance in instances:
        if instance.state == "instantiated":
            try:
                instance.terminate()
            except FmuStatusError as error:
                problem = problem or error
    for instance in instances:
        instance.free()
    return problem
