"""The explanations of the findings: the tip-acceleration loop and the filter that breaks it."""
import numpy as np
import pytest

from fsr_cosim.analysis import start_loop_gain
from fsr.filters import FirstOrderLowPass


def test_the_measured_tip_acceleration_closes_a_loop_with_gain_above_one():
    """At Eq. (67), with the final scheme's LQR: rho(L) = 1.45 per sample, whatever T."""
    gain, tip_acc = start_loop_gain(0.01)
    assert np.all(np.abs(tip_acc) > 1e4)  # xi(0) = 0.01 on every function
    assert np.abs(np.linalg.eigvals(gain)).max() == pytest.approx(1.447, rel=0.01)


def test_the_loop_gain_grows_with_the_initial_deflection():
    """The Eq. (59) compensation cancels the joint torques' direct path; what is left runs
    through the LQR's design model and its state feedback, so rho(L) is proportional to xi(0)."""
    rho = [np.abs(np.linalg.eigvals(start_loop_gain(xi0)[0])).max() for xi0 in (0.0, 0.005, 0.01)]
    assert rho[0] < 1e-6 and rho[2] == pytest.approx(2 * rho[1], rel=0.02)


def test_without_the_term_there_is_no_loop():
    assert np.abs(start_loop_gain(0.01, tip_acceleration=0)[0]).max() < 1e-9


def test_low_pass_from_rest_is_the_exact_discretisation():
    tau, T = 0.05, 1e-3
    low_pass = FirstOrderLowPass(tau)
    outputs = [low_pass(np.ones(2), T)[0] for _ in range(200)]
    exact = 1.0 - np.exp(-T * np.arange(1, 201) / tau)
    assert np.allclose(outputs, exact, rtol=0, atol=1e-14)
    assert np.array_equal(FirstOrderLowPass(0.0)(np.array([3.0, -1.0]), T), [3.0, -1.0])
    with pytest.raises(ValueError, match="time constant"):
        FirstOrderLowPass(-1.0)


def test_the_filter_moves_the_loop_eigenvalues_inside_the_unit_circle():
    """y(k) = (a I + (1 - a) L) y(k-1): stable for a = exp(-T/tau) with tau = 50 ms."""
    L = start_loop_gain(0.01)[0]
    a = np.exp(-1e-3 / 0.05)
    assert np.abs(np.linalg.eigvals(a * np.eye(2) + (1 - a) * L)).max() < 1.0
