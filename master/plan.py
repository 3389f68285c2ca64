"""From a scenario path and the command-line choices to a validated RunPlan.

Everything is checked before any FMU is instantiated, and every problem is reported at
once (SspError): the SSP structure, each connection and parameter against the FMUs'
model descriptions, the experiment (start, stop, step) and the algebraic loops.
"""
from __future__ import annotations

import math
import numbers
from collections import Counter
from collections.abc import Collection
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .algorithms import ALGORITHMS, AlgebraicLoopError, Edge, algorithm_named
from .description import Connection, CouplingOption, Parameter, ParameterValue, SystemDescription
from .errors import Problem, SspError
from .fmus import INTEGER_RANGES, FmuInterface, Variable, load_fmu
from .ssp import OSP_ANNOTATION, open_scenario, parse_value, read_system, read_system_leniently

DEFAULT_ALGORITHM = "gauss-seidel"
CAUSALITY_OF_KIND = {"input": "input", "output": "output", "parameter": "parameter",
                     "calculatedParameter": "calculatedParameter"}
SETTABLE_TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration")
# which SSV value types may be given to a variable of each type class (an integer is a real)
ACCEPTED_VALUES = {"Real": ("Real", "Integer"), "Enumeration": ("Integer",)}


@dataclass(frozen=True)
class Override:
    """A parameter value that wins over the SSP's: `value` typed (float, int, bool, str), or
    text as the command line's --set gives it, read by the type of the FMU's variable. Either
    is checked against that type and its range when the plan is prepared."""

    component: str
    name: str
    value: ParameterValue

    @classmethod
    def at(cls, target: str, value: ParameterValue) -> "Override":
        """The override of ``INSTANCE.PARAM`` `target`; SspError for another shape."""
        component, dot, name = target.partition(".")
        if not (dot and component and name):
            raise SspError([Problem(target, "expected INSTANCE.PARAM")])
        return cls(component, name, value)

    def __str__(self) -> str:
        return f"{self.component}.{self.name}={value_text(self.value)}"


def value_text(value: ParameterValue) -> str:
    """A value as text that parse_value reads back as the same value (bools as true/false)."""
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        return repr(float(value))
    return str(value)


def parse_override(text: str) -> Override:
    """``INSTANCE.PARAM=VALUE`` (--set) as an Override of the text VALUE; SspError when it
    has another shape."""
    target, equals, value = text.partition("=")
    component, dot, name = target.partition(".")
    if not (equals and dot and component and name):
        raise SspError([Problem(f"--set {text}", "expected INSTANCE.PARAM=VALUE")])
    return Override(component=component, name=name, value=value)


def parse_coupling_option(option: str, text: str) -> CouplingOption:
    """``INSTANCE=N`` of `option` (--delay, --rate) as a CouplingOption; SspError otherwise."""
    component, equals, number = text.partition("=")
    if not (equals and component and number):
        raise SspError([Problem(f"{option} {text}", "expected INSTANCE=N")])
    return CouplingOption(component=component, value=number, location=f"{option} {text}")


def delay(component: str, samples: int) -> CouplingOption:
    """`component`'s outputs reach their readers `samples` steps later (as --delay)."""
    return CouplingOption(component, samples, f"delay {component}={samples}")


def rate(component: str, multiple: int) -> CouplingOption:
    """`component` steps every `multiple`-th base step (as --rate)."""
    return CouplingOption(component, multiple, f"rate {component}={multiple}")


@dataclass(frozen=True)
class RunOptions:
    """Command-line choices; None or empty means: take it from the SSP. `delays` and `rates`
    win over the SSP's for the instances they name. `variant` names the SSD to read, an .ssd
    file of the scenario's root by file name or stem (None: SystemStructure.ssd)."""

    step_size: float | None = None
    stop_time: float | None = None
    algorithm: str | None = None
    overrides: tuple[Override, ...] = ()
    delays: tuple[CouplingOption, ...] = ()
    rates: tuple[CouplingOption, ...] = ()
    variant: str | None = None


@dataclass(frozen=True)
class Coupling:
    """A validated connection: the value references of both ends; `sampled` when the start
    output is computed from inputs of the same step (it declares a dependency on an input of
    its FMU), so that its readers must step after it. Every other output, an FMU's without
    inputs included, is the value at the FMU's own time (FMI 2.0: after doStep(t_k, T), at
    t_k+1), read before the FMU steps again."""

    connection: Connection
    start: Variable
    end: Variable
    sampled: bool


