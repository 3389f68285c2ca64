"""Time integration of Eq. (19): invariants of free motion, work-energy balance, the order of
the scheme and its convergence, the step-size control."""
import functools
import math

import numpy as np
import pytest

from fsr.plant import PlantModel, StepControl, StepSizeError, substeps
from fsr.robot import N_RIGID, Robot, paper_initial_state
from fsr.runge_kutta import DP8

ROBOT = Robot()
PLANT = PlantModel(ROBOT)


def _initial_states():
    """Eq. (67) and a random velocity from the same configuration, as one batch (2, 16)."""
    q0, qd0 = paper_initial_state()
    rng = np.random.default_rng(2)
    qd1 = rng.normal(size=16) * np.r_[0.2 * np.ones(6), 0.5 * np.ones(10)]
    return np.stack([q0, q0]), np.stack([qd0, qd1])


@pytest.fixture(scope="module")
def free_motion():
    """2 s of free motion (F = 0) at h = 2.5e-4 s, sampled every 0.1 s."""
    q, qd = _initial_states()
    samples = [(q, qd)]
    for _ in range(20):
        q, qd = PLANT.advance(q, qd, np.zeros(16), 0.1, 2.5e-4)
        samples.append((q, qd))
    return samples


def test_free_motion_conserves_energy_to_1e_8(free_motion):
    q0, qd0 = free_motion[0]
    E0 = ROBOT.energy(q0, qd0)
    drift = max(np.abs(ROBOT.energy(q, qd) / E0 - 1.0).max() for q, qd in free_motion)
    assert drift < 1e-8


def test_free_motion_conserves_linear_and_angular_momentum(free_motion):
    q0, qd0 = free_motion[0]
    p0, H0 = ROBOT.linear_momentum(q0, qd0), ROBOT.angular_momentum(q0, qd0)
    scale = np.abs(ROBOT.mass_matrix(q0) @ qd0[..., None]).max() + 1.0
    for q, qd in free_motion[1:]:
        assert np.allclose(ROBOT.linear_momentum(q, qd), p0, rtol=0, atol=1e-9 * scale)
        assert np.allclose(ROBOT.angular_momentum(q, qd), H0, rtol=0, atol=1e-9 * scale * 30)
    assert np.abs(free_motion[-1][0][1, :2] - q0[1, :2]).max() > 0.01  # the base really moved


def test_work_energy_balance_under_a_constant_load():
    """dE/dt = qd^T G F; with F constant, E(t) - E(0) = (G F)^T (q(t) - q(0))."""
    q0, qd0 = _initial_states()
    F = np.array([30.0, -20.0, 15.0, 10.0, -8.0, 4.0, *np.linspace(-1, 1, 5), *np.linspace(1, -1, 5)])
    q, qd = PLANT.advance(q0, qd0, F, 0.5, 2.5e-4)
    work = (q - q0) @ ROBOT.generalized_force(F)
    gained = ROBOT.energy(q, qd) - ROBOT.energy(q0, qd0)
    assert np.all(np.abs(work) > 0.5)  # the load really did work
    assert np.allclose(gained, work, rtol=1e-7, atol=1e-8 * ROBOT.energy(q0, qd0).max())


@functools.cache
def _trees(order: int) -> tuple:
    """The rooted trees with `order` nodes, each the sorted tuple of its root's subtrees."""
    return tuple(sorted(_forests(order - 1)))


@functools.cache
def _forests(nodes: int) -> frozenset:
    """The multisets (sorted tuples) of rooted trees with `nodes` nodes in all."""
    if nodes == 0:
        return frozenset({()})
    return frozenset(tuple(sorted(forest + (tree,))) for first in range(1, nodes + 1)
                     for tree in _trees(first) for forest in _forests(nodes - first))


def _order_condition_residual(weights: np.ndarray, tree: tuple) -> float:
    """|b . Phi(tree) gamma(tree) - 1| for the weights b over DP8.a: the condition that the
    elementary differential of `tree` is integrated exactly (Butcher)."""
    def phi(t):  # the stage values of the elementary weight, and gamma
        values, density, nodes = np.ones(DP8.stages), 1, 1
        for child in t:
            child_values, child_density, child_nodes = phi(child)
            values = values * (DP8.a @ child_values)
            density, nodes = density * child_density, nodes + child_nodes
        return values, density * nodes, nodes
    values, density, _ = phi(tree)
    return abs(weights @ values * density - 1.0)


