"""The master as a Python library: prepare a plan from a scenario, run it with observers.

    from master.api import RunOptions, prepare, run_scenario
    plan = prepare(Path("build/ssp/docking_case2.ssp"), workdir, RunOptions(step_size=1e-3))
    outcome = run_scenario(plan, Path("results/docking_case2"), [CsvWriter(...)])

The CLI, the studies and the tests run scenarios through `run_scenario`.
"""
from __future__ import annotations

import logging
from collections.abc import Sequence
from contextlib import contextmanager
from pathlib import Path

from .engine import run
from .fmi import FMU_LOGGER
from .observers import Observer, SummaryWriter
from .outcome import Outcome
from .plan import Override, RunOptions, RunPlan, prepare

__all__ = ["FMU_LOG_FILE", "Outcome", "Override", "RunOptions", "RunPlan", "SUMMARY_FILE", "prepare",
           "run_scenario"]

SUMMARY_FILE, FMU_LOG_FILE = "summary.json", "fmu.log"


def run_scenario(plan: RunPlan, out: Path | None = None, observers: Sequence[Observer] = ()) -> Outcome:
    """Run `plan` with `observers` (in this order; see master.observers) and return how it
    ended. With `out` (created if needed), what the FMUs log goes to out/fmu.log and the
    outcome, the experiment, the parameters and every observer's metrics to
    out/summary.json (written at the end, also after a failure or an interruption)."""
    if out is None:
        return run(plan, observers)
    out.mkdir(parents=True, exist_ok=True)
    summary = SummaryWriter(out / SUMMARY_FILE, observers, plan.parameters)
    with _fmu_log_file(out / FMU_LOG_FILE):
        return run(plan, [*observers, summary])


@contextmanager
def _fmu_log_file(path: Path):
    """Send the FMUs' log messages to `path` (and nowhere else) while the block runs."""
    handler = logging.FileHandler(path, mode="w", encoding="utf-8")
    handler.setFormatter(logging.Formatter("%(levelname)s %(message)s"))
    FMU_LOGGER.addHandler(handler)
    FMU_LOGGER.setLevel(logging.INFO)
    FMU_LOGGER.propagate = False
    try:
        yield
    finally:
        FMU_LOGGER.removeHandler(handler)
        handler.close()
