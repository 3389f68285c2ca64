"""Explicit Runge-Kutta pairs as Butcher tableaus, and the one the plant integrates with.

DP8 is the pair of Dormand and Prince of order 8 with embedded results of orders 5 and 3
(DOP853; Hairer, Norsett and Wanner, Solving Ordinary Differential Equations I, 2nd ed.,
Sec. II.10): twelve stages. Its coefficients are scipy's (`scipy.integrate._ivp.
dop853_coefficients`, the published tableau), not retyped; the tests check its order
conditions. `master build` saves them beside this file (`save_tableau`), so that an FMU reads
them with numpy alone; from the sources they come from scipy. The plant's numpy model
(fsr.plant) and its compiled kernel (fsr.native) both take the scheme from here.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: DP8's coefficients as `master build` saves them in the FMUs' copy of this package
SAVED = Path(__file__).resolve().parent / "dop853.npz"


@dataclass(frozen=True)
class ButcherTableau:
    """An explicit Runge-Kutta pair with s stages: stage i is evaluated at
    x + h sum_j a[i, j] k_j (a (s, s), strictly lower triangular), the step is
    x + h b . k (b (s,)), and h e5 . k, h e3 . k (e5, e3 (s,)) are its differences to the
    embedded fifth- and third-order results."""

    a: np.ndarray
    b: np.ndarray
    e5: np.ndarray
    e3: np.ndarray

    @property
    def stages(self) -> int:
        return len(self.b)


def _frozen(values) -> np.ndarray:
    """A read-only float copy of values."""
    array = np.array(values, dtype=float)
    array.setflags(write=False)
    return array


def _dop853() -> dict[str, np.ndarray]:
    """The twelve stages of scipy's DOP853 tableau (the thirteenth weight of its error
    estimates, on f(x_new), is zero): saved, or from scipy."""
    if SAVED.is_file():
        with np.load(SAVED) as saved:
            return dict(saved)
    from scipy.integrate._ivp import dop853_coefficients as published
    n = published.N_STAGES
    return {"a": published.A[:n, :n], "b": published.B, "e5": published.E5[:n], "e3": published.E3[:n]}


def save_tableau() -> None:
    """Save DP8's coefficients as SAVED (the build, in the FMUs' copy of this package)."""
    np.savez(SAVED, **_dop853())


#: the Dormand-Prince 8(5,3) tableau
DP8 = ButcherTableau(**{name: _frozen(values) for name, values in _dop853().items()})
