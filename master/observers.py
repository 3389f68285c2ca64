"""Observers of a run: the engine hands each of them every row and the outcome.

Interface (subclass Observer, override what you need):
* ``columns(variables) -> names | None`` first: which of the run's ``instance.variable``
  names the observer reads; None (the default) means all. The master reads from the FMUs
  only what some observer asks for, plus what the connections carry;
* ``on_types(integral)`` just before on_start: for each of the variables, whether its values
  are integers (Integer, Enumeration, Boolean as 0/1; the value vector holds them as float64);
* ``on_start(system, variables, experiment)`` before any FMU is instantiated: the
  SystemDescription, the names ``instance.variable`` of the value vector, and the
  Experiment (start, stop, step (s), steps, algorithm and why);
* ``on_step(time, values) -> str | None`` for the row after initialization (t0) and after
  each full step (t_k+1); `values` is the engine's vector (read it, do not keep or change
  it). Returning a non-empty string asks the master to stop cleanly after this row, the
  string being the reason ("stopped by observer");
* ``on_end(outcome)`` once, however the run ended;
* ``metrics() -> dict`` what the observer measured; SummaryWriter merges these into
  summary.json under "metrics", keyed by the observer's `name`.
"""
from __future__ import annotations

import json
import math
import os
import re
import sys
import time as clock
from collections.abc import Collection, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .errors import Problem, SspError

if TYPE_CHECKING:
    from .description import SystemDescription
    from .description import Parameter
    from .outcome import Outcome
    from .plan import Experiment

FLUSH_SECONDS = 0.25


class Observer:
    """No-op base; see the module docstring for the protocol."""

    name = "observer"

    def columns(self, variables: Sequence[str]) -> Collection[str] | None:
        """The names of `variables` this observer reads in on_step; None: every one."""
        return None

    def on_types(self, integral: Sequence[bool]) -> None:
        """Called once before on_start: whether each variable's values are integers."""

    def on_start(self, system: SystemDescription, variables: Sequence[str], experiment: Experiment) -> None:
        """Called once before instantiation."""

    def on_step(self, time: float, values: np.ndarray) -> str | None:
        """Called with each row; return a reason to stop the run cleanly."""
        return None

    def on_end(self, outcome: Outcome) -> None:
        """Called once at the end."""

    def metrics(self) -> dict:
        """What this observer measured, for summary.json."""
        return {}


@contextmanager
def naming(path: Path):
    """An OSError raised while the block writes to `path` names it (a write to a full disk
    says nothing of the file)."""
    try:
        yield
    except OSError as error:
        if error.filename is not None:
            raise
        raise OSError(error.errno, error.strerror, str(path)) from error


def select_columns(variables: Sequence[str], patterns: Sequence[str], option: str) -> list[int]:
    """Indices of the variables matching any pattern (``*`` and ``?`` are wildcards, and a
    vector name such as ``plant.q`` matches its elements ``plant.q[1]`` ...), in value-vector
    order. All variables when `patterns` is empty; SspError for a pattern that matches nothing."""
    if not patterns:
        return list(range(len(variables)))
    expressions = [(pattern, _pattern_expression(pattern)) for pattern in patterns]
    unmatched = [p for p, e in expressions if not any(e.fullmatch(v) for v in variables)]
    if unmatched:
        raise SspError([Problem(f"{option} {p}", "matches no variable") for p in unmatched])
    return [i for i, v in enumerate(variables) if any(e.fullmatch(v) for _, e in expressions)]


def _pattern_expression(pattern: str) -> re.Pattern:
    body = "".join({"*": ".*", "?": "."}.get(char, re.escape(char)) for char in pattern)
    return re.compile(body + r"(\[\d+\])?")


