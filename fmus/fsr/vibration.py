"""Vibration control of Secs. V and VI: time-varying discrete LQR with disturbance
compensation, sample by sample.

At sample k (period T [s]) with the rigid state q_r(k), qd_r(k) and the elastic state
x(k) = [xi1, xi2, xi1', xi2'] (20,) [1, 1/s]:

1. the design model (M, C, K_d) (each (10, 10)) of the chosen variant at the rigid state:
     0  Eq. (51):  (M_e,  C_e,  K_e)
     1  Eq. (64):  (M_e*, C_e,  K_e)            (the paper's final scheme)
     2  Eqs. (62)-(63): (M_e*, C_e*, K_e*)
2. A = [[0, I], [-M^-1 K_d, -M^-1 C]] (20, 20), B = [[0], [M^-1]] (20, 10), Eq. (54);
   the zero-order-hold pair Ahat = e^{AT}, Bhat = int_0^T e^{As} ds B (Eq. 53, ERRATA 16)
   from the exponential of [[A, B], [0, 0]] T;
3. Khat (20, 20) of the discrete algebraic Riccati equation (57), the gain
   Kgain = (R + Bhat^T Khat Bhat)^-1 Bhat^T Khat Ahat (10, 20) of Eq. (56) (ERRATA 17),
   Q_ee = u(k) = -Kgain x(k) (10,) [N, N m];
4. Q_er(k) (10,) = d_r of Eq. (50) (qdd_r(k-1) as estimate) or Eq. (59) (u_r(k)), or 0;
5. the actuator moments tau (10,) [N m] with G_i tau_i = Q_e,i + Phi_i'(L_i) M_{i+1}
   (Eqs. 16, A7-A8): the tracker's joint torques M2, M3 already load the elastic rows
   with -Phi_i'(L_i) M_{i+1}, so the moments supply the rest of Q_e = Q_er + Q_ee.

Beyond the paper (delay_samples = D > 0, docs/flight-variant.md): the moments reach the
plant D samples after they are computed, so the plant applies Q_ee(k - D) over
[t_k, t_k+1). The LQR is then the optimal one of the delay-augmented pair (`augmented_pair`,
state [x(k), Q_ee(k-D), .., Q_ee(k-1)]), whose gain is the undelayed gain acting on the
state predicted D samples ahead over the forces in flight (`predictor_gain`): Q_ee(k) =
-Kgain xhat(k+D); this option runs on the numpy path (the compiled kernel has no delay).
compensation = 3 is Eq. (59) with, in place of the tracker's u_r, the rigid acceleration its
command F_r (6,) gives at the measured rigid state on the design model (Eq. 21,
`realised_acceleration`), in d_r and in K_M alike: the two agree when the command was
computed at that state, and differ when the tracker computed it on a predicted one (a late
tracker). The kernel computes it as compensation 2 on that acceleration.

The Riccati equation is solved by Newton's method (Hewer's iteration, in residual form)
started from the polynomial extrapolation of the last solutions Newton produced; every
solution is checked: its relative residual ||Res(Khat)||_F / ||Khat||_F of Eq. (57) must
fall below RICCATI_TOLERANCE and Ahat - Bhat Kgain must be Schur stable (a Lyapunov
certificate, see `lyapunov_certificate`, else the eigenvalues), else (and at the first
sample) scipy's solve_discrete_are is used (in a Python without scipy, a doubling
algorithm in numpy) and its solution checked the same way. The
spectral radius of the closed loop, a diagnostic, is computed only when it is asked for.

When the compiled kernel (`fsr.native.lqr`) is built, VibrationController runs the whole
sample in it: the same steps and acceptance test, with two differences of method that
give the same answers to rounding (tests/lqr): the ZOH exponential is a Pade
approximant with scaling and squaring of its own, and a warm-started Newton solution
whose Lyapunov certificate fails is not tried on its eigenvalues: the sample goes to
scipy instead. This module stays the reference and the fallback.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from .native import lqr as lqr_native
from .partition import Partition
from .robot import N_RIGID, Robot, lapack
from .vibration_model import DesignModel

N_E = 10          # elastic coordinates, xi1 (5) and xi2 (5)
N_X = 2 * N_E     # LQR state x = [xi, xi']
#: accepted relative residual ||Res||_F / ||Khat||_F of the Riccati equation (57); scipy's
#: own solutions reach about 1e-12 here, and one Newton step from the last sample's Khat
#: almost always reaches this
RICCATI_TOLERANCE = 1e-10
#: Newton (Hewer) steps tried from the warm start before falling back to scipy
NEWTON_STEPS = 4
#: squarings of the Stein doubling before the closed loop is declared not Schur stable
DOUBLING_STEPS = 40
#: the doubling of a Newton step stops once what it leaves out can add at most this share of
#: the tolerance to the next Riccati residual (see `solve_stein`)
TRUNCATION_SHARE = 1e-2
#: Newton solutions through which the warm start is extrapolated (a cubic): in docking_case2
#: it needs a Newton step at 3.8 % of the samples of the first 0.5 s at T = 1e-4 s, and at
#: 1 ms at 19 % of the samples of the 5 s (49 % in the first second); (the line through the
#: last two accepted solutions: 50 % and 100 %)
EXTRAPOLATION_POINTS = 4

#: the longest computation delay the delay-augmented design accepts [samples]
MAX_DELAY = 10

DESIGN_MODELS = {0: "Eq. (51): M_e, C_e, K_e", 1: "Eq. (64): M_e*, C_e, K_e",
                 2: "Eqs. (62)-(63): M_e*, C_e*, K_e*"}
COMPENSATIONS = {0: "none", 1: "Eq. (50) with qdd_r(k-1)", 2: "Eq. (59) with u_r(k)",
                 3: "Eq. (59) with the acceleration F_r(k) gives, M_r^-1 (G_r F_r - C_r qd_r)"}
#: compensation 3 is compensation 2 on the acceleration F_r realises (`command_acceleration`)
REALISED = 3
STATE_SOURCES = {0: "sensor readings w, w' through Eq. (11)", 1: "q, qd"}

_EPS = np.finfo(float).eps
_EYE_E = np.eye(N_E)
_A_PATTERN = np.eye(N_X, k=N_E)  # the [0, I] rows of A in Eq. (54)


class LqrParameterError(ValueError):
    """A setting of the vibration controller is out of its range."""


class LqrNumericalError(ArithmeticError):
    """The controller produced a non-finite number or an unsolvable Riccati equation."""


@dataclass(frozen=True)
class LqrSettings:
    """The controller's parameters (the LQR FMU's parameters, Eq. 72).

    enabled: 0 gives zero moments. compensation: see COMPENSATIONS. design_model: see
    DESIGN_MODELS. q_weight_xi1, q_weight_xi2, q_weight_xi1d, q_weight_xi2d: the diagonal of
    Q (Eq. 72, ERRATA 19) on xi1, xi2 [1/m^2-like, per modal coordinate] and their rates.
    r_weight: R = r_weight I (10, 10). gain_update_period [s]: the gain is recomputed at
    the first sample and then whenever this much time has passed (0: every sample).
    state_source: see STATE_SOURCES. delay_samples: D >= 0, the samples after which the
    host applies the moments (computation delay); the gain is the delay-augmented one.
    """

    enabled: int = 1
    compensation: int = 2
    design_model: int = 1
    q_weight_xi1: float = 2.0e4
    q_weight_xi2: float = 1.0e4
    q_weight_xi1d: float = 2.0e4
    q_weight_xi2d: float = 1.0e4
    r_weight: float = 1.0
    gain_update_period: float = 0.0
    state_source: int = 0
    delay_samples: int = 0

    def __post_init__(self):
        for name, allowed in (("enabled", (0, 1)), ("compensation", COMPENSATIONS),
                              ("design_model", DESIGN_MODELS), ("state_source", STATE_SOURCES)):
            if getattr(self, name) not in allowed:
                raise LqrParameterError(f"{name} = {getattr(self, name)!r}: must be one of "
                                        f"{sorted(allowed)}")
        for name in ("q_weight_xi1", "q_weight_xi2", "q_weight_xi1d", "q_weight_xi2d"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise LqrParameterError(f"{name} = {getattr(self, name)!r}: must be finite, >= 0")
        if not (np.isfinite(self.r_weight) and self.r_weight > 0):
            raise LqrParameterError(f"r_weight = {self.r_weight!r}: must be finite and > 0")
        if not (np.isfinite(self.gain_update_period) and self.gain_update_period >= 0):
            raise LqrParameterError(
                f"gain_update_period = {self.gain_update_period!r} s: must be finite and >= 0")
        if not (isinstance(self.delay_samples, int) and 0 <= self.delay_samples <= MAX_DELAY):
            raise LqrParameterError(f"delay_samples = {self.delay_samples!r}: must be an integer "
                                    f"in [0, {MAX_DELAY}] (samples)")

    def weights(self) -> tuple[np.ndarray, np.ndarray]:
        """Q (20, 20) and R (10, 10) of Eqs. (55), (72)."""
        q = np.repeat([self.q_weight_xi1, self.q_weight_xi2, self.q_weight_xi1d,
                       self.q_weight_xi2d], N_E // 2)
        return np.diag(q), self.r_weight * np.eye(N_E)


# ---------------------------------------------------------------------------- the design model
def design_matrices(blocks: Partition, design_model: int):
    """(M, C, K_d) (each (10, 10)) of the design model 0, 1 or 2 (DESIGN_MODELS)."""
    if design_model == 0:
        return blocks.M_e, blocks.C_e, blocks.K_e
    if design_model == 1:
        return blocks.modified_mass(), blocks.C_e, blocks.K_e
    return blocks.modified()


def state_space(M, C, K_d):
    """A (20, 20) [1, 1/s, 1/s^2] and B (20, 10) [1/kg-like] of Eq. (54): M^-1 K_d, M^-1 C
    and M^-1 from one LU factorisation of M (LAPACK dgesv)."""
    _, _, solved, info = lapack("dgesv")(M, np.concatenate((K_d, C, _EYE_E), axis=1))
    if info != 0:
        raise np.linalg.LinAlgError(f"the design-model mass matrix is singular (dgesv info {info})")
    A = _A_PATTERN.copy()
    A[N_E:] = -solved[:, :N_X]
    B = np.zeros((N_X, N_E))
    B[N_E:] = solved[:, N_X:]
    return A, B


def zero_order_hold(A, B, T: float):
    """Ahat = e^{AT} (20, 20), Bhat = int_0^T e^{As} ds B (20, 10): Eq. (53), ERRATA 16,
    from the exponential of the augmented matrix [[A, B], [0, 0]] T (valid for singular A)."""
    n, m = B.shape
    augmented = np.zeros((n + m, n + m))
    augmented[:n, :n] = A * T
    augmented[:n, n:] = B * T
    from scipy.linalg import expm  # the numpy path only: the kernel has its own exponential
    E = expm(augmented)
    return E[:n, :n], E[:n, n:]


def augmented_pair(Ahat, Bhat, D: int):
    """The sampled pair with the input D samples late, x(k+1) = Ahat x(k) + Bhat u(k-D):
    state z = [x(k), u(k-D), .., u(k-1)] (20 + 10 D,), z(k+1) = Aaug z(k) + Baug u(k),
    Aaug (20 + 10 D, 20 + 10 D), Baug (20 + 10 D, 10). D = 0 gives (Ahat, Bhat)."""
    n, m = Bhat.shape
    size = n + m * D
    Aaug, Baug = np.zeros((size, size)), np.zeros((size, m))
    Aaug[:n, :n] = Ahat
    if D == 0:
        Baug[:n] = Bhat
        return Aaug, Baug
    Aaug[:n, n:n + m] = Bhat
    Aaug[n:size - m, n + m:] = np.eye(m * (D - 1))  # the forces in flight move up the line
    Baug[size - m:] = np.eye(m)
    return Aaug, Baug


def prediction_maps(Ahat, Bhat, D: int) -> list[np.ndarray]:
    """[Phi_0, .., Phi_D], Phi_i (20, 20 + 10 D) the map from z(k) of `augmented_pair` to
    the state x(k+i) that the forces in flight fix (i <= D): Phi_0 = [I, 0],
    Phi_(i+1) = Ahat Phi_i + Bhat [the (i+1)-th force in flight]."""
    n, m = Bhat.shape
    maps = [np.eye(n, n + m * D)]
    for i in range(D):
        step = Ahat @ maps[-1]
        step[:, n + m * i:n + m * (i + 1)] += Bhat
        maps.append(step)
    return maps


def predictor_gain(gain, Ahat, Bhat, D: int):
    """Kaug = Kgain Phi_D (10, 20 + 10 D) (`prediction_maps`): u(k) = -Kaug z(k) =
    -Kgain xhat(k+D), xhat(k+D) = Ahat^D x(k) + sum_i Ahat^(D-1-i) Bhat u(k-D+i), the
    state when u(k) takes effect. The optimal gain of `augmented_pair` for the weights
    Qaug = diag(Q, 0), R (see `augmented_riccati_solution`)."""
    return gain @ prediction_maps(Ahat, Bhat, D)[-1]


def augmented_riccati_solution(Khat, Q, Ahat, Bhat, D: int):
    """The solution (20 + 10 D, 20 + 10 D) of Eq. (57) for `augmented_pair` with
    Qaug = diag(Q, 0), from the undelayed one Khat: the forces in flight fix x(k..k+D),
    costing sum_(i<D) x(k+i)^T Q x(k+i), and from x(k+D) on the cost is the undelayed
    problem's, xhat^T Khat xhat: Kaug_hat = sum_(i<D) Phi_i^T Q Phi_i + Phi_D^T Khat Phi_D.
    Its gain (Eq. 56) is `predictor_gain`: u(k) moves only x(k+D+1) on."""
    maps = prediction_maps(Ahat, Bhat, D)
    solution = maps[-1].T @ Khat @ maps[-1]
    for Phi in maps[:-1]:
        solution += Phi.T @ Q @ Phi
    return solution


# ---------------------------------------------------------------------------- Riccati, gain
def riccati_residual(AB, Q, R, Khat):
    """Res = Ahat^T Khat Ahat - Khat - Ahat^T Khat Bhat (R + Bhat^T Khat Bhat)^-1 Bhat^T Khat
    Ahat + Q of Eq. (57) (20, 20), with the gain (10, 20) of Eq. (56) at this Khat, for
    AB = [Ahat Bhat] (20, 30) (or an augmented pair's, `augmented_pair`). The three products
    X^T Khat Y (X, Y = Ahat, Bhat) are the blocks of one AB^T Khat AB."""
    n = Khat.shape[0]  # 20, or the size of an augmented pair
    W = AB.T @ (Khat @ AB)
    _, _, gain, info = lapack("dgesv")(R + W[n:, n:], W[n:, :n])
    if info != 0:
        raise np.linalg.LinAlgError(f"R + Bhat^T Khat Bhat is singular (dgesv info {info})")
    residual = W[:n, :n] - Khat - W[:n, n:] @ gain + Q
    return 0.5 * (residual + residual.T), gain


def relative_residual(residual, Khat) -> float:
    """||Res||_F / ||Khat||_F."""
    return float(np.sqrt(np.vdot(residual, residual) / np.vdot(Khat, Khat)))


def solve_stein(Acl, W, enough: float = 0.0):
    """X with X = Acl^T X Acl + W (20, 20), by doubling (X = sum_j Acl^jT W Acl^j);
    None when Acl is not Schur stable (the powers of Acl do not decay).

    The partial sum X_N of N = 2^j terms solves X_N - Acl^T X_N Acl = W - P^T W P with
    P = Acl^N, so as a Newton step it leaves P^T W P, of Frobenius norm at most
    ||P||_F^2 ||W||_F, in the next residual. The doubling stops when that bound falls below
    `enough` [the units of W] (or ||P||_F^2 below 1e-18), after one more term."""
    X, power = W.copy(), Acl
    floor = max(1e-18, enough / math.sqrt(np.vdot(W, W))) if enough > 0 else 1e-18
    for _ in range(DOUBLING_STEPS):
        X += power.T @ (X @ power)
        power = power @ power
        size = np.vdot(power, power)  # ||Acl^(2^j)||_F^2
        if size < floor:
            return X + power.T @ (X @ power)
        if not size < 1e24:
            return None
    return None


def spectral_radius(matrix) -> float:
    """max |eig| of a square matrix (LAPACK dgeev, eigenvalues only; numpy's, which calls
    dgeev too, in a Python without scipy)."""
    try:
        real, imaginary, _, _, info = lapack("dgeev")(matrix, compute_vl=0, compute_vr=0)
    except ImportError:
        return float(np.abs(np.linalg.eigvals(matrix)).max())
    if info != 0:
        raise np.linalg.LinAlgError(f"eigenvalues did not converge (dgeev info {info})")
    return float(np.hypot(real, imaginary).max())


def lyapunov_certificate(closed, Khat) -> bool:
    """True only if closed = Ahat - Bhat Kgain (20, 20) is Schur stable, proven without
    eigenvalues: Khat > 0 and W = Khat - closed^T Khat closed > 0 give, for every eigenpair
    closed v = lambda v, (1 - |lambda|^2) v* Khat v = v* W v > 0, so |lambda| < 1. Both
    are tested by Cholesky (LAPACK dpotrf), W less an allowance for its rounding (Khat
    ~ 1e11 cancels to W ~ 1e4): the first-order bound of the two products and the
    difference, elementwise eps (21 |closed|^T |Khat| |closed| + |Khat|), in the Frobenius
    norm, bounded in turn by eps (21 ||closed||_F^2 + 1) ||Khat||_F (|| |X| ||_F = ||X||_F
    and the norm is submultiplicative; at a solution here about 0.3 against W >= 1e4).
    False proves nothing: the caller then looks at the eigenvalues.

    Why it holds at a Riccati solution: with S = R + Bhat^T Khat Bhat and the gain
    Kgain = S^-1 Bhat^T Khat Ahat of Eq. (56) (so Bhat^T Khat Ahat = S Kgain), and Res of
    Eq. (57) = Ahat^T Khat Ahat - Khat - Kgain^T S Kgain + Q,
        closed^T Khat closed = Ahat^T Khat Ahat - 2 Kgain^T S Kgain + Kgain^T (S - R) Kgain
                             = Res + Khat - Q - Kgain^T R Kgain,
    so W = Q + Kgain^T R Kgain - Res >= lambda_min(Q) - ||Res||: positive whenever Q > 0
    and the residual is small (at 1e-10 ||Khat||, ~10 against lambda_min(Q) = 1e4). (For a
    gain solved in floating point, r = Bhat^T Khat Ahat - S Kgain != 0 adds
    (Kgain^T r + r^T Kgain) / 2 to W, which is why W is formed directly.)
    """
    if lapack("dpotrf")(Khat)[1] != 0:
        return False
    W = Khat - closed.T @ (Khat @ closed)
    W.flat[::N_X + 1] -= _EPS * (21.0 * np.vdot(closed, closed) + 1.0) * math.sqrt(np.vdot(Khat, Khat))
    return lapack("dpotrf")(W)[1] == 0


def extrapolate(times, values, t: float):
    """The polynomial through (times[i], values[i]) (distinct times [s], arrays of one
    shape) evaluated at t [s], in Lagrange form."""
    weights = [1.0] * len(times)
    for i, ti in enumerate(times):
        for j, tj in enumerate(times):
            if j != i:
                weights[i] *= (t - tj) / (ti - tj)
    stacked = np.array(values)
    return np.dot(weights, stacked.reshape(len(values), -1)).reshape(stacked.shape[1:])


@dataclass  # not frozen: a frozen one costs 2 us more to make, at every sample
class RiccatiSolution:
    """Khat (20, 20) of Eq. (57), the gain Kgain (10, 20) of Eq. (56), the closed loop
    Ahat - Bhat Kgain (20, 20), the relative residual of the returned Khat, how many Newton
    steps were taken, and whether scipy's solver was used. `rho`, the closed loop's
    spectral radius, is computed on first use."""

    Khat: np.ndarray
    gain: np.ndarray
    closed_loop: np.ndarray
    residual: float
    newton_steps: int
    used_scipy: bool

    @cached_property
    def rho(self) -> float:
        return spectral_radius(self.closed_loop)


class RiccatiSolver:
    """Eq. (57) warm-started from the last solutions (see the module docstring)."""

    def __init__(self, Q, R, tolerance: float = RICCATI_TOLERANCE):
        self.Q, self.R, self.tolerance = Q, R, tolerance
        self._last: np.ndarray | None = None
        #: (t, Khat) of the last EXTRAPOLATION_POINTS solutions from a Newton step or scipy
        self._solved: list[tuple[float, np.ndarray]] = []

    def solve(self, Ahat, Bhat, t: float) -> RiccatiSolution:
        """The solution at the design point (Ahat, Bhat) of time t [s] (the abscissa of the
        warm start's extrapolation)."""
        AB = np.concatenate((Ahat, Bhat), axis=1)
        for start in self._warm_starts(t):
            solution = self._newton(AB, start)
            if solution is not None:
                break
        else:
            solution = self._scipy(AB)
        self._remember(t, solution)
        return solution

    def _warm_starts(self, t: float):
        """Newton's starting points, best first: the polynomial through the last solutions
        that a Newton step (or scipy) produced, evaluated at t, then the last solution.
        Accepted extrapolations stay out of the polynomial: their error (up to the
        tolerance) would come back amplified (x 15 for a cubic) in the next start, and
        would need a Newton step every other sample. Either way the answer is accepted
        only on its own residual and Schur stability."""
        if len(self._solved) >= 2:
            times, values = zip(*self._solved)
            yield extrapolate(times, values, t)
        if self._last is not None:
            yield self._last

    def _remember(self, t: float, solution: RiccatiSolution) -> None:
        self._last = solution.Khat
        if solution.newton_steps or solution.used_scipy:
            kept = [(s, K) for s, K in self._solved if s != t]  # distinct times
            self._solved = kept[1 - EXTRAPOLATION_POINTS:] + [(t, solution.Khat)]

    def _newton(self, AB, Khat, stable_only: bool = True) -> RiccatiSolution | None:
        """Hewer's iteration in residual form: Acl = Ahat - Bhat Kgain(Khat),
        Delta = Acl^T Delta Acl + Res(Khat), Khat <- Khat + Delta; quadratic convergence.
        AB = [Ahat Bhat] (20, 30). None unless it reaches the tolerance, with a Schur-stable
        closed loop if stable_only (by the certificate, else by rho)."""
        Ahat, Bhat = AB[:, :N_X], AB[:, N_X:]
        for step in range(NEWTON_STEPS + 1):
            residual, gain = riccati_residual(AB, self.Q, self.R, Khat)
            size = relative_residual(residual, Khat)
            closed = Ahat - Bhat @ gain
            if size < self.tolerance:
                solution = RiccatiSolution(Khat, gain, closed, size, step, False)
                stable = not stable_only or lyapunov_certificate(closed, Khat) or solution.rho < 1.0
                return solution if stable else None
            if step == NEWTON_STEPS:
                return None
            delta = solve_stein(closed, residual,
                                TRUNCATION_SHARE * self.tolerance * math.sqrt(np.vdot(Khat, Khat)))
            if delta is None:
                return None
            Khat = Khat + delta
            Khat = 0.5 * (Khat + Khat.T)

    def _scipy(self, AB) -> RiccatiSolution:
        Ahat, Bhat = AB[:, :N_X], AB[:, N_X:]
        Khat = reference_solution(Ahat, Bhat, self.Q, self.R)
        residual, gain = riccati_residual(AB, self.Q, self.R, Khat)
        size = relative_residual(residual, Khat)
        if not np.isfinite(size):
            raise LqrNumericalError("Riccati equation (57): scipy returned a non-finite Khat")
        # scipy is the reference: accept its answer, then sharpen it by Newton when it can
        sharpened = self._newton(AB, Khat, stable_only=False) if size >= self.tolerance else None
        if sharpened is None:
            return RiccatiSolution(Khat, gain, Ahat - Bhat @ gain, size, 0, True)
        return RiccatiSolution(sharpened.Khat, sharpened.gain, sharpened.closed_loop,
                               sharpened.residual, sharpened.newton_steps, True)


def reference_solution(Ahat, Bhat, Q, R) -> np.ndarray:
    """Khat (20, 20) of Eq. (57) by scipy's solve_discrete_are (the reference solver), or,
    in a Python without scipy, by `doubling_solution`."""
    try:
        from scipy.linalg import solve_discrete_are
    except ImportError:
        return doubling_solution(Ahat, Bhat, Q, R)
    try:
        return solve_discrete_are(Ahat, Bhat, Q, R)
    except (np.linalg.LinAlgError, ValueError) as error:
        raise LqrNumericalError(f"Riccati equation (57) unsolvable: {error}") from error


def doubling_solution(Ahat, Bhat, Q, R) -> np.ndarray:
    """Khat (20, 20) of Eq. (57) by the structure-preserving doubling algorithm (Chu, Fan and
    Lin, 2005) in numpy: the reference where scipy is not installed. Each step doubles the
    horizon of the Riccati recursion (H_k is its solution over 2^k samples), so that
    DOUBLING_STEPS reach any loop whose closed-loop spectral radius is below 1 - 1e-11; the
    callers check the answer (its residual and stability) as they check scipy's."""
    A, G, H = Ahat, Bhat @ np.linalg.solve(R, Bhat.T), Q
    identity = np.eye(len(A))
    for _ in range(DOUBLING_STEPS):
        W = identity + G @ H
        A_W, G_W = np.linalg.solve(W.T, A.T).T, np.linalg.solve(W, G)  # A W^-1, W^-1 G
        H_next = H + A.T @ H @ np.linalg.solve(W, A)
        A, G = A_W @ A, G + A @ G_W @ A.T
        if not np.all(np.isfinite(H_next)):
            raise LqrNumericalError("Riccati equation (57) unsolvable: the doubling diverged")
        converged = np.linalg.norm(H_next - H) <= _EPS * np.linalg.norm(H_next)
        H = 0.5 * (H_next + H_next.T)
        if converged:
            break
    return H


# ---------------------------------------------------------------------------- sensors, actuators
def block_diagonal(blocks: list[np.ndarray]) -> np.ndarray:
    """The block-diagonal matrix of the 2-D `blocks` (scipy.linalg.block_diag's)."""
    out = np.zeros(tuple(np.sum([block.shape for block in blocks], axis=0)))
    row = column = 0
    for block in blocks:
        out[row:row + block.shape[0], column:column + block.shape[1]] = block
        row, column = row + block.shape[0], column + block.shape[1]
    return out


class Collocation:
    """The sensors (Eq. 11) and actuators (Eqs. 16, A7-A8) of one robot's arms."""

    def __init__(self, robot: Robot):
        arms = robot.arms
        self.sensor_inverse = [np.linalg.inv(arm.Phi_st) for arm in arms]   # (5, 5) each
        inverse = block_diagonal([np.linalg.inv(arm.ddPhi_st.T) for arm in arms])
        slopes = block_diagonal([arm.dPhi_L[:, None] for arm in arms])  # Phi_i'(L_i)
        self.actuator_inverse = inverse                  # (10, 10): G_1^-1, G_2^-1
        self.joint_load = inverse @ slopes               # (10, 2): G_i^-1 Phi_i'(L_i)

    def modal_state(self, w1, w2, w1d, w2d) -> np.ndarray:
        """x = [xi1, xi2, xi1', xi2'] (20,) from the readings w_i = Phi_st,i xi_i (5,) [m]
        and their rates [m/s], Eq. (11)."""
        S1, S2 = self.sensor_inverse
        return np.concatenate([S1 @ w1, S2 @ w2, S1 @ w1d, S2 @ w2d])

    def moments(self, Q_e, M_joint) -> np.ndarray:
        """tau (10,) [N m] with G_i tau_i = Q_e,i + Phi_i'(L_i) M_{i+1}: Q_e (10,), M_joint =
        [M2, M3] [N m] the tracker's joint torques."""
        return self.actuator_inverse @ Q_e + self.joint_load @ M_joint


# ---------------------------------------------------------------------------- the controller
@dataclass  # not frozen, as RiccatiSolution
class LqrOutput:
    """One sample's result: tau (10,) [N m], Q_er (10,), Q_ee (10,) [N, N m], residual the
    Riccati relative residual of the gain in use, solution that gain's RiccatiSolution
    (0 and None while disabled)."""

    tau: np.ndarray
    Q_er: np.ndarray
    Q_ee: np.ndarray
    residual: float
    solution: RiccatiSolution | None = None

    @property
    def rho(self) -> float:
        """Spectral radius of Ahat - Bhat Kgain of the gain in use (0 while disabled),
        computed on first use (once per gain)."""
        return 0.0 if self.solution is None else self.solution.rho


class VibrationController:
    """The LQR of Secs. V-VI with its state between samples (warm start, gain in use)."""

    def __init__(self, robot: Robot, settings: LqrSettings, design: DesignModel | None = None,
                 native: bool = True, kernel_folder: Path = lqr_native.HERE):
        """native: run the samples in the compiled kernel when it is built in kernel_folder
        (beside fsr.native.lqr by default, as `master build` stages it; False: numpy)."""
        self.settings = settings
        self.design = design or DesignModel.cached(robot)
        self.collocation = Collocation(robot)
        Q, R = settings.weights()
        self.riccati = RiccatiSolver(Q, R)
        self.native = lqr_native.load(
            self.design, self.collocation, Q, R, design_model=settings.design_model,
            compensation=2 if settings.compensation == REALISED else settings.compensation,
            state_source=settings.state_source,
            tolerance=RICCATI_TOLERANCE, truncation_share=TRUNCATION_SHARE, newton_steps=NEWTON_STEPS,
            doubling_steps=DOUBLING_STEPS, extrapolation_points=EXTRAPOLATION_POINTS, folder=kernel_folder,
        ) if native and settings.enabled and self.kernel_computes(settings) else None
        self._G_r = robot.G[:N_RIGID, :N_RIGID]
        #: Q_ee (10,) of the last delay_samples samples, oldest first: the forces in flight
        self._in_flight = [np.zeros(N_E) for _ in range(settings.delay_samples)]
        self._feedback: np.ndarray | None = None  # Kgain, or predictor_gain's Kaug
        self._gain_time: float | None = None
        self._solution: RiccatiSolution | None = None  # of the gain in use
        self._bound: lqr_native.Port | None = None  # see bind
        self._bound_F_r: np.ndarray | None = None

    @staticmethod
    def kernel_computes(settings: LqrSettings) -> bool:
        """Whether the compiled kernel computes these settings (not with a delay)."""
        return not settings.delay_samples

    def elastic_state(self, q, qd, w1, w2, w1d, w2d) -> np.ndarray:
        """x (20,) from q, qd (16,) or from the sensors, per settings.state_source."""
        if self.settings.state_source == 1:
            return np.concatenate([q[N_RIGID:], qd[N_RIGID:]])
        return self.collocation.modal_state(w1, w2, w1d, w2d)

    def gain_due(self, t: float, T: float) -> bool:
        """Whether the gain is recomputed at t_k = t (half a sample of tolerance)."""
        return (self._gain_time is None
                or t - self._gain_time >= self.settings.gain_update_period - 0.5 * T)

    def update_gain(self, blocks: Partition, T: float, t: float) -> None:
        """Eqs. (53)-(57) at the design point of `blocks`."""
        A, B = state_space(*design_matrices(blocks, self.settings.design_model))
        Ahat, Bhat = zero_order_hold(A, B, T)
        self._solution = self.riccati.solve(Ahat, Bhat, t)
        D = self.settings.delay_samples
        self._feedback = predictor_gain(self._solution.gain, Ahat, Bhat, D) if D else self._solution.gain
        self._gain_time = t

    def feedback(self, x) -> np.ndarray:
        """Q_ee (10,) = -Kgain x, or with delay_samples = D, -Kaug [x, forces in flight]
        (`predictor_gain`); the new force joins the forces in flight."""
        if not self._in_flight:
            return -self._feedback @ x
        Q_ee = -self._feedback @ np.concatenate([x, *self._in_flight])
        self._in_flight.pop(0)
        self._in_flight.append(Q_ee)
        return Q_ee

    def realised_acceleration(self, blocks: Partition, F_r) -> np.ndarray:
        """qdd_r (6,) [m/s^2, rad/s^2] that the rigid command F_r (6,) [N, N m] gives at the
        rigid state of `blocks` on the design model, Eq. (21) at xi = 0:
        M_r qdd_r + C_r qd_r = G_r F_r."""
        return np.linalg.solve(blocks.M_r, self._G_r @ F_r - blocks.Cqd_r)

    def command_acceleration(self, q_r, qd_r, u_r, F_r) -> np.ndarray:
        """The rigid acceleration (6,) that stands for the tracker's command in Eq. (59) and
        in K_M: u_r, or for compensation 3 the one F_r (6,) [N, N m] realises at q_r, qd_r."""
        if self.settings.compensation != REALISED:
            return u_r
        if F_r is None:
            raise LqrParameterError("compensation = 3 needs the tracker's command F_r")
        return self.realised_acceleration(self.design.blocks(q_r, qd_r, u_r), F_r)

    def compensation(self, blocks: Partition, qdd_r, u_r) -> np.ndarray:
        """Q_er (10,) [N, N m]: 0, Eq. (50) with qdd_r (6,) or Eq. (59) with u_r (6,) (the
        command_acceleration)."""
        if self.settings.compensation == 0:
            return np.zeros(N_E)
        return blocks.d_r(qdd_r if self.settings.compensation == 1 else u_r)

    def design_acceleration(self, qdd_r, u_r):
        """The rigid acceleration of K_M, K_M^e in the design model: the one the compensation
        uses, qdd_r(k-1) for Eq. (50), else the tracker's u_r(k) (Eqs. 35, 59)."""
        return qdd_r if self.settings.compensation == 1 else u_r

    def step(self, t: float, T: float, q, qd, qdd_r, u_r, M_joint,
             w1=None, w2=None, w1d=None, w2d=None, F_r=None) -> LqrOutput:
        """One sample at t_k = t [s] with period T [s]. q, qd (16,) (the rigid state always,
        xi when state_source = 1), qdd_r (6,) the last measured rigid acceleration, u_r (6,)
        the tracker's command, M_joint = [M2, M3] [N m], w1, w2, w1d, w2d (5,) the sensors,
        F_r (6,) [N, N m] the tracker's rigid command (read by compensation 3 only)."""
        if not self.settings.enabled:
            zero = np.zeros(N_E)
            return LqrOutput(zero, zero, zero, 0.0)
        u_r = self.command_acceleration(q[:N_RIGID], qd[:N_RIGID], u_r, F_r)
        if self.native is not None:
            return self._native_step(t, T, q, qd, qdd_r, u_r, M_joint, w1, w2, w1d, w2d)
        q_r, qd_r = q[:N_RIGID], qd[:N_RIGID]
        with np.errstate(over="ignore", invalid="ignore"):  # a diverging run: reported below
            blocks = self.design.blocks(q_r, qd_r, self.design_acceleration(qdd_r, u_r))
            if self.gain_due(t, T):
                self.update_gain(blocks, T, t)
            x = self.elastic_state(q, qd, w1, w2, w1d, w2d)
            Q_ee = self.feedback(x)
            Q_er = self.compensation(blocks, qdd_r, u_r)
            tau = self.collocation.moments(Q_er + Q_ee, M_joint)
        if not np.all(np.isfinite(tau)):
            raise LqrNumericalError("non-finite actuator moments (state, inputs or gain)")
        return LqrOutput(tau, Q_er, Q_ee, self._solution.residual, self._solution)

    @property
    def solution(self) -> RiccatiSolution | None:
        """The RiccatiSolution of the gain in use (None before the first sample and while
        disabled)."""
        return self._solution

    def bind(self, inputs: np.ndarray, outputs: np.ndarray, F_r: np.ndarray | None = None) -> None:
        """Let `step_bound` read its samples from inputs (66,) [w1, w2, w1d, w2d, q, qd, qdd_r,
        u_r, M2, M3] (fsr.native.lqr.INPUTS) and write [tau, Q_er, Q_ee] into outputs (30,):
        for a host whose variables lie so (the LQR FMU), the kernel reads and writes them in
        place. Both float64, C-contiguous, alive while bound. F_r (6,): where the tracker's
        rigid command lies (compensation 3)."""
        self._bound = lqr_native.Port(inputs, outputs)
        self._bound_F_r = F_r
        if self.native is not None:
            self.native.bind(inputs, outputs)

    def step_bound(self, t: float, T: float) -> None:
        """`step` at t_k = t [s] with period T [s] on the bound inputs, its tau, Q_er, Q_ee into
        the bound outputs (see `bind`); the gain's solution is `solution`."""
        if self.native is not None and self.settings.compensation != REALISED:
            self._native_sample(t, T, self.native.bound)
            return
        inputs, outputs = self._bound.inputs, self._bound.outputs
        w1, w2, w1d, w2d = inputs[0:5], inputs[5:10], inputs[10:15], inputs[15:20]
        out = self.step(t, T, inputs[20:36], inputs[36:52], inputs[52:58], inputs[58:64],
                        inputs[64:66], w1, w2, w1d, w2d, self._bound_F_r)
        outputs[:N_E], outputs[N_E:2 * N_E], outputs[2 * N_E:] = out.tau, out.Q_er, out.Q_ee

    def _native_step(self, t, T, q, qd, qdd_r, u_r, M_joint, w1, w2, w1d, w2d) -> LqrOutput:
        """`step` in the compiled kernel, on its own input and output vectors."""
        native = self.native
        native.set_inputs(q, qd, qdd_r, u_r, M_joint, w1, w2, w1d, w2d)
        self._native_sample(t, T, native.own)
        outputs = native.own.outputs.copy()
        return LqrOutput(outputs[:N_E], outputs[N_E:2 * N_E], outputs[2 * N_E:],
                         self._solution.residual, self._solution)

    def _native_sample(self, t: float, T: float, port: lqr_native.Port) -> None:
        """One sample in the kernel on port (its inputs set); scipy's solution where no warm
        start is accepted."""
        native = self.native
        update = self.gain_due(t, T)
        code = native.step(t, T, update, port)
        if code == lqr_native.NEEDS_REFERENCE:
            Q, R = self.riccati.Q, self.riccati.R
            code = native.reference(reference_solution(native.AB[:, :N_X], native.AB[:, N_X:], Q, R), t)
            if code == lqr_native.NOT_FINITE:
                raise LqrNumericalError("Riccati equation (57): scipy returned a non-finite Khat")
            code = code or native.output(port)
        if code == lqr_native.SINGULAR:
            raise np.linalg.LinAlgError("a design-model mass matrix (M_r or M) or R + Bhat^T Khat "
                                        "Bhat is singular (or not finite)")
        if code == lqr_native.NOT_FINITE:
            raise LqrNumericalError("non-finite actuator moments (state, inputs or gain)")
        if update:
            self._gain_time = t
            self._solution = RiccatiSolution(native.Khat.copy(), native.gain.copy(),
                                             native.closed.copy(), native.residual,
                                             native.newton_steps, native.used_reference)
