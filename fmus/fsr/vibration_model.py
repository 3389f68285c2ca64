"""The blocks of Eqs. (21)-(22) at one rigid state in a few microseconds, identified once
from `fsr.partition` (and so from `fsr.robot`: one model, nothing transcribed).

`fsr.partition.partition` evaluates the full model on 61 configurations (about 0.4 ms);
the vibration controller needs the blocks every sample. They have a fixed structure in
the rigid state q_r = [x0, y0, th0..th3], qd_r, qdd_r, which follows from the kinetic
energy (Eq. 13) being a sum of squared velocities of points whose position vectors are
rotations Rot(th_i) of constants: every block entry is a trigonometric polynomial

    f(q_r, qd_r, qdd_r) = sum_m c_m phi_m(th) p(qd_r, qdd_r),

phi = [1, cos th_i, sin th_i, cos(th_i - th_j), sin(th_i - th_j)] (i < j; 21 functions),
p a monomial of the kind each block has (w = [th0', .., th3']: a translation of the base
does not enter the velocity terms):

  group        blocks                          p
  "mass"       M_r, M_re, M_e                   1
  "gyro"       C_re, C_e (d h / d xi')          w[k]              (linear in the rates)
  "centrifugal" C_r qd_r, C_er qd_r, K_C, K_C^e  w[k] w[l]         (quadratic)
  "inertial"   K_M, K_M^e                       qdd_r[k]          (linear)

The coefficients c are fitted by least squares to `partition()` at random rigid states
when the model is built; most are zero by structure (an entry involves few of the
functions) and are set to zero (STRUCTURAL_ZERO). The remaining fit must reproduce the
samples to rounding (relative residual below FIT_TOLERANCE, checked); otherwise the
structure above does not hold for the model and construction fails rather than hand out
approximate blocks.

The fit evaluates `partition()` FIT_SAMPLES times (about 0.1 s, more than a whole docking
run of the compiled controller). `master build` therefore fits the paper's robot once and
leaves the terms in CACHE, with the digest of everything they depend on (the robot
parameters, the fit settings and the sources of the model); `DesignModel.cached(robot)`
takes them from there when the digest is the robot's, and fits otherwise.
"""
from __future__ import annotations

import functools
import hashlib
from dataclasses import astuple, dataclass
from pathlib import Path

import numpy as np

from .partition import Partition, partition
from .robot import N_RIGID, Robot

#: the largest relative misfit (per group, Frobenius) accepted when identifying the blocks
FIT_TOLERANCE = 1e-11
#: fitted coefficients below this fraction of their group's largest are zero by structure
#: (they come out of the fit at 1e-13 of it and less, the others at 1e-4 and more); about
#: 480 of the 75,000 coefficients remain, and the blocks are their sums (no dense product)
STRUCTURAL_ZERO = 1e-8
#: random rigid states used for the fit (the largest group has 4 * 5 / 2 * 21 = 210 terms)
FIT_SAMPLES = 320

_PAIRS = [(i, j) for i in range(4) for j in range(i + 1, 4)]
#: the arguments th_i and th_i - th_j as rows of a (10, 4) matrix acting on th
_ARGUMENTS = np.vstack([np.eye(4)] + [np.eye(4)[i] - np.eye(4)[j] for i, j in _PAIRS])
_ANGLE_RATES = slice(2, N_RIGID)  # the velocity terms do not depend on x0', y0'
_UPPER = np.triu_indices(N_RIGID - 2)

_HERE = Path(__file__).resolve().parent
#: where `master build` leaves the fitted terms of the default robot (see DesignModel.cached)
CACHE = _HERE / "native" / "design_model.npz"
#: the sources the fitted terms depend on
_SOURCES = ("robot.py", "modal.py", "partition.py", "vibration_model.py")

_N_ARGUMENTS = _ARGUMENTS.shape[0]
_N_TRIG = 1 + 2 * _N_ARGUMENTS
# (fields of Partition, group name) in the order of the monomials p, and how many of them
_GROUPS = (
    (("M_r", "M_re", "M_e"), "mass"),
    (("C_re", "C_e"), "gyro"),
    (("Cqd_r", "Cqd_er", "K_C", "K_Ce"), "centrifugal"),
    (("K_M", "K_Me"), "inertial"),
)
_GROUP_MONOMIALS = (1, 4, 10, N_RIGID)
_N_MONOMIALS = sum(_GROUP_MONOMIALS)


