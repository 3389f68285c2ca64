"""The planar flexible space robot of SPEC section 2: kinematics, Eq. (13) mass matrix,
velocity term, stiffness, input matrix, energy and momenta, derived from the kinetic energy.

Coordinates q (16) = [x0, y0, th0, th1, th2, th3, xi1(5), xi2(5)], angles absolute.
With e(a) = [cos a, sin a] and n(a) = [-sin a, cos a]:

    O1 = R + L0 n0,  arm i point:  P_i(x) = O_i + x e_i + u_i(x) n_i,  u_i = Phi_i^T xi_i,
    O2 = O1 + L1 e1 + u_1(L1) n1,  O3 = O2 + L2 e2 + u_2(L2) n2,  end effector O3 + s e3.

Each joint point has a Jacobian J_Oi (2, 16), V_Oi = J_Oi qd. In the frame (e_i, n_i) of
arm i let a = e_i^T J_Oi qd, b = n_i^T J_Oi qd. Integrating |dP_i/dt|^2 over the arm gives

    2 T_i = m (a^2 + b^2) - 2 a th_i' Phibar^T xi + th_i'^2 (I + xi^T Lam xi)
            + 2 S b th_i' + 2 b Phibar^T xi' + 2 th_i' Phitilde^T xi' + xi'^T Lam xi',

so M (Eq. 13) is assembled from J_Oi and the modal integrals of `fsr.modal`. The velocity
term h = C(q, qd) qd of Eq. (19) is the generalised inertia force of the velocity-dependent
point accelerations, h = sum_bodies int rho J_p^T (dJ_p/dt qd) dD, which equals the
Christoffel form of M exactly (Lagrange's equations for a continuum of particles).

Every function accepts leading batch dimensions (..., 16) and broadcasts q against qd.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from .modal import N_MODES, ArmIntegrals, mode_shapes

N_RIGID = 6
N_ELASTIC = 2 * N_MODES
N_Q = N_RIGID + N_ELASTIC
XI1 = slice(6, 6 + N_MODES)
XI2 = slice(6 + N_MODES, 6 + 2 * N_MODES)
XI = (XI1, XI2)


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
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([c, s], axis=-1), np.stack([-s, c], axis=-1)


def _dot2(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Planar dot product over the last axis (..., 2) -> (...)."""
    return u[..., 0] * v[..., 0] + u[..., 1] * v[..., 1]


