"""Time integration of the plant, Eq. (19), over one communication step with F held.

The classical fourth-order Runge-Kutta scheme on x = (q, qd), with a fixed internal step that
divides the communication step T: n = ceil(T / h_max) substeps of T / n. The elastic modes
reach about 805 rad/s (free-floating, Eq. 67 configuration), so RK4 is stable for
h < 2.8 / 805 = 3.5 ms, and its amplitude error per step, (w h)^6 / 144, stays below 1e-6
for w h < 0.24, i.e. h <= 3e-4 s: that is why DEFAULT_H_MAX is 2.5e-4 s (four substeps at
T = 1 ms). Energy conservation to 1e-8 over 2 s needs h of about 2e-5 s (see tests).

One configuration at a time (the FMU's case), the steps run in the compiled kernel of
`fsr.native` when `master build` has built it (15 times faster, same arithmetic to rounding);
batches of configurations, or no kernel, run in numpy.
"""
from __future__ import annotations

import math

import numpy as np

from . import native
from .robot import N_Q, N_RIGID, XI, Robot

DEFAULT_H_MAX = 2.5e-4  # [s]
#: RK4 (Butcher tableau): stage i + 1 is evaluated at x + _RK4_NODES[i] h slope_i; the step
#: is x + h / 6 (_RK4_WEIGHTS . slopes)
_RK4_NODES = (0.5, 0.5, 1.0, None)
_RK4_WEIGHTS = np.array([1.0, 2.0, 2.0, 1.0])


class NonFiniteStateError(ArithmeticError):
    """The integration produced a non-finite state (the run has diverged); an FMU reports it
    in the FMI log category `log_category`."""

    log_category = "divergence"


