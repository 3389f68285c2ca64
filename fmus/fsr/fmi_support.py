"""What every FMU of the project shares: array-backed variables and a correct ModelStructure.

pythonfmu declares scalar variables one by one and writes a ModelStructure without
dependencies (which FMI 2.0 reads as "depends on every input") and without
InitialUnknowns. This base class

* backs every Real variable by one float64 buffer indexed by value reference, so that a
  vector such as ``q[1..16]`` is a numpy view the model code reads and writes directly,
  and ``fmi2GetReal``/``fmi2SetReal`` are a single fancy-indexing operation (each distinct
  list of value references is converted to an index array and checked once);
* writes ``ModelStructure/Outputs`` and ``InitialUnknowns`` with explicit dependencies:
  none for a plant (no direct feedthrough), every input for a sampled controller, whose
  commands for [t_k, t_k+1) are computed in doStep(t_k) from the inputs set at t_k.

It also owns the error protocol, with the project's FMI binary (fmus/binary): subclasses
implement `initialise()` and `step(t, h)` instead of the pythonfmu callbacks. A problem found
at initialisation (an invalid parameter) raises out of exit_initialization_mode, which the
binary returns as fmi2Error with the message; a failed step is logged with a message naming
the time and returns fmi2Discard. The binary reads and writes Real variables directly in
`fmi_real_buffer`, except those listed in `fmi_real_read_hooks` (read through get_real).

It is the only module of ``fsr`` that knows FMI; the model modules never import it.
"""
from __future__ import annotations

import uuid
from dataclasses import fields
from xml.etree.ElementTree import Element, SubElement

import numpy as np
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status

from .robot import Robot, RobotParameters

ROBOT_PARAMETER_UNITS = {"m": "kg", "L": "m", "I": "kg m^2", "E": "N m^2"}  # by first letter
CAPACITY = 2048  # value references per FMU; far above what any FMU here declares
MAX_REMEMBERED_LISTS = 64  # distinct value-reference lists of get_real/set_real kept converted


