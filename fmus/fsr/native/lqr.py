"""The vibration controller's compiled kernel: one sample of Secs. V-VI in C.

`fsr.vibration` computes a sample in numpy in about 280 us of CPU (docking_case2 replayed),
nearly all of it the per-call cost of numpy and LAPACK on 10x10..30x30 matrices; through this
kernel VibrationController.step takes about 40 us, the Python around it included (a sample
without a Newton step: the ZOH 10 us, the residual of the warm start 3 us, the certificate
3 us; a Newton step adds about 30 us, at 19 % of the samples at 1 ms).
`native/lqr_kernel.c` does the same arithmetic in plain C loops, with the numpy path's
algorithms (see its header): the design blocks from the terms that
`fsr.vibration_model.DesignModel` fitted to `fsr.robot` (passed in at load, nothing
transcribed), the design model, Eq. (54), the ZOH pair of Eq. (53)
(a Pade exponential with scaling and squaring instead of scipy's expm), Newton's method on
Eq. (57) from the same warm start with the same acceptance test (relative residual below
the tolerance and the Lyapunov certificate of Schur stability), the gain and the moments.
When no warm start is accepted the kernel says so and `fsr.vibration` solves Eq. (57) with
scipy, as the numpy path does, and hands the solution back. The numpy path stays the
reference; tests/lqr check the kernel against it and against scipy.

`build_lqr_kernel(folder)` compiles `libfsr_lqr.so` with the C compiler (`cc`, or $CC)
into folder (default: fsr/native, so that every FMU carrying the `fsr` package carries
it); the library reports the digest of the sources it was built from (lqr_kernel.c and the
cholesky.h it shares with the plant's kernel) and the sizes of its two structures, and `load`
uses only a library built from the current sources whose layouts match `_Model` and `_State`
(fsr.native.open_checked, the plant kernel's loader too), else returns None (the numpy path
runs).
"""
from __future__ import annotations

import ctypes
import functools
import hashlib
import logging
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from . import CHOLESKY, KernelIdentity, beside, compile_shared, open_checked

LOG = logging.getLogger(__name__)
HERE = Path(__file__).resolve().parent
SOURCE = HERE / "lqr_kernel.c"
LIBRARY = "libfsr_lqr.so"
N_E, N_X, N_A = 10, 20, 30
MAX_HISTORY = 4
MAX_ENTRIES = 2048
#: the inputs of one sample, in the kernel's order (that of the LQR FMU's declarations)
INPUTS = (("w1", 5), ("w2", 5), ("w1d", 5), ("w2d", 5), ("q", 16), ("qd", 16), ("qdd_r", 6),
          ("u_r", 6), ("M_joint", 2))
#: the outputs of one sample, in the kernel's order
OUTPUTS = (("tau", 10), ("Q_er", 10), ("Q_ee", 10))
#: return codes of fsr_lqr_step / fsr_lqr_reference / fsr_lqr_output
OK, NEEDS_REFERENCE, SINGULAR, NOT_FINITE = 0, 1, 2, 3
#: the design blocks the kernel reads, in the order of its field offsets
FIELDS = ("M_r", "M_re", "M_e", "C_re", "C_e", "Cqd_r", "Cqd_er", "K_C", "K_Ce", "K_M", "K_Me")


class LqrKernelBuildError(RuntimeError):
    """The C compiler is missing or failed; the message says which and why."""


class LqrKernelLimitError(ValueError):
    """A design model, warm start or vector that does not fit the kernel's fixed layout."""


@functools.cache
def source_digest(source: Path = SOURCE) -> str:
    """The digest a library built from the kernel source (default: this package's) and this
    package's cholesky.h reports (read once: see _open)."""
    return hashlib.sha256(source.read_bytes() + (HERE / CHOLESKY).read_bytes()).hexdigest()


