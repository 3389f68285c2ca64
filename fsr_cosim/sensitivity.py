"""Why the final scheme fails under model error, computation delay and a slower LQR: the
linearised sampled loop of the model itself (docs/findings.md).

Two levels, both on the project's model (`fsr.robot`, `fsr.partition`, `fsr.vibration`,
`fsr.tracking`, `fsr.plant`), nothing transcribed:

1. The elastic subsystem alone. When the Eq. (59) compensation cancels d_r exactly (the
   tracker's u_r and joint torques and the LQR's moments act over the same sample) and the
   rigid loop follows Eq. (35), the plant's elastic coordinates obey Eq. (62)-(63) with the
   plant's own blocks (true EI, m3): M_e* xi'' + C_e* xi' + K_e* xi = Q_ee. The LQR's gain
   (Eqs. 53-57) is designed on Eq. (64) with the design robot. `elastic_loop_radius` is the
   spectral radius of Ahat_p - Bhat_p Kgain of that pair, per sample.

2. The whole sampled loop. `SampledLoop` runs plant (RK4, `fsr.plant`), tracker
   (`fsr.tracking`) and LQR (`fsr.vibration`) as the master couples them, Gauss-Seidel, with
   the options of the sweeps: a delay of D samples on the tracker's or the LQR's outputs
   (their readers see the outputs of D samples before, the delay line primed with the
   initial outputs, zero), and the LQR at rate M (it steps at every M-th sample with step
   M T and holds its moments). `SampledLoop.jacobian` linearises the map over M samples by
   central differences about a point of the trajectory: the state is the plant's (q, qd)
   (32,) and the outputs in the delay lines. Its spectral radius is the local growth per
   M samples; above 1 the loop diverges from that point.

Units: SI throughout; T [s]; radii per sample unless a name says otherwise.
"""
from __future__ import annotations

import copy
from collections import deque
from dataclasses import dataclass, replace

import numpy as np
import scipy.linalg

from fsr.partition import Partition, partition
from fsr.plant import DEFAULT_H_MAX, PlantModel
from fsr.robot import N_Q, N_RIGID, Robot, RobotParameters, paper_initial_state
from fsr.target import Eq66Trajectory
from fsr.tracking import Measurement, TrackerSettings, TrackingLaw
from fsr.vibration import (N_E, LqrSettings, RiccatiSolver, VibrationController, augmented_pair,
                           design_matrices, predictor_gain, spectral_radius, state_space,
                           zero_order_hold)

#: the tracker of docking_case2 (ssp/make_scenarios.py FINAL_TRACKER)
FINAL_TRACKER = TrackerSettings(algorithm=2, case=2, eps_sat=0.02, tip_acceleration=0)
#: the LQR of docking_case2: Eq. (59) compensation, Eq. (64) design model, Eq. (72) weights
FINAL_LQR = LqrSettings(compensation=2, design_model=1)
T_PAPER = 1e-3  # [s]


def robot_with(ei_factor: float = 1.0, m3: float | None = None) -> Robot:
    """The robot of Eq. (65) with both arms' EI scaled by ei_factor and, if given, the
    payload mass m3 [kg]."""
    p = RobotParameters()
    return Robot(replace(p, EI1=p.EI1 * ei_factor, EI2=p.EI2 * ei_factor,
                         m3=p.m3 if m3 is None else m3))


def start_point():
    """(q_r, qd_r) (6,) each of Eq. (67) [m, rad], [m/s, rad/s]."""
    q, qd = paper_initial_state()
    return q[:N_RIGID], qd[:N_RIGID]


