"""Reading an SSP 1.0 scenario (an .ssp archive or an unpacked folder) into a SystemDescription.

Accepted subset (anything else is reported, never ignored):
* one ssd:System of ssd:Component elements of type application/x-fmu-sharedlibrary whose
  source is a relative path inside the scenario (by convention resources/<name>.fmu), each
  connector name declared once per component;
* ssd:Connection between component connectors, optionally with ssc:LinearTransformation;
* component ssd:ParameterBinding with inline ssv:ParameterSet or a source .ssv file resolved
  against the SSD (no prefix, no sourceBase="component", no ssm:ParameterMapping), both checked
  against the SSV schema, values of type Real, Integer (32 bits), Boolean, String;
* ssd:DefaultExperiment startTime/stopTime, and the fixed step in an annotation (on the
  root or on DefaultExperiment) of type ``org.fsr-cosim.master`` (element
  ``master:FixedStep`` with ``stepSize`` and optional ``algorithm``, namespace MASTER_NS, with
  optional ``master:Coupling component="NAME" delay="D" rate="M"`` children)
  or ``com.opensimulationplatform`` (``osp:FixedStepAlgorithm`` with ``baseStepSize``).
The SSD read is SystemStructure.ssd in the scenario's root or, chosen by name, another .ssd file
of the root (SSP 1.0's variants of the system). Other files are allowed (and noted): from an
archive only the chosen SSD and the files it references are extracted, after every entry has
been checked (master.archive). A folder holds no symbolic links.
"""
from __future__ import annotations

import math
import os
from dataclasses import replace
from pathlib import Path, PurePosixPath

from lxml import etree

from .algorithms import ALGORITHMS
from .archive import CheckedArchive
from .description import (DEFAULT_VARIANT, Component, Connection, Connector, CouplingOption, Parameter,
                          ParameterValue, StepSetting, SystemDescription)
from .errors import Problem, SspError
from .xmlio import read_xml, schema_problems, tag, where

SSD_NAME = DEFAULT_VARIANT
SSD_SUFFIX = ".ssd"
MASTER_ANNOTATION = "org.fsr-cosim.master"
MASTER_NS = "urn:fsr-cosim:master:1"
OSP_ANNOTATION = "com.opensimulationplatform"
FMU_TYPE = "application/x-fmu-sharedlibrary"
PARAMETER_SET_TYPE = "application/x-ssp-parameter-set"
VALUE_TYPES = ("Real", "Integer", "Boolean", "String")
INTEGER_MIN, INTEGER_MAX = -2**31, 2**31 - 1  # fmi2Integer is a C int


class ScenarioFiles:
    """The files of an unpacked scenario folder `root`, found by their path relative to it
    (refusing absolute paths, escapes, links and missing files); `shown` names the scenario.
    A context manager, as ArchiveFiles is."""

    not_read = "not read"  # what happens to a file the SSD does not reference

    def __init__(self, root: Path, shown: str):
        self.root, self.shown = root, shown

    def variants(self) -> tuple[str, ...]:
        """The .ssd files of the root, SystemStructure.ssd first, the others by name."""
        return _variant_order(p.name for p in self.root.iterdir()
                              if p.name.endswith(SSD_SUFFIX) and (p.is_symlink() or p.is_file()))

    def locate(self, relative: str | None, what: str) -> str:
        """`relative` normalized (``a/./b`` as ``a/b``) if it names a file of the scenario;
        SspError naming `what` otherwise."""
        name = _relative_name(relative, what)
        path = self.path(name)
        try:
            if any(p.is_symlink() for p in [path, *path.parents]
                   if p.is_relative_to(self.root) and p != self.root):
                raise SspError([Problem(what, "is a symbolic link")])
            if not path.is_file():
                raise SspError([Problem(what, "missing from the scenario")])
        except OSError as error:  # a name too long for the file system, and the like
            raise SspError([Problem(what, f"cannot be looked up ({error.strerror})")]) from error
        return name

    def path(self, name: str) -> Path:
        """The file of a name `locate` returned."""
        return self.root.joinpath(*PurePosixPath(name).parts)

    def others(self, referenced: set[str], ssd: str) -> tuple[list[Problem], list[Problem]]:
        """(problems, notes): the links of the folder (refused), and a note for each file that
        is neither referenced nor a variant (an .ssd file of the root)."""
        problems, notes, variants = [], [], set(self.variants())
        for path in sorted(_walk(self.root)):
            shown = path.relative_to(self.root).as_posix()
            if path.is_symlink():
                problems.append(Problem(shown, "symbolic links are not allowed in a scenario"))
            elif path.is_file() and shown not in referenced and shown not in variants:
                notes.append(Problem(shown, f"not referenced by {ssd} ({self.not_read})"))
        return problems, notes

    def close(self) -> None:
        """Nothing to release for a folder."""

    def __enter__(self) -> "ScenarioFiles":
        return self

    def __exit__(self, *exception) -> None:
        self.close()


