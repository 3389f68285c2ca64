"""The plant's compiled kernel: Eq. (19) and its Runge-Kutta steps in C, generated from robot.py.

Python spends about 19 us on one evaluation of qdd (16,) (numpy's per-call cost and float
arithmetic), so a 1 ms sample at the accuracy-driven internal step (24 evaluations) would
cost 0.5 ms. The kernel does the same arithmetic in C (about 1.5 us per evaluation) without a second
copy of the model: the scalar formulas of robot.py (`Robot._pose_from`, `_mass_coefficients`,
`_velocity_coefficients_from`, Eqs. R3-R7) are traced, operation by operation, into C
statements (`scalar_source`), and every table (modal functionals, the mass-entry map of R5,
M_0, the load map of R8, the scheme's Butcher tableau) is the numpy model's own, copied into
the kernel's `fsr_model`. `kernel.c` adds only the vector glue. A change to robot.py changes the generated source and
its digest; a library whose digest differs from the current source is not used.

`build_kernel(folder)` writes the generated header (and a copy of kernel.c) and compiles
`libfsr_kernel.so` with the C compiler (`cc`, or $CC) into `folder` (default: beside this
file, so that every FMU carrying the `fsr` package carries the kernel); `load(robot, ...)`
returns a `NativeDynamics` when a current library is there, else None (the numpy model is
used: same results to rounding).
A library that is there but cannot be used (corrupt, foreign, from other sources, of
another layout of `fsr_model`) is logged once, as a warning of the logger "fsr.native", and
the numpy model is used: logging rather than `warnings`, because nothing in the calling
code is to be changed (the remedy is `master build`), and because a host that embeds the
FMU routes Python's logging where it wants it.
"""
from __future__ import annotations

import ctypes
import functools
import hashlib
import logging
import os
import shutil
import subprocess
import types
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..robot import N_ELASTIC, N_MASS_COEFFICIENTS, N_Q, N_RIGID, Robot
from ..runge_kutta import DP8

HERE = Path(__file__).resolve().parent
LIBRARY = "libfsr_kernel.so"
HEADER = "scalar_generated.h"
#: the Cholesky factorisation both kernels include
CHOLESKY = "cholesky.h"
#: the robot constants the traced formulas read, in the order of fsr_model.parameters
PARAMETER_GROUPS = ("_lengths", "_body_masses", "_body_moments", "_outboard_masses", "_outboard_moments")
N_VELOCITY_COEFFICIENTS = 20
#: return codes of fsr_acceleration / fsr_advance / fsr_estimated_step (kernel.c)
OK, NOT_DEFINITE, NOT_FINITE = 0, 1, 2
#: stages of the explicit Runge-Kutta scheme (N_STAGES of kernel.c)
N_STAGES = DP8.stages
LOG = logging.getLogger(__name__)


class KernelBuildError(RuntimeError):
    """The C compiler is missing or failed; the message says which and why."""


# ---------------------------------------------------------------------------- tracing
class _Tracer:
    """Records scalar float arithmetic as C statements, one per operation, in Python's order."""

    def __init__(self):
        self.lines: list[str] = []

    def symbol(self, expression: str) -> "_Symbol":
        return _Symbol(self, expression)

    def emit(self, expression: str) -> "_Symbol":
        name = f"t{len(self.lines)}"
        self.lines.append(f"    const double {name} = {expression};")
        return _Symbol(self, name)


