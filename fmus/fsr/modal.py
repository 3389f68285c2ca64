"""Admissible functions of the flexible arms, Eq. (12), and their integrals.

phi_k(x) = cosh(l x/L) - cos(l x/L) - s (sinh(l x/L) - sin(l x/L)), five per arm, used
unnormalised (Eq. 12). Near x = L the hyperbolic terms nearly cancel (1 - s is as
small as 8e-4), so they are evaluated as

    cosh z - s sinh z = ((1 - s) e^z + (1 + s) e^-z) / 2,
    sinh z - s cosh z = ((1 - s) e^z - (1 + s) e^-z) / 2,

with 1 - s formed by an exact floating-point subtraction (Sterbenz: s lies in [0.5, 2]).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: (lambda_k, sigma_k) of Eq. (12), k = 1..5; odd k clamped-free, even k clamped-clamped.
MODE_TABLE = np.array([
    (1.8751040687119611, 0.7340955137589127),
    (4.730040744862704, 0.982502214576238),
    (4.694091132974175, 1.0184673187592193),
    (7.853204624095838, 1.000777311907269),
    (7.854757438237613, 0.9992244965174284),
])
N_MODES = len(MODE_TABLE)
N_STATIONS = 5
QUADRATURE_POINTS = 48  # Gauss-Legendre; the integrals converge to rounding well before


def _hyperbolic_parts(z: np.ndarray, s: np.ndarray):
    """(cosh z - s sinh z, sinh z - s cosh z) without cancellation. z, s broadcast."""
    grow = (1.0 - s) * np.exp(z)
    decay = (1.0 + s) * np.exp(-z)
    return 0.5 * (grow + decay), 0.5 * (grow - decay)


def mode_shapes(x, length: float, derivative: int = 0) -> np.ndarray:
    """Phi(x) or its derivative, Eq. (12). x: (...,) [m] -> (..., 5) [1, 1/m, 1/m^2]."""
    lam, sig = MODE_TABLE[:, 0], MODE_TABLE[:, 1]
    z = np.asarray(x, dtype=float)[..., None] * lam / length
    even, odd = _hyperbolic_parts(z, sig)  # cosh - s sinh, sinh - s cosh
    cos_z, sin_z = np.cos(z), np.sin(z)
    scale = (lam / length) ** derivative
    if derivative == 0:
        return even - cos_z + sig * sin_z
    if derivative == 1:
        return scale * (odd + sin_z + sig * cos_z)
    if derivative == 2:
        return scale * (even + cos_z - sig * sin_z)
    raise ValueError(f"derivative must be 0, 1 or 2, not {derivative}")


@dataclass(frozen=True)
class ArmIntegrals:
    """Everything the model needs of one uniform Euler-Bernoulli arm (mass m, length L, EI).

    rho = m / L. Attributes (shapes for n = 5 functions):
      m [kg], L [m], S = m L / 2 [kg m], I = m L^2 / 3 [kg m^2] (about the root),
      Phibar = rho int Phi dx (n,) [kg], Phitilde = rho int x Phi dx (n,) [kg m],
      Lam = rho int Phi Phi^T dx (n, n) [kg], Kbar = EI int Phi'' Phi''^T dx (n, n) [N/m],
      Phi_L = Phi(L) (n,) [1], dPhi_L = Phi'(L) (n,) [1/m],
      Phi_st (m_s, n): row j = Phi(x_j)^T at the stations x_j = j L / 5 [1] (Eq. 11 sensors),
      ddPhi_st (m_s, n): row j = Phi''(x_j)^T [1/m^2] (G_i of Eq. A8 is its transpose).
    """

    m: float
    L: float
    EI: float
    S: float
    I: float
    Phibar: np.ndarray
    Phitilde: np.ndarray
    Lam: np.ndarray
    Kbar: np.ndarray
    Phi_L: np.ndarray
    dPhi_L: np.ndarray
    Phi_st: np.ndarray
    ddPhi_st: np.ndarray

    @classmethod
    def of(cls, m: float, L: float, EI: float, points: int = QUADRATURE_POINTS) -> "ArmIntegrals":
        nodes, weights = np.polynomial.legendre.leggauss(points)
        x = 0.5 * L * (nodes + 1.0)
        w = 0.5 * L * weights
        rho = m / L
        phi = mode_shapes(x, L)
        curvature = mode_shapes(x, L, 2)
        stations = L * np.arange(1, N_STATIONS + 1) / N_STATIONS
        return cls(
            m=m, L=L, EI=EI, S=m * L / 2.0, I=m * L * L / 3.0,
            Phibar=rho * w @ phi,
            Phitilde=rho * (w * x) @ phi,
            Lam=rho * (phi.T * w) @ phi,
            Kbar=EI * (curvature.T * w) @ curvature,
            Phi_L=mode_shapes(L, L),
            dPhi_L=mode_shapes(L, L, 1),
            Phi_st=mode_shapes(stations, L),
            ddPhi_st=mode_shapes(stations, L, 2),
        )
