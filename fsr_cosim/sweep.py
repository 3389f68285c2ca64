"""Sweeps on Dask: a grid of runs over the values of some keys (--vary), each grid point
optionally a bisection on one more key (--bisect) for the boundary where docking stops.

The keys and their values are fsr_cosim.sweep_keys'; the lines fsr_cosim.sweep_lines'; the
searches fsr_cosim.search's; a run is a RunRequest (fsr_cosim.runs) judged by
fsr_cosim.verdict; the files are written by fsr_cosim.sweep_files. Each line's next run is submitted as soon as its last one returned, so
the lines' searches run concurrently. The stability map (fsr_cosim.stability_map) is one
sweep: a line per variant, bisection on ``step``. The runs go to the workers with the
scenario as data and come back as data (fsr_cosim.cluster): a cluster needs no disk in
common with the client.
"""
from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from master.errors import MasterError, Problem, SspError

from .cluster import RETRIES, ClusterError, dask_client, scenario_folder, scenarios_on_workers
from .runs import RunRequest, run_here
from .search import BisectSpec
from .sweep_files import run_row, write_run, write_sweep
from .sweep_lines import Grid, Line, ProbeResult, grid_lines
from .verdict import judge


class SweepError(MasterError):
    """A run of the sweep could not be made as asked (the scenario refused its options)."""


def run_probe(request: RunRequest) -> ProbeResult:
    """Run `request` in this (worker) process, recording only what the metrics read, and judge
    docking. Bad input is returned, not judged."""
    try:
        result = run_here(request)
        verdict = judge(result)
    except MasterError as error:  # bad input, or a run with nothing to judge (VerdictError)
        return ProbeResult(False, "bad input", None, str(error))
    return ProbeResult(verdict.docks, verdict.outcome, result)


def run_probe_on_worker(digest: str, request: RunRequest) -> ProbeResult:
    """run_probe on a Dask worker, of the scenario with this digest that the worker holds
    (fsr_cosim.cluster) in place of the client's path in `request`."""
    return run_probe(replace(request, scenario=scenario_folder(digest)))


def run_lines(client, lines: Sequence[Line], key: str | None, out: Path, label: str, progress: bool) -> None:
    """Run every line's search to its end on `client`, writing each run into out/runs. The
    workers are checked and given the scenarios first (fsr_cosim.cluster.scenarios_on_workers);
    a run on a worker that dies is run again on another."""
    scenarios = [(line.request.scenario, line.request.options.variant) for line in lines]
    with scenarios_on_workers(client, scenarios) as digests:
        _search(client, digests, lines, key, out, label, progress)


def _search(client, digests: dict[Path, str], lines: Sequence[Line], key: str | None, out: Path, label: str,
            progress: bool) -> None:
    from distributed import KilledWorker, as_completed
    from tqdm import tqdm
    by_name = {line.name: line for line in lines}
    pending = as_completed(loop=client.loop)
    running = {}

    def submit(line: Line) -> None:
        for value in line.search.take():
            request = line.request_for(value, key)
            future = client.submit(run_probe_on_worker, digests[request.scenario], request, pure=False,
                                   key=f"probe-{line.name}-{value!r}", retries=RETRIES)
            running[future.key] = (line.name, value)
            pending.add(future)

    for line in lines:
        submit(line)
    total = sum(line.search.expected_runs() for line in lines)
    with tqdm(total=total, unit="run", desc=label, disable=not progress, file=sys.stderr) as bar:
        for future in pending:
            name, value = running.pop(future.key)
            at = f" at {key}={value!r}" if value is not None else ""
            try:
                result: ProbeResult = future.result()
            except KilledWorker as error:
                raise ClusterError(f"{name}{at}: lost: {error.allowed_failures + 1} worker(s) died running it, "
                                   f"the last {error.last_worker.address}") from error
            if result.error is not None:
                raise SweepError(f"{name}{at}: {result.error}")
            line = by_name[name]
            write_run(out / "runs" / name / ("run" if value is None else f"{key}_{value!r}"), result)
            line.search.record(value, result.docks, result.outcome)
            line.runs.append(run_row(value, result))
            bar.update()
            bar.set_postfix_str(f"{name}{at}: {result.outcome}", refresh=False)
            if not line.search.done:
                submit(line)
            if bar.n >= bar.total and pending.count():
                bar.total = bar.n + pending.count()


def sweep(base: RunRequest, vary: Grid, bisect: BisectSpec | None, out: Path, workers: int | None = None,
          scheduler: str | None = None, progress: bool = True) -> list[Line]:
    """Run the sweep on a Dask client of its own and write sweep.csv, sweep.json and sweep.png
    into `out`."""
    if bisect is not None and bisect.key in dict(vary):
        raise SspError([Problem(f"--bisect {bisect.key}", "the bisected key is also varied")])
    with dask_client(workers, scheduler) as client:
        return sweep_on(client, base, vary, bisect, out, progress)


def sweep_on(client, base: RunRequest, vary: Grid, bisect: BisectSpec | None, out: Path,
             progress: bool = True) -> list[Line]:
    """`sweep` on a given Dask client (several sweeps can share one cluster)."""
    lines = grid_lines(base, vary, bisect)
    out.mkdir(parents=True, exist_ok=True)
    run_lines(client, lines, bisect.key if bisect else None, out, "sweep", progress)
    write_sweep(lines, [key for key, _ in vary], bisect, base, out)
    return lines