class _Symbol:
    """A traced double: +, -, * and unary minus with numbers or other symbols, nothing else
    (a comparison or a function call in the formulas fails the trace instead of being frozen)."""

    __slots__ = ("tracer", "name")

    def __init__(self, tracer: _Tracer, name: str):
        self.tracer, self.name = tracer, name

    def _binary(self, other, operator: str, reflected: bool = False) -> "_Symbol":
        if isinstance(other, _Symbol):
            right = other.name
        elif isinstance(other, (int, float)) and not isinstance(other, bool):
            right = f"({float(other)!r})"
        else:
            return NotImplemented
        left, right = (right, self.name) if reflected else (self.name, right)
        return self.tracer.emit(f"{left} {operator} {right}")

    def __add__(self, other):
        return self._binary(other, "+")

    def __radd__(self, other):
        return self._binary(other, "+", reflected=True)

    def __sub__(self, other):
        return self._binary(other, "-")

    def __rsub__(self, other):
        return self._binary(other, "-", reflected=True)

    def __mul__(self, other):
        return self._binary(other, "*")

    def __rmul__(self, other):
        return self._binary(other, "*", reflected=True)

    def __neg__(self):
        return self.tracer.emit(f"-{self.name}")


def _inputs(tracer: _Tracer, array: str, size: int) -> list[_Symbol]:
    return [tracer.symbol(f"{array}[{i}]") for i in range(size)]


@functools.cache
def scalar_source() -> str:
    """The C function fsr_scalar_coefficients: the row [c (27), g (20)] of Eq. (R8) from the
    robot constants, cosines and sines of th0..th3, the modal functionals of q, xi, qd and its
    modal functionals, traced from robot.py; with its digest (of this text and kernel.c)."""
    tracer = _Tracer()
    constants = _inputs(tracer, "p", 3 * len(PARAMETER_GROUPS))
    robot = types.SimpleNamespace(**{group: tuple(constants[3 * i:3 * i + 3])
                                     for i, group in enumerate(PARAMETER_GROUPS)})
    pose = Robot._pose_from(robot, _inputs(tracer, "c", 4), _inputs(tracer, "s", 4),
                            _inputs(tracer, "modal", 4 + N_ELASTIC), _inputs(tracer, "xi", N_ELASTIC))
    row = [*Robot._mass_coefficients(robot, pose),
           *Robot._velocity_coefficients_from(robot, pose, _inputs(tracer, "v", N_Q), _inputs(tracer, "rates", 4))]
    if len(row) != N_MASS_COEFFICIENTS + N_VELOCITY_COEFFICIENTS or not all(isinstance(x, _Symbol) for x in row):
        raise KernelBuildError("robot.py's scalar formulas did not trace to 47 coefficients")
    body = "\n".join([
        "static void fsr_scalar_coefficients(const double *p, const double *c, const double *s,",
        "                                    const double *modal, const double *xi, const double *v,",
        "                                    const double *rates, double *row)",
        "{", *tracer.lines, *[f"    row[{k}] = {x.name};" for k, x in enumerate(row)], "}"])
    sources = body + (HERE / "kernel.c").read_text() + (HERE / CHOLESKY).read_text()
    digest = hashlib.sha256(sources.encode()).hexdigest()
    return f'/* generated by fsr.native from robot.py: do not edit */\n#define FSR_SCALAR_DIGEST "{digest}"\n{body}\n'


def source_digest() -> str:
    """The digest a library built from the current sources reports."""
    return scalar_source().split('"')[1]


# ---------------------------------------------------------------------------- build
def build_kernel(folder: Path = HERE) -> Path:
    """Write the generated header and compile the kernel into folder/libfsr_kernel.so."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / HEADER).write_text(scalar_source())
    # kernel.c beside the header it includes: a compiler looks for a quoted include beside
    # the including file first, so the header of another folder could not be picked up
    source = folder / "kernel.c"
    if source.resolve() != (HERE / "kernel.c"):
        shutil.copyfile(HERE / "kernel.c", source)
    headers = [folder / HEADER, beside(source, CHOLESKY)]
    # -funroll-loops: a fifth less time a step, the same bits (no operation is reordered);
    # -ffp-contract=off: a*b + c rounded as Python rounds it
    return compile_shared(source, folder / LIBRARY, ["-O2", "-funroll-loops", "-ffp-contract=off"],
                          KernelBuildError, "the plant's kernel", headers=headers)


def beside(source: Path, header: str) -> Path:
    """This package's `header`, copied beside the C file `source` (where the compiler looks
    for a quoted include first) unless it is this package's own; -> the copy."""
    copy = source.parent / header
    if copy.resolve() != (HERE / header):
        shutil.copyfile(HERE / header, copy)
    return copy