class DesignModelFitError(ArithmeticError):
    """The blocks of the model are not the trigonometric polynomials this module assumes."""


def trig_basis(theta: np.ndarray) -> np.ndarray:
    """phi(th) (..., 21) for the absolute angles th = [th0, th1, th2, th3] (..., 4) [rad]."""
    arguments = theta @ _ARGUMENTS.T
    phi = np.empty(theta.shape[:-1] + (_N_TRIG,))
    phi[..., 0] = 1.0
    np.cos(arguments, out=phi[..., 1:1 + _N_ARGUMENTS])
    np.sin(arguments, out=phi[..., 1 + _N_ARGUMENTS:])
    return phi


def monomials(qd_r: np.ndarray, qdd_r: np.ndarray) -> np.ndarray:
    """p = [1, w (4), w_k w_l (k <= l, 10), qdd_r (6)] (..., 21) of all groups, in the order
    of _GROUPS, from qd_r (..., 6) [m/s, rad/s] and qdd_r (..., 6) [m/s^2, rad/s^2]."""
    w = qd_r[..., _ANGLE_RATES]
    p = np.empty(qd_r.shape[:-1] + (_N_MONOMIALS,))
    p[..., 0] = 1.0
    p[..., 1:5] = w
    np.multiply(w[..., _UPPER[0]], w[..., _UPPER[1]], out=p[..., 5:15])
    p[..., 15:] = qdd_r
    return p


def features(q_r: np.ndarray, qd_r: np.ndarray, qdd_r: np.ndarray) -> np.ndarray:
    """All products p_k phi_m (..., 21 * 21), group after group (see _GROUP_MONOMIALS)."""
    p, phi = monomials(qd_r, qdd_r), trig_basis(q_r[..., 2:])
    return (p[..., :, None] * phi[..., None, :]).reshape(p.shape[:-1] + (-1,))


def _fit(features_of_group: np.ndarray, targets: np.ndarray, names) -> np.ndarray:
    """Least-squares coefficients c (features, entries) of one group, those below
    STRUCTURAL_ZERO of the largest set to zero; raises DesignModelFitError unless they
    reproduce the targets (samples, entries) to FIT_TOLERANCE."""
    coefficients = np.linalg.lstsq(features_of_group, targets, rcond=None)[0]
    coefficients[np.abs(coefficients) <= STRUCTURAL_ZERO * np.abs(coefficients).max()] = 0.0
    misfit = np.linalg.norm(features_of_group @ coefficients - targets) / np.linalg.norm(targets)
    if not misfit < FIT_TOLERANCE:
        raise DesignModelFitError(
            f"design-model blocks {names}: trigonometric fit misfit {misfit:.2e} "
            f"> {FIT_TOLERANCE:.0e}; the model's structure has changed")
    return coefficients


@dataclass(frozen=True)
class _Field:
    name: str
    shape: tuple[int, ...]
    span: slice  # where the field lies in the flat vector of all entries


def fit_digest(robot: Robot, samples: int = FIT_SAMPLES, seed: int = 0) -> str:
    """The digest of what a fit depends on: the robot parameters, the fit settings and the
    model's sources."""
    digest = hashlib.sha256(repr((astuple(robot.parameters), samples, seed, FIT_TOLERANCE,
                                  STRUCTURAL_ZERO)).encode())
    digest.update(_sources())
    return digest.hexdigest()


@functools.cache
def _sources() -> bytes:
    """The model's sources, read once: a host may run the FMU again after deleting the folder
    of its first run, the FMU's modules staying loaded."""
    return b"".join((_HERE / name).read_bytes() for name in _SOURCES)


@functools.cache
def _saved(path: Path) -> dict | None:
    """The terms saved at path (DesignModel.save), read once (see _sources); None without."""
    if not path.is_file():
        return None
    with np.load(path) as saved:
        return {name: saved[name] for name in saved.files}