# ---------------------------------------------------------------------------- elastic subsystem
def design_gain(design: Robot, q_r, qd_r, u_r, T: float, settings: LqrSettings = FINAL_LQR):
    """The LQR gain of Eqs. (53)-(57) on the design model of `settings` (Eq. 64 by default)
    at the rigid state q_r, qd_r (6,) with the rigid acceleration u_r (6,) in K_M:
    (Kgain (10, 20) [N/1, N s], Ahat (20, 20), Bhat (20, 10)). Solved by scipy."""
    blocks = partition(design, q_r, qd_r, u_r)
    A, B = state_space(*design_matrices(blocks, settings.design_model))
    Ahat, Bhat = zero_order_hold(A, B, T)
    Q, R = settings.weights()
    Khat = scipy.linalg.solve_discrete_are(Ahat, Bhat, Q, R)
    gain = np.linalg.solve(R + Bhat.T @ Khat @ Bhat, Bhat.T @ Khat @ Ahat)
    return gain, Ahat, Bhat


def plant_elastic_pair(plant: Robot, q_r, qd_r, qdd_r, T: float):
    """(Ahat, Bhat) (20, 20), (20, 10): the zero-order-hold pair of the plant's elastic
    dynamics when Eq. (59) cancels d_r exactly and the rigid loop follows Eq. (35),
    Eqs. (62)-(63) with the plant's own blocks at q_r, qd_r, qdd_r (6,) (input Q_ee)."""
    A, B = state_space(*partition(plant, q_r, qd_r, qdd_r).modified())
    return zero_order_hold(A, B, T)


def elastic_loop_radius(plant: Robot, design: Robot, q_r=None, qd_r=None, u_r=None,
                        T: float = T_PAPER, settings: LqrSettings = FINAL_LQR) -> float:
    """Spectral radius per sample of Ahat_p - Bhat_p Kgain: the design robot's gain
    (`design_gain`) on the plant's elastic pair (`plant_elastic_pair`), at the rigid state
    (default Eq. 67 at rest, u_r = 0)."""
    q0, qd0 = start_point()
    q_r = q0 if q_r is None else q_r
    qd_r = qd0 if qd_r is None else qd_r
    u_r = np.zeros(N_RIGID) if u_r is None else u_r
    gain = design_gain(design, q_r, qd_r, u_r, T, settings)[0]
    Ahat, Bhat = plant_elastic_pair(plant, q_r, qd_r, u_r, T)
    return spectral_radius(Ahat - Bhat @ gain)


def delayed_elastic_radius(plant: Robot, design: Robot, T: float = T_PAPER,
                           settings: LqrSettings = FINAL_LQR) -> float:
    """Spectral radius per sample of the elastic loop at Eq. (67) at rest with the LQR's
    moments one sample late, x(k+1) = Ahat x(k) + Bhat u(k-1), u(k) = -Kgain x(k):
    the (30, 30) matrix [[Ahat, Bhat], [-Kgain, 0]]."""
    q_r, qd_r = start_point()
    u_r = np.zeros(N_RIGID)
    gain = design_gain(design, q_r, qd_r, u_r, T, settings)[0]
    Ahat, Bhat = plant_elastic_pair(plant, q_r, qd_r, u_r, T)
    loop = np.block([[Ahat, Bhat], [-gain, np.zeros((N_E, N_E))]])
    return spectral_radius(loop)


def critical_ei_factor(lo: float = 0.9, hi: float = 1.0, tol: float = 1e-4, **kwargs) -> float:
    """The EI factor (plant EI / design EI, both arms) where `elastic_loop_radius` crosses 1,
    by bisection on [lo, hi] (radius above 1 at lo, below at hi); kwargs as for
    elastic_loop_radius but plant and design."""
    design = Robot()
    radius = lambda f: elastic_loop_radius(robot_with(f), design, **kwargs)
    if not (radius(lo) > 1.0 > radius(hi)):
        raise ValueError(f"the radius does not cross 1 between EI factors {lo} and {hi}")
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if radius(mid) > 1.0 else (lo, mid)
    return 0.5 * (lo + hi)