def build_cache() -> Path:
    """Where compiled libraries are kept for later builds: $FSR_BUILD_CACHE, else fsr-cosim/build
    in $XDG_CACHE_HOME (~/.cache)."""
    if os.environ.get("FSR_BUILD_CACHE"):
        return Path(os.environ["FSR_BUILD_CACHE"])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "fsr-cosim" / "build"


@functools.cache
def _compiler_identity(compiler: str) -> bytes:
    """What distinguishes the compiler's output: its path and its --version."""
    try:
        version = subprocess.run([compiler, "--version"], capture_output=True, check=False).stdout
    except OSError:
        version = b""
    return compiler.encode() + b"\0" + version


def _cache_key(compiler: str, options: list[str], inputs: list[Path]) -> str:
    """The digest of a compilation: the compiler, its options (the command but for the paths
    of the source and the output) and the text of every input (the source and its headers)."""
    digest = hashlib.sha256(_compiler_identity(compiler))
    for part in [option.encode() for option in options] + [path.read_bytes() for path in inputs]:
        digest.update(part + b"\0")
    return digest.hexdigest()


def compile_shared(source: Path, target: Path, flags: list[str], error: type[Exception], what: str,
                   headers: list[Path] = (), libraries: list[str] = ()) -> Path:
    """Compile the C file `source` (which includes `headers`) into the shared library `target`
    with the machine's compiler (`cc`, `gcc` or $CC), `flags` and `libraries`; `error` (one
    line, naming `what`) when there is no compiler or it fails. A library compiled before from
    the same inputs by the same compiler is taken from build_cache() instead. The library is
    written by rename: a process that has the old one loaded keeps it."""
    compiler = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not compiler:
        raise error(f"no C compiler (cc or gcc, or $CC) to build {what}")
    options = [*flags, "-fPIC", "-shared", *libraries, "-lm"]
    cached = build_cache() / f"{_cache_key(compiler, options, [source, *headers])}.so"
    partial = target.parent / f".{target.name}.{os.getpid()}"
    if cached.is_file():
        shutil.copyfile(cached, partial)
        partial.replace(target)
        return target
    command = [compiler, *flags, "-fPIC", "-shared", "-o", str(partial), str(source), *libraries, "-lm"]
    try:
        result = subprocess.run(command, capture_output=True, text=True, check=False)
    except OSError as failure:
        raise error(f"the C compiler {compiler} could not be run: {failure}") from failure
    if result.returncode != 0:
        partial.unlink(missing_ok=True)
        raise error(f"{' '.join(command)} failed: {' '.join(result.stderr.split())}")
    _keep(partial, cached)
    partial.replace(target)
    return target


def _keep(library: Path, cached: Path) -> None:
    """A copy of `library` as `cached` (by rename: never half-written), if the cache is writable."""
    try:
        cached.parent.mkdir(parents=True, exist_ok=True)
        copy = cached.with_name(f".{cached.name}.{os.getpid()}")
        shutil.copyfile(library, copy)
        copy.replace(cached)
    except OSError:  # a cache that cannot be written only costs the next build its time
        pass


def _library(path: Path) -> ctypes.CDLL | None:
    """The kernel at path when it exists and was built from the current sources."""
    return _open(path)


@dataclass(frozen=True)
class KernelIdentity:
    """How a compiled kernel says what it is: `what` it is and what runs without it (for the
    warnings), the function that returns the digest of its sources and the digest expected,
    and {size function: the ctypes structure that must have that size}."""

    what: str
    fallback: str
    digest_function: str
    digest: str
    layouts: dict[str, type[ctypes.Structure]]