class DesignModel:
    """Blocks of Eqs. (21)-(22) of one robot, evaluated from fitted coefficients.

    `blocks(q_r, qd_r, qdd_r)` returns the same `fsr.partition.Partition` that
    `partition(robot, q_r, qd_r, qdd_r)` returns, to rounding (relative 1e-12).
    """

    def __init__(self, robot: Robot, samples: int = FIT_SAMPLES, seed: int = 0):
        self.robot = robot
        self.digest = fit_digest(robot, samples, seed)
        rng = np.random.default_rng(seed)
        q_r = np.column_stack([rng.normal(0.0, 10.0, (samples, 2)),
                               rng.uniform(-np.pi, np.pi, (samples, 4))])
        qd_r = rng.normal(0.0, 1.0, (samples, N_RIGID))
        qdd_r = rng.normal(0.0, 1.0, (samples, N_RIGID))
        parts = [partition(robot, *state) for state in zip(q_r, qd_r, qdd_r)]
        all_features = features(q_r, qd_r, qdd_r)
        self._fields = []
        terms = []  # (feature indices, entry indices, coefficients) of the nonzero c_m, per group
        feature_start = entry_start = 0
        for (names, _), count in zip(_GROUPS, _GROUP_MONOMIALS):
            columns = slice(feature_start, feature_start + count * _N_TRIG)
            targets = np.stack([np.concatenate([getattr(p, f).ravel() for f in names])
                                for p in parts])
            coefficients = _fit(all_features[:, columns], targets, names)
            feature, entry = np.nonzero(coefficients)
            terms.append((feature + columns.start, entry + entry_start, coefficients[feature, entry]))
            for f in names:
                shape = getattr(parts[0], f).shape
                size = int(np.prod(shape))
                self._fields.append(_Field(f, shape, slice(entry_start, entry_start + size)))
                entry_start += size
            feature_start = columns.stop
        # term t adds c_t f[_term_feature[t]] to entry _term_entry[t]
        self._term_feature, self._term_entry, self._term_coefficient = (
            np.concatenate(column) for column in zip(*terms))
        self._n_entries = entry_start
        self._K = parts[0].K

    @classmethod
    def cached(cls, robot: Robot, path: Path = CACHE) -> "DesignModel":
        """The model of robot from the terms saved at path when they were fitted to this robot
        by the current sources (see fit_digest), else a new fit."""
        saved = _saved(path)
        if saved is not None and str(saved["digest"]) == fit_digest(robot):
            model = cls.__new__(cls)
            model.robot, model.digest = robot, str(saved["digest"])
            model._term_feature, model._term_entry, model._term_coefficient = (
                saved["feature"], saved["entry"], saved["coefficient"])
            model._fields = [_Field(str(name), tuple(int(n) for n in shape if n), slice(start, stop))
                             for name, shape, start, stop in zip(
                                 saved["names"], saved["shapes"], saved["starts"], saved["stops"])]
            model._n_entries = int(saved["n_entries"])
            model._K = saved["K"]
            return model
        return cls(robot)

    def save(self, path: Path = CACHE) -> None:
        """Write the fitted terms and their digest to path (an .npz) for `cached`."""
        np.savez(path, digest=self.digest, feature=self._term_feature,
                 entry=self._term_entry, coefficient=self._term_coefficient,
                 names=[f.name for f in self._fields],
                 shapes=[f.shape + (0,) * (2 - len(f.shape)) for f in self._fields],
                 starts=[f.span.start for f in self._fields],
                 stops=[f.span.stop for f in self._fields],
                 n_entries=self._n_entries, K=self._K)

    @property
    def stiffness(self) -> np.ndarray:
        """K (10, 10) of Eq. (14) [N/m..], the elastic block."""
        return self._K

    def terms(self):
        """The fitted blocks as a compiled kernel evaluates them: (feature (t,), entry (t,),
        coefficient (t,), {field name: offset in the flat entries}, number of entries), the
        flat entries being sum over t of coefficient[t] features(...)[feature[t]] into
        entry[entry[t]], each field row-major from its offset."""
        return (self._term_feature, self._term_entry, self._term_coefficient,
                {field.name: field.span.start for field in self._fields}, self._n_entries)

    def blocks(self, q_r, qd_r, qdd_r) -> Partition:
        """The Partition (Eqs. 21-22, Appendix B) at q_r (6,) [m, rad], qd_r (6,) [m/s, rad/s],
        qdd_r (6,) [m/s^2, rad/s^2], the acceleration used in K_M and K_M^e."""
        qdd_r = np.asarray(qdd_r, float)
        f = features(np.asarray(q_r, float), np.asarray(qd_r, float), qdd_r)
        flat = np.bincount(self._term_entry, f[self._term_feature] * self._term_coefficient,
                           self._n_entries)  # every entry: the sum of its terms c_m p phi_m
        values = {field.name: flat[field.span].reshape(field.shape) for field in self._fields}
        return Partition(K=self._K, qdd_r=qdd_r, **values)
