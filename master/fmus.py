"""What the master needs to know of each FMU: its FMI version, variables and output
dependencies. FMI 1.0, 2.0 and 3.0 co-simulation FMUs are read (through FMPy); what the
master cannot honour of them is refused here, with the place in the model description."""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import fmpy
from fmpy import read_model_description
from fmpy.model_description import ValidationError

from .archive import unpack_archive
from .errors import Problem, SspError
from .xmlio import one_line, read_xml

MODEL_DESCRIPTION = "modelDescription.xml"
# FMI 2.0: the modelIdentifier names the shared library binaries/<platform>/<id>.so, so it
# must stay a plain file name; a C identifier as the standard asks
C_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
FMPY_LINE = re.compile(r"\(line (\d+)")
# how a shared library of this platform begins (ELF; PE; Mach-O 64-bit or universal)
LIBRARY_MAGIC = {"linux": (b"\x7fELF",), "windows": (b"MZ",), "darwin": (b"\xcf\xfa\xed\xfe", b"\xca\xfe\xba\xbe")}
FMI_VERSIONS = ("1.0", "2.0", "3.0")
# the SSP/FMI 2.0 type class of each FMI 3.0 type (SSD connectors and SSV values use these)
TYPE_CLASS = {"Float64": "Real", "Float32": "Real", "Enumeration": "Enumeration",
              **{f"{sign}Int{bits}": "Integer" for sign in ("", "U") for bits in (8, 16, 32, 64)}}
# the types of scalars the master exchanges and records: FMI 1.0/2.0's and FMI 3.0's numbers,
# Booleans and Enumerations (not String, Binary, Clock)
EXCHANGED_TYPES = ("Real", "Integer", "Boolean", "Enumeration", *TYPE_CLASS)
# the integer range of each FMI type an Integer value can be set to
INTEGER_RANGES = {"Integer": (-2**31, 2**31 - 1), "Enumeration": (-2**31, 2**31 - 1),
                  **{f"Int{bits}": (-2**(bits - 1), 2**(bits - 1) - 1) for bits in (8, 16, 32, 64)},
                  **{f"UInt{bits}": (0, 2**bits - 1) for bits in (8, 16, 32, 64)}}


@dataclass(frozen=True)
class Variable:
    """One model variable. `type` is its SSP type class (Real, Integer, Boolean, String,
    Enumeration; FMI 3.0's Binary and Clock as they are), `fmi_type` the type the FMU
    declares (FMI 3.0: Float64, Int32, ...), `dimensions` its array sizes as written (FMI 3.0;
    () for a scalar). `feedthrough` (outputs only) is True when the output depends on at least
    one input; `declares_dependencies` False when it says nothing of them, which FMI reads as
    "depends on every input". `start` is the start value as written (None: none)."""

    name: str
    value_reference: int
    type: str
    causality: str
    variability: str
    feedthrough: bool
    start: str | None = None
    fmi_type: str = ""
    dimensions: tuple[str, ...] = ()
    declares_dependencies: bool = True

    @property
    def is_exchanged(self) -> bool:
        """Whether the master can exchange and record it: a scalar of EXCHANGED_TYPES."""
        return self.fmi_type in EXCHANGED_TYPES and not self.dimensions

    @property
    def is_integral(self) -> bool:
        """Whether its values are integers (Integer, Enumeration, Boolean as 0/1)."""
        return self.type in ("Integer", "Enumeration", "Boolean")


@dataclass(frozen=True)
class FmuInterface:
    """An unpacked co-simulation FMU: `fmi_version` is "1.0", "2.0" or "3.0"; `guid` its
    GUID (FMI 3.0: instantiation token)."""

    unzip_dir: Path
    guid: str
    model_identifier: str
    variables: dict[str, Variable]
    fmi_version: str

    @property
    def has_inputs(self) -> bool:
        return any(v.causality == "input" for v in self.variables.values())


def load_fmu(fmu_path: Path, source: str, destination: Path) -> FmuInterface:
    """Unpack the FMU safely into `destination` and read its modelDescription.xml; SspError
    names `source` (and the line of the model description where known)."""
    unpack_archive(fmu_path, destination, shown_as=source)
    shown = f"{source}!{MODEL_DESCRIPTION}"
    root = read_xml(destination / MODEL_DESCRIPTION, shown)  # refuses DTDs, entities, encodings
    version = root.get("fmiVersion")
    if root.tag != "fmiModelDescription" or version not in FMI_VERSIONS:
        raise SspError([Problem(f"{shown}:{root.sourceline}", f"<{root.tag} fmiVersion={version!r}>: "
                                f"not an FMI {', '.join(FMI_VERSIONS)} model description")])
    try:
        model = read_model_description(str(destination), validate=True)
    except ValidationError as error:  # the schema's and FMPy's own checks, one entry each
        raise SspError([_fmpy_problem(shown, problem) for problem in error.problems]) from error
    except Exception as error:  # FMPy raises bare Exception (and lets AttributeError, KeyError,
        # ValueError out of its attribute parsing) for descriptions it cannot read
        raise SspError([_fmpy_problem(shown, f"invalid ({type(error).__name__}: {error})")]) from error
    if model.coSimulation is None:
        raise SspError([Problem(shown, "not a co-simulation FMU (no "
                                f"{'Implementation' if version == '1.0' else 'CoSimulation'} element)")])
    problems = _unsupported(root, model, shown)
    if problems:
        raise SspError(problems)
    identifier = model.coSimulation.modelIdentifier
    if not C_IDENTIFIER.fullmatch(identifier):
        raise SspError([Problem(shown, f"modelIdentifier {identifier!r} is not a C identifier")])
    _check_library(destination, source, identifier, version)
    return FmuInterface(unzip_dir=destination, guid=model.guid, model_identifier=identifier,
                        variables=_variables(model, root), fmi_version=version)