class Robot:
    """One model of the robot for the plant and the controllers' design models."""

    def __init__(self, parameters: RobotParameters | None = None):
        p = parameters or RobotParameters()
        self.parameters = p
        self.arms = (ArmIntegrals.of(p.m1, p.L1, p.EI1), ArmIntegrals.of(p.m2, p.L2, p.EI2))
        self.S3 = p.m3 * p.L3 / 2.0
        self.I3 = p.m3 * p.L3 ** 2 / 3.0
        self.I0 = p.I0x + p.I0y
        self._joint_masses = np.array([p.m1, p.m2, p.m3])
        self.K = self._stiffness()
        self.G = self._input_matrix()
        self._M_constant = self._constant_mass()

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
        """The configuration-independent part of M (16, 16)."""
        M = np.zeros((N_Q, N_Q))
        M[0, 0] = M[1, 1] = self.parameters.m0
        M[2, 2] = self.I0
        for b, (arm, xs) in enumerate(zip(self.arms, XI)):
            th = 3 + b
            M[th, th] += arm.I
            M[xs, xs] += arm.Lam
            M[th, xs] += arm.Phitilde
            M[xs, th] += arm.Phitilde
        M[5, 5] += self.I3
        return M

    # ------------------------------------------------------------------ kinematics
    def tip_deflections(self, q: np.ndarray) -> np.ndarray:
        """q_u = [u_1(L1), u_2(L2)], Eq. (10). q: (..., 16) -> (..., 2) [m]."""
        return np.stack([q[..., XI1] @ self.arms[0].Phi_L, q[..., XI2] @ self.arms[1].Phi_L],
                        axis=-1)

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

    def _body_rows(self, q: np.ndarray):
        """J_O, e, n and the rows A_b = e_b^T J_Ob, B_b = n_b^T J_Ob of bodies 1..3."""
        J_O = self.joint_jacobians(q)
        e, n = _frames(q[..., 2:6])
        A = np.einsum("...bk,...bki->...bi", e[..., 1:, :], J_O)
        B = np.einsum("...bk,...bki->...bi", n[..., 1:, :], J_O)
        return J_O, e, n, A, B

    # ------------------------------------------------------------------ dynamics
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Mass matrix M(q), Eq. (13). q: (..., 16) -> (..., 16, 16) [kg, kg m, kg m^2]."""
        return self._mass_matrix(q, self._body_rows(q))

    def dynamics(self, q: np.ndarray, qd: np.ndarray):
        """(M(q), h(q, qd)) sharing one evaluation of the kinematics."""
        rows = self._body_rows(q)
        return self._mass_matrix(q, rows), self._velocity_term(q, qd, rows)

    def _mass_matrix(self, q, rows):
        J_O, _, _, A, B = rows
        M = self._M_constant + np.einsum("b,...bki,...bkj->...ij", self._joint_masses, J_O, J_O)
        for b, (arm, xs) in enumerate(zip(self.arms, XI)):
            th = 3 + b
            xi = q[..., xs]
            Y = arm.S * B[..., b, :] - (xi @ arm.Phibar)[..., None] * A[..., b, :]
            M[..., th, :] += Y
            M[..., :, th] += Y
            M[..., th, th] += np.einsum("...i,ij,...j->...", xi, arm.Lam, xi)
            coupling = B[..., b, :, None] * arm.Phibar
            M[..., :, xs] += coupling
            M[..., xs, :] += np.swapaxes(coupling, -1, -2)
        Y3 = self.S3 * B[..., 2, :]
        M[..., 5, :] += Y3
        M[..., :, 5] += Y3
        return M

    def velocity_term(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """h(q, qd) = C(q, qd) qd of Eq. (19). (..., 16), (..., 16) -> (..., 16) [N, N m]."""
        return self._velocity_term(q, qd, self._body_rows(q))

    def _velocity_term(self, q, qd, rows):
        J_O, e, n, A, B = rows
        shape = np.broadcast_shapes(q.shape, qd.shape)
        h = np.zeros(shape)
        thd = qd[..., 2:6]
        # velocity-dependent acceleration of O1 (the base turning), then along the chain
        joint_acc = -self.parameters.L0 * (thd[..., 0] ** 2)[..., None] * n[..., 0, :]
        for b, (arm, xs) in enumerate(zip(self.arms, XI)):
            w = thd[..., b + 1]
            xi, xid = q[..., xs], qd[..., xs]
            e_b, n_b = e[..., b + 1, :], n[..., b + 1, :]
            alpha0, beta0 = _dot2(e_b, joint_acc), _dot2(n_b, joint_acc)
            pb, pbd, pt = xi @ arm.Phibar, xid @ arm.Phibar, xi @ arm.Phitilde
            lam_xi = xi @ arm.Lam
            int_alpha = arm.m * alpha0 - w * (arm.S * w + 2.0 * pbd)
            int_alpha_u = alpha0 * pb - w * (w * pt + 2.0 * np.sum(xid * lam_xi, axis=-1))
            int_beta = arm.m * beta0 - w * w * pb
            int_beta_x = arm.S * beta0 - w * w * pt
            h += A[..., b, :] * int_alpha[..., None] + B[..., b, :] * int_beta[..., None]
            h[..., 3 + b] += int_beta_x - int_alpha_u
            h[..., xs] += arm.Phibar * beta0[..., None] - (w * w)[..., None] * lam_xi
            u_tip, u_tip_d = xi @ arm.Phi_L, xid @ arm.Phi_L
            joint_acc = (joint_acc - ((arm.L * w + 2.0 * u_tip_d) * w)[..., None] * e_b
                         - (u_tip * w * w)[..., None] * n_b)
        w3 = thd[..., 3]
        force = self.parameters.m3 * joint_acc - (self.S3 * w3 * w3)[..., None] * e[..., 3, :]
        h += np.einsum("...k,...ki->...i", force, J_O[..., 2, :, :])
        h[..., 5] += self.S3 * _dot2(n[..., 3, :], joint_acc)
        return h

    def generalized_force(self, F: np.ndarray) -> np.ndarray:
        """Q = G F, Eq. (17). F: (..., 16) [N, N m] -> (..., 16)."""
        return F @ self.G.T

    def acceleration(self, q, qd, F, damping: float = 0.0) -> np.ndarray:
        """qdd from Eq. (19), M qdd = G F - h - K q - damping K qd (stiffness-proportional
        structural damping, coefficient [s], default none). (..., 16) x3 -> (..., 16)."""
        M, h = self.dynamics(q, qd)
        rhs = self.generalized_force(F) - h - (q + damping * qd) @ self.K
        return np.linalg.solve(M, rhs[..., None])[..., 0]

    # ------------------------------------------------------------------ energy, momenta
    def kinetic_energy(self, q, qd) -> np.ndarray:
        """T = 1/2 qd^T M qd, Eq. (13). -> (...) [J]."""
        return 0.5 * np.einsum("...i,...ij,...j->...", qd, self.mass_matrix(q), qd)

    def potential_energy(self, q) -> np.ndarray:
        """V = 1/2 q^T K q, Eq. (14). -> (...) [J]."""
        return 0.5 * np.einsum("...i,ij,...j->...", q, self.K, q)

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
        qb = np.concatenate([q[..., :N_RIGID], self.tip_deflections(q)], axis=-1)
        if qd is None:
            return qb
        return qb, np.concatenate([qd[..., :N_RIGID], self.tip_deflections(qd)], axis=-1)

    def end_effector(self, qbar) -> np.ndarray:
        """y_e = [x_e, y_e, th_e], Eq. (31). qbar: (..., 8) -> (..., 3) [m, m, rad]."""
        p = self.parameters
        e, n = _frames(qbar[..., 2:6])
        xy = (qbar[..., :2] + p.L0 * n[..., 0, :] + p.L1 * e[..., 1, :] + p.L2 * e[..., 2, :]
              + p.L3 * e[..., 3, :] + qbar[..., 6, None] * n[..., 1, :]
              + qbar[..., 7, None] * n[..., 2, :])
        return np.concatenate([xy, qbar[..., 5, None]], axis=-1)

    def jacobian_bar(self, qbar) -> np.ndarray:
        """Jbar = [J_r J_u] = d y_e / d qbar, Eqs. (32a)-(32b). (..., 8) -> (..., 3, 8)."""
        p = self.parameters
        e, n = _frames(qbar[..., 2:6])
        J = np.zeros(qbar.shape[:-1] + (3, 8))
        J[..., 0, 0] = J[..., 1, 1] = J[..., 2, 5] = 1.0
        J[..., :2, 2] = -p.L0 * e[..., 0, :]
        J[..., :2, 3] = p.L1 * n[..., 1, :] - qbar[..., 6, None] * e[..., 1, :]
        J[..., :2, 4] = p.L2 * n[..., 2, :] - qbar[..., 7, None] * e[..., 2, :]
        J[..., :2, 5] = p.L3 * n[..., 3, :]
        J[..., :2, 6] = n[..., 1, :]
        J[..., :2, 7] = n[..., 2, :]
        return J

    def jacobian_bar_dot(self, qbar, qbar_d) -> np.ndarray:
        """d Jbar / dt, so that yddot_e = Jbar qbar'' + Jbar' qbar', Eq. (33b). -> (..., 3, 8)."""
        p = self.parameters
        e, n = _frames(qbar[..., 2:6])
        w = qbar_d[..., 2:6]
        Jd = np.zeros(np.broadcast_shapes(qbar.shape, qbar_d.shape)[:-1] + (3, 8))
        Jd[..., :2, 2] = -p.L0 * w[..., 0, None] * n[..., 0, :]
        for b, length in ((1, p.L1), (2, p.L2)):
            u, ud = qbar[..., 5 + b, None], qbar_d[..., 5 + b, None]
            Jd[..., :2, 2 + b] = (-(length * w[..., b, None] + ud) * e[..., b, :]
                                  - u * w[..., b, None] * n[..., b, :])
            Jd[..., :2, 5 + b] = -w[..., b, None] * e[..., b, :]
        Jd[..., :2, 5] = -p.L3 * w[..., 3, None] * e[..., 3, :]
        return Jd


@dataclass(frozen=True)
class BodyPoints:
    """Sample points of one body: positions, velocities (..., p, 2) and mass weights (p,)."""

    positions: np.ndarray
    velocities: np.ndarray
    mass_weights: np.ndarray


def _cross2(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """z-component of r x v for planar vectors (..., 2) -> (...)."""
    return r[..., 0] * v[..., 1] - r[..., 1] * v[..., 0]