@dataclass(frozen=True)
class Experiment:
    """The resolved time grid (s): t_k = start_time + k * step_size, k = 0 .. steps, and the
    coupling: `delays` {instance: D}, the samples by which its outputs reach their readers
    later than the algorithm passes them on; `rates` {instance: M}, it steps every M-th base
    step with step M * step_size (its outputs held in between). Instances not named: 0 and 1.
    `algorithm_reason` says where the algorithm came from (see `algorithm_choice`)."""

    start_time: float
    stop_time: float
    step_size: float
    steps: int
    algorithm: str
    delays: dict[str, int] = field(default_factory=dict)
    rates: dict[str, int] = field(default_factory=dict)
    algorithm_reason: str = "default"

    def time(self, k: int) -> float:
        """Communication point t_k (s), from the integer counter k."""
        return self.start_time + k * self.step_size


@dataclass(frozen=True)
class RunPlan:
    """All a run needs: the system, its FMUs, the couplings, the parameters and the grid."""

    description: SystemDescription
    fmus: dict[str, FmuInterface]
    couplings: tuple[Coupling, ...]
    parameters: tuple[Parameter, ...]
    experiment: Experiment
    order: tuple[str, ...]
    recorded: dict[str, tuple[Variable, ...]] = field(default_factory=dict)

    @property
    def variables(self) -> tuple[str, ...]:
        """Names ``instance.variable`` of the value vector, in order."""
        return tuple(f"{name}.{v.name}" for name in self.order for v in self.recorded[name])

    @property
    def integral(self) -> tuple[bool, ...]:
        """For each of `variables`, whether its values are integers (Integer, Enumeration,
        Boolean as 0/1)."""
        return tuple(v.is_integral for name in self.order for v in self.recorded[name])

    def recording(self, names: Collection[str] | None) -> "RunPlan":
        """This plan recording only `names` (``instance.variable``) and the outputs that feed
        a connection (the exchange reads them from the value vector); None: all."""
        if names is None:
            return self
        kept = set(names) | {c.connection.start for c in self.couplings}
        recorded = {name: tuple(v for v in variables if f"{name}.{v.name}" in kept)
                    for name, variables in self.recorded.items()}
        return replace(self, recorded=recorded)


def read_scenario(scenario: Path, workdir: Path, variant: str | None = None) -> SystemDescription:
    """Open the scenario (from an archive, extracting into `workdir` what the SSD references)
    and read its SSD: SystemStructure.ssd, or the variant named (see RunOptions.variant)."""
    with open_scenario(scenario, workdir) as files:
        return read_system(files, _scenario_name(scenario), variant)


def _scenario_name(scenario: Path) -> str:
    return scenario.stem if scenario.is_file() else scenario.resolve().name


def prepare(scenario: Path, workdir: Path, options: RunOptions) -> RunPlan:
    """Read, unpack and validate everything; raise SspError listing every problem."""
    with open_scenario(scenario, workdir) as files:
        description, problems = read_system_leniently(files, _scenario_name(scenario), options.variant)
    fmus, fmu_problems = _load_fmus(description, workdir)
    problems.extend(fmu_problems)
    couplings = _couplings(description, fmus, problems)
    parameters = _parameters(description, fmus, options.overrides, problems)
    experiment = _experiment(description, options, problems)
    experiment = replace(experiment, delays=_coupling_numbers(description, "delay", options.delays, 0, problems),
                         rates=_coupling_numbers(description, "rate", options.rates, 1, problems))
    order = _order(description, fmus, couplings, experiment, problems)
    if problems:
        raise SspError(problems)
    recorded = {name: _recorded_variables(fmus[name]) for name in order}
    return RunPlan(description=description, fmus=fmus, couplings=couplings, parameters=parameters,
                   experiment=experiment, order=order, recorded=recorded)


def _load_fmus(description: SystemDescription, workdir: Path) -> tuple[dict[str, FmuInterface], list[Problem]]:
    fmus, problems = {}, []
    for index, component in enumerate(description.components):
        if not component.fmu_path.is_file():
            continue  # already reported by the reader
        try:  # the folder is named by the index alone: a component name is untrusted text
            fmus[component.name] = load_fmu(component.fmu_path, component.source, workdir / "fmus" / str(index))
        except SspError as error:
            problems.extend(error.problems)
    for component in description.components:
        if component.name in fmus:
            problems.extend(_connector_problems(component, fmus[component.name]))
    return fmus, problems


