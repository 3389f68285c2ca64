"""Analyses of the sampled closed loop that explain the findings (docs/findings.md).

The tip-acceleration loop. With `tip_acceleration` = 1 the tracker feeds the measured tip
acceleration qddot_u back through the J_u qddot_u term of Eq. (38). The acceleration the plant
reports at t_k is the one at the end of the last step, under the commands of sample k-1, so

    qddot_u(k) = L qddot_u(k-1) + (terms that do not depend on qddot_u),

with L (2, 2) = d qddot_u(plant) / d F  .  d F / d qddot_u(tracker), the LQR's moments included
(they respond to the tracker's u_r and joint torques). The loop closes through no dynamics at
all: whatever T, the commands grow like rho(L)^k when rho(L) > 1.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from fsr.plant import PlantModel
from fsr.robot import N_RIGID, Robot, paper_initial_state
from fsr.target import Eq66Trajectory
from fsr.tracking import Measurement, TrackerSettings, TrackingLaw
from fsr.vibration import LqrSettings, VibrationController


def closed_loop_tip_acceleration(robot: Robot, law: TrackingLaw, lqr: VibrationController,
                                 t: float, T: float, q, qd, m: Measurement) -> np.ndarray:
    """The plant's tip acceleration (2,) [m/s^2] at the state q, qd (16,) when the tracker
    and the LQR have computed their commands for sample t [s] from measurement m."""
    command = law.step(t, m)
    arm1, arm2 = robot.arms
    w = (arm1.Phi_st @ q[6:11], arm2.Phi_st @ q[11:16], arm1.Phi_st @ qd[6:11], arm2.Phi_st @ qd[11:16])
    qdd_r = np.zeros(N_RIGID)
    moments = lqr.step(t, T, q, qd, qdd_r, command.u_r, command.F[4:6], *w).tau
    F = np.concatenate([command.F, moments])
    return robot.tip_deflections(robot.acceleration(q, qd, F))


def tip_acceleration_loop_gain(robot: Robot, make_law, make_lqr, t: float, T: float, q, qd,
                               m: Measurement, step: float = 1.0) -> np.ndarray:
    """L (2, 2) = d qddot_u(out) / d qddot_u(in) by central differences of
    `closed_loop_tip_acceleration` (affine in qddot_u(in) up to the LQR's K_M dependence on
    u_r; `step` [m/s^2] is small against the 1e4 m/s^2 of the start). make_law and make_lqr
    return fresh controllers, so that no warm start or fixed rate leaks between evaluations."""
    columns = []
    for j in range(2):
        offset = np.zeros(2)
        offset[j] = step
        plus = closed_loop_tip_acceleration(robot, make_law(), make_lqr(), t, T, q, qd,
                                            replace(m, u_tip_dd=m.u_tip_dd + offset))
        minus = closed_loop_tip_acceleration(robot, make_law(), make_lqr(), t, T, q, qd,
                                             replace(m, u_tip_dd=m.u_tip_dd - offset))
        columns.append((plus - minus) / (2.0 * step))
    return np.stack(columns, axis=-1)


def start_loop_gain(xi0: float = 0.01, T: float = 1e-3, case: int = 2, tip_acceleration: int = 1):
    """(L (2, 2), measured tip acceleration (2,) [m/s^2]) at the Eq. (67) configuration with
    xi(0) = xi0 on every function, for the final scheme (modified tracker, with the J_u qddot_u
    term unless tip_acceleration = 0; LQR on Eq. 64 with the Eq. 59 compensation), the Eq. (66)
    target and period T [s]."""
    robot = Robot()
    q, qd = paper_initial_state()
    q[N_RIGID:] = xi0
    qbar, qbar_d = robot.qbar(q, qd)
    tip_acc = robot.tip_deflections(PlantModel(robot).acceleration(q, qd, np.zeros(q.shape)))
    m = Measurement(*Eq66Trajectory()(0.0), q[:N_RIGID], qd[:N_RIGID], qbar[N_RIGID:], qbar_d[N_RIGID:], tip_acc)
    gain = tip_acceleration_loop_gain(
        robot, lambda: TrackingLaw(robot, TrackerSettings(case=case, tip_acceleration=tip_acceleration)),
        lambda: VibrationController(robot, LqrSettings()), 0.0, T, q, qd, m)
    return gain, tip_acc
