"""The tracker FMU: rigid-body maneuver control, Secs. III and IV, by `fsr.tracking`.

A sampled controller with direct feedthrough: doStep(t_k, T) samples the inputs set at t_k
and holds the commands computed from them over [t_k, t_k+1); the sample time t_k (as the
master gives it) drives the case-2 schedule of Eq. (70). The decay rates sigma / alpha_i are
fixed at the first doStep from the Lyapunov values there (ERRATA 7, 13). Until the first
doStep every output is zero.

Delay compensation (`delay_compensation` = D > 0, for a tracker whose commands reach the
plant D samples after they are computed): the law runs on the measurement carried forward
over the D commands already sent (fsr.tracking.predicted) and at the sample time t_k + D T.
Beyond it (fsr.tracking.CommandSchedule, docs/flight-variant.md): `command_lead` L puts each
command on F L samples after it is computed, and at once on F_ahead, u_r_ahead (for the
LQR), the law predicting over D + L; `command_period` P computes a new command every P-th
sample and holds it between.
"""
import numpy as np
from pythonfmu import Fmi2Causality

from fsr.filters import FirstOrderLowPass
from fsr.fmi_support import ArraySlave
from fsr.robot import N_RIGID
from fsr.tracking import (MAX_SCHEDULE, PAPER_DTHETA, CommandSchedule, Measurement, ScheduledLaw,
                          TrackerSettings, TrackingLaw)

PARAMETER = Fmi2Causality.parameter
INPUT = Fmi2Causality.input
OUTPUT = Fmi2Causality.output
DEFAULTS = TrackerSettings()
SCALARS = {  # name: description (with units)
    "beta": "beta of Eqs. (26b)/(36b) [1/s]",
    "eps": "epsilon of Eqs. (27b)/(68): V(t_s) = eps [m^2/s^2 (z^2/2)]",
    "t_s": "settling time of the Lyapunov functions, Eqs. (27b)/(68) [s]",
    "delta": "delta of Eq. (29b), algorithm 1 [m^2/s^2 (units of z^T J w)]",
    "eps_sat": "width of the saturation of Eq. (71) in z, ERRATA 14 [m/s, rad/s]",
    "t_f": "duration of the case-2 bang-bang maneuver, Eq. (70) [s]",
}