def build_lqr_kernel(folder: Path = HERE, source: Path = SOURCE) -> Path:
    """Compile source (with cholesky.h beside it) into folder/libfsr_lqr.so;
    LqrKernelBuildError if it cannot."""
    folder.mkdir(parents=True, exist_ok=True)
    header = beside(source, CHOLESKY)
    return compile_shared(source, folder / LIBRARY, ["-O3", f'-DFSR_LQR_DIGEST="{source_digest(source)}"'],
                          LqrKernelBuildError, "the LQR's kernel", headers=[header])


def build_in(package: Path, problem: str | None) -> str | None:
    """What `master build` calls before packing: compile the staged shared package's own
    native/lqr_kernel.c beside it, and save the design model of the paper's robot fitted by
    that package's sources (fsr.vibration_model.CACHE, in a child process, so that those
    sources are the ones run). problem: the one-line warning of the plant's kernel, or None.
    -> the one-line warning of both kernels, or None when both were built."""
    folder = package / "native"
    problems = [problem] if problem else []
    try:
        build_lqr_kernel(folder, folder / SOURCE.name)
    except LqrKernelBuildError as error:
        problems.append("nor the LQR's, whose FMU will run the same controller in numpy, about five "
                        "times slower" if problem else
                        f"the LQR's compiled kernel was not built ({error}); the LQR FMU will run "
                        "the same controller in numpy, about five times slower")
    environment = {**os.environ, "PYTHONPATH": str(package.parent)}
    fitted = subprocess.run([sys.executable, "-c", _SAVE_DESIGN_MODEL.format(package=package.name)],
                            capture_output=True, text=True, env=environment, check=False)
    if fitted.returncode != 0:
        last_line = (fitted.stderr.strip().splitlines() or ["no message"])[-1]
        problems.append(f"the LQR's design model was not saved ({last_line}): each LQR FMU fits "
                        "it when initialised, about 0.1 s")
    return "; ".join(problems) or None


_SAVE_DESIGN_MODEL = ("from {package}.robot import Robot; from {package}.vibration_model import DesignModel; "
                      "DesignModel(Robot()).save()")


@functools.cache
def _open(path: Path) -> ctypes.CDLL | None:
    """The library at path, verified (fsr.native.open_checked). Kept for the process: a host
    that runs the FMU again after deleting the folder of its first run (the FMU's modules stay
    loaded) keeps the kernel."""
    identity = KernelIdentity("the LQR's compiled kernel", "the numpy controller", "fsr_lqr_digest",
                              source_digest(), {"fsr_lqr_model_size": _Model, "fsr_lqr_state_size": _State})
    library = open_checked(path, identity, LOG)
    if library is None:
        return None
    pointer, double = ctypes.c_void_p, ctypes.c_double
    library.fsr_lqr_step.argtypes = [pointer] * 3 + [double, double, ctypes.c_int, pointer]
    library.fsr_lqr_output.argtypes = [pointer] * 4
    library.fsr_lqr_reference.argtypes = [pointer] * 3 + [double]
    library.fsr_lqr_zero_order_hold.argtypes = [pointer] * 3 + [double, pointer]
    library.fsr_lqr_zero_order_hold.restype = None
    return library


def library(folder: Path = HERE) -> ctypes.CDLL | None:
    """The kernel in folder when it exists and was built from the current source."""
    return _open(folder / LIBRARY)


# ---------------------------------------------------------------------------- the structures
_doubles = lambda n: ctypes.c_double * n  # noqa: E731


class _Model(ctypes.Structure):
    """fsr_lqr_model of lqr_kernel.c."""

    _fields_ = [("term_feature", ctypes.c_void_p), ("term_entry", ctypes.c_void_p),
                ("term_coefficient", ctypes.c_void_p), ("n_terms", ctypes.c_int),
                ("n_entries", ctypes.c_int), ("field", ctypes.c_int * len(FIELDS)),
                ("stiffness", _doubles(N_E * N_E)), ("Q", _doubles(N_X * N_X)),
                ("R", _doubles(N_E * N_E)), ("sensor_inverse", _doubles(2 * 25)),
                ("actuator_inverse", _doubles(N_E * N_E)), ("joint_load", _doubles(N_E * 2)),
                ("tolerance", ctypes.c_double), ("truncation_share", ctypes.c_double),
                ("newton_steps", ctypes.c_int),
                ("doubling_steps", ctypes.c_int), ("extrapolation_points", ctypes.c_int),
                ("design_model", ctypes.c_int), ("compensation", ctypes.c_int),
                ("state_source", ctypes.c_int)]