def stiffness_left(design: Robot, q_r=None, qd_r=None, T: float = T_PAPER,
                   settings: LqrSettings = FINAL_LQR) -> np.ndarray:
    """How much of the arms' stiffness the LQR leaves: the generalised eigenvalues mu (10,)
    (sorted, real parts) of (K_e + Kgain_x) v = mu K_e v at Eq. (67) at rest, Kgain_x (10, 10)
    the gain's position block [N/1] (the static part of -Q_ee = Kgain x). mu = 1: the LQR
    adds no stiffness; mu << 1: it cancels the spring in that direction, and a plant softer
    by more than mu (as a fraction of EI) has a negative closed-loop stiffness there."""
    q0, qd0 = start_point()
    q_r = q0 if q_r is None else q_r
    qd_r = qd0 if qd_r is None else qd_r
    u_r = np.zeros(N_RIGID)
    gain = design_gain(design, q_r, qd_r, u_r, T, settings)[0]
    K_e = partition(design, q_r, qd_r, u_r).K_e
    return np.sort(scipy.linalg.eigvals(K_e + gain[:, :N_E], K_e).real)


def closed_loop_rates(design: Robot, T: float = T_PAPER, settings: LqrSettings = FINAL_LQR):
    """The design closed loop's eigenvalues at Eq. (67) at rest as continuous rates
    s = ln(lambda) / T (20,) [1/s], sorted by real part."""
    q_r, qd_r = start_point()
    gain, Ahat, Bhat = design_gain(design, q_r, qd_r, np.zeros(N_RIGID), T, settings)
    s = np.log(np.linalg.eigvals(Ahat - Bhat @ gain).astype(complex)) / T
    return s[np.argsort(s.real)]


def design_frequencies(robot: Robot, q_r=None) -> np.ndarray:
    """The free-floating elastic frequencies (10,) [rad/s] of Eq. (64) at rest,
    sqrt(eig(M_e*^-1 K)), at q_r (default Eq. 67), sorted."""
    q_r = start_point()[0] if q_r is None else q_r
    blocks = partition(robot, q_r, np.zeros(N_RIGID))
    return np.sort(np.sqrt(scipy.linalg.eigvals(blocks.K, blocks.modified_mass()).real))


def design_model_rate(design: Robot, q_r, qd_r, u_r, design_model: int = 1) -> float:
    """The largest real part [1/s] of the eigenvalues of A (Eq. 54) of a design model
    (0 Eq. 51, 1 Eq. 64, 2 Eqs. 62-63) at q_r, qd_r, u_r (6,). The plant's own elastic
    motion (Eq. 62) grows at no such rate; Eq. (64) pairs the clamped-base C_e with the
    free-floating M_e*, which gives a real eigenvalue that grows with the angular rates."""
    blocks = partition(design, q_r, qd_r, u_r)
    A, _ = state_space(*design_matrices(blocks, design_model))
    return float(np.linalg.eigvals(A).real.max())


def delayed_saturation_radius(delta_i: float, eps_sat: float, alpha: float, T: float) -> float:
    """Spectral radius per sample of one channel of the modified tracker (Eq. 45) inside the
    band of Eq. (71) (|z| < eps_sat) with its command one sample late. On the design model
    z' = -(alpha / 2 + delta_i / eps_sat) z (Eqs. 36b, 45, 46); sampled with the command of
    the sample before, z(k+1) = z(k) - g T z(k-1), g = alpha / 2 + delta_i / eps_sat [1/s]:
    the roots of r^2 - r + g T = 0. For g T = 1 (delta_i T = eps_sat) they are
    exp(+-i pi / 3): |r| = 1, a period of 6 samples."""
    g = 0.5 * alpha + delta_i / eps_sat
    return float(np.abs(np.roots([1.0, -1.0, g * T])).max())


# ---------------------------------------------------------------------------- the sampled loop
@dataclass(frozen=True)
class Coupling:
    """The master's coupling of the loop: tracker_delay, lqr_delay [samples] (0 or more:
    the outputs reach their readers that many samples late); lqr_rate M (the LQR steps
    every M-th sample with step M T). Jacobi coupling is tracker_delay = lqr_delay = 1
    (every FMU steps on the last exchange's values)."""

    tracker_delay: int = 0
    lqr_delay: int = 0
    lqr_rate: int = 1


JACOBI = Coupling(tracker_delay=1, lqr_delay=1)


