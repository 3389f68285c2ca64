"""The lines of a sweep (fsr_cosim.sweep) as data: a Line per combination of the varied
values, with its request, its search and its runs, and what one run gave (ProbeResult).
"""
from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

from master.api import RunResult
from master.plan import ParameterValue

from .runs import RunRequest
from .search import BisectSpec, LogSearch, SingleRun
from .sweep_keys import apply

Grid = Sequence[tuple[str, Sequence[ParameterValue]]]


@dataclass(frozen=True)
class ProbeResult:
    """What a run did: whether it docked, a one-line outcome and its RunResult (None when
    the scenario could not be run as asked, `error` then says why)."""

    docks: bool
    outcome: str
    result: RunResult | None
    error: str | None = None


@dataclass
class Line:
    """One line of a sweep: a name, the values of the varied keys, the request they make, the
    search along the bisected key (or a single run) and the runs so far (sweep_files.run_row)."""

    name: str
    values: dict[str, ParameterValue]
    request: RunRequest
    search: LogSearch | SingleRun
    runs: list[dict] = field(default_factory=list)

    def request_for(self, value, key: str | None) -> RunRequest:
        """The run of `value` of the bisected `key` (None: the line's one run). A bisection
        only needs the verdict: its runs stop as soon as they can no longer dock."""
        if value is None:
            return self.request
        return replace(apply(self.request, key, value), stop_when_undockable=True)


def grid_lines(base: RunRequest, vary: Grid, bisect: BisectSpec | None) -> list[Line]:
    """A line per combination of the --vary values (one line when nothing varies)."""
    keys = [key for key, _ in vary]
    lines = []
    for combination in itertools.product(*(values for _, values in vary)):
        request = base
        for key, value in zip(keys, combination):
            request = apply(request, key, value)
        name = "_".join(f"{key}={value}" for key, value in zip(keys, combination)) or "base"
        lines.append(Line(_safe(name), dict(zip(keys, combination)), request,
                          bisect.search() if bisect else SingleRun()))
    return lines


def _safe(name: str) -> str:
    """A folder name: the characters of a key and a value that a file system takes."""
    return "".join(c if c.isalnum() or c in "=._-+" else "_" for c in name)
