"""Runs of the project's scenarios from Python, as the studies, the findings and the tests
make them: one scenario, its options, the run metrics, optionally the CSV, each run in a
process of its own when asked (a pythonfmu FMU's library cannot be unloaded, so runs that
must not share a process do not)."""
from __future__ import annotations

import multiprocessing
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path

from master.api import NO_OPTIONS, RunOptions, RunResult, simulate
from master.observers import CsvWriter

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
    """One run of a study: the scenario (.ssp or folder) and its typed options
    (master.api.RunOptions: step, stop, algorithm, overrides, delays, rates, SSP variant; None
    or empty: the scenario's own), the output folder with the CSV columns to write (patterns
    as --output; None: no CSV) or None for no files at all, whether the run has the study
    metrics (which stop a diverging run), and whether it stops as soon as it can no longer
    dock (metrics.DockingDeadline: for searches)."""

    scenario: Path
    options: RunOptions = NO_OPTIONS
    out: Path | None = None
    columns: tuple[str, ...] | None = ()
    metrics: bool = True
    stop_when_undockable: bool = False

    def with_options(self, **changes) -> "RunRequest":
        """This request with some of its RunOptions fields changed."""
        return replace(self, options=replace(self.options, **changes))


def run_here(request: RunRequest) -> RunResult:
    """Run `request` in this process (master.api.simulate) with the study metrics; -> its
    RunResult (outcome, metrics, the summary.json document, also written when request.out is
    set). MasterError on bad input."""
    with single_threaded_blas():
        return simulate(request.scenario, request.options, out=request.out,
                        observers=lambda plan, out: _observers(request, plan))


def _observers(request: RunRequest, plan) -> list:
    from .metrics import DockingDeadline, study_observers
    observers = study_observers(plan) if request.metrics else []
    if request.stop_when_undockable:
        observers.append(DockingDeadline())
    if request.out is not None and request.columns is not None:
        observers.insert(0, CsvWriter(request.out / RESULTS_FILE, request.columns))
    return observers


def run_apart(requests: Sequence[RunRequest], jobs: int = 1) -> list[RunResult]:
    """Run each request in a fresh process (spawned, one run per process), `jobs` at a
    time; -> their results, in order."""
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=jobs, mp_context=context, max_tasks_per_child=1) as pool:
        return list(pool.map(run_here, requests))