def open_checked(path: Path, identity: KernelIdentity, logger: logging.Logger) -> ctypes.CDLL | None:
    """The library at path, if it is loadable, reports the expected digest and lays out every
    structure as Python mirrors it; else None, with one warning on `logger` saying why (none
    when there is no file). The one loader of both kernels (the plant's and the LQR's)."""
    if not path.is_file():
        return None
    try:
        library = ctypes.CDLL(str(path))
        getattr(library, identity.digest_function).restype = ctypes.c_char_p
        digest = getattr(library, identity.digest_function)().decode()
        sizes = {name: getattr(library, name)() for name in identity.layouts}
    except (OSError, AttributeError, UnicodeDecodeError) as error:  # not loadable, or not this kernel
        logger.warning("%s %s cannot be used (%s): %s is used instead (run `master build`)", identity.what,
                       path, error, identity.fallback)
        return None
    if digest != identity.digest:
        logger.warning("%s %s was built from other sources: %s is used instead (run `master build`)",
                       identity.what, path, identity.fallback)
        return None
    wrong = [f"{name}() = {size}, {identity.layouts[name].__name__} {ctypes.sizeof(identity.layouts[name])}"
             for name, size in sizes.items() if size != ctypes.sizeof(identity.layouts[name])]
    if wrong:
        logger.warning("%s %s lays out its structures otherwise than Python (%s): %s is used instead "
                       "(run `master build`)", identity.what, path, "; ".join(wrong), identity.fallback)
        return None
    return library


@functools.cache
def _open(path: Path) -> ctypes.CDLL | None:
    """The library at path, verified (open_checked). Kept for the process: a host that runs
    the FMU again after deleting the folder of its first run (as a master unpacking each run
    anew does: the FMU's modules stay loaded) keeps the kernel it had."""
    identity = KernelIdentity("the plant's compiled kernel", "the numpy model", "fsr_kernel_digest",
                              source_digest(), {"fsr_model_size": _Model})
    library = open_checked(path, identity, LOG)
    if library is None:
        return None
    pointer = ctypes.c_void_p
    library.fsr_acceleration.argtypes = [pointer] * 5
    library.fsr_advance.argtypes = [pointer] * 4 + [ctypes.c_double, ctypes.c_int, pointer]
    library.fsr_estimated_step.argtypes = [pointer] * 4 + [ctypes.c_double] + [pointer] * 5
    library.fsr_inverse_dynamics.argtypes = [pointer] * 5
    library.fsr_energy.argtypes = [pointer] * 3
    library.fsr_energy.restype = ctypes.c_double
    return library


# ---------------------------------------------------------------------------- use
class _Model(ctypes.Structure):
    """fsr_model of kernel.c."""

    _fields_ = [("parameters", ctypes.c_double * (3 * len(PARAMETER_GROUPS))),
                ("modal", ctypes.c_double * (N_Q * (4 + N_ELASTIC))),
                ("rate_modal", ctypes.c_double * (N_Q * 4)),
                ("mass_constant", ctypes.c_double * (N_Q * N_Q)),
                ("mass_scale", ctypes.c_double * (N_Q * N_Q)),
                ("load_map", ctypes.c_double * ((N_VELOCITY_COEFFICIENTS + N_Q + N_ELASTIC) * N_Q)),
                ("stiffness", ctypes.c_double * (N_ELASTIC * N_ELASTIC)),
                ("tableau", ctypes.c_double * (N_STAGES * N_STAGES)),
                ("weights", ctypes.c_double * N_STAGES),
                ("error5", ctypes.c_double * N_STAGES),
                ("error3", ctypes.c_double * N_STAGES),
                ("mass_coefficient", ctypes.c_int * (N_Q * N_Q)),
                ("damping", ctypes.c_double),
                ("rigid", ctypes.c_int)]


def _fill(field, values) -> None:
    np.ctypeslib.as_array(field)[:] = np.ravel(values)


