"""Fixtures of the master's tests: the test FMUs (built once per session) and a small
writer of SSP scenarios around them."""
from __future__ import annotations

import csv
import json
import shutil
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import pytest

FMU_SOURCES = Path(__file__).parent / "fmus"
TEST_FMUS = {"MtClock": "mt_clock.py", "MtGain": "mt_gain.py", "MtIntegrator": "mt_integrator.py",
             "MtFaulty": "mt_faulty.py", "MtBusy": "mt_busy.py"}
CONNECTORS = {
    "MtClock": (("t", "output"), ("steps", "output"), ("grid_errors", "output")),
    "MtGain": (("u", "input"), ("y", "output")),
    "MtIntegrator": (("u", "input"), ("x", "output")),
    "MtFaulty": (("u", "input"), ("y", "output")),
    "MtBusy": (("steps", "output"),),
}
HEADER = ('<?xml version="1.0" encoding="UTF-8"?>\n'
          '<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"'
          ' xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"'
          ' xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"'
          ' xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations"'
          ' xmlns:master="urn:fsr-cosim:master:1" name="{name}" version="1.0">\n')


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory) -> Path:
    """The test FMUs, built with pythonfmu into a session folder as <ClassName>.fmu."""
    from pythonfmu import FmuBuilder
    out = tmp_path_factory.mktemp("test_fmus")
    for source in TEST_FMUS.values():
        FmuBuilder.build_FMU(FMU_SOURCES / source, dest=out)
    return out


def parameter_set(values: dict[str, object]) -> str:
    """An ssv:ParameterSet body; ints as ssv:Integer, str as given (for bad values), else Real."""
    lines = []
    for name, value in values.items():
        kind = "Integer" if isinstance(value, int) else "Real"
        lines.append(f'<ssv:Parameter name="{name}"><ssv:{kind} value="{value}"/></ssv:Parameter>')
    return "<ssv:Parameters>" + "".join(lines) + "</ssv:Parameters>"


def ssv_file(values: dict[str, object]) -> str:
    return ('<?xml version="1.0" encoding="UTF-8"?>\n<ssv:ParameterSet version="1.0" name="p" '
            'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues">'
            + parameter_set(values) + "</ssv:ParameterSet>\n")


