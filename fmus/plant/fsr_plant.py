"""The plant FMU: the flexible space robot's nonlinear dynamics, Eq. (19), integrated inside
each doStep by `fsr.plant` (the Dormand-Prince 8(5,3) pair): without a tolerance in
fmi2SetupExperiment, in fixed internal steps of at most h_max that divide the communication
step; with one, in steps chosen by the pair's error estimate to that tolerance, at most h_max.

Outputs after doStep(t_k, T) are the state at t_k+1; none depends on an input (no direct
feedthrough). qdd is the acceleration at that state under the input held over the step; when
the next step's input is the same, it is that step's first stage (24 evaluations of Eq. (19)
per step of 1 ms at the default h_max instead of 25).
"""
import math

import numpy as np
from pythonfmu import Fmi2Causality

from fsr.fmi_support import ArraySlave
from fsr.plant import DEFAULT_H_MAX, NonFiniteStateError, PlantModel, StepControl
from fsr.robot import N_Q, paper_initial_state

PARAMETER = Fmi2Causality.parameter
INPUT = Fmi2Causality.input
OUTPUT = Fmi2Causality.output
Q_UNITS = "x0, y0 [m]; th0..th3 [rad]; xi1, xi2 [1]"


class Plant(ArraySlave):
    """Flexible space robot (rigid base, two flexible arms, rigid end effector)."""

    FEEDTHROUGH = False
    description = "Planar flexible space robot, Eq. (19), Dormand-Prince 8(5,3) inside each step"
    author = "fsr-cosim"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.robot_parameters("robot parameter")
        q0, qd0 = paper_initial_state()
        self.q0 = self.real_vector("q0", N_Q, PARAMETER, f"initial q, Eq. (67): {Q_UNITS}", start=q0)
        self.qd0 = self.real_vector("qd0", N_Q, PARAMETER, "initial qd [m/s, rad/s, 1/s]", start=qd0)
        self.h_max = self.real_scalar("h_max", PARAMETER, "largest internal step [s]; without a tolerance "
                                      "the step used divides the communication step", start=DEFAULT_H_MAX)
        self.damping = self.real_scalar("damping", PARAMETER, "stiffness-proportional structural damping "
                                        "coefficient [s] (0: none)", start=0.0)
        self.integer_parameter("rigid", 0, "1 freezes the elastic coordinates at zero")
        self.F = self.real_vector("F", N_Q, INPUT, "actuator inputs [Fx Fy [N], M0..M3 [N m], tau1, tau2 [N m]]")
        self.q = self.real_vector("q", N_Q, OUTPUT, f"generalized coordinates: {Q_UNITS}")
        self.qd = self.real_vector("qd", N_Q, OUTPUT, "generalized velocities [m/s, rad/s, 1/s]")
        self.qdd = self.real_vector("qdd", N_Q, OUTPUT, "generalized accelerations [m/s^2, rad/s^2, 1/s^2]")
        self.ye = self.real_vector("ye", 3, OUTPUT, "end-effector pose x_e, y_e [m], th_e [rad], Eq. (31)")
        self.yed = self.real_vector("yed", 3, OUTPUT, "end-effector velocity [m/s, m/s, rad/s], Eq. (33a)")
        self.u_tip = self.real_vector("u_tip", 2, OUTPUT, "tip deflections u_1(L1), u_2(L2) [m]")
        self.u_tip_d = self.real_vector("u_tip_d", 2, OUTPUT, "tip deflection rates [m/s]")
        self.u_tip_dd = self.real_vector("u_tip_dd", 2, OUTPUT, "tip deflection accelerations [m/s^2]")
        self.w1 = self.real_vector("w1", 5, OUTPUT, "sensor readings u_1(j L1/5), j = 1..5 [m], Eq. (11)")
        self.w2 = self.real_vector("w2", 5, OUTPUT, "sensor readings u_2(j L2/5), j = 1..5 [m], Eq. (11)")
        self.w1d = self.real_vector("w1d", 5, OUTPUT, "sensor reading rates of arm 1 [m/s]")
        self.w2d = self.real_vector("w2d", 5, OUTPUT, "sensor reading rates of arm 2 [m/s]")
        self.energy = self.real_scalar("energy", OUTPUT, "mechanical energy T + V [J]")
        self.model = None
        self.tolerance = None  # of fmi2SetupExperiment, when the tool gives one
        self.control = None  # the step-size control to that tolerance
        self._F_of_qdd = b""  # the bytes of the F under which the published qdd was computed

    def setup_experiment(self, start_time, stop_time, tolerance):
        self.tolerance = tolerance

    def initialise(self):
        if self.rigid not in (0, 1):
            raise ValueError(f"rigid = {self.rigid}: must be 0 or 1")
        if not (math.isfinite(self.h_max[0]) and self.h_max[0] > 0):
            raise ValueError(f"h_max = {self.h_max[0]}: must be finite and > 0")
        if not (np.all(np.isfinite(self.q0)) and np.all(np.isfinite(self.qd0))):
            raise ValueError("q0 and qd0 must be finite")
        self.control = None if self.tolerance is None else StepControl(float(self.tolerance))
        robot = self.robot()
        self.model = PlantModel(robot, rigid=bool(self.rigid), damping=float(self.damping[0]))
        self._publish(*self.model.initial_state(self.q0, self.qd0))

    def step(self, current_time, step_size):
        if not np.isfinite(self.F).all():
            raise ValueError("the input F is not finite")
        F = self.F.copy()
        # qdd was published for the current state under the F of the last step: when F is
        # bit for bit the same, it is the first stage of this step
        known = self.qdd if F.tobytes() == self._F_of_qdd else None
        q, qd = self.model.advance(self.q, self.qd, F, step_size, self.h_max[0], known, self.control)
        self._publish(q, qd)

    def _publish(self, q, qd):
        """Set every output from the state (q, qd) and the input held."""
        qdd = self.model.acceleration(q, qd, self.F)
        if not np.isfinite(qdd).all():
            raise NonFiniteStateError("the acceleration is no longer finite")
        robot = self.model.robot
        self.q[:], self.qd[:], self.qdd[:] = q, qd, qdd
        self._F_of_qdd = self.F.tobytes()
        readings = self.model.readings(q, qd, qdd)
        self.u_tip[:], self.u_tip_d[:], self.u_tip_dd[:] = readings[:, :2]
        self.w1[:], self.w1d[:] = readings[:2, 2:7]
        self.w2[:], self.w2d[:] = readings[:2, 7:]
        self.ye[:], self.yed[:] = robot.end_effector_motion(*robot.qbar(q, qd))[:2]
        self.energy[0] = self.model.energy(q, qd)