class ArchiveFiles(ScenarioFiles):
    """The files of an .ssp archive, every entry checked first (CheckedArchive, SspError),
    each file written into `destination` only when asked for (`path`)."""

    not_read = "not extracted"

    def __init__(self, archive: Path, destination: Path):
        self.archive = CheckedArchive(archive, destination)  # its problems name archive.name
        super().__init__(destination, str(archive))

    def variants(self) -> tuple[str, ...]:
        return _variant_order(n for n in self.archive.names if "/" not in n and n.endswith(SSD_SUFFIX))

    def locate(self, relative: str | None, what: str) -> str:
        name = _relative_name(relative, what)
        if name not in self.archive.names:
            raise SspError([Problem(what, "missing from the scenario")])
        return name

    def path(self, name: str) -> Path:
        return self.archive.extract(name)

    def others(self, referenced: set[str], ssd: str) -> tuple[list[Problem], list[Problem]]:
        variants = set(self.variants())
        return [], [Problem(name, f"not referenced by {ssd} ({self.not_read})")
                    for name in sorted(self.archive.names) if name not in referenced and name not in variants]

    def close(self) -> None:
        self.archive.close()


def open_scenario(scenario: Path, workdir: Path) -> ScenarioFiles:
    """The files of `scenario`: a folder as it is, an .ssp archive checked and then extracted
    on demand into workdir/ssp. Use it as a context manager (the archive stays open)."""
    if scenario.is_dir():
        return ScenarioFiles(scenario, str(scenario))
    if not scenario.is_file():
        raise SspError([Problem(str(scenario), "no such scenario file or folder")])
    return ArchiveFiles(scenario, workdir / "ssp")


def choose_variant(files: ScenarioFiles, variant: str | None) -> str:
    """The SSD file to read: SystemStructure.ssd when `variant` is None, else the .ssd file of
    the root that `variant` names, by file name or stem; SspError naming the scenario and its
    variants when there is none such, or when `variant` is not a plain file name."""
    variants = files.variants()
    listed = ", ".join(variants) or "none"
    if variant is None:
        if SSD_NAME in variants or not variants:
            return SSD_NAME  # when missing, reading it says so
        raise SspError([Problem(files.shown, f"no {SSD_NAME} in the scenario's root, but other .ssd files: "
                                             f"{listed} (choose one with --variant)")])
    if not _is_plain_name(variant):
        raise SspError([Problem(f"--variant {variant}", "must be the file name of an .ssd file in the "
                                                        "scenario's root (no path)")])
    name = variant if variant.endswith(SSD_SUFFIX) else variant + SSD_SUFFIX
    if name not in variants:
        raise SspError([Problem(f"--variant {variant}", f"scenario {files.shown} has no variant {name} "
                                                        f"(its variants: {listed})")])
    return name