class CsvWriter(Observer):
    """Streams rows to `path`: ``"time"`` then the selected ``"instance.variable"`` columns
    (FMPy's format: quoted header, one row per line, each number in Python's shortest
    round-trip form, `repr`; Integer, Enumeration and Boolean columns as integers, 0/1), every
    `every`-th row plus the last one. Rows are kept in a
    block of BLOCK_ROWS and written as whole lines at least every FLUSH_SECONDS, so a failed
    or killed run leaves a file whose complete lines all parse."""

    name = "csv"
    BLOCK_ROWS = 1024

    def __init__(self, path: Path, patterns: Sequence[str] = (), every: int = 1):
        self.path, self.patterns, self.every = path, tuple(patterns), max(1, every)
        self._columns = np.zeros(0, dtype=np.intp)
        self._integral: Sequence[bool] = ()
        self._integer_cells = np.zeros(0, dtype=np.intp)  # the block's integer columns
        self._block = np.zeros((0, 1))
        self._count = 0  # rows in the block
        self._row = 0
        self._last_row: np.ndarray | None = None  # a row skipped by `every`
        self._flushed_at = 0.0
        self._file = None
        self.rows_written = 0

    def columns(self, variables):
        return [variables[i] for i in select_columns(variables, self.patterns, "--output")]

    def on_types(self, integral):
        self._integral = integral

    def on_start(self, system, variables, experiment):
        self._columns = np.array(select_columns(variables, self.patterns, "--output"), dtype=np.intp)
        self._integer_cells = np.array([1 + n for n, i in enumerate(self._columns) if self._integral[i]],
                                       dtype=np.intp) if len(self._integral) else np.zeros(0, dtype=np.intp)
        self._block = np.zeros((self.BLOCK_ROWS, len(self._columns) + 1))
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")
        names = ["time"] + [variables[i] for i in self._columns]
        with naming(self.path):
            self._file.write((",".join(f'"{name}"' for name in names) + "\n").encode("utf-8"))
            self._file.flush()

    def on_step(self, time, values):
        if self._row % self.every == 0:
            row = self._block[self._count]
            row[0] = time
            np.take(values, self._columns, out=row[1:])
            self._count += 1
            self._last_row = None
        else:  # written only if it turns out to be the last row
            self._last_row = np.concatenate(([time], values[self._columns]))
        self._row += 1
        if self._count == self.BLOCK_ROWS or clock.monotonic() - self._flushed_at > FLUSH_SECONDS:
            self._flush()
        return None

    def on_end(self, outcome):
        if self._file is None:
            return
        if self._last_row is not None:
            self._block[self._count] = self._last_row
            self._count += 1
        self._flush()
        with naming(self.path):
            self._file.close()

    def _flush(self) -> None:
        with naming(self.path):
            if self._count:
                self._file.write(csv_lines(self._block[:self._count], self._integer_cells))
                self.rows_written += self._count
                self._count = 0
            self._file.flush()
        self._flushed_at = clock.monotonic()

    def metrics(self):
        return {"file": self.path.name, "rows": self.rows_written, "columns": len(self._columns) + 1}


# orjson writes the shortest round-trip digits, as repr does, and in the same notation except for
# magnitudes in [1e-9, 1e-4) (1e-7 for repr's 1e-07, 0.000015 for 1.5e-05) and the non-finite,
# which it cannot write: those cells are written by repr.
REPR_ONLY = (1e-9, 1e-4)


def csv_lines(table: np.ndarray, integers: np.ndarray = np.zeros(0, dtype=np.intp)) -> bytes:
    """The rows of table (n, m) as CSV lines, each number exactly as repr writes it (shortest
    round-trip decimal; nan, inf), the columns `integers` (indices) as integers, one
    newline-terminated line per row."""
    import orjson
    magnitude = np.abs(table)
    by_repr = ~((magnitude < REPR_ONLY[0]) | (magnitude >= REPR_ONLY[1])) | ~np.isfinite(table)
    by_repr[:, integers] = False
    cells = np.where(by_repr, np.nan, table) if by_repr.any() else table
    if len(integers):  # Python floats and ints: orjson writes an int as one, a nan as null
        rows = cells.tolist()
        for row, whole in zip(rows, table[:, integers].astype(np.int64).tolist()):
            for column, value in zip(integers.tolist(), whole):
                row[column] = value
        cells = rows
    if by_repr.any():
        pieces = orjson.dumps(cells, option=orjson.OPT_SERIALIZE_NUMPY).split(b"null")
        parts = [b""] * (2 * len(pieces) - 1)
        parts[0::2] = pieces
        parts[1::2] = [repr(value).encode("ascii") for value in table[by_repr].tolist()]
        text = b"".join(parts)
    else:
        text = orjson.dumps(cells, option=orjson.OPT_SERIALIZE_NUMPY)
    return b"\n".join(text[2:-2].split(b"],[")) + b"\n"


class Progress(Observer):
    """A tqdm bar on stderr, shown only when stderr is a terminal and not `quiet`."""

    name = "progress"
    UPDATE_EVERY = 256

    def __init__(self, quiet: bool = False):
        self.enabled = not quiet and sys.stderr.isatty()
        self._bar = None
        self._count = 0

    def columns(self, variables):
        return ()

    def on_start(self, system, variables, experiment):
        if self.enabled:
            from tqdm import tqdm
            self._bar = tqdm(total=experiment.steps, unit="step", file=sys.stderr, mininterval=0.5,
                             desc=system.name, leave=False)

    def on_step(self, time, values):
        self._count += 1
        if self._bar is not None and self._count % self.UPDATE_EVERY == 0:
            self._bar.update(self.UPDATE_EVERY)
        return None

    def on_end(self, outcome):
        if self._bar is not None:
            self._bar.close()


