"""Signal conditioning of measurements inside the sampled controllers."""
from __future__ import annotations

import math

import numpy as np


class FirstOrderLowPass:
    """Discrete first-order low-pass of a sampled signal: y_k = a y_(k-1) + (1 - a) x_k with
    a = exp(-T / tau), the exact zero-order-hold discretisation of tau y' + y = x, started from
    rest (y_(-1) = 0, so y_0 = (1 - a) x_0); tau = 0 passes the signal through.

    In the tracker it breaks the tip-acceleration loop of `fsr.analysis`: that loop maps
    qddot_u(k-1) to qddot_u(k) through a gain L with rho(L) > 1 and no dynamics; filtered, the
    loop's eigenvalues become a + (1 - a) lambda(L), inside the unit circle for a large enough.
    Starting from rest matters there: the first measured tip acceleration (about 1e4 m/s^2,
    from xi(0) = 0.01 on every function) fed in whole drives the loop out of its linear range
    before the filter can act (docs/findings.md gives the runs).
    """

    def __init__(self, tau: float):
        if not (math.isfinite(tau) and tau >= 0.0):
            raise ValueError(f"filter time constant {tau!r}: must be a finite number >= 0 [s]")
        self.tau = tau
        self.state: np.ndarray | None = None

    def __call__(self, x: np.ndarray, T: float) -> np.ndarray:
        """The filtered value for the sample x (n,) taken T [s] after the previous one."""
        if self.tau == 0.0:
            self.state = np.array(x, dtype=float)
        else:
            if self.state is None:
                self.state = np.zeros_like(np.asarray(x, dtype=float))
            a = math.exp(-T / self.tau)
            self.state = a * self.state + (1.0 - a) * np.asarray(x, dtype=float)
        return self.state.copy()
