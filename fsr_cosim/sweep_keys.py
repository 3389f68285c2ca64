"""The keys of a sweep and their values: what `--vary KEY=V1,V2` and `--bisect KEY=A:B` name,
read into typed RunOptions changes.

A key is a parameter ``INSTANCE.PARAM`` or a coupling option: ``step`` (T, s), ``stop`` (s),
``algorithm``, ``delay:INSTANCE`` (samples), ``rate:INSTANCE`` (multiple of T); several keys
joined by ``+`` get the same value (``plant.EI1+plant.EI2``, ``delay:tracker+delay:lqr``). The command line's values
are read as numbers where they are numbers (integers as int, others as float) and kept as
text otherwise (an algorithm's name); the scenario checks each against the type of what it
sets when the run is prepared.
"""
from __future__ import annotations

import math

from master.errors import Problem, SspError
from master.plan import Override, ParameterValue, delay, rate

from .runs import RunRequest
from .search import BisectSpec

COUPLING_KEYS = {"delay:": ("delays", delay), "rate:": ("rates", rate)}
RUN_KEYS = {"step": "step_size", "stop": "stop_time", "algorithm": "algorithm"}


def apply(request: RunRequest, key: str, value: ParameterValue) -> RunRequest:
    """`request` with `key` (see the module docstring; each of ``+``-joined keys) set to `value`."""
    for part in key.split("+"):
        request = _apply_one(request, part, value)
    return request


def _apply_one(request: RunRequest, key: str, value: ParameterValue) -> RunRequest:
    if key in ("step", "stop"):
        return request.with_options(**{RUN_KEYS[key]: float(value)})
    if key == "algorithm":
        return request.with_options(algorithm=str(value))
    for prefix, (field_name, option) in COUPLING_KEYS.items():
        if key.startswith(prefix):
            given = getattr(request.options, field_name)
            return request.with_options(**{field_name: (*given, option(key[len(prefix):], value))})
    return request.with_options(overrides=(*request.options.overrides, Override.at(key, value)))


def typed(text: str) -> ParameterValue:
    """A command-line value: an int, else a float, else the text itself."""
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            continue
    return text


def check_key(key: str, location: str) -> list[Problem]:
    """Problems with the shape of a key, each of ``+``-joined keys (the scenario checks the
    names when it runs)."""
    return [problem for part in key.split("+") for problem in _check_one(part, location)]


def _check_one(key: str, location: str) -> list[Problem]:
    if key in RUN_KEYS:
        return []
    if key.startswith(tuple(COUPLING_KEYS)):
        return [] if key.partition(":")[2] else [Problem(location, f"{key!r}: no instance after the colon")]
    component, _, name = key.partition(".")
    if component and name:
        return []
    return [Problem(location, f"{key!r} is not INSTANCE.PARAM, step, stop, algorithm, delay:INSTANCE or "
                              "rate:INSTANCE (several joined by +)")]


def parse_vary(text: str) -> tuple[str, tuple[ParameterValue, ...]]:
    """``KEY=V1,V2,...`` -> (key, typed values); SspError for another shape."""
    key, equals, values = text.partition("=")
    items = tuple(v.strip() for v in values.split(",")) if equals else ()
    problems = check_key(key, f"--vary {text}")
    if not items or not all(items):
        problems.append(Problem(f"--vary {text}", "expected KEY=V1,V2,..."))
    if len(set(items)) != len(items):
        problems.append(Problem(f"--vary {text}", "a value is given twice"))
    if problems:
        raise SspError(problems)
    return key, tuple(typed(item) for item in items)


def parse_bisect(text: str, tolerance: float, grid_points: int) -> BisectSpec:
    """``KEY=DOCKING:FAILING`` (positive numbers) -> BisectSpec; SspError for another shape."""
    key, equals, ends = text.partition("=")
    first, colon, second = ends.partition(":")
    problems = check_key(key, f"--bisect {text}")
    try:
        docking, failing = float(first), float(second)
    except ValueError:
        docking = failing = math.nan
    if not (equals and colon) or not (0 < docking < math.inf and 0 < failing < math.inf) or docking == failing:
        problems.append(Problem(f"--bisect {text}", "expected KEY=DOCKING:FAILING, two different numbers > 0 "
                                                    "(the value that docks first)"))
    if problems:
        raise SspError(problems)
    return BisectSpec(key, docking, failing, tolerance, grid_points)