def _connector_problems(component, fmu: FmuInterface) -> list[Problem]:
    problems = []
    for connector in component.connectors:
        variable = fmu.variables.get(connector.name)
        if variable is None:
            problems.append(Problem(connector.location,
                                    f"{component.name}: the FMU has no variable {connector.name!r}"))
            continue
        causality = CAUSALITY_OF_KIND.get(connector.kind)
        if causality is None:  # the schema admits one more kind, inout
            problems.append(Problem(connector.location, f"{component.name}.{connector.name}: connector "
                                    f"kind {connector.kind} matches no FMI causality"))
        elif causality != variable.causality:
            problems.append(Problem(connector.location, f"{component.name}.{connector.name}: connector "
                                    f"kind {connector.kind} but the FMU says {variable.causality}"))
        if connector.type is not None and connector.type != variable.type:
            problems.append(Problem(connector.location, f"{component.name}.{connector.name}: connector "
                                    f"type {connector.type} but the FMU says {variable.type}"))
        if variable.dimensions:
            problems.append(Problem(connector.location, _array_text(component.name, variable)))
    return problems


def _array_text(component: str, variable: Variable) -> str:
    return (f"{component}.{variable.name} is an array ({variable.fmi_type}"
            f"[{', '.join(variable.dimensions)}]): FMI 3.0 arrays are not supported, only scalars")


def _couplings(description: SystemDescription, fmus: dict[str, FmuInterface],
               problems: list[Problem]) -> tuple[Coupling, ...]:
    couplings = []
    drivers = Counter(c.end for c in description.connections)
    for connection in description.connections:
        if drivers[connection.end] > 1:
            problems.append(Problem(connection.location,
                                    f"input {connection.end} is driven by {drivers[connection.end]} connections"))
        start = _connection_end(description, fmus, connection, "start", "output", problems)
        end = _connection_end(description, fmus, connection, "end", "input", problems)
        if start is None or end is None:
            continue
        if start.dimensions or end.dimensions:
            continue  # reported with their connectors
        refused = _connection_problem(connection, start, end)
        if refused:
            problems.append(Problem(connection.location, f"{connection.start} -> {connection.end}: {refused}"))
            continue
        source = fmus[connection.start_element]
        couplings.append(Coupling(connection=connection, start=start, end=end,
                                  sampled=start.feedthrough and source.has_inputs))
    return tuple(couplings)


def _connection_problem(connection: Connection, start: Variable, end: Variable) -> str | None:
    """Why this output cannot drive this input, or None. Allowed: the same SSP type class
    (Real, Integer, Boolean, Enumeration; an integer into an integer type that holds every
    value of the output's), and an Integer into a Real (SSP 1.0's one conversion); a linear
    transformation only into a Real."""
    if not (start.is_exchanged and end.is_exchanged):
        return f"{(start if not start.is_exchanged else end).fmi_type} variables cannot be connected"
    if start.type != end.type and (start.type, end.type) != ("Integer", "Real"):
        return (f"the {start.type} output ({start.fmi_type}) cannot drive the {end.type} input ({end.fmi_type}): "
                "SSP 1.0 converts only Integer to Real")
    low, high = INTEGER_RANGES.get(start.fmi_type, (0, 0))
    end_low, end_high = INTEGER_RANGES.get(end.fmi_type, (low, high))
    if start.type == end.type == "Integer" and not end_low <= low <= high <= end_high:
        return f"{start.fmi_type} values do not all fit the {end.fmi_type} input"
    if end.type != "Real" and (connection.factor, connection.offset) != (1.0, 0.0):
        return f"a linear transformation into the {end.type} input is not supported (only into a Real)"
    return None


def _connection_end(description: SystemDescription, fmus: dict[str, FmuInterface],
                    connection: Connection, side: str, causality: str,
                    problems: list[Problem]) -> Variable | None:
    element = getattr(connection, f"{side}_element")
    connector = getattr(connection, f"{side}_connector")
    component = description.component(element)
    if component is None:
        problems.append(Problem(connection.location, f"{side}Element {element!r}: unknown component"))
        return None
    if connector not in {c.name for c in component.connectors}:
        problems.append(Problem(connection.location,
                                f"{side}Connector {element}.{connector}: not a connector of {element}"))
        return None
    if element not in fmus:
        return None
    variable = fmus[element].variables.get(connector)
    if variable is None:
        return None  # reported with the connector
    if variable.causality != causality:
        problems.append(Problem(connection.location, f"{element}.{connector} is {variable.causality}, "
                                f"a connection {side} must be an {causality}"))
        return None
    return variable