@dataclass
class LoopState:
    """The sampled loop at t_k = k T: k, the plant's q, qd (16,) each, the delay lines (the
    tracker's [F_r (6), u_r (6)] and the LQR's tau (10), oldest first), the LQR's moments
    held by its rate, and its controller (Riccati warm start)."""

    k: int
    q: np.ndarray
    qd: np.ndarray
    tracker_line: deque
    lqr_line: deque
    held_tau: np.ndarray
    lqr: VibrationController

    def vector(self) -> np.ndarray:
        """z = [q, qd, tracker line, lqr line] (32 + 12 D_tr + 10 D_lqr,)."""
        return np.concatenate([self.q, self.qd, *self.tracker_line, *self.lqr_line])


class SampledLoop:
    """Plant, tracker and LQR coupled as `master run` couples docking_case2 (Gauss-Seidel:
    tracker, LQR, plant; target Eq. 66 at t_k), with a `Coupling`. plant, design: the
    plant's robot and the controllers' design robot (default Eq. 65).

    resynchronised (an experiment, not a master option): the delay lines and the rate hold
    only the LQR's feedback moments G_e^-1 Q_ee; the compensation part of tau (Eq. 59's
    Q_er and the joint-load term Phi_i'(L_i) M_(i+1)) is formed at every sample from the
    tracker command that the plant receives in it and the plant's current rigid state. It
    separates what a late or held feedback does from what a late or held compensation does."""

    def __init__(self, plant: Robot | None = None, design: Robot | None = None,
                 coupling: Coupling = Coupling(), T: float = T_PAPER,
                 h_max: float = DEFAULT_H_MAX, tracker: TrackerSettings = FINAL_TRACKER,
                 lqr: LqrSettings = FINAL_LQR, resynchronised: bool = False):
        self.resynchronised = resynchronised
        self.design = design or Robot()
        self.plant_robot = plant or self.design
        self.plant = PlantModel(self.plant_robot)
        self.coupling, self.T, self.h_max = coupling, T, h_max
        self.law = TrackingLaw(self.design, tracker)
        self.lqr_settings = lqr
        self.target = Eq66Trajectory()
        self._lqr_template = VibrationController(self.design, lqr)
        q, qd = paper_initial_state()
        self.law.step(0.0, self.measurement(0, q, qd))  # fixes the decay rates, Eq. (27b)

    # ------------------------------------------------------------------ pieces
    def measurement(self, k: int, q, qd) -> Measurement:
        """What the tracker samples at t_k from the plant state q, qd (16,)."""
        tips, tips_d = self.plant_robot.tip_deflections(q), self.plant_robot.tip_deflections(qd)
        return Measurement(*self.target(k * self.T), q[:N_RIGID], qd[:N_RIGID], tips, tips_d,
                           np.zeros(2))

    def fresh_lqr(self) -> VibrationController:
        """An LQR with an empty warm start (its first solve is scipy's: a smooth function of
        the design point, for differences)."""
        controller = copy.copy(self._lqr_template)
        controller.riccati = RiccatiSolver(*self.lqr_settings.weights())
        controller._gain_time = controller._solution = None
        return controller

    def initial_state(self) -> LoopState:
        """Eq. (67) at k = 0, delay lines primed with zeros (the FMUs' initial outputs)."""
        q, qd = paper_initial_state()
        c = self.coupling
        return LoopState(0, q, qd, deque(np.zeros(12) for _ in range(c.tracker_delay)),
                         deque(np.zeros(N_E) for _ in range(c.lqr_delay)), np.zeros(N_E),
                         self.fresh_lqr())

    def commands(self, state: LoopState):
        """(tracker output [F_r, u_r] (12,) computed at t_k, LQR moments tau (10,) or None
        if the LQR does not step at k) of one sample, without advancing."""
        k, q, qd = state.k, state.q, state.qd
        command = self.law.command(k * self.T, self.measurement(k, q, qd), self.law.rates)
        out = np.concatenate([command.F, command.u_r])
        seen = state.tracker_line[0] if state.tracker_line else out
        if k % self.coupling.lqr_rate:
            return out, None
        arms = self.plant_robot.arms
        w = (arms[0].Phi_st @ q[6:11], arms[1].Phi_st @ q[11:16],
             arms[0].Phi_st @ qd[6:11], arms[1].Phi_st @ qd[11:16])
        result = state.lqr.step(k * self.T, self.coupling.lqr_rate * self.T, q, qd,
                                np.zeros(N_RIGID), seen[6:], seen[4:6], *w)
        if self.resynchronised:
            return out, state.lqr.collocation.moments(result.Q_ee, np.zeros(2))
        return out, result.tau

    def compensation(self, state: LoopState, applied) -> np.ndarray:
        """The compensation part of tau (10,) [N m] for the tracker output `applied`
        [F_r, u_r] (12,) at the plant state of `state`: G_e^-1 (Q_er of Eq. 59) plus the
        joint-load term G_e^-1 Phi_i'(L_i) M_(i+1)."""
        lqr = state.lqr
        blocks = lqr.design.blocks(state.q[:N_RIGID], state.qd[:N_RIGID], applied[6:])
        return lqr.collocation.moments(lqr.compensation(blocks, np.zeros(N_RIGID), applied[6:]),
                                       applied[4:6])

    def step(self, state: LoopState) -> LoopState:
        """One base step from t_k to t_k+1 (a new state; the LQR's warm start is shared)."""
        out, tau = self.commands(state)
        tracker_line, lqr_line = deque(state.tracker_line), deque(state.lqr_line)
        if tracker_line:
            tracker_line.append(out)
            out = tracker_line.popleft()
        held = state.held_tau if tau is None else tau
        applied = held
        if lqr_line:
            lqr_line.append(held)
            applied = lqr_line.popleft()
        if self.resynchronised:
            applied = applied + self.compensation(state, out)
        F = np.concatenate([out[:N_RIGID], applied])
        q, qd = self.plant.advance(state.q, state.qd, F, self.T, self.h_max)
        return LoopState(state.k + 1, q, qd, tracker_line, lqr_line, held, state.lqr)

    def run(self, state: LoopState, steps: int, record=None) -> LoopState:
        """`steps` base steps; record(state) is called after each if given."""
        for _ in range(steps):
            state = self.step(state)
            if record is not None:
                record(state)
        return state

    # ------------------------------------------------------------------ linearisation
    def with_vector(self, state: LoopState, z) -> LoopState:
        """`state` with its plant state and delay lines from z (see LoopState.vector) and a
        fresh LQR."""
        z = np.asarray(z, float)
        nt, nl = len(state.tracker_line), len(state.lqr_line)
        tracker = deque(z[32 + 12 * i:44 + 12 * i] for i in range(nt))
        lqr = deque(z[32 + 12 * nt + N_E * i:32 + 12 * nt + N_E * (i + 1)] for i in range(nl))
        return LoopState(state.k, z[:N_Q].copy(), z[N_Q:2 * N_Q].copy(), tracker, lqr,
                         state.held_tau, self.fresh_lqr())

    def map(self, state: LoopState, z) -> np.ndarray:
        """The loop over one LQR period (lqr_rate samples) from `state` with vector z."""
        s = self.with_vector(state, z)
        return self.run(s, self.coupling.lqr_rate).vector()

    def jacobian(self, state: LoopState, relative_step: float = 1e-7) -> np.ndarray:
        """d z(k + M) / d z(k) (n, n) by central differences, M = lqr_rate, at a state
        with k a multiple of M; step relative_step max(1, |z_j|)."""
        if state.k % self.coupling.lqr_rate:
            raise ValueError(f"k = {state.k}: the LQR does not step there")
        z = state.vector()
        columns = []
        for j in range(len(z)):
            h = relative_step * max(1.0, abs(z[j]))
            up, down = z.copy(), z.copy()
            up[j] += h
            down[j] -= h
            columns.append((self.map(state, up) - self.map(state, down)) / (2.0 * h))
        return np.stack(columns, axis=1)

    def radius(self, state: LoopState, relative_step: float = 1e-7) -> float:
        """Spectral radius of `jacobian` (per lqr_rate samples), with its difference step."""
        return float(np.abs(np.linalg.eigvals(self.jacobian(state, relative_step))).max())