def read_system(files: ScenarioFiles | Path, name: str, variant: str | None = None) -> SystemDescription:
    """Read and check the scenario's SSD (SystemStructure.ssd, or the variant named) and the
    files it references; SspError lists every problem. `files` may be a folder's path."""
    description, problems = read_system_leniently(files, name, variant)
    if problems:
        raise SspError(problems)
    return description


def read_system_leniently(files: ScenarioFiles | Path, name: str,
                          variant: str | None = None) -> tuple[SystemDescription, list[Problem]]:
    """The description and the problems found in it, so that later checks can add theirs.
    Raises SspError at once when the SSD cannot be read at all (no such variant, XML,
    namespace, schema)."""
    if not isinstance(files, ScenarioFiles):
        files = ScenarioFiles(files, str(files))
    ssd_name = choose_variant(files, variant)
    document = read_xml(files.path(files.locate(ssd_name, ssd_name)), ssd_name)
    expected = tag("ssd", "SystemStructureDescription")
    if document.tag != expected:
        raise SspError([Problem(where(ssd_name, document),
                                f"root element is {document.tag}, expected {expected}")])
    problems = schema_problems(document, "SystemStructureDescription.xsd", ssd_name)
    if problems:
        raise SspError(problems)
    reader = _SsdReader(files, ssd_name)
    description = reader.read(document, name)
    links, notes = files.others(reader.referenced, ssd_name)
    description = replace(description, variants=files.variants(), notes=tuple(notes))
    return description, reader.problems + links


