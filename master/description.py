"""The system read from an SSP, as frozen dataclasses (nothing here touches an FMU)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from .errors import Problem

ParameterValue = float | int | bool | str
DEFAULT_VARIANT = "SystemStructure.ssd"  # SSP 1.0: the system's default SSD, in the root


@dataclass(frozen=True)
class Connector:
    """An SSD connector of a component: `kind` is input/output/parameter/...; `type` the
    ssc type element's local name (Real, Integer, ...) or None when the SSD omits it."""

    name: str
    kind: str
    type: str | None
    location: str


@dataclass(frozen=True)
class Component:
    """One FMU instance: `source` as written in the SSD, `fmu_path` where it was found."""

    name: str
    source: str
    fmu_path: Path
    connectors: tuple[Connector, ...]
    location: str


@dataclass(frozen=True)
class Connection:
    """start.connector -> end.connector, the end receiving factor * start + offset."""

    start_element: str
    start_connector: str
    end_element: str
    end_connector: str
    factor: float
    offset: float
    location: str

    @property
    def start(self) -> str:
        return f"{self.start_element}.{self.start_connector}"

    @property
    def end(self) -> str:
        return f"{self.end_element}.{self.end_connector}"


@dataclass(frozen=True)
class Parameter:
    """A value bound to `component`'s variable `name`; `type` is Real/Integer/Boolean/String."""

    component: str
    name: str
    type: str
    value: ParameterValue
    location: str


@dataclass(frozen=True)
class CouplingOption:
    """A --delay INSTANCE=D or --rate INSTANCE=M: `value` the number, or its text as the
    command line or an SSD annotation gives it (checked when the plan is prepared);
    `location` names where it was given (the option, or the SSD annotation's file:line)."""

    component: str
    value: int | str
    location: str


@dataclass(frozen=True)
class StepSetting:
    """A fixed communication step (s) read from an annotation, the algorithm it names and the
    coupling of its instances (delays and rates). `annotation` is the annotation's type
    (``org.fsr-cosim.master`` or ``com.opensimulationplatform``), `element` the element read,
    as it is usually written (``master:FixedStep``, ``osp:FixedStepAlgorithm``), `location`
    its ``file:line``."""

    step_size: float
    algorithm: str | None
    location: str
    delays: tuple[CouplingOption, ...] = ()
    rates: tuple[CouplingOption, ...] = ()
    annotation: str = "org.fsr-cosim.master"
    element: str = "master:FixedStep"


@dataclass(frozen=True)
class SystemDescription:
    """A whole scenario. `start_time`/`stop_time` (s) come from ssd:DefaultExperiment.
    `variant` is the SSD file it was read from (a file name in the scenario's root; SSP 1.0's
    default SystemStructure.ssd or another variant), `variants` every .ssd file of the root
    (the default first), `notes` the scenario's files that this SSD does not reference (one
    each, located by the file's path in the scenario)."""

    name: str
    root: Path
    components: tuple[Component, ...]
    connections: tuple[Connection, ...]
    parameters: tuple[Parameter, ...]
    start_time: float
    stop_time: float | None
    step: StepSetting | None
    variant: str = DEFAULT_VARIANT
    variants: tuple[str, ...] = (DEFAULT_VARIANT,)
    notes: tuple[Problem, ...] = ()

    @property
    def run_name(self) -> str:
        """`name` for the default variant, else ``<name>-<variant stem>``: names a run's
        default output folder."""
        if self.variant == DEFAULT_VARIANT:
            return self.name
        return f"{self.name}-{PurePosixPath(self.variant).stem}"

    def component(self, name: str) -> Component | None:
        """The component called `name`, or None."""
        return next((c for c in self.components if c.name == name), None)