def radius_along(loop: SampledLoop, times, state: LoopState | None = None) -> list[tuple[float, float]]:
    """[(t_k [s], radius per sample)] of `loop` at the sample times `times` (ascending, on
    its LQR's grid) of its own run from Eq. (67). The radius per sample is the M-th root of
    the map's over M samples."""
    state = state or loop.initial_state()
    M = loop.coupling.lqr_rate
    out = []
    for t in times:
        k = int(round(t / loop.T))
        state = loop.run(state, k - state.k)
        out.append((k * loop.T, loop.radius(state) ** (1.0 / M)))
    return out


# ---------------------------------------------------------------------------- Eq. (59) residual
def elastic_force(robot: Robot, blocks: Partition, F) -> np.ndarray:
    """The generalised force (10,) [N, N m] that the input F (16,) puts on the elastic
    coordinates once the rigid rows are solved for qdd_r (Eqs. 20, 60): the elastic rows of
    G F less M_re^T M_r^-1 times its rigid rows."""
    Q = robot.G @ F
    return Q[N_RIGID:] - blocks.M_re.T @ np.linalg.solve(blocks.M_r, Q[:N_RIGID])


def cancellation_residual(loop: SampledLoop, state: LoopState, source: LoopState):
    """The Eq. (59) cancellation at the plant state of `state` (sample k) when the LQR's
    moments are formed from the tracker command of the sample of `source` (its state, e.g.
    the sample before: the compensation lags the joint torques by one sample, as with the
    LQR delayed or at half rate; the sample after: it leads) while the plant gets the
    tracker command of sample k. Returns (residual (10,), joint load (10,)) [N, N m]: the
    elastic generalised force (Eq. 60) left beyond Q_ee, and, for scale, what the joint
    torques alone put on the elastic coordinates. With source = state the residual is zero
    up to the model's second-order terms."""
    robot = loop.plant_robot
    blocks = partition(robot, state.q[:N_RIGID], state.qd[:N_RIGID])
    command = lambda s: loop.law.command(s.k * loop.T, loop.measurement(s.k, s.q, s.qd),
                                         loop.law.rates)
    now, seen = command(state), command(source)
    arms = robot.arms
    w = (arms[0].Phi_st @ state.q[6:11], arms[1].Phi_st @ state.q[11:16],
         arms[0].Phi_st @ state.qd[6:11], arms[1].Phi_st @ state.qd[11:16])
    result = loop.fresh_lqr().step(state.k * loop.T, loop.T, state.q, state.qd,
                                   np.zeros(N_RIGID), seen.u_r, seen.F[4:6], *w)
    residual = elastic_force(robot, blocks, np.concatenate([now.F, result.tau])) - result.Q_ee
    joint = np.zeros(N_Q)
    joint[:N_RIGID] = now.F
    return residual, elastic_force(robot, blocks, joint)