@dataclass
class Scenario:
    """A scenario under construction: components (instance -> FMU class name), connections
    (start, end, factor, offset), inline parameters, .ssv files, experiment and step."""

    name: str = "test"
    components: dict[str, str] = field(default_factory=dict)
    connections: list[tuple[str, str, float | None, float | None]] = field(default_factory=list)
    inline: dict[str, dict[str, object]] = field(default_factory=dict)
    ssv: dict[str, tuple[str, dict[str, object]]] = field(default_factory=dict)
    start: float = 0.0
    stop: float | None = 1.0
    step: float | None = 0.1
    annotation: str = "master"  # "master", "osp", "both" (the master's, then OSP's) or "none"
    algorithm: str | None = None
    coupling: dict[str, dict[str, int]] = field(default_factory=dict)  # instance -> {delay, rate}

    def add(self, instance: str, fmu: str, **parameters) -> "Scenario":
        self.components[instance] = fmu
        if parameters:
            self.inline[instance] = parameters
        return self

    def connect(self, start: str, end: str, factor: float | None = None,
                offset: float | None = None) -> "Scenario":
        self.connections.append((start, end, factor, offset))
        return self

    def ssd(self) -> str:
        parts = [HEADER.format(name=self.name), '<ssd:System name="system"><ssd:Elements>']
        for instance, fmu in self.components.items():
            parts.append(self._component(instance, fmu))
        parts.append("</ssd:Elements>" + ("<ssd:Connections>" if self.connections else ""))
        for start, end, factor, offset in self.connections:
            (se, sc), (ee, ec) = start.split("."), end.split(".")
            attributes = "".join(f' {k}="{v}"' for k, v in (("factor", factor), ("offset", offset))
                                 if v is not None)
            body = f"<ssc:LinearTransformation{attributes}/>" if attributes else ""
            parts.append(f'<ssd:Connection startElement="{se}" startConnector="{sc}" '
                         f'endElement="{ee}" endConnector="{ec}">{body}</ssd:Connection>')
        parts.append(("</ssd:Connections>" if self.connections else "") + "</ssd:System>")
        stop = f' stopTime="{self.stop}"' if self.stop is not None else ""
        parts.append(f'<ssd:DefaultExperiment startTime="{self.start}"{stop}>{self._annotation()}'
                     "</ssd:DefaultExperiment>")
        parts.append("</ssd:SystemStructureDescription>\n")
        return "\n".join(parts)

    def _component(self, instance: str, fmu: str) -> str:
        connectors = "".join(f'<ssd:Connector name="{n}" kind="{k}"><ssc:Real/></ssd:Connector>'
                             for n, k in CONNECTORS[fmu])
        bindings = []
        if instance in self.inline:
            bindings.append('<ssd:ParameterBinding><ssd:ParameterValues><ssv:ParameterSet version="1.0" '
                            f'name="inline">{parameter_set(self.inline[instance])}</ssv:ParameterSet>'
                            "</ssd:ParameterValues></ssd:ParameterBinding>")
        if instance in self.ssv:
            bindings.append(f'<ssd:ParameterBinding source="{self.ssv[instance][0]}"/>')
        binding_xml = f"<ssd:ParameterBindings>{''.join(bindings)}</ssd:ParameterBindings>" if bindings else ""
        return (f'<ssd:Component name="{instance}" source="resources/{fmu}.fmu">'
                f"<ssd:Connectors>{connectors}</ssd:Connectors>{binding_xml}</ssd:Component>")

    def _annotation(self) -> str:
        if self.step is None or self.annotation == "none":
            return ""
        osp = ('<ssc:Annotation type="com.opensimulationplatform"><osp:Algorithm>'
               f'<osp:FixedStepAlgorithm baseStepSize="{self.step}"/></osp:Algorithm></ssc:Annotation>')
        if self.annotation == "osp":
            return f"<ssd:Annotations>{osp}</ssd:Annotations>"
        algorithm = f' algorithm="{self.algorithm}"' if self.algorithm else ""
        couplings = "".join(f'<master:Coupling component="{name}"'
                            + "".join(f' {kind}="{number}"' for kind, number in numbers.items()) + "/>"
                            for name, numbers in self.coupling.items())
        return ('<ssd:Annotations><ssc:Annotation type="org.fsr-cosim.master">'
                f'<master:FixedStep stepSize="{self.step}"{algorithm}>{couplings}</master:FixedStep>'
                "</ssc:Annotation>" + (osp if self.annotation == "both" else "") + "</ssd:Annotations>")

    def write(self, folder: Path, fmu_dir: Path, ssd: str | None = None, ssd_name: str = "SystemStructure.ssd",
              files: dict[str, str | bytes] | None = None) -> Path:
        """The unpacked scenario in `folder` (SSD as `ssd_name`, .ssv files, the FMUs it uses)
        plus `files` {relative path: content}; writing another Scenario with another
        `ssd_name` into the same folder adds a variant."""
        (folder / "resources").mkdir(parents=True, exist_ok=True)
        (folder / ssd_name).write_text(self.ssd() if ssd is None else ssd, encoding="utf-8")
        for fmu in set(self.components.values()):
            shutil.copy(fmu_dir / f"{fmu}.fmu", folder / "resources" / f"{fmu}.fmu")
        for file_name, values in self.ssv.values():
            (folder / file_name).write_text(ssv_file(values), encoding="utf-8")
        for name, content in (files or {}).items():
            (folder / name).parent.mkdir(parents=True, exist_ok=True)
            if isinstance(content, bytes):
                (folder / name).write_bytes(content)
            else:
                (folder / name).write_text(content, encoding="utf-8")
        return folder


def zip_folder(folder: Path, archive: Path) -> Path:
    """`folder`'s files as a zip archive."""
    with zipfile.ZipFile(archive, "w", zipfile.ZIP_DEFLATED) as zipped:
        for path in sorted(folder.rglob("*")):
            if path.is_file():
                zipped.write(path, path.relative_to(folder).as_posix())
    return archive


def read_results(path: Path) -> tuple[list[str], list[list[float]]]:
    """Header and float rows of a results.csv."""
    with open(path, newline="") as file:
        rows = list(csv.reader(file))
    return rows[0], [[float(x) for x in row] for row in rows[1:]]


def column(header: list[str], rows: list[list[float]], name: str) -> list[float]:
    index = header.index(name)
    return [row[index] for row in rows]


def read_summary(folder: Path) -> dict:
    return json.loads((folder / "summary.json").read_text())


@pytest.fixture
def chain() -> Scenario:
    """clock -> gain (k = 2) -> integrator, 10 steps of 0.1 s."""
    return (Scenario().add("clock", "MtClock").add("gain", "MtGain", k=2.0)
            .add("integrator", "MtIntegrator").connect("clock.t", "gain.u")
            .connect("gain.y", "integrator.u"))


def simulate(scenario: Path, out: Path, options=None, observers=(), every: int = 1):
    """prepare + run_scenario in process with the observers and a CsvWriter (every `every`-th
    row) into `out` (summary.json and fmu.log too); the Outcome."""
    from master.api import RunOptions, prepare, run_scenario
    from master.observers import CsvWriter
    plan = prepare(scenario, out / "work", options or RunOptions())
    return run_scenario(plan, out, [*observers, CsvWriter(out / "results.csv", every=every)])


@pytest.fixture
def kit():
    """The helpers above, for the test modules (conftest is not importable by name)."""
    from types import SimpleNamespace
    return SimpleNamespace(Scenario=Scenario, zip_folder=zip_folder, read_results=read_results,
                           column=column, read_summary=read_summary, simulate=simulate,
                           ssv_file=ssv_file, parameter_set=parameter_set)