class PlotWriter(Observer):
    """Keeps the variables matching each pattern and draws one PNG per pattern at the end
    (matplotlib, Agg backend): plot_<n>.png in `folder`, value against time (s)."""

    name = "plots"

    def __init__(self, folder: Path, patterns: Sequence[str], every: int = 1):
        self.folder, self.patterns, self.every = folder, tuple(patterns), max(1, every)
        self._groups: list[list[int]] = []
        self._names: Sequence[str] = ()
        self._times: list[float] = []
        self._rows: list[np.ndarray] = []
        self._count = 0
        self.files: list[str] = []

    def columns(self, variables):
        return [variables[i] for i in select_columns(variables, self.patterns, "--plot")]

    def on_start(self, system, variables, experiment):
        self._groups = [select_columns(variables, [pattern], "--plot") for pattern in self.patterns]
        self._names = variables
        self._wanted = sorted({i for group in self._groups for i in group})

    def on_step(self, time, values):
        if self._count % self.every == 0:
            self._times.append(time)
            self._rows.append(values[self._wanted].copy())
        self._count += 1
        return None

    def on_end(self, outcome):
        if not self._rows:
            return
        from .plotting import DPI, new_figure
        table = np.array(self._rows)
        position = {index: column for column, index in enumerate(self._wanted)}
        for number, (pattern, group) in enumerate(zip(self.patterns, self._groups), start=1):
            figure = new_figure(height=4.5)
            axes = figure.add_subplot()
            for index in group:
                axes.plot(self._times, table[:, position[index]], label=self._names[index])
            axes.set_xlabel("time (s)")
            axes.set_title(f"{pattern} ({outcome.status})")
            if len(group) <= 12:
                axes.legend(fontsize="small")
            self.folder.mkdir(parents=True, exist_ok=True)
            file_name = f"plot_{number}.png"
            figure.savefig(self.folder / file_name, dpi=DPI)
            self.files.append(file_name)

    def metrics(self):
        return {"files": self.files}


class SummaryWriter(Observer):
    """Writes summary.json at the end (atomically): see `summary_document`. `parameters`
    are the values the run applied (SSD, .ssv and --set)."""

    name = "summary"

    def __init__(self, path: Path, sources: Sequence[Observer] = (),
                 parameters: Sequence[Parameter] = ()):
        self.path, self.sources, self.parameters = path, tuple(sources), tuple(parameters)
        self._experiment = None
        self._system = None
        self._variant = None

    def columns(self, variables):
        return ()

    def on_start(self, system, variables, experiment):
        self._system, self._experiment = system.name, experiment
        self._variant = getattr(system, "variant", None)

    def on_end(self, outcome):
        summary = summary_document(self._system, self._experiment, outcome, self.sources, self.parameters,
                                   variant=self._variant)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        temporary = self.path.with_suffix(".json.tmp")
        with naming(temporary):
            temporary.write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n", encoding="utf-8")
        os.replace(temporary, self.path)


def summary_document(system: str, experiment: Experiment, outcome: Outcome,
                     sources: Sequence[Observer] = (), parameters: Sequence[Parameter] = (),
                     variant: str | None = None) -> dict:
    """The run as strict JSON data: the scenario's name and the SSD file it was read from
    (`variant`, e.g. SystemStructure.ssd), the outcome, the experiment (with the reason for its
    algorithm), the parameters applied ({"instance.name": value}) and, under "metrics", what
    each of `sources` measured, by observer name (an observer with nothing to report is left
    out)."""
    return json_safe({
        "scenario": system,
        "variant": variant,
        **outcome.as_dict(),
        "start_time": experiment.start_time,
        "stop_time": experiment.stop_time,
        "step_size": experiment.step_size,
        "algorithm": experiment.algorithm,
        "algorithm_reason": getattr(experiment, "algorithm_reason", "default"),
        "delays": experiment.delays,
        "rates": experiment.rates,
        "planned_steps": experiment.steps,
        "parameters": {f"{p.component}.{p.name}": p.value for p in parameters},
        "metrics": {source.name: measured for source in sources if (measured := source.metrics())},
    })


def json_safe(value):
    """`value` with numpy scalars and arrays made plain and non-finite floats written as text
    ("nan", "inf"), so that summary.json is strict JSON."""
    if isinstance(value, dict):
        return {str(key): json_safe(item) for key, item in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [json_safe(item) for item in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    return value
