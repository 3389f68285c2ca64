"""Master algorithms: the order in which FMUs step, what values their inputs see, and which
of them take part in a base step.

Both use the same instance protocol (`Stepper`): ``set_inputs(values)`` copies the
connected outputs (linear transformation applied) from the value vector into the FMU,
``do_step(t, h)`` steps it, ``read(values)`` copies its recorded variables back, and
``hold(values)`` is its part in a base step it does not take (its outputs held; what its
readers see later, a delay line, moves on).

* GaussSeidel: instances step one after the other in `order`, each reading its inputs
  from the latest values, so that an FMU stepped earlier in the same step passes on what it
  computed for [t_k, t_k+1) without delay.
* Jacobi: every instance steps on the values of the last exchange (one sample of delay on
  every connection), then all are read; its initial exchange is one Jacobi pass per instance.

Multi-rate stepping is the algorithm's, as libcosim's decimation factor is: an instance of
rate M takes part in every M-th base step (`BaseStep.due`), over M base steps
(`BaseStep.span`, fewer at the end of the run), and holds its outputs in between.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from graphlib import CycleError, TopologicalSorter
from typing import TYPE_CHECKING, ClassVar, Protocol

if TYPE_CHECKING:
    import numpy as np


class Stepper(Protocol):
    name: str
    rate: int  # it takes part in every rate-th base step

    def set_inputs(self, values: np.ndarray) -> None: ...

    def do_step(self, time: float, step_size: float) -> None: ...

    def read(self, values: np.ndarray) -> None: ...

    def hold(self, values: np.ndarray) -> None: ...


@dataclass(frozen=True)
class BaseStep:
    """Base step k of a run of `steps`: from `time` over `step_size` (s)."""

    k: int
    steps: int
    time: float
    step_size: float

    def due(self, instance: Stepper) -> bool:
        """Whether `instance` takes part in this base step (every rate-th one)."""
        return self.k % instance.rate == 0

    def span(self, instance: Stepper) -> float:
        """The step (s) a due `instance` takes: its rate's base steps, fewer at the run's end."""
        return self.step_size if instance.rate == 1 else min(instance.rate, self.steps - self.k) * self.step_size


@dataclass(frozen=True)
class Edge:
    """A connection between instances: `sampled` when the start output is computed from the
    inputs of its own step (it declares a dependency on an input, and its FMU has inputs), so
    its consumer must step after it; otherwise (an FMU without inputs, or an output that
    depends on none) the output is a state at the FMU's own time, read before it steps again,
    so its consumer should step before it (a preference, dropped where it would contradict a
    sampled edge)."""

    start: str
    end: str
    sampled: bool


class AlgebraicLoopError(ValueError):
    """The sampled edges contain a cycle; `cycle` lists the instances on it."""

    def __init__(self, cycle: list[str]):
        self.cycle = cycle
        super().__init__("algebraic loop (every FMU on it has feedthrough): " + " -> ".join(cycle))


class Algorithm(ABC):
    """How one communication step is taken."""

    name: ClassVar[str]

    @abstractmethod
    def order(self, names: Sequence[str], edges: Sequence[Edge]) -> tuple[str, ...]:
        """The stepping order of the instances; raises AlgebraicLoopError where it cannot run."""

    @abstractmethod
    def step(self, instances: Sequence[Stepper], base: BaseStep, values: np.ndarray) -> None:
        """Take the base step `base` with the instances due in it, leaving the new values."""

    def initial_exchange(self, instances: Sequence[Stepper], values: np.ndarray) -> None:
        """In initialization mode: pass outputs on in stepping order."""
        for instance in instances:
            instance.set_inputs(values)
            instance.read(values)


class GaussSeidel(Algorithm):
    name = "gauss-seidel"

    def order(self, names, edges):
        return dependency_order(names, edges)

    def step(self, instances, base, values):
        for instance in instances:
            if base.due(instance):
                instance.set_inputs(values)
                instance.do_step(base.time, base.span(instance))
                instance.read(values)
            else:
                instance.hold(values)


class Jacobi(Algorithm):
    name = "jacobi"

    def order(self, names, edges):
        return tuple(names)

    def step(self, instances, base, values):
        due = [instance for instance in instances if base.due(instance)]
        for instance in due:
            instance.set_inputs(values)
        for instance in due:
            instance.do_step(base.time, base.span(instance))
        for instance in instances:
            if base.due(instance):
                instance.read(values)
            else:
                instance.hold(values)

    def initial_exchange(self, instances, values):
        """In initialization mode: as many Jacobi passes (every input set from the last values,
        then every output read) as there are instances, which carries a value along any path
        of connections whatever the declaration order, as libcosim's fixed-step algorithm
        initializes."""
        for _ in instances:
            for instance in instances:
                instance.set_inputs(values)
            for instance in instances:
                instance.read(values)


ALGORITHMS: dict[str, type[Algorithm]] = {GaussSeidel.name: GaussSeidel, Jacobi.name: Jacobi}


def algorithm_named(name: str) -> Algorithm:
    """The algorithm called `name` (a key of ALGORITHMS); KeyError otherwise."""
    return ALGORITHMS[name]()


def dependency_order(names: Sequence[str], edges: Sequence[Edge]) -> tuple[str, ...]:
    """Topological order of `names` under the sampled edges and, where they agree with them,
    the state-edge preferences; ties keep the declaration order."""
    predecessors: dict[str, set[str]] = {name: set() for name in names}
    for edge in edges:
        if edge.sampled:
            if edge.start == edge.end:
                raise AlgebraicLoopError([edge.start, edge.start])
            predecessors[edge.end].add(edge.start)
    _check_acyclic(names, predecessors)
    for edge in edges:
        if not edge.sampled and edge.start != edge.end and not _reaches(predecessors, edge.start, edge.end):
            predecessors[edge.start].add(edge.end)
    return _in_declaration_order(names, predecessors)


def _check_acyclic(names: Sequence[str], predecessors: dict[str, set[str]]) -> None:
    """AlgebraicLoopError naming one cycle in the direction of the data, [a, b, ..., a]."""
    try:
        TopologicalSorter(predecessors).prepare()
    except CycleError as error:
        cycle = list(reversed(error.args[1]))  # graphlib lists each node's predecessor after it
        start = min(range(len(cycle) - 1), key=lambda i: names.index(cycle[i]))
        raise AlgebraicLoopError(cycle[start:-1] + cycle[:start + 1]) from error


def _reaches(predecessors: dict[str, set[str]], source: str, target: str) -> bool:
    """Whether data flows from `source` to `target` along the edges so far."""
    seen, stack = set(), [target]
    while stack:
        node = stack.pop()
        if node == source:
            return True
        if node not in seen:
            seen.add(node)
            stack.extend(predecessors[node])
    return False


def _in_declaration_order(names: Sequence[str], predecessors: dict[str, set[str]]) -> tuple[str, ...]:
    """graphlib's topological order, taking among the ready instances the first declared."""
    position = {name: index for index, name in enumerate(names)}
    sorter = TopologicalSorter(predecessors)
    sorter.prepare()
    ready: list[str] = []
    order = []
    while sorter.is_active():
        ready.extend(sorter.get_ready())
        node = min(ready, key=position.__getitem__)
        ready.remove(node)
        order.append(node)
        sorter.done(node)
    return tuple(order)
