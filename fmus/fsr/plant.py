"""Time integration of the plant, Eq. (19), over one communication step with F held.

The scheme is the explicit Runge-Kutta pair of Dormand and Prince of order 8 with embedded
estimates of orders 5 and 3 (DOP853; Hairer, Norsett and Wanner, Solving Ordinary
Differential Equations I, 2nd ed., Sec. II.10), twelve evaluations of Eq. (19) a step, on
x = (q, qd): k_i = f(x + h sum_j a_ij k_j), x_new = x + h sum_i b_i k_i (`fsr.runge_kutta.DP8`).

Why order 8: the elastic modes reach about 815 rad/s (free-floating, Eq. 67 configuration),
and what limits the accuracy is the phase error of that mode, which accumulates over the
run: on x' = i w x one step of the scheme is off by |R(i w h) - exp(i w h)| (R: the
stability polynomial), 2e-11 at w h = 0.41 (h = 0.5 ms) against 2.9e-6 for classical RK4 at
w h = 0.2 (h = 0.25 ms). Over 0.5 s that is 2e-8 of the mode's amplitude against 6e-3: with
that mode's station rates near 100 m/s (Eq. 67 sets xi = 0.01 on every function), RK4
misses them by 0.05-0.2 m/s; this scheme by 1e-6 m/s.

Without a tolerance, the steps are fixed: n = ceil(T / h_max) equal steps of T / n, at most
DEFAULT_H_MAX = 0.5 ms (two steps, 24 evaluations, at T = 1 ms). With a tolerance
(`StepControl`, the FMI tolerance of fmi2SetupExperiment), the step is chosen by the
embedded error estimate, at most h_max, the communication step split into equal parts no
longer than the step the control proposes.

One configuration at a time (the FMU's case), the steps run in the compiled kernel of
`fsr.native` when `master build` has built it (same arithmetic to rounding); batches of
configurations, or no kernel, run in numpy.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import native
from .robot import N_Q, N_RIGID, XI, Robot
from .runge_kutta import DP8

DEFAULT_H_MAX = 5e-4  # [s]
#: step-size control (Hairer et al., Sec. II.4): h_new = h min(GROWTH, max(SHRINK,
#: SAFETY err^(-1/8))), no growth right after a rejected step
SAFETY, SHRINK, GROWTH = 0.9, 0.2, 6.0
#: a step the control would shorten below this fraction of h_max cannot be taken
SMALLEST_STEP = 1e-8


class NonFiniteStateError(ArithmeticError):
    """The integration produced a non-finite state (the run has diverged); an FMU reports it
    in the FMI log category `log_category`."""

    log_category = "divergence"


class StepSizeError(ArithmeticError):
    """The step-size control found no step long enough that meets the tolerance."""


@dataclass
class StepControl:
    """Step-size control of `PlantModel.advance` to a tolerance (the FMI tolerance of
    fmi2SetupExperiment), relative and absolute at once: a step is accepted when the
    embedded estimate, in the RMS norm of its components each divided by
    tolerance (1 + max(|x_i|, |x_new_i|)) (units of q, qd), is at most 1.
    h: the step [s] the control proposes for the next step (None: start at h_max); kept
    from one communication step to the next."""

    tolerance: float
    h: float | None = None

    def __post_init__(self):
        if not (math.isfinite(self.tolerance) and self.tolerance > 0.0):
            raise ValueError(f"tolerance = {self.tolerance!r}: must be a finite number > 0")

    def error(self, x: np.ndarray, x_new: np.ndarray, e5: np.ndarray, e3: np.ndarray) -> float:
        """The scaled error of a step from x to x_new (2, ..., 16) whose fifth- and
        third-order differences are e5, e3 (same shape): DOP853's combination
        |e5|^2 / sqrt(|e5|^2 + 0.01 |e3|^2) of the RMS norms, which is O(h^8); infinite
        when it overflows."""
        scale = self.tolerance * (1.0 + np.maximum(np.abs(x), np.abs(x_new)))
        with np.errstate(over="ignore", invalid="ignore"):
            e5_squared = float(np.mean(np.square(e5 / scale)))
            e3_squared = float(np.mean(np.square(e3 / scale)))
            if e5_squared == 0.0:
                return 0.0
            combined = e5_squared / math.sqrt(e5_squared + 0.01 * e3_squared)
        return combined if math.isfinite(combined) else math.inf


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

    def step(self, x: np.ndarray, F: np.ndarray, h: float, qdd: np.ndarray | None = None,
             estimate: bool = False):
        """One step of length h [s] of the DOP853 scheme on the state x = [q, qd] (2, ..., 16)
        -> x_new (2, ..., 16); with estimate, (x_new, e5, e3): also the differences to the
        embedded fifth- and third-order results (2, ..., 16). qdd: the acceleration at x
        under F when the caller already has it (the first stage)."""
        k = np.empty((DP8.stages,) + x.shape)  # [qd, qdd] (2, ..., 16) at the twelve stages
        k[0, 0] = x[1]
        k[0, 1] = self.acceleration(x[0], x[1], F) if qdd is None else qdd
        for i in range(1, DP8.stages):
            stage = x + h * _combination(DP8.a[i, :i], k[:i])
            k[i, 0] = stage[1]
            k[i, 1] = self.acceleration(stage[0], stage[1], F)
        x_new = x + h * _combination(DP8.b, k)
        if not estimate:
            return x_new
        return x_new, h * _combination(DP8.e5, k), h * _combination(DP8.e3, k)

    def advance(self, q, qd, F, T: float, h_max: float = DEFAULT_H_MAX, qdd=None,
                control: StepControl | None = None):
        """Integrate over [0, T] [s] with F held; q, qd (..., 16). Without control, in
        ceil(T / h_max) equal steps; with it, in steps chosen to its tolerance, at most h_max
        [s]. qdd: the acceleration at (q, qd) under F when known (saves one evaluation).
        Returns (q, qd). Raises NonFiniteStateError when the state stops being finite,
        StepSizeError when the control finds no step it can take."""
        n = substeps(T, h_max)  # checks T and h_max too
        if control is not None:
            return self._advance_controlled(q, qd, F, T, h_max, qdd, control)
        if self.kernel is not None and np.ndim(q) == np.ndim(qd) == np.ndim(F) == 1:
            q, qd, code = self.kernel.advance(q, qd, F, T, n, qdd)
            _raise_for(code)
            return q, qd
        h = T / n
        x = np.array(np.broadcast_arrays(q, qd), dtype=float)
        with np.errstate(over="ignore", invalid="ignore"):  # divergence is checked below
            for i in range(n):
                x = self.step(x, F, h, qdd if i == 0 else None)
        if not np.all(np.isfinite(x)):
            raise NonFiniteStateError("the state is no longer finite")
        return x[0], x[1]

    def _advance_controlled(self, q, qd, F, T: float, h_max: float, qdd, control: StepControl):
        """`advance` with step-size control: what remains of [0, T] is split into the fewest
        equal steps no longer than the proposed step; a step whose scaled error exceeds 1 is
        taken again shorter, an accepted one sets the next proposal (at most h_max). The last
        step is what remains, so the integration ends at T itself."""
        x = np.array(np.broadcast_arrays(q, qd), dtype=float)
        remaining, proposal, may_grow = T, min(control.h or h_max, h_max), True
        while True:
            n = substeps(remaining, proposal)
            h = remaining / n
            if qdd is None:
                qdd = self.acceleration(x[0], x[1], F)
            x_new, e5, e3 = self._estimated_step(x, F, h, qdd)
            error = control.error(x, x_new, e5, e3)
            factor = GROWTH if error == 0.0 else min(GROWTH, max(SHRINK, SAFETY * error ** -0.125))
            if error <= 1.0:
                x, qdd = x_new, None
                proposal = min(h_max, h * (factor if may_grow else min(factor, 1.0)))
                may_grow = True
                if n == 1:
                    control.h = proposal
                    return x[0], x[1]
                remaining -= h
            else:
                proposal, may_grow = h * factor, False
                if proposal < SMALLEST_STEP * h_max:
                    raise StepSizeError(f"the tolerance {control.tolerance:g} needs a step shorter than "
                                        f"{SMALLEST_STEP * h_max:.3g} s, {T - remaining:.9g} s into the step")

    def _estimated_step(self, x: np.ndarray, F, h: float, qdd: np.ndarray):
        """`step` with its error estimate, on the kernel for one configuration; checked finite."""
        if self.kernel is not None and x.ndim == 2 and np.ndim(F) == 1:
            q, qd, e5, e3, code = self.kernel.estimated_step(x[0], x[1], F, h, qdd)
            _raise_for(code)
            return np.array([q, qd]), e5, e3
        with np.errstate(over="ignore", invalid="ignore"):  # divergence is checked below
            x_new, e5, e3 = self.step(x, F, h, qdd, estimate=True)
        if not np.all(np.isfinite(x_new)):
            raise NonFiniteStateError("the state is no longer finite")
        return x_new, e5, e3

    def initial_state(self, q0: np.ndarray, qd0: np.ndarray):
        """The state the integration starts from: in rigid mode xi = xi' = 0."""
        q, qd = np.array(q0, dtype=float), np.array(qd0, dtype=float)
        if self.rigid:
            q[N_RIGID:] = 0.0
            qd[N_RIGID:] = 0.0
        return q, qd


def _combination(weights: np.ndarray, slopes: np.ndarray) -> np.ndarray:
    """sum_j weights[j] slopes[j]: weights (m,), slopes (m, ...) -> (...) (one vector-matrix
    product; np.tensordot costs four times as much on these small arrays)."""
    return (weights @ slopes.reshape(len(weights), -1)).reshape(slopes.shape[1:])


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