class _State(ctypes.Structure):
    """fsr_lqr_state of lqr_kernel.c."""

    _fields_ = [("last", _doubles(N_X * N_X)), ("has_last", ctypes.c_int),
                ("n_history", ctypes.c_int), ("history_time", _doubles(MAX_HISTORY)),
                ("history", _doubles(MAX_HISTORY * N_X * N_X)),
                ("Khat", _doubles(N_X * N_X)), ("gain", _doubles(N_E * N_X)),
                ("closed", _doubles(N_X * N_X)), ("residual", ctypes.c_double),
                ("steps", ctypes.c_int), ("used_reference", ctypes.c_int),
                ("blocks", _doubles(MAX_ENTRIES)), ("AB", _doubles(N_X * N_A)),
                ("x", _doubles(N_X))]


def _fill(field, values) -> None:
    np.ctypeslib.as_array(field)[:] = np.ravel(values)


def _view(field, shape) -> np.ndarray:
    return np.ctypeslib.as_array(field).reshape(shape)


class Port:
    """The vectors a sample reads and writes: inputs (66,) in INPUTS order and outputs (30,)
    in OUTPUTS order, each C-contiguous float64; the kernel is handed their addresses, so
    the Port keeps them alive."""

    def __init__(self, inputs: np.ndarray, outputs: np.ndarray):
        for name, array, layout in (("inputs", inputs, INPUTS), ("outputs", outputs, OUTPUTS)):
            size = sum(n for _, n in layout)
            if array.shape != (size,) or array.dtype != np.float64 or not array.flags.c_contiguous:
                raise LqrKernelLimitError(f"{name}: a C-contiguous float64 vector ({size},) is needed")
        self.inputs, self.outputs = inputs, outputs
        self.input_address, self.output_address = inputs.ctypes.data, outputs.ctypes.data


