"""The LQR on the plant damps the vibration of Eq. (67) with zero rigid commands."""
import numpy as np
import pytest

from fsr.plant import PlantModel
from fsr.robot import Robot, paper_initial_state
from fsr.vibration import LqrSettings, VibrationController

T = 1e-3          # the paper's sampling period
DURATION = 2.0    # [s]
FIRST_SWING = 0.25  # [s]: the initial peak is the largest tip deflection before this


def simulate(enabled: int, native: bool) -> np.ndarray:
    """Tip deflections (n, 2) [m] at t_k = (k + 1) T: rigid commands zero (F[0:6] = 0, the
    rigid coordinates move only in reaction), sensors from the plant's state (Eq. 11)."""
    robot = Robot()
    plant = PlantModel(robot)
    controller = VibrationController(robot, LqrSettings(enabled=enabled), native=native)
    q, qd = paper_initial_state()
    qdd = plant.acceleration(q, qd, np.zeros(16))
    arm1, arm2 = robot.arms
    tips = []
    for k in range(int(round(DURATION / T))):
        out = controller.step(k * T, T, q, qd, qdd[:6], np.zeros(6), np.zeros(2),
                              arm1.Phi_st @ q[6:11], arm2.Phi_st @ q[11:],
                              arm1.Phi_st @ qd[6:11], arm2.Phi_st @ qd[11:])
        F = np.zeros(16)
        F[6:] = out.tau
        q, qd = plant.advance(q, qd, F, T)
        qdd = plant.acceleration(q, qd, F)
        tips.append(robot.tip_deflections(q))
    return np.abs(np.array(tips))


@pytest.mark.parametrize("native", [True, False])  # the compiled kernel, when built, and numpy
@pytest.mark.parametrize("enabled", [1, 0])
def test_lqr_damps_tip_vibration(enabled, native):
    tips = simulate(enabled, native)
    first = int(FIRST_SWING / T)
    peak = tips[:first].max(axis=0)
    settled = tips[-int(0.1 / T):].max(axis=0)  # the last 0.1 s before t = 2 s
    if enabled:
        assert np.all(settled < 0.1 * peak), (settled, peak)
    else:
        assert np.all(settled > 0.1 * peak), (settled, peak)
