"""Explicit Runge-Kutta pairs as Butcher tableaus, and the one the plant integrates with.

DP8 is the pair of Dormand and Prince of order 8 with embedded results of orders 5 and 3
(DOP853; Hairer, Norsett and Wanner, Solving Ordinary Differential Equations I, 2nd ed.,
Sec. II.10): twelve stages. Its coefficients are scipy's (`scipy.integrate._ivp.
dop853_coefficients`, the published tableau), not retyped; the tests check its order
conditions. The plant's numpy model (fsr.plant) and its compiled kernel (fsr.native) both
take the scheme from here.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate._ivp import dop853_coefficients as _dop853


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


#: the Dormand-Prince 8(5,3) tableau, its twelve stages (the thirteenth weight of its
#: error estimates, on f(x_new), is zero)
DP8 = ButcherTableau(a=_frozen(_dop853.A[:_dop853.N_STAGES, :_dop853.N_STAGES]), b=_frozen(_dop853.B),
                     e5=_frozen(_dop853.E5[:_dop853.N_STAGES]), e3=_frozen(_dop853.E3[:_dop853.N_STAGES]))
