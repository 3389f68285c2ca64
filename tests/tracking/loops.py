"""Closed loops of a tracking law and the rigid plant (xi frozen at zero), for the tests.

`run_discrete`: the law sampled every T and held (zero-order hold), the plant advanced by
`fsr.plant.PlantModel.advance` (DOP853) over each sample. `run_continuous`: the law evaluated
at every stage of scipy's solve_ivp (DOP853, tight tolerances), i.e. in continuous time.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from fsr.plant import PlantModel
from fsr.robot import N_Q, N_RIGID, paper_initial_state
from fsr.tracking import Command, Measurement, TrackingLaw, predicted

METHOD = "LSODA"


def rigid_initial_state():
    """Eq. (67) with xi = xi' = 0: q, qd (16,)."""
    q0, qd0 = paper_initial_state()
    q0[N_RIGID:] = 0.0
    return q0, qd0


def measurement(trajectory, t, q, qd):
    """The tracker's inputs at t from the target and a rigid plant state (no tip deflection)."""
    yt, ytd, ytdd = trajectory(t)
    zero = np.zeros(2)
    return Measurement(yt, ytd, ytdd, q[:N_RIGID], qd[:N_RIGID], zero, zero, zero)


@dataclass
class Run:
    """Time series of a closed-loop run: t (n,), q, qd (n, 6), e, z, V_i (n, 3), u_r, F (n, 6)."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    e: np.ndarray
    z: np.ndarray
    V_i: np.ndarray
    u_r: np.ndarray
    F: np.ndarray

    def tracking_error(self) -> np.ndarray:
        """max(|position error| [m], |orientation error| [rad]) (n,)."""
        return np.maximum(np.hypot(self.e[:, 0], self.e[:, 1]), np.abs(self.e[:, 2]))

    def settling_time(self, tol: float = 1e-3) -> float:
        """First time after which the tracking error stays below tol (inf if never)."""
        above = np.flatnonzero(self.tracking_error() >= tol)
        if above.size == 0:
            return float(self.t[0])
        return float(self.t[above[-1] + 1]) if above[-1] + 1 < self.t.size else np.inf


def _series(t, states, commands):
    q = np.array([s[0][:N_RIGID] for s in states])
    qd = np.array([s[1][:N_RIGID] for s in states])
    pick = lambda name: np.array([getattr(c, name) for c in commands])  # noqa: E731
    return Run(np.asarray(t), q, qd, pick("e"), pick("z"), pick("V_i"), pick("u_r"), pick("F"))


def run_discrete(law: TrackingLaw, trajectory, T: float, t_end: float, delay: int = 0,
                 compensated: bool = False) -> Run:
    """Sample the law at t_k = k T, hold F over [t_k+D, t_k+D+1) (a computation delay of
    D = `delay` samples; zero commands before the first arrives), advance the rigid plant.
    `compensated`: the law runs on the measurement predicted over the D commands sent and
    not yet applied (fsr.tracking.predicted), at t_k + D T."""
    plant = PlantModel(law.robot, rigid=True)
    q, qd = rigid_initial_state()
    F = np.zeros(N_Q)
    in_flight = deque(command_at_rest() for _ in range(delay))
    times, states, commands = [], [], []
    for k in range(int(round(t_end / T)) + 1):
        t = k * T
        m = measurement(trajectory, t, q, qd)
        if compensated:
            m = predicted(m, [c.u_r for c in in_flight], T)
        command = law.step(t + delay * T if compensated else t, m)
        times.append(t), states.append((q, qd)), commands.append(command)
        in_flight.append(command)
        F[:N_RIGID] = in_flight.popleft().F
        q, qd = plant.advance(q, qd, F, T, T)
    return _series(times, states, commands)


def command_at_rest() -> Command:
    """What the plant applies before the first command of a delayed law arrives: nothing."""
    zero = np.zeros(N_RIGID)
    return Command(zero, zero, np.zeros(3), np.zeros(3), np.zeros(3), 0.0, np.zeros(3))


def run_continuous(law: TrackingLaw, trajectory, t_eval: np.ndarray, breaks=()) -> Run:
    """The law at every solver stage; integration restarted at the times in `breaks`
    (discontinuities of the law, Eq. 70). Rates fixed from the initial state."""
    plant = PlantModel(law.robot, rigid=True)
    q0, qd0 = rigid_initial_state()
    law.step(0.0, measurement(trajectory, 0.0, q0, qd0))

    def state(x):
        q, qd = np.zeros(N_Q), np.zeros(N_Q)
        q[:N_RIGID], qd[:N_RIGID] = x[:N_RIGID], x[N_RIGID:]
        return q, qd

    def rhs(t, x):
        q, qd = state(x)
        F = np.zeros(N_Q)
        F[:N_RIGID] = law.command(t, measurement(trajectory, t, q, qd), law.rates).F
        return np.concatenate([qd[:N_RIGID], plant.acceleration(q, qd, F)[:N_RIGID]])

    edges = [float(t_eval[0]), *breaks, float(t_eval[-1])]
    x = np.concatenate([q0[:N_RIGID], qd0[:N_RIGID]])
    times, xs = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        inside = np.union1d(t_eval[(t_eval > a) & (t_eval < b)], [a, b])
        sol = solve_ivp(rhs, (a, b), x, method=METHOD, t_eval=inside, rtol=1e-10, atol=1e-10)
        assert sol.success, sol.message
        start = 1 if times else 0  # a segment's first point is the last one of the previous
        times.extend(sol.t[start:]), xs.extend(sol.y.T[start:])
        x = sol.y[:, -1]
    states = [state(x) for x in xs]
    # the law at a break uses the sample on the left of it (t in (0, t_f/2] is the first half)
    commands = [law.command(t, measurement(trajectory, t, *s), law.rates)
                for t, s in zip(times, states)]
    return _series(times, states, commands)