def _parameters(description: SystemDescription, fmus: dict[str, FmuInterface],
                overrides: tuple[Override, ...], problems: list[Problem]) -> tuple[Parameter, ...]:
    """SSD/SSV parameters checked against the FMUs, then the --set overrides (which win)."""
    checked = {}
    for parameter in description.parameters:
        if _is_settable_parameter(description, fmus, parameter.component, parameter.name,
                              parameter.location, problems):
            variable = fmus[parameter.component].variables[parameter.name]
            if parameter.type not in ACCEPTED_VALUES.get(variable.type, (variable.type,)):
                problems.append(Problem(parameter.location, f"{parameter.component}.{parameter.name} is "
                                        f"{variable.fmi_type}, the value is {parameter.type}"))
            elif variable.fmi_type in INTEGER_RANGES and parameter.type == "Integer":
                try:  # SSV's Integer has 32 bits; an FMI 3.0 Int8 ... UInt64 has its own range
                    parse_value("Integer", str(parameter.value), INTEGER_RANGES[variable.fmi_type])
                except ValueError as error:
                    problems.append(Problem(parameter.location, f"{parameter.component}.{parameter.name} is "
                                            f"{variable.fmi_type}: {error}"))
            checked[parameter.component, parameter.name] = parameter
    for override in overrides:
        location = f"--set {override.component}.{override.name}"
        if _is_settable_parameter(description, fmus, override.component, override.name, location, problems):
            variable = fmus[override.component].variables[override.name]
            try:
                value = parse_value(variable.type, value_text(override.value), INTEGER_RANGES.get(variable.fmi_type))
            except ValueError as error:
                problems.append(Problem(location, str(error)))
                continue
            checked[override.component, override.name] = Parameter(
                component=override.component, name=override.name, type=variable.type,
                value=value, location=location)
    return tuple(checked.values())


def _is_settable_parameter(description, fmus, component: str, name: str, location: str,
                           problems: list[Problem]) -> bool:
    """True when component.name is an FMU parameter that can be set; else records why not."""
    if description.component(component) is None:
        problems.append(Problem(location, f"{component!r}: unknown component"))
        return False
    if component not in fmus:
        return False
    variable = fmus[component].variables.get(name)
    if variable is None:
        problems.append(Problem(location, f"{component}: the FMU has no variable {name!r}"))
        return False
    if variable.causality != "parameter" or variable.variability == "constant":
        problems.append(Problem(location, f"{component}.{name} is {variable.causality} "
                                f"({variable.variability}), not a parameter that can be set"))
        return False
    if variable.dimensions:
        problems.append(Problem(location, _array_text(component, variable)))
        return False
    if variable.type not in SETTABLE_TYPES:
        problems.append(Problem(location, f"{component}.{name} is {variable.fmi_type}: parameters of "
                                f"type {variable.fmi_type} are not supported"))
        return False
    return True


def _experiment(description: SystemDescription, options: RunOptions,
                problems: list[Problem]) -> Experiment:
    step_setting = description.step
    step = options.step_size if options.step_size is not None else (
        step_setting.step_size if step_setting is not None else None)
    stop = options.stop_time if options.stop_time is not None else description.stop_time
    algorithm, reason = algorithm_choice(description, options.algorithm)
    start = description.start_time
    if algorithm not in ALGORITHMS:
        problems.append(Problem("--algorithm", f"{algorithm!r} is not one of {', '.join(ALGORITHMS)}"))
    if step is None:
        problems.append(Problem("step size", "none given: use --step or the org.fsr-cosim.master "
                                "(or OSP) annotation"))
    elif not math.isfinite(step) or step <= 0:
        problems.append(Problem("step size", f"{step!r} must be a finite number > 0"))
    if stop is None:
        problems.append(Problem("stop time", "none given: use --stop or DefaultExperiment stopTime"))
    elif not math.isfinite(stop) or not stop > start:
        problems.append(Problem("stop time", f"{stop!r} must be finite and > start time {start!r}"))
    if problems or step is None or stop is None:
        return Experiment(start, start, 1.0, 0, algorithm, algorithm_reason=reason)
    if not math.isfinite((stop - start) / step):
        problems.append(Problem("step size", f"{step!r} s from {start!r} to {stop!r} s: more steps than "
                                "can be counted"))
        return Experiment(start, start, 1.0, 0, algorithm, algorithm_reason=reason)
    return Experiment(start_time=start, stop_time=stop, step_size=step,
                      steps=step_count(start, stop, step), algorithm=algorithm, algorithm_reason=reason)


