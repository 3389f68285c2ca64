"""The target's motion as measured on line (Sec. VII): y_t = [x_t, y_t, th_t] and its rates.

Three trajectories, each a pure function of time t [s] that returns (y_t, y_t', y_t''),
each (3,) in [m, m, rad], [m/s, m/s, rad/s], [m/s^2, m/s^2, rad/s^2]:

* `Eq66Trajectory` -- Eq. (66): x_t = 10 sin(pi t / 10), y_t = 10 + 10 sin(pi t / 10),
  th_t = 3 pi t / 20 (the paper's example; it is defined for all t, not only [0, 5 s]);
* `ConstantPose` -- a target at rest at pose y0;
* `PiecewiseAcceleration` -- segments of constant acceleration: starting from pose y0 and rate
  yd0 at t = 0, segment j (j = 1..n) lasts durations[j] seconds with the constant acceleration
  accelerations[j] (3,); after the last segment the target coasts at the rate it has reached
  (zero acceleration). Before t = 0 it coasts back along y0 + yd0 t.

`measure` adds the optional measurement noise: zero-mean Gaussian noise of standard deviation
noise_std [m, m, rad] on the pose only (rates and accelerations exact). The noise is a pure
function of (seed, t): the same seed and the same sample times give the same measurements in
every run, and measuring twice at the same t gives the same value.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


class TargetParameterError(ValueError):
    """A trajectory or noise parameter is not usable."""


def _finite(name: str, values) -> np.ndarray:
    array = np.array(values, dtype=float)
    if not np.all(np.isfinite(array)):
        raise TargetParameterError(f"{name} = {array.tolist()}: must be finite numbers")
    return array


@dataclass(frozen=True)
class Eq66Trajectory:
    """Eq. (66). No parameters."""

    def __call__(self, t: float):
        w = math.pi / 10.0
        s, c = math.sin(w * t), math.cos(w * t)
        yt = np.array([10.0 * s, 10.0 + 10.0 * s, 3.0 * math.pi / 20.0 * t])
        ytd = np.array([10.0 * w * c, 10.0 * w * c, 3.0 * math.pi / 20.0])
        ytdd = np.array([-10.0 * w * w * s, -10.0 * w * w * s, 0.0])
        return yt, ytd, ytdd


@dataclass(frozen=True)
class ConstantPose:
    """A target at rest at pose y0 (3,) [m, m, rad]."""

    y0: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "y0", _finite("pose y0", self.y0).reshape(3))

    def __call__(self, t: float):
        return self.y0.copy(), np.zeros(3), np.zeros(3)


@dataclass(frozen=True)
class PiecewiseAcceleration:
    """Constant-acceleration segments. y0, yd0 (3,) [m, m, rad], [m/s, m/s, rad/s] at t = 0;
    durations (n,) [s], each > 0; accelerations (n, 3) [m/s^2, m/s^2, rad/s^2]."""

    y0: np.ndarray
    yd0: np.ndarray
    durations: np.ndarray
    accelerations: np.ndarray

    def __post_init__(self):
        durations = _finite("segment durations", self.durations).reshape(-1)
        accelerations = _finite("segment accelerations", self.accelerations).reshape(-1, 3)
        if durations.size == 0:
            raise TargetParameterError("a piecewise profile needs at least one segment")
        if np.any(durations <= 0.0):
            raise TargetParameterError(f"segment durations {durations.tolist()}: must be > 0 s")
        if accelerations.shape[0] != durations.size:
            raise TargetParameterError(
                f"{durations.size} durations but {accelerations.shape[0]} accelerations")
        y0 = _finite("initial pose y0", self.y0).reshape(3)
        yd0 = _finite("initial rate yd0", self.yd0).reshape(3)
        # pose and rate at the start of every segment, and after the last one
        starts = np.concatenate([[0.0], np.cumsum(durations)])
        poses, rates = [y0], [yd0]
        for duration, acceleration in zip(durations, accelerations):
            poses.append(poses[-1] + rates[-1] * duration + 0.5 * acceleration * duration ** 2)
            rates.append(rates[-1] + acceleration * duration)
        for name, value in (("y0", y0), ("yd0", yd0), ("durations", durations),
                            ("accelerations", accelerations)):
            object.__setattr__(self, name, value)
        object.__setattr__(self, "_starts", starts)
        object.__setattr__(self, "_poses", np.array(poses))
        object.__setattr__(self, "_rates", np.array(rates))
        object.__setattr__(self, "_accel", np.vstack([accelerations, np.zeros((1, 3))]))

    def __call__(self, t: float):
        # segment j covers [starts[j], starts[j+1]); index n is the coast after the last
        j = int(np.searchsorted(self._starts, t, side="right")) - 1
        j = min(max(j, 0), self.durations.size)
        tau = t - self._starts[j]
        a = self._accel[j] if t >= 0.0 else np.zeros(3)
        yt = self._poses[j] + self._rates[j] * tau + 0.5 * a * tau ** 2
        return yt, self._rates[j] + a * tau, a.copy()


def measure(trajectory, t: float, noise_std: float = 0.0, seed: int = 0):
    """(y_t, y_t', y_t'') at time t [s], the pose with measurement noise of standard deviation
    noise_std [m, m, rad] drawn from a generator keyed by (seed, t in whole nanoseconds):
    repeatable, and the same for the times t0 + k T and t_k-1 + T that differ by rounding."""
    yt, ytd, ytdd = trajectory(t)
    if noise_std > 0.0:
        key = round(t * 1e9) % (1 << 64)
        yt = yt + noise_std * np.random.default_rng([seed, key]).standard_normal(3)
    return yt, ytd, ytdd


def check_noise(noise_std: float, seed: int) -> None:
    """Raise TargetParameterError unless noise_std >= 0 is finite and seed >= 0."""
    if not (math.isfinite(noise_std) and noise_std >= 0.0):
        raise TargetParameterError(f"noise_std = {noise_std!r}: must be a finite number >= 0")
    if seed < 0:
        raise TargetParameterError(f"seed = {seed}: must be >= 0")