class NativeLqr:
    """One controller's kernel: its constants (`_Model`), its state between samples
    (`_State`: warm start and gain in use), its own Port (`own`, filled by `set_inputs`) and
    the one a host may bind (`bound`), and numpy views of the solution in use (Khat (20, 20),
    gain (10, 20), closed (20, 20)) and of this sample's [Ahat Bhat] (20, 30)."""

    def __init__(self, library: ctypes.CDLL, design, collocation, Q, R, *, design_model: int,
                 compensation: int, state_source: int, tolerance: float,
                 truncation_share: float, newton_steps: int,
                 doubling_steps: int, extrapolation_points: int):
        feature, entry, coefficient, offsets, n_entries = design.terms()
        if n_entries > MAX_ENTRIES or extrapolation_points > MAX_HISTORY:
            raise LqrKernelLimitError(f"the LQR kernel holds {MAX_ENTRIES} design entries and "
                             f"{MAX_HISTORY} warm-start solutions")
        self._library = library
        self._terms = (np.ascontiguousarray(feature, np.intc), np.ascontiguousarray(entry, np.intc),
                       np.ascontiguousarray(coefficient, float))  # kept alive: the kernel reads them
        self._model = model = _Model()
        model.term_feature, model.term_entry, model.term_coefficient = (
            a.ctypes.data for a in self._terms)
        model.n_terms, model.n_entries = len(coefficient), n_entries
        model.field[:] = [offsets[name] for name in FIELDS]
        _fill(model.stiffness, design.stiffness)
        _fill(model.Q, Q)
        _fill(model.R, R)
        _fill(model.sensor_inverse, collocation.sensor_inverse)
        _fill(model.actuator_inverse, collocation.actuator_inverse)
        _fill(model.joint_load, collocation.joint_load)
        model.tolerance, model.newton_steps = tolerance, newton_steps
        model.truncation_share = truncation_share
        model.doubling_steps, model.extrapolation_points = doubling_steps, extrapolation_points
        model.design_model, model.compensation, model.state_source = (
            design_model, compensation, state_source)
        self._state = state = _State()
        self._no_readings = np.zeros(5)
        self.Khat, self.gain = _view(state.Khat, (N_X, N_X)), _view(state.gain, (N_E, N_X))
        self.closed, self.AB = _view(state.closed, (N_X, N_X)), _view(state.AB, (N_X, N_A))
        self.own = Port(np.zeros(sum(n for _, n in INPUTS)), np.zeros(sum(n for _, n in OUTPUTS)))
        self.bound: Port | None = None
        self._model_address, self._state_address = ctypes.addressof(model), ctypes.addressof(state)
        self._step, self._output = library.fsr_lqr_step, library.fsr_lqr_output
        self._reference = library.fsr_lqr_reference

    @property
    def residual(self) -> float:
        """Relative residual of Eq. (57) for the Khat in use."""
        return self._state.residual

    @property
    def newton_steps(self) -> int:
        return self._state.steps

    @property
    def used_reference(self) -> bool:
        return bool(self._state.used_reference)

    def bind(self, inputs: np.ndarray, outputs: np.ndarray) -> None:
        """The host's vectors (see Port) as `bound`, for samples without copies."""
        self.bound = Port(inputs, outputs)

    def set_inputs(self, q, qd, qdd_r, u_r, M_joint, w1, w2, w1d, w2d) -> None:
        """The sample's inputs (see INPUTS) into `own`; w1..w2d may be None when the state
        comes from q, qd."""
        if w1 is None:
            w1 = w2 = w1d = w2d = self._no_readings
        np.concatenate((w1, w2, w1d, w2d, q, qd, qdd_r, u_r, M_joint), out=self.own.inputs)

    def step(self, t: float, T: float, update: bool, port: Port) -> int:
        """One sample at t [s] with period T [s] on the inputs of port; the gain recomputed
        when update. -> a return code (OK: outputs written; NEEDS_REFERENCE: see `reference`)."""
        return self._step(self._model_address, self._state_address, port.input_address, t, T,
                          int(update), port.output_address)

    def reference(self, Khat: np.ndarray, t: float) -> int:
        """Take Khat (20, 20), the reference solution of this sample's Eq. (57) at t [s],
        sharpened by Newton where it misses the tolerance, as the solution in use.
        -> a return code (OK, SINGULAR, NOT_FINITE); then call `output`."""
        Khat = np.ascontiguousarray(Khat, float)
        return self._reference(self._model_address, self._state_address, Khat.ctypes.data, t)

    def output(self, port: Port) -> int:
        """tau, Q_er, Q_ee into port's outputs from the gain in use. -> OK or NOT_FINITE."""
        return self._output(self._model_address, self._state_address, port.input_address,
                            port.output_address)

    def zero_order_hold(self, Kt, Ct, Minv, T: float) -> tuple[np.ndarray, np.ndarray]:
        """The kernel's (Ahat (20, 20), Bhat (20, 10)) of Eq. (53) for A = [[0, I], [-Kt, -Ct]],
        B = [[0], [Minv]] (each block (10, 10)), T [s]."""
        blocks = [np.ascontiguousarray(a, float) for a in (Kt, Ct, Minv)]
        AB = np.zeros((N_X, N_A))
        self._library.fsr_lqr_zero_order_hold(*(a.ctypes.data for a in blocks), T, AB.ctypes.data)
        return AB[:, :N_X], AB[:, N_X:]


def load(design, collocation, Q, R, folder: Path = HERE, **constants) -> NativeLqr | None:
    """The kernel for one controller (see NativeLqr) when a current library is in folder,
    else None."""
    found = library(folder)
    return None if found is None else NativeLqr(found, design, collocation, Q, R, **constants)
