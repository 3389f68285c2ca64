"""The master algorithms on recording steppers (no FMU): the calls each makes in a base step,
and the decimation they own (an instance of rate M steps every M-th base step over M steps,
fewer at the run's end, and holds in between)."""
from __future__ import annotations

from dataclasses import dataclass, field

import pytest

from master.algorithms import ALGORITHMS, BaseStep, GaussSeidel, Jacobi

T = 0.5


@dataclass
class Recorder:
    """A Stepper that logs (name, call, arguments) into a shared list."""

    name: str
    rate: int
    log: list = field(default_factory=list)

    def set_inputs(self, values):
        self.log.append((self.name, "set"))

    def do_step(self, time, step_size):
        self.log.append((self.name, "step", time, step_size))

    def read(self, values):
        self.log.append((self.name, "read"))

    def hold(self, values):
        self.log.append((self.name, "hold"))


def run(algorithm, rates: dict[str, int], steps: int) -> list:
    log = []
    instances = [Recorder(name, rate, log) for name, rate in rates.items()]
    for k in range(steps):
        algorithm.step(instances, BaseStep(k, steps, k * T, T), None)
    return log


def test_gauss_seidel_steps_each_due_instance_in_turn_and_holds_the_others():
    log = run(GaussSeidel(), {"a": 1, "b": 3}, 7)
    steps = [(entry[0], entry[2], entry[3]) for entry in log if entry[1] == "step"]
    assert [s for s in steps if s[0] == "b"] == [("b", 0.0, 3 * T), ("b", 1.5, 3 * T), ("b", 3.0, T)]  # 6 + 3 > 7
    assert [s for s in steps if s[0] == "a"] == [("a", k * T, T) for k in range(7)]
    assert log[:8] == [("a", "set"), ("a", "step", 0.0, T), ("a", "read"), ("b", "set"), ("b", "step", 0.0, 3 * T),
                       ("b", "read"), ("a", "set"), ("a", "step", 0.5, T)]
    assert log.count(("b", "hold")) == 4  # k = 1, 2, 4, 5


def test_jacobi_sets_every_due_input_first_then_steps_then_reads_or_holds():
    log = run(Jacobi(), {"a": 1, "b": 2}, 3)
    assert log == [("a", "set"), ("b", "set"), ("a", "step", 0.0, T), ("b", "step", 0.0, 2 * T), ("a", "read"),
                   ("b", "read"),
                   ("a", "set"), ("a", "step", 0.5, T), ("a", "read"), ("b", "hold"),
                   ("a", "set"), ("b", "set"), ("a", "step", 1.0, T), ("b", "step", 1.0, T), ("a", "read"),
                   ("b", "read")]


@pytest.mark.parametrize("name", sorted(ALGORITHMS))
def test_at_rate_one_every_instance_steps_the_base_step_exactly(name):
    log = run(ALGORITHMS[name](), {"a": 1, "b": 1}, 4)
    assert [entry[2:] for entry in log if entry[1] == "step"] == [(k * T, T) for k in range(4) for _ in "ab"]
    assert not [entry for entry in log if entry[1] == "hold"]
