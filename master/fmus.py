"""What the master needs to know of each FMU: its variables and output dependencies."""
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


@dataclass(frozen=True)
class Variable:
    """One ScalarVariable. `feedthrough` (outputs only) is True when the output declares a
    dependency on at least one input (or declares none, meaning all, in FMI 2.0 terms);
    `start` is the start value as the model description writes it (None: none)."""

    name: str
    value_reference: int
    type: str
    causality: str
    variability: str
    feedthrough: bool
    start: str | None = None


@dataclass(frozen=True)
class FmuInterface:
    """An unpacked FMI 2.0 co-simulation FMU."""

    unzip_dir: Path
    guid: str
    model_identifier: str
    variables: dict[str, Variable]

    @property
    def has_inputs(self) -> bool:
        return any(v.causality == "input" for v in self.variables.values())


def load_fmu(fmu_path: Path, source: str, destination: Path) -> FmuInterface:
    """Unpack the FMU safely into `destination` and read its modelDescription.xml; SspError
    names `source` (and the line of the model description where known)."""
    unpack_archive(fmu_path, destination, shown_as=source)
    shown = f"{source}!{MODEL_DESCRIPTION}"
    root = read_xml(destination / MODEL_DESCRIPTION, shown)  # refuses DTDs, entities, encodings
    if root.tag != "fmiModelDescription" or root.get("fmiVersion") != "2.0":
        raise SspError([Problem(f"{shown}:{root.sourceline}", f"<{root.tag} fmiVersion="
                                f"{root.get('fmiVersion')!r}>: not an FMI 2.0 model description")])
    try:
        model = read_model_description(str(destination), validate=True)
    except ValidationError as error:  # the schema's and FMPy's own checks, one entry each
        raise SspError([_fmpy_problem(shown, problem) for problem in error.problems]) from error
    except Exception as error:  # FMPy raises bare Exception (and lets AttributeError, KeyError,
        # ValueError out of its attribute parsing) for descriptions it cannot read
        raise SspError([_fmpy_problem(shown, f"invalid ({type(error).__name__}: {error})")]) from error
    if model.coSimulation is None:
        raise SspError([Problem(shown, "not a co-simulation FMU (no CoSimulation element)")])
    identifier = model.coSimulation.modelIdentifier
    if not C_IDENTIFIER.fullmatch(identifier):
        raise SspError([Problem(shown, f"modelIdentifier {identifier!r} is not a C identifier")])
    _check_library(destination, source, identifier)
    return FmuInterface(unzip_dir=destination, guid=model.guid,
                        model_identifier=identifier, variables=_variables(model))


def _check_library(unzip_dir: Path, source: str, identifier: str) -> None:
    """SspError unless the FMU holds a shared library for this platform that at least begins
    as one (what a run would load; checked here so that validation says so)."""
    relative = f"binaries/{fmpy.platform}/{identifier}{fmpy.sharedLibraryExtension}"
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


def _variables(model) -> dict[str, Variable]:
    feedthrough = {unknown.variable.name: unknown.dependencies is None or len(unknown.dependencies) > 0
                   for unknown in model.outputs}
    return {v.name: Variable(name=v.name, value_reference=v.valueReference, type=v.type,
                             causality=v.causality, variability=v.variability,
                             feedthrough=feedthrough.get(v.name, False), start=v.start)
            for v in model.modelVariables}


def fmu_identity(fmu_path: Path, source: str, destination: Path) -> list[str]:
    """Which FMU this is, as "key: value" lines from its modelDescription.xml: model name,
    FMI version, version, generation tool, GUID, and each vendor annotation's tool with the
    attributes of its elements (a build digest, for example)."""
    unpack_archive(fmu_path, destination, shown_as=source)
    root = read_xml(destination / MODEL_DESCRIPTION, f"{source}!{MODEL_DESCRIPTION}")
    lines = [f"{key}: {root.get(attribute)}" for key, attribute in (
        ("model", "modelName"), ("FMI", "fmiVersion"), ("version", "version"),
        ("generation tool", "generationTool"), ("GUID", "guid")) if root.get(attribute) is not None]
    for tool in root.iterfind("VendorAnnotations/Tool"):
        details = ", ".join(f"{element.tag} {key}={value}" for element in tool for key, value in element.attrib.items())
        lines.append(f"annotation {tool.get('name')}: {details or '(no attributes)'}")
    return lines
