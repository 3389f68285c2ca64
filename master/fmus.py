"""What the master needs to know of each FMU: its variables and output dependencies."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from fmpy import read_model_description

from .archive import unpack_archive
from .errors import Problem, SspError
from .xmlio import read_xml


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
    """Unpack the FMU safely into `destination` and read its modelDescription.xml."""
    unpack_archive(fmu_path, destination)
    description_file = destination / "modelDescription.xml"
    read_xml(description_file, f"{source}!modelDescription.xml")  # refuses DTDs and entities
    try:
        model = read_model_description(str(destination), validate=True)
    except Exception as error:  # FMPy raises bare Exception for invalid model descriptions
        raise SspError([Problem(f"{source}!modelDescription.xml", f"invalid ({error})")]) from error
    if model.fmiVersion != "2.0" or model.coSimulation is None:
        raise SspError([Problem(source, "not an FMI 2.0 co-simulation FMU")])
    return FmuInterface(unzip_dir=destination, guid=model.guid,
                        model_identifier=model.coSimulation.modelIdentifier,
                        variables=_variables(model))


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
    unpack_archive(fmu_path, destination)
    root = read_xml(destination / "modelDescription.xml", f"{source}!modelDescription.xml")
    lines = [f"{key}: {root.get(attribute)}" for key, attribute in (
        ("model", "modelName"), ("FMI", "fmiVersion"), ("version", "version"),
        ("generation tool", "generationTool"), ("GUID", "guid")) if root.get(attribute) is not None]
    for tool in root.iterfind("VendorAnnotations/Tool"):
        details = ", ".join(f"{element.tag} {key}={value}" for element in tool for key, value in element.attrib.items())
        lines.append(f"annotation {tool.get('name')}: {details or '(no attributes)'}")
    return lines