class PlantModel:
    """The flexible robot as an initial-value problem: q'' = f(q, q', F).

    rigid: freeze the elastic coordinates at zero (only the six rigid equations, with
    xi = xi' = 0), for studies of the tracking law alone.
    damping: stiffness-proportional structural damping coefficient [s] (D = damping K).
    compiled: use the compiled kernel for single configurations: None when it is built,
    False never (numpy only), True always (ValueError when it is not built).
    """

    def __init__(self, robot: Robot, rigid: bool = False, damping: float = 0.0,
                 compiled: bool | None = None):
        if not (math.isfinite(damping) and damping >= 0.0):
            raise ValueError(f"damping = {damping!r}: must be a finite number >= 0")
        self.robot = robot
        self.rigid = rigid
        self.damping = damping
        self.kernel = None if compiled is False else native.load(robot, rigid, damping)
        if compiled and self.kernel is None:
            raise ValueError("the compiled kernel is not built (run `master build`) or is out of date")
        self._readings_map = _readings_map(robot)
        self._motion = np.zeros((3, N_Q))  # q, qd, qdd of `readings`

    def readings(self, q, qd, qdd) -> np.ndarray:
        """The tip deflections u_i(L_i) (Eq. 10) and the sensor readings u_i(x_ij) (Eq. 11)
        of q, qd and qdd (16,): rows [m, m/s, m/s^2], columns [u_1, u_2, w_1 (5), w_2 (5)]."""
        self._motion[0], self._motion[1], self._motion[2] = q, qd, qdd
        return self._motion @ self._readings_map

    def acceleration(self, q: np.ndarray, qd: np.ndarray, F: np.ndarray) -> np.ndarray:
        """qdd (16,) [m/s^2, rad/s^2, 1/s^2] at q, qd (16,) under F (16,) [N, N m]."""
        if self.kernel is not None and q.ndim == qd.ndim == np.ndim(F) == 1:
            qdd, code = self.kernel.acceleration(q, qd, F)
            _raise_for(code)
            return qdd
        if not self.rigid:
            return self.robot.acceleration(q, qd, F, self.damping)
        M, h = self.robot.dynamics(q, qd)
        rhs = self.robot.generalized_force(F)[:N_RIGID] - h[:N_RIGID]
        qdd = np.zeros_like(q)
        qdd[:N_RIGID] = np.linalg.solve(M[:N_RIGID, :N_RIGID], rhs)
        return qdd

    def energy(self, q: np.ndarray, qd: np.ndarray):
        """Mechanical energy T + V [J] of the robot at q, qd (..., 16)."""
        if self.kernel is not None and q.ndim == qd.ndim == 1:
            return self.kernel.energy(q, qd)
        return self.robot.energy(q, qd)

    def rk4_step(self, x: np.ndarray, F: np.ndarray, h: float, qdd: np.ndarray | None = None):
        """One classical RK4 step of length h [s] on the state x = [q, qd] (2, ..., 16) ->
        (2, ..., 16). qdd: the acceleration at x under F when the caller already has it."""
        slopes = np.empty((4,) + x.shape)  # [qd, qdd] (2, ..., 16) at the four stages
        stage = x
        for slope, node in zip(slopes, _RK4_NODES):
            slope[0] = stage[1]
            slope[1] = self.acceleration(stage[0], stage[1], F) if qdd is None else qdd
            qdd = None
            if node:
                stage = x + (node * h) * slope
        return x + (h / 6.0) * (_RK4_WEIGHTS @ slopes.reshape(4, -1)).reshape(x.shape)

    def advance(self, q, qd, F, T: float, h_max: float = DEFAULT_H_MAX, qdd=None):
        """Integrate over [0, T] [s] with F held, in ceil(T / h_max) equal substeps; q, qd
        (..., 16). qdd: the acceleration at (q, qd) under F when known (saves one evaluation).
        Returns (q, qd). Raises NonFiniteStateError when the state stops being finite."""
        n = substeps(T, h_max)
        if self.kernel is not None and np.ndim(q) == np.ndim(qd) == np.ndim(F) == 1:
            q, qd, code = self.kernel.advance(q, qd, F, T, n, qdd)
            _raise_for(code)
            return q, qd
        h = T / n
        if np.shape(q) != np.shape(qd):
            q, qd = np.broadcast_arrays(q, qd)
        x = np.array([q, qd], dtype=float)
        with np.errstate(over="ignore", invalid="ignore"):  # divergence is checked below
            for i in range(n):
                x = self.rk4_step(x, F, h, qdd if i == 0 else None)
        if not np.all(np.isfinite(x)):
            raise NonFiniteStateError("the state is no longer finite")
        return x[0], x[1]

    def initial_state(self, q0: np.ndarray, qd0: np.ndarray):
        """The state the integration starts from: in rigid mode xi = xi' = 0."""
        q, qd = np.array(q0, dtype=float), np.array(qd0, dtype=float)
        if self.rigid:
            q[N_RIGID:] = 0.0
            qd[N_RIGID:] = 0.0
        return q, qd


def _readings_map(robot: Robot) -> np.ndarray:
    """(16, 12): q @ map = [u_1(L1), u_2(L2), u_1(x_1j) (5), u_2(x_2j) (5)]."""
    readings = np.zeros((N_Q, 12))
    readings[:, :2] = robot.tip_deflections(np.eye(N_Q))
    for b, (arm, xs) in enumerate(zip(robot.arms, XI)):
        readings[xs, 2 + 5 * b:7 + 5 * b] = arm.Phi_st.T
    return readings


def _raise_for(code: int) -> None:
    """The exception of a kernel return code, as the numpy path raises it."""
    if code == native.NOT_FINITE:
        raise NonFiniteStateError("the state is no longer finite")
    if code != native.OK:
        raise np.linalg.LinAlgError("the mass matrix is not positive definite")


def substeps(T: float, h_max: float) -> int:
    """Number of equal internal steps of at most h_max [s] that divide T [s]."""
    if not (T > 0.0 and h_max > 0.0 and math.isfinite(T) and math.isfinite(h_max)):
        raise ValueError(f"step {T!r} and internal step {h_max!r} must be finite and > 0")
    return max(1, math.ceil(T / h_max * (1.0 - 1e-12)))