def _unsupported(root, model, shown: str) -> list[Problem]:
    """What of this FMU the master cannot run: an FMI 1.0 FMU that needs its tool, FMI 3.0
    clocks (they need event mode)."""
    problems = []
    tool = root.find("Implementation/CoSimulation_Tool")
    if tool is not None:
        problems.append(Problem(f"{shown}:{tool.sourceline}", "CoSimulation_Tool: an FMI 1.0 FMU that "
                                "needs its simulation tool is not supported (only CoSimulation_StandAlone)"))
    clocks = [v for v in model.modelVariables if v.type == "Clock"]
    if clocks:
        problems.append(Problem(f"{shown}:{clocks[0].sourceline}", "FMI 3.0 clocks are not supported "
                                f"(they need event mode): {', '.join(v.name for v in clocks)}"))
    return problems


def _check_library(unzip_dir: Path, source: str, identifier: str, version: str) -> None:
    """SspError unless the FMU holds a shared library for this platform that at least begins
    as one (what a run would load; checked here so that validation says so)."""
    platform = fmpy.platform_tuple if version == "3.0" else fmpy.platform
    relative = f"binaries/{platform}/{identifier}{fmpy.sharedLibraryExtension}"
    library = unzip_dir / relative
    if not library.is_file():
        raise SspError([Problem(f"{source}!{relative}", "missing: the FMU has no binary for this platform")])
    with open(library, "rb") as file:
        head = file.read(4)
    if not head.startswith(LIBRARY_MAGIC.get(fmpy.system, (b"",))):
        raise SspError([Problem(f"{source}!{relative}", f"not a shared library of this platform "
                                f"({fmpy.system}): it begins with {head!r}")])


def _fmpy_problem(shown: str, text: str) -> Problem:
    """One of FMPy's messages as a Problem at its line, when it gives one."""
    line = FMPY_LINE.search(text)
    return Problem(f"{shown}:{line[1]}" if line else shown, one_line(text))


def _variables(model, root) -> dict[str, Variable]:
    dependencies = _output_dependencies(model, root)
    return {v.name: Variable(name=v.name, value_reference=v.valueReference,
                             type=TYPE_CLASS.get(v.type, v.type), causality=v.causality,
                             variability=v.variability,
                             feedthrough=v.causality == "output" and dependencies.get(v.name, []) != [],
                             start=None if v.start is None else str(v.start), fmi_type=v.type,
                             dimensions=tuple(str(d.start if d.start is not None else d.valueReference)
                                              for d in v.dimensions),
                             declares_dependencies=dependencies.get(v.name, []) is not None)
            for v in model.modelVariables}


def _output_dependencies(model, root) -> dict[str, list[str] | None]:
    """{output: the inputs it depends on, or None where the FMU does not say (FMI: on all)}.
    FMI 2.0 and 3.0 say it in ModelStructure (as FMPy reads it), FMI 1.0 in each output's
    DirectDependency element."""
    if root.get("fmiVersion") != "1.0":
        return {unknown.variable.name: None if unknown.dependencies is None
                else [v.name for v in unknown.dependencies] for unknown in model.outputs}
    found = {}
    for element in root.iterfind("ModelVariables/ScalarVariable[@causality='output']"):
        direct = element.find("DirectDependency")
        found[element.get("name")] = None if direct is None else [
            (name.text or "").strip() for name in direct.iterfind("Name")]
    return found


def fmu_identity(fmu_path: Path, source: str, destination: Path) -> list[str]:
    """Which FMU this is, as "key: value" lines from its modelDescription.xml: model name,
    FMI version, version, generation tool, GUID (FMI 3.0: instantiation token), and each vendor
    annotation's tool with the attributes of its elements (a build digest, for example)."""
    unpack_archive(fmu_path, destination, shown_as=source)
    root = read_xml(destination / MODEL_DESCRIPTION, f"{source}!{MODEL_DESCRIPTION}")
    lines = [f"{key}: {root.get(attribute)}" for key, attribute in (
        ("model", "modelName"), ("FMI", "fmiVersion"), ("version", "version"),
        ("generation tool", "generationTool"), ("GUID", "guid"), ("instantiation token", "instantiationToken"))
        if root.get(attribute) is not None]
    for tool in root.iterfind("VendorAnnotations/Tool"):
        details = ", ".join(f"{element.tag} {key}={value}" for element in tool for key, value in element.attrib.items())
        lines.append(f"annotation {tool.get('name')}: {details or '(no attributes)'}")
    return lines
