"""The vibration-control FMU: time-varying discrete LQR with disturbance
compensation, Secs. V-VI. The math is in fsr.vibration; this class declares the variables
and calls it once per sample. Sampled: doStep(t_k, T) reads the inputs set at t_k and holds
its outputs over [t_k, t_k+1) (outputs depend on every input: FEEDTHROUGH).

The output `rho` (the closed loop's spectral radius, a diagnostic: an eigenvalue solve of
about 30 us, as much as the rest of a sample in the compiled kernel) is computed when a
getReal asks for it, at most once per step; a master that does not read it does not pay for
it. The controller reads the inputs and writes tau, Q_er, Q_ee where the FMU keeps them
(VibrationController.bind): no copies per step.

The joint torques of the tracker are the inputs `M2` and `M3` [N m] (F[5], F[6] of the
tracker): they load the elastic coordinates with -Phi_i'(L_i) M_{i+1}, which tau accounts for.
"""

from pythonfmu import Fmi2Causality

from fsr.fmi_support import ArraySlave
from fsr.vibration import (COMPENSATIONS, DESIGN_MODELS, MAX_DELAY, STATE_SOURCES, LqrSettings,
                           VibrationController)

_IN, _OUT, _PAR = Fmi2Causality.input, Fmi2Causality.output, Fmi2Causality.parameter


def _choices(table: dict) -> str:
    return ", ".join(f"{key} {text}" for key, text in table.items())


class Lqr(ArraySlave):
    FEEDTHROUGH = True

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        # the inputs w1 .. M3 and the outputs tau, Q_er, Q_ee are declared in the order of
        # fsr.native.lqr.INPUTS and OUTPUTS: the controller reads and writes them in place
        self._inputs_vr = len(self.vars)
        self.w1 = self.real_vector("w1", 5, _IN, "sensor readings u_1(x_1j), j = 1..5 (m)")
        self.w2 = self.real_vector("w2", 5, _IN, "sensor readings u_2(x_2j), j = 1..5 (m)")
        self.w1d = self.real_vector("w1d", 5, _IN, "rates of the readings w1 (m/s)")
        self.w2d = self.real_vector("w2d", 5, _IN, "rates of the readings w2 (m/s)")
        self.q = self.real_vector("q", 16, _IN, "generalized coordinates of the plant "
                                  "(m, rad, 1): rigid state always, xi when state_source = 1")
        self.qd = self.real_vector("qd", 16, _IN, "their rates (m/s, rad/s, 1/s)")
        self.qdd = self.real_vector("qdd", 6, _IN, "measured rigid accelerations of the last "
                                    "step, qdd_r(k-1) of Eq. (50) (m/s^2, rad/s^2)")
        self.u_r = self.real_vector("u_r", 6, _IN, "tracker's rigid acceleration command "
                                    "u_r(k), Eq. (59) (m/s^2, rad/s^2)")
        self.M2 = self.real_scalar("M2", _IN, "tracker's joint torque M2 at joint 2 (N m)")
        self.M3 = self.real_scalar("M3", _IN, "tracker's joint torque M3 at joint 3 (N m)")
        self._outputs_vr = len(self.vars)
        self.tau = self.real_vector("tau", 10, _OUT, "actuator moments tau1(5), tau2(5) at "
                                    "x_ij = j L_i / 5, held over the step (N m)")
        self.Q_er = self.real_vector("Q_er", 10, _OUT, "disturbance compensation Q_er, "
                                     "Eqs. (50)/(59) (N, N m; generalized elastic forces)")
        self.Q_ee = self.real_vector("Q_ee", 10, _OUT, "LQR force Q_ee = -Kgain x, Eq. (56) "
                                     "(generalized elastic forces)")
        self._rho_vr = len(self.vars)  # the value reference real_scalar gives rho
        self.rho = self.real_scalar("rho", _OUT, "spectral radius of Ahat - Bhat Kgain of the "
                                    "gain in use (1); 0 when disabled")
        self._rho_due = False  # rho of the last step not yet computed (see get_real)
        self.fmi_real_read_hooks.add(self._rho_vr)
        self.riccati_residual = self.real_scalar(
            "riccati_residual", _OUT, "relative residual ||Res||_F/||Khat||_F of Eq. (57) "
            "for the gain in use (1); 0 when disabled")
        self.F_r = self.real_vector("F_r", 6, _IN, "tracker's rigid commands Fx, Fy [N], M0..M3 "
                                    "[N m], read by compensation = 3 only")
        self.integer_parameter("enabled", 1, "1 vibration control on, 0 zero moments")
        self.integer_parameter("compensation", 2, _choices(COMPENSATIONS))
        self.integer_parameter("design_model", 1, _choices(DESIGN_MODELS))
        self.integer_parameter("state_source", 0, _choices(STATE_SOURCES))
        self.integer_parameter("delay_samples", 0, "D: the host applies the moments D samples "
                               f"after they are computed (computation delay, 0..{MAX_DELAY} "
                               "samples); the gain is the delay-augmented one, on the numpy path "
                               "(0: the paper's LQR)")
        defaults = LqrSettings()
        self.weights = {}
        for name, text in (("q_weight_xi1", "xi1"), ("q_weight_xi2", "xi2"),
                           ("q_weight_xi1d", "xi1 rates"), ("q_weight_xi2d", "xi2 rates")):
            self.weights[name] = self.real_scalar(
                name, _PAR, f"Q weight on {text}, Eq. (72) (1)", start=getattr(defaults, name))
        self.weights["r_weight"] = self.real_scalar(
            "r_weight", _PAR, "R = r_weight I, Eq. (72) (1)", start=defaults.r_weight)
        self.weights["gain_update_period"] = self.real_scalar(
            "gain_update_period", _PAR, "time between gain updates, 0 = every sample (s)",
            start=defaults.gain_update_period)
        self.robot_parameters("design-model robot parameter")
        self.controller: VibrationController | None = None

    def settings(self) -> LqrSettings:
        return LqrSettings(
            enabled=self.enabled, compensation=self.compensation,
            design_model=self.design_model, state_source=self.state_source,
            delay_samples=self.delay_samples,
            **{name: float(view[0]) for name, view in self.weights.items()})

    def initialise(self):
        robot = self.robot()
        self.controller = VibrationController(robot, self.settings())
        inputs, outputs = self._inputs_vr, self._outputs_vr  # views of ArraySlave's buffer
        self.controller.bind(self._buffer[inputs:inputs + 66], self._buffer[outputs:outputs + 30],
                             self.F_r)

    def step(self, current_time, step_size):
        self.controller.step_bound(current_time, step_size)  # tau, Q_er, Q_ee in place
        solution = self.controller.solution
        self.riccati_residual[0] = 0.0 if solution is None else solution.residual
        self._rho_due = True

    def get_real(self, vrs):
        if self._rho_due and self._rho_vr in vrs:
            solution = self.controller.solution
            self.rho[0] = 0.0 if solution is None else solution.rho
            self._rho_due = False
        return super().get_real(vrs)