class _SsdReader:
    """Collects the description and every problem of one SSD in one pass."""

    def __init__(self, files: ScenarioFiles, ssd: str):
        self.files, self.root, self.ssd = files, files.root, ssd
        self.problems: list[Problem] = []
        self.referenced: set[str] = {ssd}

    def problem(self, element: etree._Element, message: str, file: str | None = None) -> None:
        self.problems.append(Problem(where(file or self.ssd, element), message))

    def read(self, document: etree._Element, name: str) -> SystemDescription:
        system = document.find(tag("ssd", "System"))
        for unsupported in ("ParameterBindings", "SignalDictionaries"):
            for element in system.findall(tag("ssd", unsupported)):
                self.problem(element, f"system-level ssd:{unsupported} are not supported")
        components = self.components(system)
        experiment = document.find(tag("ssd", "DefaultExperiment"))
        start, stop = self.experiment(experiment)
        return SystemDescription(
            name=name, root=self.root, components=components,
            connections=self.connections(system),
            parameters=tuple(p for c in system.iterfind(f"{tag('ssd', 'Elements')}/{tag('ssd', 'Component')}")
                             for p in self.bindings(c)),
            start_time=start, stop_time=stop, step=self.step_setting(document, experiment),
            variant=self.ssd)

    # ----------------------------------------------------------------- components
    def components(self, system: etree._Element) -> tuple[Component, ...]:
        elements = system.find(tag("ssd", "Elements"))
        if elements is None:
            self.problem(system, "the system has no ssd:Elements")
            return ()
        found: dict[str, Component] = {}
        for element in elements:
            if element.tag != tag("ssd", "Component"):
                self.problem(element, f"{etree.QName(element).localname} elements are not supported "
                                      "(only ssd:Component)")
                continue
            component = self.component(element)
            if component.name in found:
                self.problem(element, f"component name {component.name!r} used twice")
            found[component.name] = component
        return tuple(found.values())

    def component(self, element: etree._Element) -> Component:
        name, source = element.get("name"), element.get("source")
        kind = element.get("type", FMU_TYPE)
        if kind != FMU_TYPE:
            self.problem(element, f"component {name}: type {kind!r} is not supported (only {FMU_TYPE})")
        if element.get("implementation", "any") not in ("any", "CoSimulation"):
            self.problem(element, f"component {name}: implementation {element.get('implementation')} "
                                  "is not supported (only CoSimulation)")
        path = self.referenced_file(element, source, f"component {name} source")
        connectors: dict[str, Connector] = {}
        for child in element.iterfind(f"{tag('ssd', 'Connectors')}/{tag('ssd', 'Connector')}"):
            connector = self.connector(child)
            if connector.name in connectors:
                self.problem(child, f"component {name}: connector {connector.name!r} declared twice "
                                    f"(first at {connectors[connector.name].location})")
                continue
            connectors[connector.name] = connector
        return Component(name=name, source=source, fmu_path=path, connectors=tuple(connectors.values()),
                         location=where(self.ssd, element))

    def connector(self, element: etree._Element) -> Connector:
        types = [etree.QName(child).localname for child in element
                 if etree.QName(child).namespace == etree.QName(tag("ssc", "Real")).namespace]
        return Connector(name=element.get("name"), kind=element.get("kind"),
                         type=types[0] if types else None, location=where(self.ssd, element))

    def referenced_file(self, element: etree._Element, relative: str, what: str) -> Path:
        """Resolve a file reference inside the scenario, recording it as referenced (and, from
        an archive, extracting it)."""
        try:
            name = self.files.locate(relative, f"{what} {relative!r}")
        except SspError as error:
            self.problems.extend(Problem(where(self.ssd, element), f"{p.location} {p.message}")
                                 for p in error.problems)
            return self.root / "missing"
        self.referenced.add(name)
        return self.files.path(name)

    # ----------------------------------------------------------------- connections
    def connections(self, system: etree._Element) -> tuple[Connection, ...]:
        return tuple(filter(None, (self.connection(element) for element in
                                   system.iterfind(f"{tag('ssd', 'Connections')}/{tag('ssd', 'Connection')}"))))

    def connection(self, element: etree._Element) -> Connection | None:
        start, end = element.get("startElement"), element.get("endElement")
        if start is None or end is None:
            self.problem(element, "connections to the system's own connectors are not supported")
            return None
        factor, offset = 1.0, 0.0
        for child in element:
            local = etree.QName(child).localname
            if child.tag == tag("ssc", "LinearTransformation"):
                factor = self.finite(child, child.get("factor", "1"), "factor")
                offset = self.finite(child, child.get("offset", "0"), "offset")
            elif local.endswith("Transformation"):
                self.problem(child, f"ssc:{local} is not supported (only ssc:LinearTransformation)")
        return Connection(start_element=start, start_connector=element.get("startConnector"),
                          end_element=end, end_connector=element.get("endConnector"),
                          factor=factor, offset=offset, location=where(self.ssd, element))

    def finite(self, element: etree._Element, text: str, what: str, file: str | None = None) -> float:
        """`text` as a finite float; records a problem and returns nan otherwise."""
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not math.isfinite(value):
            self.problem(element, f"{what} {text!r} is not a finite number", file)
        return value

    # ----------------------------------------------------------------- parameters
    def bindings(self, component: etree._Element) -> list[Parameter]:
        found = []
        for binding in component.iterfind(f"{tag('ssd', 'ParameterBindings')}/{tag('ssd', 'ParameterBinding')}"):
            found.extend(self.binding(component.get("name"), binding))
        return found

    def binding(self, component: str, binding: etree._Element) -> list[Parameter]:
        if binding.get("prefix"):
            self.problem(binding, "ParameterBinding prefix is not supported")
        if binding.get("type", PARAMETER_SET_TYPE) != PARAMETER_SET_TYPE:
            self.problem(binding, f"ParameterBinding type {binding.get('type')!r} is not supported")
        if binding.find(tag("ssd", "ParameterMapping")) is not None:
            self.problem(binding, "ssd:ParameterMapping is not supported")
        if binding.get("sourceBase", "SSD") != "SSD":
            self.problem(binding, f"ParameterBinding sourceBase {binding.get('sourceBase')!r} is not "
                                  "supported (only SSD)")
        source = binding.get("source")
        values = binding.find(tag("ssd", "ParameterValues"))
        if source is not None:
            if values is not None:
                self.problem(values, "ParameterBinding has both a source and ssd:ParameterValues")
            return self.parameter_file(component, binding, source)
        parameter_set = None if values is None else values.find(tag("ssv", "ParameterSet"))
        if parameter_set is None:
            self.problem(binding, "ParameterBinding has neither a source nor an inline ssv:ParameterSet")
            return []
        # the SSD schema admits any content here (XML Schema 1.0 cannot say ssv:ParameterSet)
        problems = schema_problems(parameter_set, "SystemStructureParameterValues.xsd", self.ssd)
        if problems:
            self.problems.extend(problems)
            return []
        return self.parameter_set(component, parameter_set, self.ssd)

    def parameter_file(self, component: str, binding: etree._Element, source: str) -> list[Parameter]:
        path = self.referenced_file(binding, source, "parameter file")
        if not path.is_file():
            return []
        try:
            document = read_xml(path, source)
        except SspError as error:
            self.problems.extend(error.problems)
            return []
        if document.tag != tag("ssv", "ParameterSet"):
            self.problem(document, f"root element is {document.tag}, expected {tag('ssv', 'ParameterSet')}",
                         source)
            return []
        problems = schema_problems(document, "SystemStructureParameterValues.xsd", source)
        if problems:
            self.problems.extend(problems)
            return []
        return self.parameter_set(component, document, source)

    def parameter_set(self, component: str, parameter_set: etree._Element, file: str) -> list[Parameter]:
        found: dict[str, Parameter] = {}
        for element in parameter_set.iterfind(f"{tag('ssv', 'Parameters')}/{tag('ssv', 'Parameter')}"):
            name = element.get("name")
            if name in found:
                self.problem(element, f"parameter {name!r} given twice in one set (first at "
                                      f"{found[name].location})", file)
                continue
            typed = next((child for child in element
                          if child.tag in {tag("ssv", t) for t in VALUE_TYPES}), None)
            if typed is None:
                self.problem(element, f"parameter {name}: only {', '.join(VALUE_TYPES)} "
                                      "values are supported", file)
                continue
            value_type = etree.QName(typed).localname
            value = self.parameter_value(typed, value_type, name, file)
            found[name] = Parameter(component=component, name=name, type=value_type, value=value,
                                    location=where(file, element))
        return list(found.values())

    def parameter_value(self, element: etree._Element, value_type: str, name: str,
                        file: str) -> ParameterValue:
        text = element.get("value", "")
        try:
            return parse_value(value_type, text)
        except ValueError as error:
            self.problem(element, f"parameter {name}: {error}", file)
            return text

    # ----------------------------------------------------------------- experiment
    def experiment(self, experiment: etree._Element | None) -> tuple[float, float | None]:
        if experiment is None:
            return 0.0, None
        start = self.finite(experiment, experiment.get("startTime", "0"), "startTime")
        stop_text = experiment.get("stopTime")
        stop = None if stop_text is None else self.finite(experiment, stop_text, "stopTime")
        return start, stop

    def step_setting(self, document: etree._Element,
                     experiment: etree._Element | None) -> StepSetting | None:
        """The master's own annotation wins over OSP's; both may sit on the root or on
        DefaultExperiment."""
        holders = [document] + ([experiment] if experiment is not None else [])
        annotations = [a for holder in holders
                       for a in holder.iterfind(f"{tag('ssd', 'Annotations')}/{tag('ssc', 'Annotation')}")]
        for annotation_type, element_name, attribute, shown in (
                (MASTER_ANNOTATION, f"{{{MASTER_NS}}}FixedStep", "stepSize", "master:FixedStep"),
                (OSP_ANNOTATION, "FixedStepAlgorithm", "baseStepSize", "osp:FixedStepAlgorithm")):
            for annotation in annotations:
                if annotation.get("type") == annotation_type:
                    setting = self.step_from(annotation, element_name, attribute)
                    if setting is not None:
                        return replace(setting, annotation=annotation_type, element=shown)
        return None

    def step_from(self, annotation: etree._Element, element_name: str,
                  attribute: str) -> StepSetting | None:
        matches = [e for e in annotation.iter()  # elements only: see xmlio.read_xml
                   if e.tag == element_name or etree.QName(e).localname == element_name]
        if not matches:
            self.problem(annotation, f"annotation {annotation.get('type')} has no {element_name} element")
            return None
        element = matches[0]
        step = self.finite(element, element.get(attribute, ""), attribute)
        if math.isfinite(step) and step <= 0:
            self.problem(element, f"{attribute} {step!r} must be > 0")
        algorithm = element.get("algorithm")
        if algorithm is not None and algorithm not in ALGORITHMS:
            self.problem(element, f"algorithm {algorithm!r} is not one of {', '.join(sorted(ALGORITHMS))}")
        delays, rates = self.couplings([e for e in element if e.tag == f"{{{MASTER_NS}}}Coupling"])
        return StepSetting(step_size=step, algorithm=algorithm, location=where(self.ssd, element),
                           delays=delays, rates=rates)

    def couplings(self, elements: list[etree._Element]) -> tuple[tuple[CouplingOption, ...], ...]:
        """(delays, rates) of the master:Coupling elements: their delay and rate attributes
        (checked by the plan against the system, like the command line's)."""
        found = {"delay": [], "rate": []}
        for element in elements:
            component = element.get("component")
            if component is None:
                self.problem(element, "master:Coupling has no component attribute")
                continue
            for kind, options in found.items():
                if element.get(kind) is not None:
                    options.append(CouplingOption(component, element.get(kind), where(self.ssd, element)))
        return tuple(found["delay"]), tuple(found["rate"])


