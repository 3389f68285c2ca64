"""Rigid-body maneuver control of the end effector: the tracking laws of Secs. III and IV.

Both laws command the rigid coordinates through the computed-torque form of Eqs. (28)/(34),

    Q_r = M_r(q_r) u_r + C_r(q_r, q_r') q_r',   F_r = G_r^-1 Q_r,             (34)

with the design model's M_r and C_r q_r' (Eq. 21, the robot of `fsr.robot` at xi = 0) and G_r
the rigid 6x6 block of the input matrix G (Eq. A7), F_r = [Fx, Fy, M0, M1, M2, M3] [N, N m].
They differ in u_r (6,) [m/s^2, rad/s^2]. Common quantities (ERRATA 8, 11, 12):

    qbar = [q_r, q_u] (8,), q_u = [u_12, u_23] the tip deflections [m]                (31)
    y_e = f(qbar), Jbar = [J_r J_u] (3x8), e = y_t - y_e, e' = y_t' - Jbar qbar'   (31)-(33)
    z = e' + beta e (3,)                                                             (26b)/(36b)
    h = y_t'' - Jbar' qbar' + beta e' - J_u q_u'' (3,) [m/s^2, rad/s^2]               (38)

flexible_kinematics = 0 takes q_u = q_u' = q_u'' = 0 (the rigid kinematics of Eq. 24);
tip_acceleration = 0 drops the J_u q_u'' term (the measured tip acceleration closes an
acceleration loop through the plant: ERRATA, last section).

Algorithm 1, Sec. III (Eqs. 26-30): V = z^T z / 2, w = J_r^T z (ERRATA 9),
    Delta = max(z^T J_r w, delta), u_r = (h1 + h2) w / Delta,
    h1 = z^T h (ERRATA 8), h2 = sigma V, so that V' = -sigma V (27a) while Delta >= delta.
    It resolves the redundancy by w; only case 1 is accepted with it.

Algorithm 2, Sec. IV (Eqs. 36-48): V_i = z_i^2 / 2, and u_r solves J_r u_r = s (46),
    s = h + alpha z / 2 + delta_i sat(z) (45), with sat of Eq. (71) (ERRATA 14):
    sat(z) = sgn(z) for |z| >= eps_sat, z / eps_sat otherwise. On the design model
    V_i' = -alpha_i V_i - delta_i z_i sat(z_i) <= -alpha_i V_i (42).
    The three redundant components u_r3, u_r4, u_r5 are prescribed, case 1 (Eq. 69): zero;
    case 2 (Eq. 70): the bang-bang profile +-4 Delta-theta / t_f^2 of the sample time t.
    J_r[:, (0, 1, 5)] is unit upper triangular (Eq. 32a), so u_r1, u_r2, u_r6 follow by
    back substitution (Eq. 48 when the prescribed part is zero).

Beyond the paper, `ScheduledLaw` (docs/flight-variant.md): a host that applies the commands
D samples late (the law predicts over them, `predicted`), commands computed L samples
before they go out on F (and sent at once to the LQR, so that its moments, late by L, meet
the torques they compensate), and a new command only every P-th sample.

Decay rates (ERRATA 7 and 13): sigma = ln(V(0)/eps) / t_s and alpha_i = ln(V_i(0)/eps) / t_s,
fixed at the first sample. Floor: when V(0) <= e eps (the channel starts within, or within a
factor e = 2.718 of, the eps neighbourhood) the rate is 1 / t_s, the value for V(0) = e eps,
so every channel keeps a positive designed decay rate.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from . import native
from .robot import N_Q, N_RIGID, Robot

#: Eq. (68) and Sec. VII: the paper's design numbers
PAPER_DELTA_I = (20.0, 20.0, 20.0)
PAPER_DTHETA = (math.pi / 6.0, math.pi / 4.0, -math.pi / 6.0)


class TrackerParameterError(ValueError):
    """A tracking-law parameter is not usable."""


@dataclass(frozen=True)
class TrackerSettings:
    """The tracking law's parameters (Eqs. 26-30, 36-48, 68-71, ERRATA 7-14).

    algorithm: 1 = Sec. III coupled law, 2 = Sec. IV decoupled law.
    case: 1 = Eq. (69) (u_r3 = u_r4 = u_r5 = 0), 2 = Eq. (70) (bang-bang over t_f).
    beta [1/s], eps [m^2/s^2 (mixed units of z^2/2)], t_s [s], delta_i (3,) [m/s^2, rad/s^2],
    delta (Eq. 29b, Sec. III) [m^2/s^2 ...], eps_sat [m/s, rad/s] (width of Eq. 71 in z),
    t_f [s], dtheta = (Delta-theta_0, Delta-theta_1, Delta-theta_2) [rad],
    flexible_kinematics, tip_acceleration: 0 or 1 (see the module docstring).
    """

    algorithm: int = 2
    case: int = 1
    beta: float = 20.0
    eps: float = 1.0e-3
    t_s: float = 2.5
    delta_i: tuple[float, float, float] = PAPER_DELTA_I
    delta: float = 1.0e-6
    eps_sat: float = 0.02
    t_f: float = 4.0
    dtheta: tuple[float, float, float] = PAPER_DTHETA
    flexible_kinematics: int = 1
    tip_acceleration: int = 1

    def __post_init__(self):
        object.__setattr__(self, "delta_i", tuple(float(v) for v in self.delta_i))
        object.__setattr__(self, "dtheta", tuple(float(v) for v in self.dtheta))
        choices = {"algorithm": (1, 2), "case": (1, 2), "flexible_kinematics": (0, 1),
                   "tip_acceleration": (0, 1)}
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise TrackerParameterError(
                    f"{name} = {getattr(self, name)!r}: must be one of {allowed}")
        for f in fields(self):
            values = np.atleast_1d(np.asarray(getattr(self, f.name), dtype=float))
            if not np.all(np.isfinite(values)):
                raise TrackerParameterError(f"{f.name} = {getattr(self, f.name)!r}: must be finite")
        for name in ("beta", "eps", "t_s", "delta", "eps_sat", "t_f"):
            if not getattr(self, name) > 0.0:
                raise TrackerParameterError(f"{name} = {getattr(self, name)!r}: must be > 0")
        if len(self.delta_i) != 3 or min(self.delta_i) < 0.0:
            raise TrackerParameterError(f"delta_i = {self.delta_i}: must be three numbers >= 0")
        if len(self.dtheta) != 3:
            raise TrackerParameterError(f"dtheta = {self.dtheta}: must be three angles")
        if self.algorithm == 1 and self.case == 2:
            raise TrackerParameterError(
                "case = 2 (Eq. 70) prescribes u_r3..u_r5, which the Sec. III law (algorithm = 1, "
                "w = J^T z) does not: use case = 1 with algorithm = 1")


@dataclass(frozen=True)
class Measurement:
    """What the tracker samples at t_k. yt, ytd, ytdd (3,) [m, m, rad] and rates; q_r, qd_r
    (6,) [m, rad] and rates; u_tip, u_tip_d, u_tip_dd (2,) tip deflections q_u [m] and rates."""

    yt: np.ndarray
    ytd: np.ndarray
    ytdd: np.ndarray
    q_r: np.ndarray
    qd_r: np.ndarray
    u_tip: np.ndarray
    u_tip_d: np.ndarray
    u_tip_dd: np.ndarray


@dataclass(frozen=True)
class Command:
    """The law's output at one sample. F (6,) [N, N, N m x4]; u_r (6,) [m/s^2, rad/s^2];
    e, ed, z (3,) [m, rad], [m/s, rad/s]; V (Eq. 26a, or the sum of the V_i) and V_i (3,)
    (Eq. 36a) [m^2/s^2, rad^2/s^2]."""

    F: np.ndarray
    u_r: np.ndarray
    e: np.ndarray
    ed: np.ndarray
    z: np.ndarray
    V: float
    V_i: np.ndarray


def predicted(m: Measurement, past_u_r, T: float) -> Measurement:
    """The measurement `m` (sampled at t_k) carried forward over the commands already sent
    and not yet applied: past_u_r, the rigid accelerations u_r (6,) [m/s^2, rad/s^2] the plant
    applies over the next len(past_u_r) steps of T [s], oldest first. The rigid design model
    (Eq. 21 with the commands realised: q_r'' = u_r), a target at constant acceleration and
    tips at constant rate (their measured acceleration, up to 1e4 m/s^2 at the start of a
    manoeuvre, is the elastic vibration's, not a trend), each step exact for that motion. For a controller whose
    commands reach the plant D samples late (delay compensation): its law then runs on the
    state at t_k+D."""
    q_r, qd_r, yt, ytd, tip, tip_d = m.q_r, m.qd_r, m.yt, m.ytd, m.u_tip, m.u_tip_d
    for u_r in past_u_r:
        q_r, qd_r = q_r + T * qd_r + 0.5 * T * T * u_r, qd_r + T * u_r
        yt, ytd = yt + T * ytd + 0.5 * T * T * m.ytdd, ytd + T * m.ytdd
        tip = tip + T * tip_d
    return Measurement(yt, ytd, m.ytdd, q_r, qd_r, tip, tip_d, m.u_tip_dd)


def sat(z: float, eps_sat: float) -> float:
    """Eq. (71) as ERRATA 14 reads it, for one component z: sgn(z) for |z| >= eps_sat,
    z / eps_sat inside. (NaN stays NaN.)"""
    return min(max(z / eps_sat, -1.0), 1.0)


def decay_rate(V0, eps: float, t_s: float):
    """sigma (Eq. 27b) or alpha_i (ERRATA 13) = ln(V0 / eps) / t_s [1/s], floored at 1 / t_s
    (the rate for V0 = e eps) so that it stays positive when V0 <= eps. V0: scalar or (3,)."""
    ratio = np.maximum(np.asarray(V0, dtype=float) / eps, math.e)
    return np.log(ratio) / t_s


def prescribed_accelerations(t: float, t_f: float, dtheta) -> np.ndarray:
    """Case 2, Eq. (70): [u_r3, u_r4, u_r5] (3,) [rad/s^2] at sample time t [s]:
    4 dtheta / t_f^2 on (0, t_f/2], -4 dtheta / t_f^2 on (t_f/2, t_f], 0 otherwise."""
    if not 0.0 < t <= t_f:
        return np.zeros(3)
    level = 4.0 if t <= 0.5 * t_f else -4.0
    return np.array([level * d / t_f ** 2 for d in dtheta])


class TrackingLaw:
    """Algorithms 1 and 2 on a design model `robot` (its rigid part, Eq. 21). Per sample they
    work on Python floats, but for the design model's dynamics: on vectors of 3 and 6 numpy's
    per-call cost exceeds the arithmetic."""

    def __init__(self, robot: Robot, settings: TrackerSettings):
        self.robot = robot
        self.settings = settings
        self._G_r_inv = np.linalg.inv(robot.G[:N_RIGID, :N_RIGID])
        self._at_rest = np.zeros(2)  # q_u = q_u' = 0 of the rigid kinematics
        self._no_rigid_acceleration = np.zeros(N_RIGID)  # q_r'' = 0 in h, Eq. (38)
        self._design_state = np.zeros(N_Q), np.zeros(N_Q), np.zeros(N_Q)  # (q, qd, qdd), xi = 0, Eq. (21)
        self._kernel = native.load(robot)  # Eq. (34) in C when built (fsr.native), else numpy
        self.rates = None  # sigma () or alpha (3,) [1/s], fixed by the first `step`

    # ------------------------------------------------------------------ pieces
    def errors(self, m: Measurement):
        """(e, e', z, h, Jbar) of Eqs. (26b), (31)-(33), (38): four lists of 3 floats and Jbar
        as 3 lists of 8 (J_r: the first 6 columns). h = y_t'' - y_e'' + beta e' with y_e'' at
        q_r'' = 0, that is Jbar' qbar' + J_u q_u''."""
        s = self.settings
        tip, tip_d = (m.u_tip, m.u_tip_d) if s.flexible_kinematics else (self._at_rest,) * 2
        qbar_dd = None  # q_u'' = 0 with rigid kinematics or without the tip acceleration
        if s.tip_acceleration and s.flexible_kinematics:
            qbar_dd = np.concatenate((self._no_rigid_acceleration, m.u_tip_dd))
        y_e, ye_d, ye_dd, J = self.robot.end_effector_motion(
            np.concatenate((m.q_r, tip)), np.concatenate((m.qd_r, tip_d)), qbar_dd)
        beta = s.beta
        e = [a - b for a, b in zip(m.yt.tolist(), y_e)]
        ed = [a - b for a, b in zip(m.ytd.tolist(), ye_d)]
        z = [d + beta * x for d, x in zip(ed, e)]
        h = [a - b + beta * d for a, b, d in zip(m.ytdd.tolist(), ye_dd, ed)]
        return e, ed, z, h, J

    def initial_rates(self, z):
        """sigma (algorithm 1) or alpha_i (algorithm 2) from the Lyapunov values of z (3,)."""
        s = self.settings
        z = np.asarray(z)
        V0 = 0.5 * z @ z if s.algorithm == 1 else 0.5 * z * z
        return decay_rate(V0, s.eps, s.t_s)

    def maneuver(self, t: float, z: list, h: list, J: list, rates) -> np.ndarray:
        """u_r (6,) [m/s^2, rad/s^2]: Eq. (29) for algorithm 1, Eqs. (45)-(48)/(70) for 2;
        z, h and the rows of Jbar as from `errors`."""
        s = self.settings
        if s.algorithm == 1:
            z_x, z_y, z_th = z
            w = [z_x * a + z_y * b + z_th * c for a, b, c in zip(*J)][:N_RIGID]  # J_r^T z
            Delta = max(sum([w_k * w_k for w_k in w]), s.delta)  # (29b): z^T J_r w = w^T w
            V = 0.5 * (z_x * z_x + z_y * z_y + z_th * z_th)
            gain = (z_x * h[0] + z_y * h[1] + z_th * h[2] + float(rates) * V) / Delta  # (29a), (30)
            return np.array([gain * w_k for w_k in w])
        t_x, t_y, t_th = [h_i + 0.5 * a_i * z_i + d_i * sat(z_i, s.eps_sat)           # (45)
                          for z_i, h_i, a_i, d_i in zip(z, h, rates.tolist(), s.delta_i)]
        (Jx2, Jx3, Jx4, Jx5), (Jy2, Jy3, Jy4, Jy5) = J[0][2:6], J[1][2:6]
        if s.case == 1:
            u2 = u3 = u4 = 0.0                                               # (69)
        else:                                                                # (70)
            u2, u3, u4 = prescribed_accelerations(t, s.t_f, s.dtheta).tolist()
            t_x -= Jx2 * u2 + Jx3 * u3 + Jx4 * u4
            t_y -= Jy2 * u2 + Jy3 * u3 + Jy4 * u4
        # J_r[:, (0, 1, 5)] = [[1, 0, Jx5], [0, 1, Jy5], [0, 0, 1]]: back substitution (48)
        return np.array([t_x - Jx5 * t_th, t_y - Jy5 * t_th, u2, u3, u4, t_th])

    def actuator_commands(self, m: Measurement, u_r: np.ndarray) -> np.ndarray:
        """F_r = G_r^-1 (M_r u_r + C_r q_r'), Eq. (34), on the design model. (6,) [N, N m].
        A non-finite state gives a non-finite command (the caller reports it)."""
        q, qd, qdd = self._design_state
        q[:N_RIGID], qd[:N_RIGID], qdd[:N_RIGID] = m.q_r, m.qd_r, u_r
        if self._kernel is not None:  # the rigid rows of M qdd + h at xi = 0 (K q = 0 there)
            Q, code = self._kernel.inverse_dynamics(q, qd, qdd)
            return self._G_r_inv @ Q[:N_RIGID] if code == native.OK else np.full(N_RIGID, np.nan)
        M, Cqd = self.robot.dynamics(q, qd)
        return self._G_r_inv @ (M[:N_RIGID, :N_RIGID] @ u_r + Cqd[:N_RIGID])

    # ------------------------------------------------------------------ the law
    def command(self, t: float, m: Measurement, rates) -> Command:
        """The commands for the sample at time t [s] with the given decay rates."""
        e, ed, z, h, J = self.errors(m)
        u_r = self.maneuver(t, z, h, J, rates)
        V_i = [0.5 * z_i * z_i for z_i in z]
        V = V_i[0] + V_i[1] + V_i[2]
        e, ed, z, V_i = np.array([e, ed, z, V_i])  # one array, four rows
        return Command(self.actuator_commands(m, u_r), u_r, e, ed, z, V, V_i)

    def step(self, t: float, m: Measurement) -> Command:
        """`command` with the rates fixed from this measurement if it is the first one."""
        if self.rates is None:
            self.rates = self.initial_rates(self.errors(m)[2])
        return self.command(t, m, self.rates)


#: the longest delay, lead or period a CommandSchedule accepts [samples]
MAX_SCHEDULE = 10


@dataclass(frozen=True)
class CommandSchedule:
    """When the tracker's commands are computed and when the plant gets them [samples].

    delay D: the host applies F D samples after the tracker outputs it (computation delay;
    the tracker FMU's delay_compensation). lead L: each command goes out on F L samples
    after it is computed, and at once as the `ahead` command, which the LQR reads: with the
    LQR's moments reaching the plant L samples after the tracker's ahead command reaches
    the LQR, the Eq. (59) compensation and the joint torques act over the same samples.
    period P: a new command at the samples k with k % P == 0, held over the P samples (an
    LQR stepping every P-th sample then compensates one command over its whole step).
    The law runs on the measurement predicted over the D + L commands in flight
    (`predicted`), at the sample time t_k + (D + L) T. (0, 0, 1): the paper's tracker.
    """

    delay: int = 0
    lead: int = 0
    period: int = 1

    def __post_init__(self):
        for name, low in (("delay", 0), ("lead", 0), ("period", 1)):
            value = getattr(self, name)
            if not (isinstance(value, int) and low <= value <= MAX_SCHEDULE):
                raise TrackerParameterError(
                    f"{name} = {value!r}: must be an integer in [{low}, {MAX_SCHEDULE}] (samples)")

    @property
    def horizon(self) -> int:
        """D + L: the samples between a measurement and the plant's use of its command."""
        return self.delay + self.lead


def zero_command() -> Command:
    """The outputs before a first command: all zero."""
    zero3 = np.zeros(3)
    return Command(np.zeros(N_RIGID), np.zeros(N_RIGID), zero3, zero3, zero3, 0.0, zero3)


class ScheduledLaw:
    """A TrackingLaw on a CommandSchedule (see there), sample by sample."""

    def __init__(self, law: TrackingLaw, schedule: CommandSchedule):
        self.law, self.schedule = law, schedule
        #: u_r (6,) the plant applies over the next D + L samples, oldest first
        self.in_flight = [np.zeros(N_RIGID) for _ in range(schedule.horizon)]
        #: commands computed and not yet on F, oldest first
        self.pending = [zero_command() for _ in range(schedule.lead)]
        self.held: Command | None = None

    def step(self, t: float, T: float, m: Measurement) -> tuple[Command, Command]:
        """(the command on F, the ahead command) of the sample at t_k = t [s] (k = t / T
        rounded, T [s] the period) from the measurement m sampled there."""
        if self.held is None or round(t / T) % self.schedule.period == 0:
            if self.in_flight:
                m = predicted(m, self.in_flight, T)
            self.held = self.law.step(t + len(self.in_flight) * T, m)
        ahead = self.held
        if self.in_flight:
            self.in_flight.pop(0)
            self.in_flight.append(ahead.u_r.copy())
        if not self.pending:
            return ahead, ahead
        self.pending.append(ahead)
        return self.pending.pop(0), ahead