class ArraySlave(Fmi2Slave):
    """Base of the project's FMUs. Subclasses declare variables with `real_vector`,
    `real_scalar` and `integer_parameter`, and set FEEDTHROUGH."""

    #: the FMI log categories: pythonfmu's, and one per `log_category` of an expected error
    log_categories = {**Fmi2Slave.log_categories,
                      "divergence": "the state or an output stopped being finite (the run diverged)"}

    #: True when outputs are computed in doStep from the inputs set before it (sampled
    #: controllers); False when outputs depend only on the internal state (the plant).
    FEEDTHROUGH = False

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._buffer = np.zeros(CAPACITY)
        self._is_real = np.zeros(CAPACITY, dtype=bool)
        self._indices_of: dict[tuple, np.ndarray] = {}  # see _real_indices
        #: value references whose get_real computes the value (the binary asks Python for them)
        self.fmi_real_read_hooks: set[int] = set()

    @property
    def fmi_real_buffer(self) -> np.ndarray:
        """Every Real variable's value at its value reference, for the FMI binary."""
        return self._buffer

    # ------------------------------------------------------------------ declaration
    def real_vector(self, name: str, size: int, causality: Fmi2Causality, description: str,
                    start=0.0, variability: Fmi2Variability | None = None) -> np.ndarray:
        """Declare name[1..size] (1-based, structured naming) and return its view (size,)."""
        first = len(self.vars)
        if first + size > CAPACITY:
            raise ValueError(f"{name}: more than {CAPACITY} variables in one FMU")
        view = self._buffer[first:first + size]
        view[:] = start
        variability = variability or _default_variability(causality)
        for i in range(size):
            vr = first + i
            self._is_real[vr] = True
            self.register_variable(Real(
                f"{name}[{i + 1}]", causality=causality, variability=variability,
                description=description, getter=_element_getter(self._buffer, vr),
                setter=_element_setter(self._buffer, vr)))
        return view

    def real_scalar(self, name: str, causality: Fmi2Causality, description: str,
                    start: float = 0.0, variability: Fmi2Variability | None = None) -> np.ndarray:
        """Declare one Real; returns a (1,) view so that the FMU code can write view[0]."""
        vr = len(self.vars)
        view = self._buffer[vr:vr + 1]
        view[0] = start
        self._is_real[vr] = True
        self.register_variable(Real(
            name, causality=causality,
            variability=variability or _default_variability(causality),
            description=description, getter=_element_getter(self._buffer, vr),
            setter=_element_setter(self._buffer, vr)))
        return view

    def robot_parameters(self, role: str) -> None:
        """Declare the robot parameters m0 .. EI2 of Eq. (65) (defaults: the paper's) as Real
        parameters; `role` says whose robot they describe (the plant, a design model)."""
        defaults = RobotParameters()
        self._robot_parameters = {
            f.name: self.real_scalar(f.name, Fmi2Causality.parameter,
                                     f"{role} {f.name} [{ROBOT_PARAMETER_UNITS[f.name[0]]}], Eq. (65)",
                                     start=getattr(defaults, f.name))
            for f in fields(RobotParameters)}

    def robot(self) -> Robot:
        """The Robot of the declared parameters; ModelParameterError names a bad one."""
        return Robot(RobotParameters(**{name: float(view[0]) for name, view in self._robot_parameters.items()}))

    def integer_parameter(self, name: str, start: int, description: str) -> None:
        """Declare a fixed Integer parameter stored as attribute `name`."""
        setattr(self, name, int(start))
        self.register_variable(Integer(
            name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
            description=description))

    # ------------------------------------------------------------------ fast access
    def get_real(self, vrs):
        return self._buffer[self._real_indices(vrs)].tolist()

    def set_real(self, vrs, values):
        self._buffer[self._real_indices(vrs)] = values

    def _real_indices(self, vrs):
        """vrs as an index array into the buffer, checked to name Reals; a master passes the
        same few lists every step, so each distinct list is converted and checked once."""
        key = tuple(vrs)
        indices = self._indices_of.get(key)
        if indices is None:
            indices = np.asarray(key, dtype=np.intp)
            if not self._is_real[indices].all():
                raise TypeError(f"{self.instance_name}: a value reference in {vrs} is not a Real")
            if len(self._indices_of) < MAX_REMEMBERED_LISTS:
                self._indices_of[key] = indices
        return indices

    # ------------------------------------------------------------------ error protocol
    #: what a failing initialise() or step() may raise; anything else is a programming error
    EXPECTED_ERRORS = (ValueError, ArithmeticError, np.linalg.LinAlgError)

    def initialise(self) -> None:
        """Read the parameters, check them (raise ValueError with a message naming the
        parameter), and set the initial outputs."""

    def step(self, current_time: float, step_size: float) -> None:
        """Advance over [current_time, current_time + step_size] [s]; raise one of
        EXPECTED_ERRORS with a message on failure."""
        raise NotImplementedError

    def exit_initialization_mode(self):
        self.initialise()  # an invalid parameter raises: fmi2Error with its message

    def do_step(self, current_time, step_size):
        if not step_size > 0:
            return self.fail(f"step size {step_size} at t = {current_time:.9g} s: must be > 0")
        try:
            self.step(current_time, step_size)
        except self.EXPECTED_ERRORS as error:
            return self.fail(f"the step from t = {current_time:.9g} s to "
                             f"{current_time + step_size:.9g} s failed: {error}",
                             getattr(error, "log_category", None))
        return True

    def fail(self, message: str, category: str | None = None) -> bool:
        """Log `message` as an error, in `category` (one of log_categories; None: pythonfmu's
        by status), and return False: pythonfmu's doStep then returns fmi2Discard."""
        self.log(f"{self.instance_name}: {message}", Fmi2Status.error, category)
        return False

    # ------------------------------------------------------------------ model description
    def to_xml(self, model_options=None):
        root = super().to_xml(model_options or {})
        _identify_build(root)
        structure = root.find("ModelStructure")
        for child in list(structure):
            structure.remove(child)
        variables = list(self.vars.values())
        outputs = [i + 1 for i, v in enumerate(variables) if v.causality == Fmi2Causality.output]
        inputs = [i + 1 for i, v in enumerate(variables) if v.causality == Fmi2Causality.input]
        dependencies = " ".join(map(str, inputs)) if self.FEEDTHROUGH else ""
        if outputs:
            _unknowns(SubElement(structure, "Outputs"), outputs, dependencies)
            _unknowns(SubElement(structure, "InitialUnknowns"), outputs, dependencies)
        return root


def _identify_build(root: Element) -> None:
    """Say which build this is, when `master build` staged the package (its module _build):
    version and generationTool, the digest of the sources in a vendor annotation, and a GUID
    that is a function of the digest (the same sources give the same GUID)."""
    try:
        from . import _build
    except ImportError:  # the package as it is in the source tree: pythonfmu's own identity
        return
    root.set("version", _build.VERSION)
    root.set("generationTool", f"{_build.TOOL} {_build.VERSION} with {root.get('generationTool', 'PythonFMU')}")
    root.set("guid", "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"urn:{_build.TOOL}:{root.get('modelName')}:"
                                                            f"{_build.DIGEST}")) + "}")
    annotations = root.find("VendorAnnotations")
    if annotations is None:
        annotations = Element("VendorAnnotations")
        root.insert(list(root).index(root.find("ModelVariables")), annotations)
    tool = SubElement(annotations, "Tool", attrib={"name": _build.TOOL})
    SubElement(tool, "Build", attrib={"version": _build.VERSION, "digest": _build.DIGEST})


def _unknowns(parent: Element, indices: list[int], dependencies: str) -> None:
    for index in indices:
        SubElement(parent, "Unknown", attrib={"index": str(index), "dependencies": dependencies})


def _default_variability(causality: Fmi2Causality) -> Fmi2Variability:
    if causality == Fmi2Causality.parameter:
        return Fmi2Variability.fixed
    return Fmi2Variability.continuous


def _element_getter(buffer: np.ndarray, vr: int):
    return lambda: float(buffer[vr])


def _element_setter(buffer: np.ndarray, vr: int):
    def setter(value):
        buffer[vr] = value
    return setter