# ---------------------------------------------------------------------------- the flight variant
# docs/flight-variant.md: why each means of ssp/docking_flight works, on the same linearised
# pieces as above.

#: the flight variant's LQR design (ssp/make_scenarios.py FLIGHT_LQR): the Eq. (62)-(63)
#: model on arms of 0.8 of the nominal EI; its compensation (3) does not enter the gain
FLIGHT_LQR = LqrSettings(compensation=3, design_model=2)
FLIGHT_EI_FACTOR = 0.8


def flight_design() -> Robot:
    """The flight variant's LQR design robot: Eq. (65) with both arms at FLIGHT_EI_FACTOR."""
    return robot_with(FLIGHT_EI_FACTOR)


def predictor_loop_radius(plant: Robot, design: Robot, D: int = 1, T: float = T_PAPER,
                          settings: LqrSettings = FINAL_LQR) -> float:
    """Spectral radius per sample of the elastic loop at Eq. (67) at rest with the moments D
    samples late and the delay-augmented gain (fsr.vibration.predictor_gain of the design
    robot's gain): the plant's augmented pair z(k+1) = Aaug_p z(k) + Baug u(k) closed by
    u(k) = -Kaug z(k), (20 + 10 D, 20 + 10 D). Compare delayed_elastic_radius (the same delay,
    the undelayed gain)."""
    q_r, qd_r = start_point()
    u_r = np.zeros(N_RIGID)
    gain, Ahat_d, Bhat_d = design_gain(design, q_r, qd_r, u_r, T, settings)
    Kaug = predictor_gain(gain, Ahat_d, Bhat_d, D)
    Aaug, Baug = augmented_pair(*plant_elastic_pair(plant, q_r, qd_r, u_r, T), D)
    return spectral_radius(Aaug - Baug @ Kaug)


