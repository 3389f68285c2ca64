"""Master algorithms: the order in which FMUs step and what values their inputs see.

Both use the same instance protocol (`Stepper`): ``set_inputs(values)`` copies the
connected outputs (linear transformation applied) from the value vector into the FMU,
``do_step(t, T)`` steps it, ``read(values)`` copies its recorded variables back.

* GaussSeidel: instances step one after the other in `order`, each reading its inputs
  from the latest values, so that an FMU stepped earlier in the same step passes on what it
  computed for [t_k, t_k+1) without delay.
* Jacobi: every instance steps on the values of the last exchange (one sample of delay on
  every connection), then all are read.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar, Protocol

import numpy as np


class Stepper(Protocol):
    name: str

    def set_inputs(self, values: np.ndarray) -> None: ...

    def do_step(self, time: float, step_size: float) -> None: ...

    def read(self, values: np.ndarray) -> None: ...


@dataclass(frozen=True)
class Edge:
    """A connection between instances: `sampled` when the start output is a value computed
    from the inputs of its own step (or its FMU has no inputs), so its consumer must step
    after it; otherwise the output is a state one step ahead, so its consumer should step
    before it (a preference, dropped where it would contradict a sampled edge)."""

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
    def step(self, instances: Sequence[Stepper], time: float, step_size: float,
             values: np.ndarray) -> None:
        """Take the step from `time` to `time + step_size` (s), leaving the new values."""

    def initial_exchange(self, instances: Sequence[Stepper], values: np.ndarray) -> None:
        """In initialization mode: pass outputs on in stepping order."""
        for instance in instances:
            instance.set_inputs(values)
            instance.read(values)


class GaussSeidel(Algorithm):
    name = "gauss-seidel"

    def order(self, names, edges):
        return dependency_order(names, edges)

    def step(self, instances, time, step_size, values):
        for instance in instances:
            instance.set_inputs(values)
            instance.do_step(time, step_size)
            instance.read(values)


class Jacobi(Algorithm):
    name = "jacobi"

    def order(self, names, edges):
        return tuple(names)

    def step(self, instances, time, step_size, values):
        for instance in instances:
            instance.set_inputs(values)
        for instance in instances:
            instance.do_step(time, step_size)
        for instance in instances:
            instance.read(values)


ALGORITHMS: dict[str, type[Algorithm]] = {GaussSeidel.name: GaussSeidel, Jacobi.name: Jacobi}


def algorithm_named(name: str) -> Algorithm:
    """The algorithm called `name` (a key of ALGORITHMS); KeyError otherwise."""
    return ALGORITHMS[name]()


def dependency_order(names: Sequence[str], edges: Sequence[Edge]) -> tuple[str, ...]:
    """Topological order of `names` under the sampled edges and, where they agree with them,
    the state-edge preferences; ties keep the declaration order."""
    successors: dict[str, set[str]] = {name: set() for name in names}
    for edge in edges:
        if edge.sampled and edge.start != edge.end:
            successors[edge.start].add(edge.end)
    cycle = _find_cycle(names, successors) or _self_loop(edges)
    if cycle:
        raise AlgebraicLoopError(cycle)
    for edge in edges:
        if not edge.sampled and edge.start != edge.end and not _reaches(successors, edge.start, edge.end):
            successors[edge.end].add(edge.start)
    return _kahn(names, successors)


def _self_loop(edges: Sequence[Edge]) -> list[str]:
    loop = next((edge for edge in edges if edge.sampled and edge.start == edge.end), None)
    return [loop.start, loop.start] if loop else []


def _reaches(successors: dict[str, set[str]], source: str, target: str) -> bool:
    seen, stack = set(), [source]
    while stack:
        node = stack.pop()
        if node == target:
            return True
        if node not in seen:
            seen.add(node)
            stack.extend(successors[node])
    return False


def _find_cycle(names: Sequence[str], successors: dict[str, set[str]]) -> list[str]:
    """One cycle as [a, b, ..., a], or [] when the graph is acyclic."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str]:
        state[node] = 1
        path.append(node)
        for successor in sorted(successors[node], key=names.index):
            if state.get(successor) == 1:
                return path[path.index(successor):] + [successor]
            if successor not in state and (cycle := visit(successor)):
                return cycle
        path.pop()
        state[node] = 2
        return []

    for name in names:
        if name not in state and (found := visit(name)):
            return found
    return []


def _kahn(names: Sequence[str], successors: dict[str, set[str]]) -> tuple[str, ...]:
    indegree = {name: 0 for name in names}
    for targets in successors.values():
        for target in targets:
            indegree[target] += 1
    ready = [name for name in names if indegree[name] == 0]
    order = []
    while ready:
        node = min(ready, key=names.index)
        ready.remove(node)
        order.append(node)
        for target in successors[node]:
            indegree[target] -= 1
            if indegree[target] == 0:
                ready.append(target)
    return tuple(order)
