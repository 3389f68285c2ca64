"""Time integration of the plant, Eq. (19), over one communication step with F held.

The classical fourth-order Runge-Kutta scheme on x = (q, qd), with a fixed internal step that
divides the communication step T: n = ceil(T / h_max) substeps of T / n. The elastic modes
reach about 805 rad/s (free-floating, Eq. 67 configuration), so RK4 is stable for
h < 2.8 / 805 = 3.5 ms, and its amplitude error per step, (w h)^6 / 144, stays below 1e-6
for w h < 0.24, i.e. h <= 3e-4 s: that is why DEFAULT_H_MAX is 2.5e-4 s (four substeps at
T = 1 ms). Energy conservation to 1e-8 over 2 s needs h of about 2e-5 s (see tests).
"""
from __future__ import annotations

import math

import numpy as np

from .robot import N_RIGID, Robot

DEFAULT_H_MAX = 2.5e-4  # [s]


class NonFiniteStateError(ArithmeticError):
    """The integration produced a non-finite state (the run has diverged)."""


class PlantModel:
    """The flexible robot as an initial-value problem: q'' = f(q, q', F).

    rigid: freeze the elastic coordinates at zero (only the six rigid equations, with
    xi = xi' = 0), for studies of the tracking law alone.
    damping: stiffness-proportional structural damping coefficient [s] (D = damping K).
    """

    def __init__(self, robot: Robot, rigid: bool = False, damping: float = 0.0):
        if not (math.isfinite(damping) and damping >= 0.0):
            raise ValueError(f"damping = {damping!r}: must be a finite number >= 0")
        self.robot = robot
        self.rigid = rigid
        self.damping = damping

    def acceleration(self, q: np.ndarray, qd: np.ndarray, F: np.ndarray) -> np.ndarray:
        """qdd (16,) [m/s^2, rad/s^2, 1/s^2] at q, qd (16,) under F (16,) [N, N m]."""
        if not self.rigid:
            return self.robot.acceleration(q, qd, F, self.damping)
        M, h = self.robot.dynamics(q, qd)
        rhs = self.robot.generalized_force(F)[:N_RIGID] - h[:N_RIGID]
        qdd = np.zeros_like(q)
        qdd[:N_RIGID] = np.linalg.solve(M[:N_RIGID, :N_RIGID], rhs)
        return qdd

    def rk4_step(self, q, qd, F, h: float):
        """One classical RK4 step of length h [s] on (q, qd) -> (q, qd)."""
        k1v = self.acceleration(q, qd, F)
        q2, qd2 = q + 0.5 * h * qd, qd + 0.5 * h * k1v
        k2v = self.acceleration(q2, qd2, F)
        q3, qd3 = q + 0.5 * h * qd2, qd + 0.5 * h * k2v
        k3v = self.acceleration(q3, qd3, F)
        q4, qd4 = q + h * qd3, qd + h * k3v
        k4v = self.acceleration(q4, qd4, F)
        q_new = q + (h / 6.0) * (qd + 2.0 * qd2 + 2.0 * qd3 + qd4)
        qd_new = qd + (h / 6.0) * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
        return q_new, qd_new

    def advance(self, q, qd, F, T: float, h_max: float = DEFAULT_H_MAX):
        """Integrate over [0, T] [s] with F held, in ceil(T / h_max) equal substeps.
        Returns (q, qd). Raises NonFiniteStateError when the state stops being finite."""
        n = substeps(T, h_max)
        h = T / n
        with np.errstate(over="ignore", invalid="ignore"):  # divergence is checked below
            for _ in range(n):
                q, qd = self.rk4_step(q, qd, F, h)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
            raise NonFiniteStateError("the state is no longer finite")
        return q, qd

    def initial_state(self, q0: np.ndarray, qd0: np.ndarray):
        """The state the integration starts from: in rigid mode xi = xi' = 0."""
        q, qd = np.array(q0, dtype=float), np.array(qd0, dtype=float)
        if self.rigid:
            q[N_RIGID:] = 0.0
            qd[N_RIGID:] = 0.0
        return q, qd


def substeps(T: float, h_max: float) -> int:
    """Number of equal internal steps of at most h_max [s] that divide T [s]."""
    if not (T > 0.0 and h_max > 0.0 and math.isfinite(T) and math.isfinite(h_max)):
        raise ValueError(f"step {T!r} and internal step {h_max!r} must be finite and > 0")
    return max(1, math.ceil(T / h_max * (1.0 - 1e-12)))