class Tracker(ArraySlave):
    """Tracking control of the end effector: algorithm 1 (Sec. III) or 2 (Sec. IV)."""

    FEEDTHROUGH = True
    description = "Rigid-body maneuver control, Secs. III (coupled) and IV (decoupled) laws"
    author = "fsr-cosim"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.integer_parameter("algorithm", DEFAULTS.algorithm,
                               "1 = Sec. III coupled law (Eqs. 26-30), 2 = Sec. IV decoupled law (Eqs. 34-48)")
        self.integer_parameter("case", DEFAULTS.case, "redundancy: 1 = Eq. (69), 2 = Eq. (70) (algorithm 2)")
        self.scalars = {name: self.real_scalar(name, PARAMETER, text, start=getattr(DEFAULTS, name))
                        for name, text in SCALARS.items()}
        self.delta_i = self.real_vector("delta_i", 3, PARAMETER, "delta_i of Eqs. (39)/(45) "
                                        "[m/s^2, m/s^2, rad/s^2]", start=DEFAULTS.delta_i)
        self.dtheta = [self.real_scalar(f"dtheta{i}", PARAMETER, f"Delta-theta_{i} of Eq. (70) [rad]",
                                        start=PAPER_DTHETA[i]) for i in range(3)]
        self.integer_parameter("flexible_kinematics", DEFAULTS.flexible_kinematics,
                               "1 = Eqs. (31)-(33) with the elastic tip terms, 0 = rigid kinematics (Eq. 24)")
        self.integer_parameter("tip_acceleration", DEFAULTS.tip_acceleration,
                               "1 = the J_u qdd_u term of Eq. (38) from the measured tip acceleration, "
                               "0 = dropped")
        self.tip_acceleration_tau = self.real_scalar(
            "tip_acceleration_tau", PARAMETER, "time constant of a first-order low-pass on the measured tip "
            "acceleration [s] (0: none); see fsr.filters", start=0.0)
        self.integer_parameter("delay_compensation", 0, "D: the commands reach the plant D samples "
                               "after they are computed; the law predicts the state over them (0: none; "
                               f"0..{MAX_SCHEDULE} samples)")
        self.integer_parameter("command_lead", 0, "L: each command goes out on F, u_r L samples after "
                               "it is computed and at once on F_ahead, u_r_ahead; the law predicts over "
                               f"D + L (0: none; 0..{MAX_SCHEDULE} samples)")
        self.integer_parameter("command_period", 1, "P: a new command at every P-th sample "
                               f"(t / T a multiple of P), held between (1: every sample; 1..{MAX_SCHEDULE})")
        self.robot_parameters("design model")
        self.yt = self.real_vector("yt", 3, INPUT, "target pose x_t, y_t [m], theta_t [rad]")
        self.ytd = self.real_vector("ytd", 3, INPUT, "target rate [m/s, m/s, rad/s]")
        self.ytdd = self.real_vector("ytdd", 3, INPUT, "target acceleration [m/s^2, m/s^2, rad/s^2]")
        self.q = self.real_vector("q", N_RIGID, INPUT, "rigid coordinates x0, y0 [m], th0..th3 [rad]")
        self.qd = self.real_vector("qd", N_RIGID, INPUT, "rigid rates [m/s, rad/s]")
        self.u_tip = self.real_vector("u_tip", 2, INPUT, "tip deflections u_12, u_23 [m]")
        self.u_tip_d = self.real_vector("u_tip_d", 2, INPUT, "tip deflection rates [m/s]")
        self.u_tip_dd = self.real_vector("u_tip_dd", 2, INPUT, "tip deflection accelerations [m/s^2]")
        self.F = self.real_vector("F", N_RIGID, OUTPUT, "rigid-body actuator commands Fx, Fy [N], "
                                  "M0..M3 [N m], F = G_r^-1 Q_r, Eq. (34)")
        self.u_r = self.real_vector("u_r", N_RIGID, OUTPUT, "commanded rigid accelerations u_r "
                                    "[m/s^2, rad/s^2], Eqs. (29)/(46)")
        self.F_ahead = self.real_vector("F_ahead", N_RIGID, OUTPUT, "the command F will carry "
                                        "command_lead samples from now [N, N m] (F when 0)")
        self.u_r_ahead = self.real_vector("u_r_ahead", N_RIGID, OUTPUT, "the u_r of F_ahead "
                                          "[m/s^2, rad/s^2] (u_r when command_lead = 0)")
        self.e = self.real_vector("e", 3, OUTPUT, "tracking error y_t - y_e [m, m, rad]")
        self.ed = self.real_vector("ed", 3, OUTPUT, "tracking error rate [m/s, m/s, rad/s]")
        self.V = self.real_scalar("V", OUTPUT, "Lyapunov function z^T z / 2 = sum of V_i [m^2/s^2, rad^2/s^2]")
        self.V_i = self.real_vector("V_i", 3, OUTPUT, "decoupled Lyapunov functions z_i^2 / 2, Eq. (36a)")
        self.law = None

    def initialise(self):
        robot = self.robot()
        settings = TrackerSettings(
            algorithm=self.algorithm, case=self.case,
            delta_i=tuple(self.delta_i), dtheta=tuple(float(d[0]) for d in self.dtheta),
            flexible_kinematics=self.flexible_kinematics, tip_acceleration=self.tip_acceleration,
            **{name: float(view[0]) for name, view in self.scalars.items()})
        self.tip_filter = FirstOrderLowPass(float(self.tip_acceleration_tau[0]))
        schedule = CommandSchedule(self.delay_compensation, self.command_lead, self.command_period)
        self.law = ScheduledLaw(TrackingLaw(robot, settings), schedule)

    def step(self, current_time, step_size):
        # the input views, not copies: the law reads them during this call and keeps none
        m = Measurement(self.yt, self.ytd, self.ytdd, self.q, self.qd, self.u_tip, self.u_tip_d,
                        self.tip_filter(self.u_tip_dd, step_size))
        command, ahead = self.law.step(current_time, step_size, m)
        values = np.concatenate((command.F, command.u_r, ahead.F, ahead.u_r, ahead.e, ahead.ed,
                                 [ahead.V], ahead.V_i))
        if not np.isfinite(values).all():
            raise ArithmeticError(f"non-finite command at t = {current_time:.9g} s "
                                  f"(F = {ahead.F.tolist()}, inputs finite: "
                                  f"{all(np.all(np.isfinite(x)) for x in vars(m).values())})")
        self.F[:], self.u_r[:], self.F_ahead[:], self.u_r_ahead[:] = (
            command.F, command.u_r, ahead.F, ahead.u_r)
        self.e[:], self.ed[:], self.V[0], self.V_i[:] = ahead.e, ahead.ed, ahead.V, ahead.V_i