def parse_value(value_type: str, text: str,
                integer_range: tuple[int, int] | None = None) -> ParameterValue:
    """Convert `text` to the Python value of an FMI/SSV `value_type`; ValueError if it is not one
    (Real values must be finite; integers within `integer_range`, default FMI 2.0's 32 bits)."""
    if value_type == "Real":
        try:
            value = float(text)
        except ValueError:
            raise ValueError(f"{text!r} is not a number") from None
        if not math.isfinite(value):
            raise ValueError(f"{text!r} is not a finite number")
        return value
    if value_type in ("Integer", "Enumeration"):
        try:
            value = int(text)
        except ValueError:
            raise ValueError(f"{text!r} is not an integer") from None
        low, high = integer_range or (INTEGER_MIN, INTEGER_MAX)
        if not low <= value <= high:
            raise ValueError(f"{text!r} is outside the range [{low}, {high}]")
        return value
    if value_type == "Boolean":
        if text.strip().lower() not in ("true", "false", "1", "0"):
            raise ValueError(f"{text!r} is not a boolean (true, false, 1, 0)")
        return text.strip().lower() in ("true", "1")
    return text


def _relative_name(relative: str | None, what: str) -> str:
    """`relative` as a normalized POSIX path inside the scenario; SspError for an empty,
    absolute or escaping path (or one with backslashes or a drive's colon)."""
    if not relative:
        raise SspError([Problem(what, "empty path")])
    pure = PurePosixPath(relative)
    if pure.is_absolute() or ".." in pure.parts or "\\" in relative or ":" in relative:
        raise SspError([Problem(what, "must be a relative path inside the scenario")])
    return pure.as_posix()


def _is_plain_name(name: str) -> bool:
    """A file name of the root: not empty, no folder, no escape, no drive, no NUL."""
    return bool(name) and name not in (".", "..") and not any(c in name for c in "/\\:\0")


def _variant_order(names) -> tuple[str, ...]:
    found = set(names)
    return tuple(sorted(found, key=lambda n: (n != SSD_NAME, n)))


def _walk(root: Path) -> list[Path]:
    """Every entry below root, without following links to folders."""
    return [Path(folder, name) for folder, folders, files in os.walk(root, followlinks=False)
            for name in folders + files]