def algorithm_choice(description: SystemDescription, chosen: str | None = None) -> tuple[str, str]:
    """(algorithm, reason): `chosen` (--algorithm); else the step annotation's `algorithm`
    attribute; else jacobi when the SSD's step is OSP's annotation (the master's own being
    absent): OSP's fixed-step algorithm (libcosim) steps every FMU on the values of the last
    exchange; else gauss-seidel. The reason is ``--algorithm``, the annotation's place and
    attribute, or ``default``."""
    if chosen:
        return chosen, "--algorithm"
    step = description.step
    if step is not None and step.algorithm is not None:
        return step.algorithm, f'{step.location} {step.element} algorithm="{step.algorithm}"'
    if step is not None and step.annotation == OSP_ANNOTATION:
        return "jacobi", f"{step.location} {step.element}: OSP's fixed-step algorithm is Jacobi-style"
    return DEFAULT_ALGORITHM, "default"


def _whole_number(value: int | str) -> int | None:
    """An integer, or the text of one; None for anything else (a bool or a float included)."""
    if isinstance(value, str):
        try:
            return int(value)
        except ValueError:
            return None
    return int(value) if isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_)) else None


def _coupling_numbers(description: SystemDescription, kind: str, given: tuple[CouplingOption, ...],
                      smallest: int, problems: list[Problem]) -> dict[str, int]:
    """{instance: N} of the SSD annotation's `kind` (delay or rate), then the options', which
    win; each N an integer >= `smallest` naming a component of the system."""
    step_setting = description.step
    annotated = getattr(step_setting, f"{kind}s") if step_setting is not None else ()
    numbers = {}
    for option in (*annotated, *given):
        if description.component(option.component) is None:
            problems.append(Problem(option.location, f"{option.component!r}: unknown component"))
            continue
        number = _whole_number(option.value)
        if number is None or number < smallest:
            problems.append(Problem(option.location, f"{kind} {option.value!r} must be an integer >= {smallest}"))
            continue
        numbers[option.component] = number
    return {name: number for name, number in numbers.items() if number != smallest}


def step_count(start: float, stop: float, step: float) -> int:
    """Number of steps n such that start + n*step reaches stop (s), within 1e-9 relative."""
    ratio = (stop - start) / step
    nearest = round(ratio)
    return nearest if math.isclose(ratio, nearest, rel_tol=1e-9) else math.ceil(ratio)


def _order(description: SystemDescription, fmus: dict[str, FmuInterface],
           couplings: tuple[Coupling, ...], experiment: Experiment,
           problems: list[Problem]) -> tuple[str, ...]:
    names = [c.name for c in description.components]
    edges = [Edge(c.connection.start_element, c.connection.end_element, c.sampled) for c in couplings]
    if experiment.algorithm not in ALGORITHMS:
        return tuple(names)
    try:
        return algorithm_named(experiment.algorithm).order(names, edges)
    except AlgebraicLoopError as error:
        silent = [name for name in dict.fromkeys(error.cycle) if _declares_no_dependencies(name, couplings)]
        said = (f"; {', '.join(silent)} declare{'s' if len(silent) == 1 else ''} no output dependencies, "
                "which FMI reads as depending on every input" if silent else "")
        problems.append(Problem("connections", f"{error}{said}; use --algorithm jacobi or break the loop"))
        return tuple(names)


def _declares_no_dependencies(instance: str, couplings: tuple[Coupling, ...]) -> bool:
    """Whether an output of `instance` that feeds a connection says nothing of its dependencies."""
    return any(not c.start.declares_dependencies for c in couplings if c.connection.start_element == instance)


def _recorded_variables(fmu: FmuInterface) -> tuple[Variable, ...]:
    """The scalar outputs and inputs of an FMU of every exchanged type (Real, Integer, Boolean,
    Enumeration; FMI 3.0's numbers), outputs first, in value-reference order."""
    scalars = sorted((v for v in fmu.variables.values() if v.is_exchanged), key=lambda v: v.value_reference)
    return tuple(v for causality in ("output", "input") for v in scalars if v.causality == causality)