def scheduled_band_radius(delta_i: float, eps_sat: float, alpha: float, T: float,
                          period: int = 1, delay: int = 0, predicted: bool = False) -> float:
    """Spectral radius per sample of one channel of the modified tracker inside the band of
    Eq. (71) on the design model, z' = -c with the correction c = g z (g = alpha / 2 +
    delta_i / eps_sat [1/s], as delayed_saturation_radius), sampled: a new c at every
    period-th sample from z there (or, predicted, from z carried over the `delay` corrections
    in flight: fsr.tracking.predicted on this channel), held over period samples and applied
    `delay` samples late; z(k+1) = z(k) - T c_applied(k). The map over one period on
    [z, c held, c in flight (delay)], its radius to the power 1 / period."""
    g = 0.5 * alpha + delta_i / eps_sat
    size = 2 + delay

    def one_period(state):
        z, held, flight = state[0], state[1], list(state[2:])
        for k in range(period):
            if k == 0:
                z_used = z - T * sum(flight) if predicted else z
                held = g * z_used
            flight.append(held)
            z = z - T * flight.pop(0)
        return np.array([z, held, *flight])

    M = np.column_stack([one_period(column) for column in np.eye(size)])
    return float(np.abs(np.linalg.eigvals(M)).max() ** (1.0 / period))


def late_command_residuals(robot: Robot, q_r, qd_r, u_r, dqd_r) -> dict[int, float]:
    """How much of the elastic generalised force (Eq. 60) the LQR's compensation leaves
    [N, N m], per compensation (2: Eq. 59 with u_r; 3: with the acceleration the command
    gives, fsr.vibration.VibrationController.realised_acceleration), when the tracker formed
    its command F_r = G_r^-1 (M_r u_r + C_r qd_r) (Eq. 34) at the rates qd_r + dqd_r (a
    prediction off by dqd_r, (6,) [m/s, rad/s]) and the plant is at q_r, qd_r (6,): the norm
    of elastic_force(F_r, tau) - elastic_force(F_r', tau') with F_r', tau' the synchronous
    pair (command and compensation at the plant's own state), which cancels to the model's
    second-order terms (cancellation_residual)."""
    lqr = VibrationController(robot, FINAL_LQR, native=False)
    G_r = robot.G[:N_RIGID, :N_RIGID]
    here, off = partition(robot, q_r, qd_r, u_r), partition(robot, q_r, np.add(qd_r, dqd_r), u_r)
    commands = {"off": np.linalg.solve(G_r, off.M_r @ u_r + off.Cqd_r),
                "here": np.linalg.solve(G_r, here.M_r @ u_r + here.Cqd_r)}

    def left(F_r, acceleration):
        tau = lqr.collocation.moments(here.d_r(acceleration), F_r[4:6])
        return elastic_force(robot, here, np.concatenate([F_r, tau]))

    synchronous = left(commands["here"], u_r)
    late = {2: left(commands["off"], u_r),
            3: left(commands["off"], lqr.realised_acceleration(here, commands["off"]))}
    return {choice: float(np.linalg.norm(force - synchronous)) for choice, force in late.items()}
