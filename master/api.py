"""The master as a Python library: run a scenario file with typed options and observers.

    from master.api import Override, RunOptions, simulate
    result = simulate(Path("build/ssp/docking_case2.ssp"),
                      RunOptions(step_size=1e-3, overrides=(Override("plant", "EI1", 8000.0),)),
                      out=Path("results/docking_case2"),
                      observers=lambda plan, out: [CsvWriter(out / "results.csv")])
    result.outcome.status == COMPLETED, result.metrics

`simulate` is the one way a run is made: the CLI's `master run` and the studies' runs
(fsr_cosim.runs) both go through it. Underneath, `prepare` reads and validates a scenario
into a RunPlan and `run_scenario` runs a plan, for callers that hold the plan themselves.
"""
from __future__ import annotations

import logging
import tempfile
from collections.abc import Callable, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from .description import CouplingOption
from .engine import run
from .fmi import FMU_LOGGER
from .observers import Observer, SummaryWriter, summary_document
from .outcome import Outcome
from .plan import Override, RunOptions, RunPlan, prepare

__all__ = ["FMU_LOG_FILE", "CouplingOption", "Outcome", "Override", "RunOptions", "RunPlan", "RunResult",
           "SUMMARY_FILE", "prepare", "run_scenario", "simulate"]

SUMMARY_FILE, FMU_LOG_FILE = "summary.json", "fmu.log"
NO_OPTIONS = RunOptions()

#: the observers of a run, made once its plan is known: (plan, output folder or None) -> observers
ObserverFactory = Callable[[RunPlan, "Path | None"], Sequence[Observer]]


@dataclass(frozen=True)
class RunResult:
    """A finished run: how it ended (`outcome`), what each observer measured (`metrics`, by
    observer name, as in summary.json), the whole summary document, the run's name
    (SystemDescription.run_name) and its output folder (None: it wrote no files)."""

    outcome: Outcome
    metrics: dict[str, dict]
    summary: dict
    run_name: str
    out: Path | None


def simulate(scenario: Path, options: RunOptions = NO_OPTIONS, *,
             out: Path | Callable[[RunPlan], Path] | None = None,
             observers: ObserverFactory | None = None) -> RunResult:
    """Read and validate `scenario` (.ssp or folder) with `options` in a temporary folder of
    its own (removed afterwards), make its observers, run it and return the result. `out` is
    the output folder or a function of the plan giving it (None: no files; see run_scenario
    for what goes there). SspError (bad input) before any FMU is instantiated."""
    with tempfile.TemporaryDirectory(prefix="master-") as workdir:
        plan = prepare(scenario, Path(workdir), options)
        folder = out(plan) if callable(out) else out
        chosen = list(observers(plan, folder)) if observers is not None else []
        outcome = run_scenario(plan, folder, chosen)
    summary = summary_document(plan.description.name, plan.experiment, outcome, chosen, plan.parameters,
                               variant=plan.description.variant)
    return RunResult(outcome, summary["metrics"], summary, plan.description.run_name, folder)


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
