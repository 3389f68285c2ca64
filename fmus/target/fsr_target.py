"""The target FMU: the target's motion as measured on line, by `fsr.target`.

A source that is true to its time, like the plant: its outputs at a communication point are
the target's values there. After exitInitializationMode they are yt(t0), ytd(t0), ytdd(t0);
after doStep(t_k, T), the values at t_k + T (the time the master gives plus the step: never
accumulated by the FMU), so a reader that samples at t_k sees yt(t_k).

Trajectory (parameter kind):
  0  Eq. (66) (default);
  1  constant pose y0[1..3];
  2  piecewise constant acceleration: from pose y0 and rate yd0 at t = 0, segment j = 1..n_segments
     lasts duration[j] s with accelerations accel_x[j], accel_y[j], accel_th[j]; after the last
     segment the target coasts at the rate it has reached. At most 8 segments.
Measurement noise: Gaussian, standard deviation noise_std on the pose (x, y [m], theta [rad]),
a pure function of (seed, t): runs with the same seed repeat exactly. `yt` is the measured pose
the controllers read; `yt_true` the pose itself, without the noise, against which docking is
judged (a quantity of the simulation, not a sensor: no controller should read it).
"""
import numpy as np
from pythonfmu import Fmi2Causality

from fsr.fmi_support import ArraySlave
from fsr.target import (ConstantPose, Eq66Trajectory, PiecewiseAcceleration, TargetParameterError,
                        check_noise, measure)

PARAMETER = Fmi2Causality.parameter
OUTPUT = Fmi2Causality.output
MAX_SEGMENTS = 8


class Target(ArraySlave):
    """Target motion: Eq. (66), a constant pose or a piecewise constant-acceleration profile."""

    FEEDTHROUGH = False
    description = "Target motion measured on line (Eq. 66, constant pose, piecewise profile)"
    author = "fsr-cosim"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.integer_parameter("kind", 0, "trajectory: 0 Eq. (66), 1 constant pose y0, "
                               "2 piecewise constant acceleration")
        self.y0 = self.real_vector("y0", 3, PARAMETER, "pose x, y [m], theta [rad] (kind 1), "
                                   "initial pose at t = 0 (kind 2)", start=[0.0, 10.0, 0.0])
        self.yd0 = self.real_vector("yd0", 3, PARAMETER, "rate at t = 0 [m/s, m/s, rad/s] (kind 2)")
        self.integer_parameter("n_segments", 1, f"number of segments (kind 2), 1..{MAX_SEGMENTS}")
        self.duration = self.real_vector("duration", MAX_SEGMENTS, PARAMETER,
                                         "segment durations [s] (kind 2)", start=1.0)
        self.accel = [self.real_vector(f"accel_{axis}", MAX_SEGMENTS, PARAMETER,
                                       f"segment accelerations of {axis} [{unit}] (kind 2)")
                      for axis, unit in (("x", "m/s^2"), ("y", "m/s^2"), ("th", "rad/s^2"))]
        self.noise_std = self.real_scalar("noise_std", PARAMETER, "standard deviation of the pose "
                                          "measurement noise [m, m, rad] (0: none)")
        self.integer_parameter("seed", 0, "seed of the measurement noise (>= 0)")
        self.yt = self.real_vector("yt", 3, OUTPUT, "target pose x_t, y_t [m], theta_t [rad]")
        self.ytd = self.real_vector("ytd", 3, OUTPUT, "target rate [m/s, m/s, rad/s]")
        self.ytdd = self.real_vector("ytdd", 3, OUTPUT, "target acceleration [m/s^2, m/s^2, rad/s^2]")
        self.yt_true = self.real_vector("yt_true", 3, OUTPUT, "true target pose x_t, y_t [m], theta_t [rad], "
                                        "without the measurement noise (for judging docking)")
        self.start_time = 0.0
        self.trajectory = None

    def setup_experiment(self, start_time, stop_time, tolerance):
        self.start_time = float(start_time)

    def initialise(self):
        self.trajectory = self._trajectory()
        check_noise(float(self.noise_std[0]), self.seed)
        self._publish(self.start_time)

    def _trajectory(self):
        if self.kind == 0:
            return Eq66Trajectory()
        if self.kind == 1:
            return ConstantPose(self.y0.copy())
        if self.kind == 2:
            if not 1 <= self.n_segments <= MAX_SEGMENTS:
                raise TargetParameterError(
                    f"n_segments = {self.n_segments}: must be 1..{MAX_SEGMENTS}")
            n = self.n_segments
            return PiecewiseAcceleration(self.y0.copy(), self.yd0.copy(), self.duration[:n].copy(),
                                         np.stack([a[:n] for a in self.accel], axis=-1))
        raise TargetParameterError(f"kind = {self.kind}: must be 0 (Eq. 66), 1 (constant pose) "
                                   "or 2 (piecewise constant acceleration)")

    def _publish(self, t):
        self.yt[:], self.ytd[:], self.ytdd[:] = measure(self.trajectory, t, float(self.noise_std[0]),
                                                        self.seed)
        self.yt_true[:] = self.trajectory(t)[0]

    def step(self, current_time, step_size):
        self._publish(current_time + step_size)
