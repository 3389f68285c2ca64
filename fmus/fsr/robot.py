"""The planar flexible space robot (conventions: README, "The model"): kinematics, Eq. (13) mass matrix,
velocity term, stiffness, input matrix, energy and momenta, derived from the kinetic energy.

Coordinates q (16) = [x0, y0, th0, th1, th2, th3, xi1(5), xi2(5)], angles absolute.
With e(a) = [cos a, sin a] and n(a) = [-sin a, cos a]:

    O1 = R + L0 n0,  arm i point:  P_i(x) = O_i + x e_i + u_i(x) n_i,  u_i = Phi_i^T xi_i,
    O2 = O1 + L1 e1 + u_1(L1) n1,  O3 = O2 + L2 e2 + u_2(L2) n2,  end effector O3 + s e3.

Joint velocities. With the joint columns t_0 = -L0 e0, t_i = L_i n_i - u_i e_i (i = 1, 2),
u_i = u_i(L_i) and the tip rates ud_i = Phi_i(L_i)^T xi_i',

    V_O1 = R' + th0' t_0,   V_O(i+1) = V_Oi + th_i' t_i + ud_i n_i.                      (R1)

Kinetic energy of arm i, with a = e_i . V_Oi, b = n_i . V_Oi and the modal integrals of
`fsr.modal` (S, I, Phibar, Phitilde, Lam; pb_i = Phibar_i^T xi_i, pbd_i = Phibar_i^T xi_i'):

    2 T_i = m (a^2 + b^2) - 2 a th_i' pb_i + th_i'^2 (I + xi^T Lam xi)
            + 2 S b th_i' + 2 b pbd_i + 2 th_i' Phitilde^T xi' + xi'^T Lam xi'.           (R2)

Mass matrix, Eq. (13). Let mu_1 = m1 + m2 + m3, mu_2 = m2 + m3, mu_3 = m3 (the mass outboard
of joint i), the tip vectors Pt_i = mu_(i+1) Phi_i(L_i) + Phibar_i (Eq. A5) and the first
moments of everything outboard of joint i, in the frame of body i,

    T_0 = mu_1 t_0,  T_i = mu_(i+1) t_i + S_i n_i - pb_i e_i (i = 1, 2),  T_3 = S_3 n_3.  (R3)

Summing (R2) over the bodies with (R1), M = M_0 + M_1(q), where M_0 holds every constant
entry (m0 + mu_1, I0 + mu_1 L0^2, I_i + mu_(i+1) L_i^2, I3, Lam_i + mu_(i+1) Phi_L Phi_L^T,
M[th_i, xi_i] = mu_(i+1) L_i Phi_i(L_i) + Phitilde_i) and, for j < i, R = (x0, y0),

    M[R, th_i] = T_i,   M[th_j, th_i] = t_j . T_i,   M[th_i, th_i] += mu_(i+1) u_i^2 + xi_i^T Lam_i xi_i,
    M[R, xi_i] = n_i Pt_i^T,   M[th_j, xi_i] = (t_j . n_i) Pt_i^T,   M[th_i, xi_j] = (T_i . n_j) Phi_j(L_j)^T,
    M[xi_1, xi_2] = (n_1 . n_2) Phi_1(L_1) Pt_2^T,   and the mirror images                (R4)

(the u_i, xi term for i = 1, 2 only). So M = M_0 + sum_k c_k(q) P_k with 27 scalar coefficients
c_k [kg, kg m, kg m^2, 1] (the entries of R3-R4 that vary: components of T_i and n_i, the dot
products, the u_i, xi terms) and constant symmetric (16, 16) patterns P_k [1, kg, kg m]. Every
entry j of M depends on one coefficient k(j) only, so M is formed entry by entry,

    M_j = (M_0)_j + (P_k(j))_j c_k(j),                                                  (R5)

with no sums: a batch gives the same bits as one configuration at a time.

Velocity term, Eq. (19): h = sum_bodies int rho J_p^T (dJ_p/dt qd) dD, the generalised
inertia force of the velocity-dependent point accelerations, which equals the Christoffel
form of M exactly. The velocity-dependent accelerations of the joints are

    alpha_1 = -L0 th0'^2 n0,  alpha_(i+1) = alpha_i - (L_i th_i' + 2 ud_i) th_i' e_i - u_i th_i'^2 n_i,  (R6)

the resultant inertia forces of the bodies f_i = m_i alpha_i - th_i' (S_i th_i' + 2 pbd_i) e_i
- th_i'^2 pb_i n_i (i = 1, 2), f_3 = m_3 alpha_3 - S_3 th3'^2 e_3, and F_i = f_i + ... + f_3. Then

    h[R] = F_1,  h[th0] = t_0 . F_1,  h[th3] = S_3 n_3 . alpha_3,
    h[th_i] = t_i . F_(i+1) + (S_i n_i - pb_i e_i) . alpha_i + 2 th_i' xi_i'^T Lam_i xi_i,
    h[xi_i] = (n_i . F_(i+1)) Phi_i(L_i) + (n_i . alpha_i) Phibar_i - th_i'^2 Lam_i xi_i,   (R7)

that is h = g(q, qd) E_h with 20 coefficients g [N, N m] (h[R], h[th0..th3], the two factors
of Phi_i(L_i) and Phibar_i, -th_i'^2 Lam_i xi_i) and a constant basis E_h (20, 16). The
right-hand side of Eq. (19) is one product of a coefficient row with a constant map,

    G F - h - K (q + damping qd) = [g, F, xi + damping xi'] [-E_h; G^T; -K[xi rows]],    (R8)

and M qdd = (R8) is solved by Cholesky (LAPACK dposv; M is symmetric positive definite).

Evaluation. The scalar work (cosines, R3, R4, R6, R7) is written once, on the columns of q and
qd: Python floats for one configuration (numpy's per-call cost, about 0.5 us, exceeds the
arithmetic on such small arrays twentyfold), one configuration at a time for batches smaller
than VECTORISED_BATCH, and the same expressions on (n,) numpy columns for larger batches. The
modal functionals (u_i, pb_i, ud_i, pbd_i, Lam_i xi_i) are one vector-times-matrix product per
configuration; (R5) and (R8) are numpy. Every operation is elementwise or per configuration,
so the results do not depend on how the configurations are batched.
Every function accepts leading batch dimensions (..., 16) and broadcasts q against qd.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass, fields
from itertools import chain

import numpy as np

from .modal import N_MODES, ArmIntegrals, mode_shapes

N_RIGID = 6
N_ELASTIC = 2 * N_MODES
N_Q = N_RIGID + N_ELASTIC
XI1 = slice(6, 6 + N_MODES)
XI2 = slice(6 + N_MODES, 6 + 2 * N_MODES)
XI = (XI1, XI2)
N_MASS_COEFFICIENTS = 27  # the c_k of Eq. (R5)
VECTORISED_BATCH = 16  # from this batch size on, the scalar arithmetic runs on numpy columns
_X0, _Y0, _TH = 0, 1, (2, 3, 4, 5)
_QUARTER_TURN = np.array([-1.0, 1.0])  # n = e[::-1] * _QUARTER_TURN: [cos, sin] -> [-sin, cos]


class ModelParameterError(ValueError):
    """A robot parameter is not a finite positive number."""


@dataclass(frozen=True)
class RobotParameters:
    """Eq. (65). Masses [kg], lengths [m], base second moments [kg m^2], EI [N m^2]."""

    m0: float = 40.0
    m1: float = 10.0
    m2: float = 10.0
    m3: float = 2.0
    L0: float = 2.5
    L1: float = 10.0
    L2: float = 10.0
    L3: float = 2.0
    I0x: float = 83.333
    I0y: float = 333.333
    EI1: float = 1.0e4
    EI2: float = 1.0e4

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise ModelParameterError(
                    f"robot parameter {f.name} = {value!r}: must be a finite number > 0")


def paper_initial_state() -> tuple[np.ndarray, np.ndarray]:
    """Eq. (67): q(0) (16,) [m, rad, 1] and qd(0) (16,) [m/s, rad/s, 1/s]."""
    q0 = np.zeros(N_Q)
    q0[:N_RIGID] = [0.0, -15.0, 0.0, 0.5 * np.pi, 0.4775 * np.pi, 0.25 * np.pi]
    q0[N_RIGID:] = 0.01
    return q0, np.zeros(N_Q)


def _frames(theta: np.ndarray):
    """e(th), n(th) for angles (..., k) -> two (..., k, 2) arrays."""
    e = np.empty(np.shape(theta) + (2,))
    e[..., 0] = np.cos(theta)
    e[..., 1] = np.sin(theta)
    return e, e[..., ::-1] * _QUARTER_TURN


class Robot:
    """One model of the robot for the plant and the controllers' design models."""

    def __init__(self, parameters: RobotParameters | None = None):
        p = parameters or RobotParameters()
        self.parameters = p
        self.arms = (ArmIntegrals.of(p.m1, p.L1, p.EI1), ArmIntegrals.of(p.m2, p.L2, p.EI2))
        self.S3 = p.m3 * p.L3 / 2.0
        self.I3 = p.m3 * p.L3 ** 2 / 3.0
        self.I0 = p.I0x + p.I0y
        a1, a2 = self.arms
        mu = (p.m1 + p.m2 + p.m3, p.m2 + p.m3, p.m3)  # mass outboard of joints 1, 2, 3
        self._lengths = (p.L0, p.L1, p.L2)
        self._body_masses = (p.m1, p.m2, p.m3)
        self._body_moments = (a1.S, a2.S, self.S3)
        self._outboard_masses = mu
        self._outboard_moments = (mu[1] * p.L1 + a1.S, mu[2] * p.L2 + a2.S, self.S3)
        self._tip_vectors = (mu[1] * a1.Phi_L + a1.Phibar, mu[2] * a2.Phi_L + a2.Phibar)  # Pt_i
        self.K = self._stiffness()
        self.G = self._input_matrix()
        self._M_constant = self._constant_mass()
        self._M_constant_flat = self._M_constant.ravel()
        self._mass_entry_coefficient, self._mass_entry_scale = self._mass_entries()
        self._velocity_basis = self._velocity_rows()
        self._load_map = np.vstack([-self._velocity_basis, self.G.T, -self.K[N_RIGID:]])
        self._modal_functionals = self._modal_columns(lam=True)
        self._modal_rate_functionals = self._modal_columns(lam=False)
        self._tip_map = self._modal_rate_functionals[:, ::2].copy()  # q @ _tip_map = [u_1, u_2]
        self._qbar_map = np.hstack([np.eye(N_Q, N_RIGID), self._tip_map])  # q @ _qbar_map = qbar

    # ------------------------------------------------------------------ constant matrices
    def _stiffness(self) -> np.ndarray:
        """K of Eqs. (14)-(15): block-diag(0_6, Kbar_1, Kbar_2). (16, 16) [N m, N/m]."""
        K = np.zeros((N_Q, N_Q))
        for arm, xs in zip(self.arms, XI):
            K[xs, xs] = arm.Kbar
        return K

    def _input_matrix(self) -> np.ndarray:
        """G of Eqs. (16)/(A7)-(A8), Q = G F with F = [Fx Fy M0 M1 M2 M3 tau1 tau2]. (16, 16)."""
        G = np.zeros((N_Q, N_Q))
        G[0, 0] = G[1, 1] = 1.0
        for j in range(2, 6):  # M_{j-2} acts on body j-2 and, reversed, on body j-3
            G[j, j] = 1.0
            if j < 5:
                G[j, j + 1] = -1.0
        G[XI1, 4] = -self.arms[0].dPhi_L  # M2 against the slope of arm 1 at its tip
        G[XI2, 5] = -self.arms[1].dPhi_L  # M3 against the slope of arm 2 at its tip
        G[XI1, XI1] = self.arms[0].ddPhi_st.T  # G_1 = [Phi1''(x_11) ... Phi1''(x_15)]
        G[XI2, XI2] = self.arms[1].ddPhi_st.T
        return G

    def _constant_mass(self) -> np.ndarray:
        """M_0 of Eq. (R4): the configuration-independent entries of M (16, 16)."""
        p, mu = self.parameters, self._outboard_masses
        M = np.zeros((N_Q, N_Q))
        M[_X0, _X0] = M[_Y0, _Y0] = p.m0 + mu[0]
        M[_TH[0], _TH[0]] = self.I0 + mu[0] * p.L0 ** 2
        for b, (arm, xs) in enumerate(zip(self.arms, XI)):
            th = _TH[b + 1]
            M[th, th] = arm.I + mu[b + 1] * arm.L ** 2
            M[xs, xs] = arm.Lam + mu[b + 1] * np.outer(arm.Phi_L, arm.Phi_L)
            M[th, xs] = M[xs, th] = mu[b + 1] * arm.L * arm.Phi_L + arm.Phitilde
        M[_TH[3], _TH[3]] = self.I3
        return M

    def _mass_pattern_list(self) -> list:
        """(rows, columns, value) of the patterns P_k of Eq. (R5), in the order of the
        coefficients of `_mass_coefficients`."""
        (PL1, PL2), (Pt1, Pt2) = (arm.Phi_L for arm in self.arms), self._tip_vectors
        th0, th1, th2, th3 = _TH
        return [*[(r, th, 1.0) for th in _TH for r in (_X0, _Y0)],                     # T_i
                (th0, th1, 1.0), (th0, th2, 1.0), (th0, th3, 1.0),                      # t_j . T_i
                (th1, th2, 1.0), (th1, th3, 1.0), (th2, th3, 1.0),
                (th1, th1, 1.0), (th2, th2, 1.0),                                       # u, xi terms
                (_X0, XI1, Pt1), (_Y0, XI1, Pt1), (th0, XI1, Pt1),                     # n_1, t_0 . n_1
                (_X0, XI2, Pt2), (_Y0, XI2, Pt2), (th0, XI2, Pt2), (th1, XI2, Pt2),    # n_2, t_j . n_2
                (th2, XI1, PL1), (th3, XI1, PL1), (th3, XI2, PL2),                     # T_i . n_j
                (XI1, XI2, np.outer(PL1, Pt2))]                                        # n_1 . n_2

    def _mass_entries(self):
        """For each entry j of M (flattened, 256): the index k(j) of the one coefficient it
        depends on and the factor P_k(j) of the pattern, so M = M_0 + P_k(j) c_k(j) (R5).
        Entries of M_0 alone get factor 0."""
        patterns = np.array([_mirrored(*entry).ravel() for entry in self._mass_pattern_list()])
        assert np.all(np.count_nonzero(patterns, axis=0) <= 1), "an entry of M with two coefficients"
        coefficient = np.argmax(patterns != 0, axis=0)
        return coefficient, patterns[coefficient, np.arange(N_Q * N_Q)]

    def _velocity_rows(self) -> np.ndarray:
        """E_h of Eq. (R7): h = g E_h. (20, 16)."""
        E = np.zeros((N_RIGID + 4 + N_ELASTIC, N_Q))
        E[:N_RIGID, :N_RIGID] = np.eye(N_RIGID)
        for b, (arm, xs) in enumerate(zip(self.arms, XI)):
            E[N_RIGID + 2 * b, xs] = arm.Phi_L
            E[N_RIGID + 2 * b + 1, xs] = arm.Phibar
        E[N_RIGID + 4:, N_RIGID:] = np.eye(N_ELASTIC)
        return E

    def _modal_columns(self, lam: bool) -> np.ndarray:
        """q @ result = [u_1, pb_1, u_2, pb_2] (and Lam_1 xi_1, Lam_2 xi_2 when lam). (16, 4 | 14)."""
        A = np.zeros((N_Q, 4 + (N_ELASTIC if lam else 0)))
        for b, (arm, xs) in enumerate(zip(self.arms, XI)):
            A[xs, 2 * b] = arm.Phi_L
            A[xs, 2 * b + 1] = arm.Phibar
            if lam:
                A[xs, 4 + N_MODES * b:4 + N_MODES * (b + 1)] = arm.Lam
        return A

    # ------------------------------------------------------------------ kinematics
    def tip_deflections(self, q: np.ndarray) -> np.ndarray:
        """q_u = [u_1(L1), u_2(L2)], Eq. (10). q: (..., 16) -> (..., 2) [m]."""
        return q @ self._tip_map

    def joint_jacobians(self, q: np.ndarray) -> np.ndarray:
        """J_O for the joints O1, O2, O3: V_Oi = J_Oi qd. q: (..., 16) -> (..., 3, 2, 16) [1, m]."""
        p = self.parameters
        e, n = _frames(q[..., 2:6])
        u_tip = self.tip_deflections(q)
        step = np.zeros(q.shape[:-1] + (3, 2, N_Q))
        step[..., 0, 0, 0] = 1.0
        step[..., 0, 1, 1] = 1.0
        step[..., 0, :, 2] = -p.L0 * e[..., 0, :]
        for b, (arm, xs) in enumerate(zip(self.arms, XI)):
            step[..., b + 1, :, 3 + b] = arm.L * n[..., b + 1, :] - u_tip[..., b, None] * e[..., b + 1, :]
            step[..., b + 1, :, xs] = n[..., b + 1, :, None] * arm.Phi_L
        return np.cumsum(step, axis=-3)

    # ------------------------------------------------------------------ dynamics
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Mass matrix M(q), Eq. (13)/(R4). q: (..., 16) -> (..., 16, 16) [kg, kg m, kg m^2]."""
        return self._mass_from(_per_configuration(self._mass_coefficients_at, q))

    def dynamics(self, q: np.ndarray, qd: np.ndarray):
        """(M(q), h(q, qd)) sharing one evaluation of the kinematics. -> (..., 16, 16), (..., 16)."""
        if q.shape != qd.shape and q.shape != np.broadcast_shapes(q.shape, qd.shape):
            return self.mass_matrix(q), self.velocity_term(q, qd)  # qd adds batch dimensions
        coefficients = _per_configuration(self._dynamics_coefficients_at, q, qd)
        return (self._mass_from(coefficients[..., :N_MASS_COEFFICIENTS]),
                coefficients[..., N_MASS_COEFFICIENTS:] @ self._velocity_basis)

    def velocity_term(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """h(q, qd) = C(q, qd) qd of Eq. (19)/(R7). (..., 16), (..., 16) -> (..., 16) [N, N m]."""
        return _per_configuration(self._velocity_coefficients_at, q, qd) @ self._velocity_basis

    def _mass_from(self, coefficients: np.ndarray) -> np.ndarray:
        """M entry by entry from its coefficient, Eq. (R5). (..., 27) -> (..., 16, 16)."""
        coefficient_of_entry = coefficients.take(self._mass_entry_coefficient, axis=-1)
        flat = self._M_constant_flat + coefficient_of_entry * self._mass_entry_scale
        return flat.reshape(flat.shape[:-1] + (N_Q, N_Q))

    def _mass_coefficients_at(self, q):
        """c of Eq. (R5) at q (16,) or (n, 16) (see `_per_configuration`)."""
        return self._mass_coefficients(self._pose(q))

    def _velocity_coefficients_at(self, q, qd):
        """g of Eq. (R7) at (q, qd)."""
        return self._velocity_coefficients(self._pose(q), qd)

    def _dynamics_coefficients_at(self, q, qd):
        """[c (27), g (20)] at (q, qd), sharing the pose."""
        pose = self._pose(q)
        return self._mass_coefficients(pose) + self._velocity_coefficients(pose, qd)

    def _acceleration_coefficients_at(self, q, qd, F, damping):
        """[c (27), g (20), F (16), xi + damping xi' (10)]: c gives M (R5), the rest times
        `_load_map` the right-hand side G F - h - K (q + damping qd) of Eq. (19), (R8)."""
        pose = self._pose(q)
        deflection = [x + damping * v for x, v in zip(pose[-2], _columns(qd[..., N_RIGID:]))]
        return [*self._mass_coefficients(pose), *self._velocity_coefficients(pose, qd),
                *_columns(F), *deflection]

    def _pose(self, q: np.ndarray) -> tuple:
        """What (R3)-(R7) need of q (16,) [Python floats] or (n, 16) [(n,) columns]: see
        `_pose_from`; the vector work (cosines, modal functionals) is numpy."""
        angles = q[..., 2:6]
        return self._pose_from(_columns(np.cos(angles)), _columns(np.sin(angles)),
                               _columns(_row_products(q, self._modal_functionals)), _columns(q)[6:])

    def _pose_from(self, cosines, sines, modal, xi) -> tuple:
        """The pose tuple of (R3)-(R7) from the cosines and sines of th0..th3, the modal
        functionals [u_1, pb_1, u_2, pb_2, Lam xi (10)] of q and xi (10): cosines and sines,
        u_i [m], pb_i = Phibar_i^T xi_i [kg], the components of the joint columns t_0, t_1, t_2
        of (R1) [m], xi and Lam xi [kg]. Scalar arithmetic only (see `fsr.native`)."""
        L0, L1, L2 = self._lengths
        c0, c1, c2, c3 = cosines
        s0, s1, s2, s3 = sines
        u1, pb1, u2, pb2, *lam_xi = modal
        return (c0, s0, c1, s1, c2, s2, c3, s3, u1, pb1, u2, pb2,
                -L0 * c0, -L0 * s0, -L1 * s1 - u1 * c1, L1 * c1 - u1 * s1,
                -L2 * s2 - u2 * c2, L2 * c2 - u2 * s2, xi, lam_xi)

    def _mass_coefficients(self, pose) -> list:
        """The 27 coefficients c_k of Eq. (R5), in the order of `_mass_pattern_list`."""
        (c0, s0, c1, s1, c2, s2, c3, s3, u1, pb1, u2, pb2,
         t0x, t0y, t1x, t1y, t2x, t2y, xi, lam_xi) = pose
        mu1, mu2, mu3 = self._outboard_masses
        a1, a2, S3 = self._outboard_moments
        b1, b2 = mu2 * u1 + pb1, mu3 * u2 + pb2
        T1x, T1y = -a1 * s1 - b1 * c1, a1 * c1 - b1 * s1
        T2x, T2y = -a2 * s2 - b2 * c2, a2 * c2 - b2 * s2
        T3x, T3y = -S3 * s3, S3 * c3
        xLx1, xLx2 = _arm_dots(xi, lam_xi)
        return [mu1 * t0x, mu1 * t0y, T1x, T1y, T2x, T2y, T3x, T3y,
                t0x * T1x + t0y * T1y, t0x * T2x + t0y * T2y, t0x * T3x + t0y * T3y,
                t1x * T2x + t1y * T2y, t1x * T3x + t1y * T3y, t2x * T3x + t2y * T3y,
                mu2 * u1 * u1 + xLx1, mu3 * u2 * u2 + xLx2,
                -s1, c1, c1 * t0y - s1 * t0x,
                -s2, c2, c2 * t0y - s2 * t0x, c2 * t1y - s2 * t1x,
                c1 * T2y - s1 * T2x, c1 * T3y - s1 * T3x, c2 * T3y - s2 * T3x,
                c1 * c2 + s1 * s2]

    def _velocity_coefficients(self, pose, qd: np.ndarray) -> list:
        """The 20 coefficients g of h = g E_h, Eqs. (R6)-(R7), in the rows of `_velocity_basis`."""
        return self._velocity_coefficients_from(
            pose, _columns(qd), _columns(_row_products(qd, self._modal_rate_functionals)))

    def _velocity_coefficients_from(self, pose, v, rates) -> list:
        """`_velocity_coefficients` from the columns v (16) of qd and its modal functionals
        rates = [ud_1, pbd_1, ud_2, pbd_2]. Scalar arithmetic only (see `fsr.native`)."""
        (c0, s0, c1, s1, c2, s2, c3, s3, u1, pb1, u2, pb2,
         t0x, t0y, t1x, t1y, t2x, t2y, xi, lam_xi) = pose
        L0, L1, L2 = self._lengths
        m1, m2, m3 = self._body_masses
        S1, S2, S3 = self._body_moments
        w0, w1, w2, w3 = v[2:6]
        ud1, pbd1, ud2, pbd2 = rates
        xdLx1, xdLx2 = _arm_dots(v[6:], lam_xi)
        k = L0 * w0 * w0                                      # alpha_1 = -L0 th0'^2 n0
        ax, ay = k * s0, -k * c0
        ea1, na1 = c1 * ax + s1 * ay, c1 * ay - s1 * ax        # e1 . alpha_1, n1 . alpha_1
        g, r = w1 * (S1 * w1 + 2.0 * pbd1), w1 * w1 * pb1
        f1x, f1y = m1 * ax - g * c1 + r * s1, m1 * ay - g * s1 - r * c1
        g, r = (L1 * w1 + 2.0 * ud1) * w1, u1 * w1 * w1        # alpha_2
        ax, ay = ax - g * c1 + r * s1, ay - g * s1 - r * c1
        ea2, na2 = c2 * ax + s2 * ay, c2 * ay - s2 * ax
        g, r = w2 * (S2 * w2 + 2.0 * pbd2), w2 * w2 * pb2
        f2x, f2y = m2 * ax - g * c2 + r * s2, m2 * ay - g * s2 - r * c2
        g, r = (L2 * w2 + 2.0 * ud2) * w2, u2 * w2 * w2        # alpha_3
        ax, ay = ax - g * c2 + r * s2, ay - g * s2 - r * c2
        g = S3 * w3 * w3
        F3x, F3y = m3 * ax - g * c3, m3 * ay - g * s3
        F2x, F2y = f2x + F3x, f2y + F3y
        F1x, F1y = f1x + F2x, f1y + F2y
        q1, q2 = -w1 * w1, -w2 * w2
        return [F1x, F1y, t0x * F1x + t0y * F1y,
                t1x * F2x + t1y * F2y + S1 * na1 - pb1 * ea1 + 2.0 * w1 * xdLx1,
                t2x * F3x + t2y * F3y + S2 * na2 - pb2 * ea2 + 2.0 * w2 * xdLx2,
                S3 * (c3 * ay - s3 * ax),
                c1 * F2y - s1 * F2x, na1, c2 * F3y - s2 * F3x, na2,
                *[q1 * value for value in lam_xi[:N_MODES]],
                *[q2 * value for value in lam_xi[N_MODES:]]]

    def generalized_force(self, F: np.ndarray) -> np.ndarray:
        """Q = G F, Eq. (17). F: (..., 16) [N, N m] -> (..., 16)."""
        return F @ self.G.T

    def acceleration(self, q, qd, F, damping: float = 0.0) -> np.ndarray:
        """qdd from Eq. (19), M qdd = G F - h - K q - damping K qd (stiffness-proportional
        structural damping, coefficient [s], default none). (..., 16) x3 -> (..., 16)."""
        coefficients = _per_configuration(
            lambda *configuration: self._acceleration_coefficients_at(*configuration, damping), q, qd, F)
        return _solve_spd(self._mass_from(coefficients[..., :N_MASS_COEFFICIENTS]),
                          coefficients[..., N_MASS_COEFFICIENTS:] @ self._load_map)

    # ------------------------------------------------------------------ energy, momenta
    def kinetic_energy(self, q, qd) -> np.ndarray:
        """T = 1/2 qd^T M qd, Eq. (13). -> (...) [J]."""
        return 0.5 * _quadratic_form(self.mass_matrix(q), qd)

    def potential_energy(self, q) -> np.ndarray:
        """V = 1/2 q^T K q, Eq. (14). -> (...) [J]."""
        return 0.5 * _quadratic_form(self.K, q)

    def energy(self, q, qd) -> np.ndarray:
        """Total mechanical energy T + V [J]."""
        return self.kinetic_energy(q, qd) + self.potential_energy(q)

    def linear_momentum(self, q, qd) -> np.ndarray:
        """Total linear momentum = dT/d(x0', y0') = (M qd)[0:2]. -> (..., 2) [kg m/s]."""
        return np.einsum("...ij,...j->...i", self.mass_matrix(q)[..., :2, :], qd)

    def angular_momentum(self, q, qd, points: int = 24) -> np.ndarray:
        """Angular momentum about the inertial origin, by Gauss quadrature over the bodies
        (exact to rounding for these smooth shapes). -> (...) [kg m^2/s]."""
        total = self.parameters.m0 * _cross2(q[..., :2], qd[..., :2]) + self.I0 * qd[..., 2]
        for body in self.body_points(q, qd, points):
            total = total + np.einsum("p,...p->...", body.mass_weights,
                                      _cross2(body.positions, body.velocities))
        return total

    def body_points(self, q, qd=None, points: int = 24) -> list["BodyPoints"]:
        """Gauss points of arm 1, arm 2 and the end effector with their positions and
        velocities (..., p, 2) [m, m/s] and mass weights (p,) [kg]."""
        p = self.parameters
        qd = np.zeros_like(q) if qd is None else qd
        J_O = self.joint_jacobians(q)
        V_O = np.einsum("...bki,...i->...bk", J_O, qd)
        O = self.joint_positions(q)
        e, n = _frames(q[..., 2:6])
        nodes, weights = np.polynomial.legendre.leggauss(points)
        result = []
        for b, (arm, xs) in enumerate(zip(self.arms, XI)):
            x = 0.5 * arm.L * (nodes + 1.0)
            phi = mode_shapes(x, arm.L)
            u, ud = q[..., None, xs] @ phi.T, qd[..., None, xs] @ phi.T  # (..., 1, p)
            u, ud = u[..., 0, :, None], ud[..., 0, :, None]
            th_d = qd[..., 3 + b, None, None]
            e_b, n_b = e[..., None, b + 1, :], n[..., None, b + 1, :]
            pos = O[..., None, b, :] + x[:, None] * e_b + u * n_b
            vel = V_O[..., None, b, :] + (x[:, None] * th_d + ud) * n_b - u * th_d * e_b
            result.append(BodyPoints(pos, vel, 0.5 * arm.L * weights * arm.m / arm.L))
        s = 0.5 * p.L3 * (nodes + 1.0)
        e3, n3 = e[..., None, 3, :], n[..., None, 3, :]
        pos = O[..., None, 2, :] + s[:, None] * e3
        vel = V_O[..., None, 2, :] + s[:, None] * qd[..., 5, None, None] * n3
        result.append(BodyPoints(pos, vel, 0.5 * p.L3 * weights * p.m3 / p.L3))
        return result

    def joint_positions(self, q) -> np.ndarray:
        """O1, O2, O3 (..., 3, 2) [m]."""
        p = self.parameters
        e, n = _frames(q[..., 2:6])
        u_tip = self.tip_deflections(q)
        O1 = q[..., :2] + p.L0 * n[..., 0, :]
        O2 = O1 + p.L1 * e[..., 1, :] + u_tip[..., 0, None] * n[..., 1, :]
        O3 = O2 + p.L2 * e[..., 2, :] + u_tip[..., 1, None] * n[..., 2, :]
        return np.stack([O1, O2, O3], axis=-2)

    # ------------------------------------------------------------------ output kinematics
    def qbar(self, q, qd=None):
        """qbar = [q_r, q_u] (8) of Sec. IV (and its rate when qd is given)."""
        if qd is None:
            return q @ self._qbar_map
        return q @ self._qbar_map, qd @ self._qbar_map

    def end_effector(self, qbar) -> np.ndarray:
        """y_e = [x_e, y_e, th_e], Eq. (31). qbar: (..., 8) -> (..., 3) [m, m, rad]."""
        return self.output_kinematics(qbar)[0]

    def jacobian_bar(self, qbar) -> np.ndarray:
        """Jbar = [J_r J_u] = d y_e / d qbar, Eqs. (32a)-(32b). (..., 8) -> (..., 3, 8)."""
        return self.output_kinematics(qbar)[1]

    def jacobian_bar_dot(self, qbar, qbar_d) -> np.ndarray:
        """d Jbar / dt, so that yddot_e = Jbar qbar'' + Jbar' qbar', Eq. (33b). -> (..., 3, 8)."""
        return self.output_kinematics(qbar, qbar_d)[2]

    def output_kinematics(self, qbar, qbar_d=None) -> tuple:
        """(y_e, Jbar) of Eqs. (31)-(32), and Jbar' (Eq. 33b) when qbar_d is given, from one
        evaluation of the cosines. qbar (..., 8), qbar_d (..., 8) broadcast -> (..., 3) [m, m,
        rad], (..., 3, 8) [1, m], (..., 3, 8) [1/s, m/s]."""
        arrays = (qbar,) if qbar_d is None else (qbar, qbar_d)
        values = _per_configuration(self._output_kinematics_at, *arrays)
        block = values.shape[:-1] + (2, 6)  # Jbar[:2, 2:]; the rest of Jbar is constant
        J = np.zeros(values.shape[:-1] + (3, 8))
        J[..., 0, 0] = J[..., 1, 1] = J[..., 2, 5] = 1.0
        J[..., :2, 2:] = values[..., 3:15].reshape(block)
        if qbar_d is None:
            return values[..., :3], J
        J_dot = np.zeros(J.shape)
        J_dot[..., :2, 2:] = values[..., 15:].reshape(block)
        return values[..., :3], J, J_dot

    def end_effector_motion(self, qbar, qbar_d, qbar_dd=None) -> tuple:
        """(y_e, y_e', y_e'', Jbar) at one configuration: y_e' = Jbar qbar' (Eq. 32) and
        y_e'' = Jbar qbar'' + Jbar' qbar' (Eq. 33b; qbar'' = 0 when not given). qbar, qbar_d,
        qbar_dd (8,) [m, rad and rates] -> three lists of 3 floats [m, m, rad] and rates, and
        Jbar as 3 lists of 8 [1, m]. Python floats, for a controller's one configuration per
        sample, where numpy's per-call cost exceeds the arithmetic (`output_kinematics` is the
        array form)."""
        x, y, th, *blocks = self._output_kinematics_at(qbar, qbar_d)
        Jx, Jy, Jx_dot, Jy_dot = blocks[:6], blocks[6:12], blocks[12:18], blocks[18:]
        v = qbar_d.tolist()
        w = v[2:]
        dot = self._dot6
        rate = [v[0] + dot(Jx, w), v[1] + dot(Jy, w), v[5]]
        acc = [dot(Jx_dot, w), dot(Jy_dot, w), 0.0]
        if qbar_dd is not None:
            a = qbar_dd.tolist()
            acc = [a[0] + dot(Jx, a[2:]) + acc[0], a[1] + dot(Jy, a[2:]) + acc[1], a[5]]
        J = [[1.0, 0.0, *Jx], [0.0, 1.0, *Jy], [0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0]]
        return [x, y, th], rate, acc, J

    @staticmethod
    def _dot6(a: list, b: list) -> float:
        """a . b of two lists of six floats."""
        return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3] + a[4] * b[4] + a[5] * b[5]

    def _output_kinematics_at(self, qbar, qbar_d=None) -> list:
        """y_e (3), the varying block Jbar[:2, 2:] (12, by rows) and, with qbar_d, Jbar'[:2, 2:]
        (12) at qbar (8,) [Python floats] or (n, 8) [(n,) columns] (see `_per_configuration`).
        With n_i = [-s_i, c_i], e_i = [c_i, s_i]: Jbar[:2] = [I, -L0 e0, L1 n1 - u1 e1,
        L2 n2 - u2 e2, L3 n3, n1, n2] and Jbar'[:2] = [0, -L0 th0' n0, -(L1 th1' + u1') e1 -
        u1 th1' n1, (same for arm 2), -L3 th3' e3, -th1' e1, -th2' e2], u_i = qbar[6 + i]."""
        L0, L1, L2 = self._lengths
        L3 = self.parameters.L3
        x0, y0, _, _, _, th3, u1, u2 = _columns(qbar)
        angles = qbar[..., 2:6]
        c0, c1, c2, c3 = _columns(np.cos(angles))
        s0, s1, s2, s3 = _columns(np.sin(angles))
        values = [x0 - L0 * s0 + L1 * c1 + L2 * c2 + L3 * c3 - u1 * s1 - u2 * s2,      # (31)
                  y0 + L0 * c0 + L1 * s1 + L2 * s2 + L3 * s3 + u1 * c1 + u2 * c2, th3,
                  -L0 * c0, -L1 * s1 - u1 * c1, -L2 * s2 - u2 * c2, -L3 * s3, -s1, -s2,  # (32)
                  -L0 * s0, L1 * c1 - u1 * s1, L2 * c2 - u2 * s2, L3 * c3, c1, c2]
        if qbar_d is None:
            return values
        _, _, w0, w1, w2, w3, ud1, ud2 = _columns(qbar_d)
        g1, g2 = L1 * w1 + ud1, L2 * w2 + ud2
        return values + [L0 * w0 * s0, u1 * w1 * s1 - g1 * c1, u2 * w2 * s2 - g2 * c2,   # (33b)
                         -L3 * w3 * c3, -w1 * c1, -w2 * c2,
                         -L0 * w0 * c0, -g1 * s1 - u1 * w1 * c1, -g2 * s2 - u2 * w2 * c2,
                         -L3 * w3 * s3, -w1 * s1, -w2 * s2]


@dataclass(frozen=True)
class BodyPoints:
    """Sample points of one body: positions, velocities (..., p, 2) and mass weights (p,)."""

    positions: np.ndarray
    velocities: np.ndarray
    mass_weights: np.ndarray


def _cross2(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """z-component of r x v for planar vectors (..., 2) -> (...)."""
    return r[..., 0] * v[..., 1] - r[..., 1] * v[..., 0]


def _quadratic_form(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """x^T A x for A (..., m, m), x (..., m) broadcast -> (...)."""
    return (x[..., None, :] @ A @ x[..., :, None])[..., 0, 0]


def _mirrored(rows, columns, value) -> np.ndarray:
    """A symmetric (16, 16) pattern holding value at [rows, columns] and its transpose."""
    P = np.zeros((N_Q, N_Q))
    P[rows, columns] = value
    P[columns, rows] = np.transpose(value)
    return P


def _per_configuration(function, *arrays) -> np.ndarray:
    """function(q (16,), ...) -> k coefficients at every configuration of the arrays (..., 16)
    broadcast together -> (..., k). One configuration: Python floats. A batch: one
    configuration at a time below VECTORISED_BATCH, else the same arithmetic on (n,) columns
    (every operation is elementwise or per row, so the bits do not depend on the batch)."""
    if all(a.ndim == 1 for a in arrays):
        return np.fromiter(function(*arrays), float)
    rows, batch = _rows(arrays)
    if len(rows[0]) < VECTORISED_BATCH:
        values = np.fromiter(chain.from_iterable(function(*configuration) for configuration in zip(*rows)),
                             float).reshape(len(rows[0]), -1)
    else:
        values = np.array(function(*rows)).T
    return values.reshape(batch + values.shape[-1:])


def _rows(arrays) -> tuple[list, tuple]:
    """Arrays (..., k_i) broadcast over their batch dimensions -> ([(n, k_i)], batch shape)."""
    shapes = {a.shape[:-1] for a in arrays}
    batch = shapes.pop() if len(shapes) == 1 else np.broadcast_shapes(*shapes)
    full = [a if a.shape[:-1] == batch else np.broadcast_to(a, batch + a.shape[-1:]) for a in arrays]
    rows = [a.reshape(-1, a.shape[-1]) for a in full]
    return rows, batch


def _columns(a: np.ndarray) -> list:
    """The last axis of a as a list: floats for a (k,), (n,) arrays for a (n, k)."""
    return a.tolist() if a.ndim == 1 else list(a.T)


def _row_products(a: np.ndarray, A: np.ndarray) -> np.ndarray:
    """a @ A row by row, (..., m) @ (m, k) -> (..., k): the same BLAS call (vector times
    matrix) for every row, so a batch gives the bits of one configuration at a time."""
    return a @ A if a.ndim == 1 else (a[..., None, :] @ A)[..., 0, :]


def _arm_dots(a: list, b: list) -> tuple:
    """(a_1 . b_1, a_2 . b_2) of two lists of 10 floats split into arm 1 and arm 2 (5 each)."""
    return (a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3] + a[4] * b[4],
            a[5] * b[5] + a[6] * b[6] + a[7] * b[7] + a[8] * b[8] + a[9] * b[9])


@functools.cache
def lapack(name: str):
    """scipy's LAPACK routine `name`, imported when first called: only the numpy paths (the
    models without their compiled kernels) and the build call them, so that a host Python
    running the compiled kernels needs numpy alone."""
    from scipy.linalg import lapack as routines
    return getattr(routines, name)


def _solve_spd(M: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """x with M x = rhs, M symmetric positive definite (..., 16, 16), overwritten; rhs (..., 16).
    One system: LAPACK dposv (Cholesky), a tenth of np.linalg.solve's cost; batches: np.linalg.solve."""
    if M.ndim == 2 and rhs.ndim == 1:
        _, x, info = lapack("dposv")(M.T, rhs, 0, 1)  # M.T: M in Fortran order; upper triangle, overwritten
        if info != 0:
            raise np.linalg.LinAlgError(f"the mass matrix is not positive definite (dposv info {info})")
        return x
    return np.linalg.solve(M, rhs[..., None])[..., 0]