def test_the_scheme_has_order_8_and_its_estimates_orders_5_and_3():
    """Butcher's conditions on the tableau: every rooted tree of up to 8 nodes (200) holds
    for b, not every one of 9 (286); b - e5 has order 5 exactly, b - e3 order 3."""
    assert [len(_trees(n)) for n in range(1, 10)] == [1, 1, 2, 4, 9, 20, 48, 115, 286]
    for weights, order in ((DP8.b, 8), (DP8.b - DP8.e5, 5), (DP8.b - DP8.e3, 3)):
        residuals = [[_order_condition_residual(weights, t) for t in _trees(n)] for n in range(1, order + 2)]
        assert max(max(r) for r in residuals[:order]) < 1e-13, order
        assert max(residuals[order]) > 1e-3, order
    assert np.all(np.triu(DP8.a) == 0)  # explicit


def test_the_plant_converges_at_eighth_order():
    """Rigid mode, spinning (rates of 1-3 rad/s), errors at t = 2 s against a fine reference
    fall at least 192x (2^7.6) when the step halves from 0.2 s. (That they do not fall
    faster than 2^8 at every step is not observable here: between 0.1 s and 0.025 s the
    error falls 700x a halving, below that it reaches rounding; the order is exactly 8 by
    the order conditions above.)"""
    rigid = PlantModel(ROBOT, rigid=True)
    q0, qd0 = rigid.initial_state(paper_initial_state()[0], np.r_[0.5, -0.5, 1.0, 2.0, -2.0, 3.0, np.zeros(10)])
    F = np.r_[10.0, 5.0, 2.0, 1.0, 1.0, 0.5, np.zeros(10)]
    reference, _ = rigid.advance(q0, qd0, F, 2.0, 1e-3)
    errors = [np.abs(rigid.advance(q0, qd0, F, 2.0, h)[0] - reference).max() for h in (0.2, 0.1, 0.05)]
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all(ratios > 192) and errors[-1] > 1e3 * np.abs(reference).max() * np.finfo(float).eps, ratios


def test_the_step_control_follows_its_tolerance():
    """0.1 s from Eq. (67) with a random velocity at T = 1 ms, steps of at most 1 ms: a
    tighter tolerance gives shorter steps and a smaller error, within a hundred times the
    tolerance over the hundred samples; a loose one takes the whole sample in one step."""
    q0, qd0 = paper_initial_state()
    qd0 = _initial_states()[1][1]
    F = np.r_[10.0, 5.0, 2.0, 1.0, 1.0, 0.5, np.zeros(10)]

    def observed(q, qd):
        return np.r_[q[:N_RIGID], PLANT.readings(q, qd, q)[:2].ravel()]

    reference = observed(*PLANT.advance(q0, qd0, F, 0.1, 1e-5))
    proposals, errors = [], []
    for tolerance in (1e-4, 1e-8, 1e-11):
        control, x = StepControl(tolerance), (q0, qd0)
        for k in range(100):
            x = PLANT.advance(*x, F, 1e-3, 1e-3, control=control)
        proposals.append(control.h)
        errors.append(np.abs(observed(*x) - reference).max())
        assert errors[-1] < 100 * tolerance * (1 + np.abs(reference).max()), (tolerance, errors[-1])
    assert proposals[0] == 1e-3 and proposals[0] > proposals[1] > proposals[2]
    assert errors[0] > errors[1] > errors[2]


def test_a_tolerance_that_cannot_be_met_is_a_step_size_error_and_a_bad_one_a_value_error():
    q0, qd0 = paper_initial_state()
    with pytest.raises(StepSizeError, match="1e-300 needs a step shorter than 1e-11 s"):
        PLANT.advance(q0, qd0, np.zeros(16), 1e-3, 1e-3, control=StepControl(1e-300))
    for bad in (0.0, -1e-6, math.nan, math.inf):
        with pytest.raises(ValueError, match="tolerance"):
            StepControl(bad)


def test_rigid_mode_freezes_the_elastic_coordinates_and_follows_M_r():
    rigid = PlantModel(ROBOT, rigid=True)
    q0, qd0 = rigid.initial_state(*paper_initial_state())
    assert np.all(q0[N_RIGID:] == 0)
    F = np.r_[10.0, 5.0, 2.0, 1.0, 1.0, 0.5, np.ones(10)]
    qdd = rigid.acceleration(q0, qd0, F)
    M = ROBOT.mass_matrix(q0)[:N_RIGID, :N_RIGID]
    assert np.allclose(M @ qdd[:N_RIGID], (ROBOT.G @ F)[:N_RIGID]) and np.all(qdd[N_RIGID:] == 0)
    q, qd = rigid.advance(q0, qd0, F, 0.1)
    assert np.all(q[N_RIGID:] == 0) and np.all(qd[N_RIGID:] == 0) and np.abs(q[:2] - q0[:2]).max() > 1e-3


def test_internal_step_divides_the_communication_step():
    assert substeps(1e-3, 2.5e-4) == 4
    assert substeps(1e-3, 3e-4) == 4
    assert substeps(1e-4, 2.5e-4) == 1
    with pytest.raises(ValueError):
        substeps(0.0, 1e-4)
