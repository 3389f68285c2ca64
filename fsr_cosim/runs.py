"""Runs of the project's scenarios from Python, as the studies, the findings and the tests
make them: one scenario, its options, the run metrics, optionally the CSV, each run in a
process of its own when asked (a pythonfmu FMU's library cannot be unloaded, so runs that
must not share a process do not)."""
from __future__ import annotations

import multiprocessing
import tempfile
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from master.api import RunOptions, prepare, run_scenario
from master.observers import CsvWriter, summary_document
from master.plan import parse_coupling_option, parse_override

RESULTS_FILE = "results.csv"


@contextmanager
def single_threaded_blas():
    """BLAS on one thread: the controllers' matrices are 10x10..30x30, where multi-threaded
    OpenBLAS is 25x slower on a 2-core machine (an LQR sample: 8 ms against 0.35 ms). scipy's
    own OpenBLAS is loaded first, so that the limit covers the one the LQR FMU uses."""
    import scipy.linalg  # noqa: F401
    from threadpoolctl import threadpool_limits
    with threadpool_limits(limits=1, user_api="blas"):
        yield


@dataclass(frozen=True)
class RunRequest:
    """One run: the scenario (.ssp or folder), the options as on the command line (None:
    the scenario's; `variant` as --variant), --set texts INSTANCE.PARAM=VALUE, --delay and --rate texts INSTANCE=N,
    the output folder with the CSV
    columns to write (patterns as --output; None: no CSV) or None for no files at all,
    whether the run has the study metrics (which stop a diverging run), and whether it stops
    as soon as it can no longer dock (metrics.DockingDeadline: for searches)."""

    scenario: Path
    step: float | None = None
    stop: float | None = None
    algorithm: str | None = None
    sets: tuple[str, ...] = ()
    variant: str | None = None
    delays: tuple[str, ...] = ()
    rates: tuple[str, ...] = ()
    out: Path | None = None
    columns: tuple[str, ...] | None = ()
    metrics: bool = True
    stop_when_undockable: bool = False

    def options(self) -> RunOptions:
        return RunOptions(step_size=self.step, stop_time=self.stop, algorithm=self.algorithm,
                          overrides=tuple(parse_override(text) for text in self.sets),
                          delays=tuple(parse_coupling_option("--delay", text) for text in self.delays),
                          rates=tuple(parse_coupling_option("--rate", text) for text in self.rates),
                          variant=self.variant)


def run_here(request: RunRequest) -> dict:
    """Run `request` in this process with the study metrics; -> the summary document (the
    content of summary.json, which is also written when request.out is set). MasterError on
    bad input."""
    from .metrics import DockingDeadline, study_observers
    with tempfile.TemporaryDirectory(prefix="fsr-run-") as workdir:
        plan = prepare(request.scenario, Path(workdir), request.options())
        observers = study_observers(plan) if request.metrics else []
        if request.stop_when_undockable:
            observers.append(DockingDeadline())
        if request.out is not None and request.columns is not None:
            observers.insert(0, CsvWriter(request.out / RESULTS_FILE, request.columns))
        with single_threaded_blas():
            outcome = run_scenario(plan, request.out, observers)
    return summary_document(plan.description.name, plan.experiment, outcome, observers, plan.parameters,
                            variant=plan.description.variant)


def run_apart(requests: Sequence[RunRequest], jobs: int = 1) -> list[dict]:
    """Run each request in a fresh process (spawned, one run per process), `jobs` at a
    time; -> their summaries, in order."""
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=jobs, mp_context=context, max_tasks_per_child=1) as pool:
        return list(pool.map(run_here, requests))
