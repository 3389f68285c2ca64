"""The partition of Eq. (20) into the design models of Eqs. (21)-(22) (Appendix B), computed
from the full model of `fsr.robot` so that it agrees with the plant by construction.

Dropping terms of second order in the elastic coordinates (xi, xi', xi'') from Eq. (20):

  rigid rows    M_r qdd_r + C_r qd_r + d_e = Q_r,
                d_e = M_re xi'' + C_re xi' + (K_M^e + K_C^e) xi                (Eq. B3/61)
  elastic rows  M_e xi'' + C_e xi' + K_e xi + d_r = Q_e,
                K_e = K + K_M + K_C,  d_r = M_re^T qdd_r + C_er qd_r          (Eq. B12/B16)

with everything evaluated at xi = xi' = 0. The linear parts are extracted exactly by
polarisation: M(q) is a polynomial of degree 2 in xi and h(q, qd) of degree 2 in xi and in
qd, so for any such polynomial f, (f(+v) - f(-v)) / 2 is its part linear in v, to rounding.

  C_re, C_e  = d h / d xi'  (linear part in xi' at qd = [qd_r, 0])
  K_C^e, K_C = d h / d xi   (at qd = [qd_r, 0])
  K_M^e, K_M = (d M[:, :6] / d xi) qdd_r
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .robot import N_ELASTIC, N_Q, N_RIGID, Robot, lapack

_R = slice(0, N_RIGID)
_E = slice(N_RIGID, N_Q)


@dataclass(frozen=True)
class Partition:
    """Blocks of Eqs. (21)-(22) at one rigid state. Shapes: r = 6, e = 10.

    M_r (r, r) [kg..kg m^2], Cqd_r = C_r qd_r (r,) [N, N m], M_re (r, e), M_e (e, e),
    C_re (r, e), C_e (e, e) [kg/s..], Cqd_er = C_er qd_r (e,), K (e, e), K_M (e, e),
    K_C (e, e), K_Me (r, e), K_Ce (r, e) [N/m..], qdd_r (r,) the rigid acceleration used
    for K_M and K_M^e.
    """

    M_r: np.ndarray
    Cqd_r: np.ndarray
    M_re: np.ndarray
    M_e: np.ndarray
    C_re: np.ndarray
    C_e: np.ndarray
    Cqd_er: np.ndarray
    K: np.ndarray
    K_M: np.ndarray
    K_C: np.ndarray
    K_Me: np.ndarray
    K_Ce: np.ndarray
    qdd_r: np.ndarray

    @property
    def K_e(self) -> np.ndarray:
        """K_e = K + K_M + K_C, Eq. (B12). (e, e)."""
        return self.K + self.K_M + self.K_C

    def d_r(self, qdd_r: np.ndarray | None = None) -> np.ndarray:
        """d_r = M_re^T qdd_r + C_er qd_r, Eq. (58)/(B16); Eq. (59) passes u_r for qdd_r. (e,)."""
        acc = self.qdd_r if qdd_r is None else qdd_r
        return self.M_re.T @ acc + self.Cqd_er

    def d_e(self, xi, xi_d, xi_dd) -> np.ndarray:
        """d_e = M_re xi'' + C_re xi' + (K_M^e + K_C^e) xi, Eq. (61)/(B3). (r,)."""
        return self.M_re @ xi_dd + self.C_re @ xi_d + (self.K_Me + self.K_Ce) @ xi

    def _coupling(self) -> np.ndarray:
        """M_re^T M_r^-1 (e, r), the factor of every correction in Eq. (63): LAPACK dgesv
        directly (numpy's solve calls it too, at three times the cost on these sizes)."""
        _, _, solved, info = lapack("dgesv")(self.M_r, self.M_re)
        if info != 0:
            raise np.linalg.LinAlgError(f"the rigid mass matrix M_r is singular (dgesv info {info})")
        return solved.T  # M_r is symmetric

    def modified_mass(self) -> np.ndarray:
        """M_e* = M_e - M_re^T M_r^-1 M_re, Eq. (63a), alone (design model Eq. 64). (e, e)."""
        return self.M_e - self._coupling() @ self.M_re

    def modified(self):
        """(M_e*, C_e*, K_e*) of Eq. (63): the elastic model once Eq. (59) compensates d_r
        and the rigid loop follows Eq. (35). Each (e, e)."""
        coupling = self._coupling()
        return (self.M_e - coupling @ self.M_re,
                self.C_e - coupling @ self.C_re,
                self.K_e - coupling @ (self.K_Me + self.K_Ce))


def partition(robot: Robot, q_r, qd_r, qdd_r=None) -> Partition:
    """Blocks of Eqs. (21)-(22) at q_r (6,) [m, rad], qd_r (6,), qdd_r (6,) (zero if None)."""
    q_r, qd_r = np.asarray(q_r, float), np.asarray(qd_r, float)
    qdd_r = np.zeros(N_RIGID) if qdd_r is None else np.asarray(qdd_r, float)
    q0 = np.concatenate([q_r, np.zeros(N_ELASTIC)])
    qd0 = np.concatenate([qd_r, np.zeros(N_ELASTIC)])
    unit = np.zeros((N_ELASTIC, N_Q))
    unit[:, _E] = np.eye(N_ELASTIC)
    # configurations: q0, q0 + e_j, q0 - e_j (j elastic); the same q0 with qd0 +- e_j
    q_batch = np.concatenate([q0[None], q0 + unit, q0 - unit, np.repeat(q0[None], 2 * N_ELASTIC, 0)])
    qd_batch = np.concatenate([qd0[None], np.repeat(qd0[None], 2 * N_ELASTIC, 0), qd0 + unit, qd0 - unit])
    M = robot.mass_matrix(q_batch[: 1 + 2 * N_ELASTIC])
    h = robot.velocity_term(q_batch, qd_batch)
    n = N_ELASTIC
    dM = 0.5 * (M[1:1 + n] - M[1 + n:1 + 2 * n])          # (j, 16, 16): d M / d xi_j
    dh_dxi = 0.5 * (h[1:1 + n] - h[1 + n:1 + 2 * n]).T      # (16, j)
    dh_dxid = 0.5 * (h[1 + 2 * n:1 + 3 * n] - h[1 + 3 * n:]).T
    dM_qdd = (dM[:, :, _R] @ qdd_r).T                        # (16, j)
    return Partition(
        M_r=M[0, _R, _R], Cqd_r=h[0, _R], M_re=M[0, _R, _E], M_e=M[0, _E, _E],
        C_re=dh_dxid[_R], C_e=dh_dxid[_E], Cqd_er=h[0, _E],
        K=robot.K[_E, _E], K_M=dM_qdd[_E], K_C=dh_dxi[_E],
        K_Me=dM_qdd[_R], K_Ce=dh_dxi[_R], qdd_r=qdd_r)