class NativeDynamics:
    """qdd, inverse dynamics, energy and the Runge-Kutta steps of fsr.runge_kutta.DP8 of one
    robot (rigid or not, with its damping) by the kernel, for one configuration at a time
    (16,). Results equal the numpy model's to rounding."""

    def __init__(self, library: ctypes.CDLL, robot: Robot, rigid: bool, damping: float):
        self._library = library
        self._model = model = _Model()
        _fill(model.parameters, [getattr(robot, group) for group in PARAMETER_GROUPS])
        _fill(model.modal, robot._modal_functionals)
        _fill(model.rate_modal, robot._modal_rate_functionals)
        _fill(model.mass_constant, robot._M_constant_flat)
        _fill(model.mass_scale, robot._mass_entry_scale)
        _fill(model.load_map, robot._load_map)
        _fill(model.stiffness, robot.K[N_RIGID:, N_RIGID:])
        _fill(model.tableau, DP8.a)
        _fill(model.weights, DP8.b)
        _fill(model.error5, DP8.e5)
        _fill(model.error3, DP8.e3)
        _fill(model.mass_coefficient, robot._mass_entry_coefficient)
        model.damping, model.rigid = damping, int(rigid)
        self._buffers = np.zeros((10, N_Q))  # q, qd, F, qdd, q_new, qd_new, e5 (2 rows), e3 (2 rows)
        self._address = [self._buffers[i].ctypes.data for i in (0, 1, 2, 3, 4, 5, 6, 8)]
        self._model_address = ctypes.addressof(model)

    def acceleration(self, q, qd, F) -> tuple[np.ndarray, int]:
        """qdd (16,) of Eq. (19) at q, qd (16,) under F (16,), and the kernel's return code
        (OK; NOT_DEFINITE: M is not positive definite; NOT_FINITE: a non-finite input)."""
        self._buffers[:3] = q, qd, F
        code = self._library.fsr_acceleration(self._model_address, *self._address)
        return self._buffers[3].copy(), code

    def inverse_dynamics(self, q, qd, qdd) -> tuple[np.ndarray, int]:
        """Q = M qdd + h + K (q + damping qd) (16,) [N, N m] at q, qd (16,) for the acceleration
        qdd (16,), and the return code (see `acceleration`)."""
        self._buffers[:3] = q, qd, qdd
        code = self._library.fsr_inverse_dynamics(self._model_address, *self._address)
        return self._buffers[3].copy(), code

    def energy(self, q, qd) -> float:
        """T + V [J] at q, qd (16,), Eqs. (13)-(14)."""
        self._buffers[:2] = q, qd
        return self._library.fsr_energy(self._model_address, *self._address[:2])

    def advance(self, q, qd, F, T: float, n: int, qdd=None) -> tuple[np.ndarray, np.ndarray, int]:
        """n steps of T / n [s] from (q, qd) with F held; qdd: the acceleration at the
        start when known. -> q, qd (16,) and the return code (see `acceleration`)."""
        self._buffers[:3] = q, qd, F
        first = None
        if qdd is not None:
            self._buffers[3] = qdd
            first = self._address[3]
        code = self._library.fsr_advance(self._model_address, *self._address[:3], T, n, first)
        return self._buffers[0].copy(), self._buffers[1].copy(), code


    def estimated_step(self, q, qd, F, h: float, qdd):
        """One step of h [s] from (q, qd) (16,), whose acceleration under F is qdd -> q_new,
        qd_new (16,), the differences e5, e3 (2, 16) to the embedded results ([q, qd] parts)
        and the return code (see `acceleration`), as fsr.plant.PlantModel.step with estimate."""
        self._buffers[:4] = q, qd, F, qdd
        code = self._library.fsr_estimated_step(self._model_address, *self._address[:3], h, *self._address[3:])
        new = self._buffers[4:].copy()
        return new[0], new[1], new[2:4], new[4:6], code


def load(robot: Robot, rigid: bool = False, damping: float = 0.0, folder: Path = HERE) -> NativeDynamics | None:
    """The kernel for this robot when a current library is in folder, else None."""
    library = _library(folder / LIBRARY)
    return None if library is None else NativeDynamics(library, robot, rigid, damping)

