"""How this project plugs into the generic master (master.extensions): the run metrics as
observers of every run, the subcommands build, report, map and findings, and one-thread BLAS
around every command.

Published in pyproject.toml under the entry-point group ``master.extensions``.
"""
from __future__ import annotations

import argparse
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

from master.cli import EXIT_OK, add_scenario_options, add_variant_option, positive_int, run_options
from master.extensions import Extension

if TYPE_CHECKING:  # the commands import what they need when they run
    from master.observers import Observer
    from master.plan import RunPlan


def study_observers(plan: RunPlan) -> list[Observer]:
    """The run metrics of fsr_cosim.metrics, for every run."""
    from .metrics import study_observers as observers
    return observers(plan)


@contextmanager
def blas_limits():
    """fsr_cosim.runs.single_threaded_blas, imported when a command runs."""
    from .runs import single_threaded_blas
    with single_threaded_blas():
        yield


def add_commands(commands: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """The project's subcommands of `master`."""
    _add_build(commands, common)
    _add_report(commands, common)
    _add_map(commands, common)
    _add_sweep(commands, common)
    _add_findings(commands, common)


def _add_build(commands, common) -> None:
    parser = commands.add_parser("build", parents=[common], help="build FMUs and pack scenarios",
                                 description="Build every FMU into OUT/fmus/<name>.fmu, then pack every "
                                             "scenario into OUT/ssp/<name>.ssp, from the sources installed "
                                             "with the package (or a checkout's, --repo).")
    parser.add_argument("--repo", type=Path, help="build from this checkout's fmus/ and ssp/ instead")
    parser.add_argument("--out", type=Path, default=Path("build"),
                        help="output folder for fmus/ and ssp/ (default ./build)")
    parser.set_defaults(handler=_build)


def _build(arguments: argparse.Namespace) -> int:
    from master.pack import pack_scenarios

    from .build import Sources, build_fmus
    sources = Sources.of_repository(arguments.repo.resolve()) if arguments.repo else Sources.installed()
    out = arguments.out.resolve()
    fmus = build_fmus(sources, out / "fmus")  # BuildError is a MasterError: exit 2
    packed = pack_scenarios(sources.scenarios, out / "fmus", out / "ssp")
    for path in [*fmus, *packed]:
        print(path)
    return EXIT_OK


def _add_report(commands, common) -> None:
    parser = commands.add_parser("report", parents=[common], help="draw the paper's figures",
                                 description="Figures like the paper's Figs. 3-9 (PNG) from the folders "
                                             "of `master run` (docs/figures.md).")
    parser.add_argument("runs", type=Path, nargs="*", metavar="RUN_DIR",
                        help="folders with results.csv and summary.json")
    parser.add_argument("--bursting", type=Path, nargs=2, metavar=("DISCRETE_DIR", "FINE_DIR"),
                        help="Fig. 3: Fx of a discrete run over a fine-step run")
    parser.add_argument("--out", type=Path, default=Path("results") / "figures",
                        help="output folder (default results/figures)")
    parser.set_defaults(handler=_report)


def _report(arguments: argparse.Namespace) -> int:
    from .figures import bursting_figure, read_run, run_figures
    paths = [path for folder in arguments.runs for path in run_figures(read_run(folder), arguments.out)]
    if arguments.bursting:
        discrete, fine = (read_run(folder) for folder in arguments.bursting)
        paths.append(bursting_figure(discrete, fine, arguments.out / "fig3_bursting.png"))
    for path in paths:
        print(path)
    return EXIT_OK


def _add_map(commands, common) -> None:
    parser = commands.add_parser(
        "map", parents=[common], help="largest sampling period that docks, per variant",
        description="Stability map: for each variant, the largest T at which the scenario still docks "
                    "(bisection on a log scale; runs in parallel on Dask). See docs/stability.md.")
    parser.add_argument("scenario", type=Path, help=".ssp archive or unpacked folder")
    parser.add_argument("--variants", type=lambda text: text.split(","), metavar="NAMES",
                        help="comma-separated variant names (default: all; see docs/stability.md)")
    add_variant_option(parser)
    parser.add_argument("--t-min", type=float, default=1e-4, help="bracket's small end (s), default 1e-4")
    parser.add_argument("--t-max", type=float, default=1e-2, help="bracket's large end (s), default 1e-2")
    parser.add_argument("--stop", type=float,
                        help="stop time of each run (s); default the scenario's: a slow divergence "
                             "can start after 2 s (docs/stability.md)")
    _add_search_options(parser, "map")
    parser.set_defaults(handler=_map)


def _add_search_options(parser: argparse.ArgumentParser, command: str) -> None:
    """The options of a search on Dask: bisection, workers or scheduler, output, progress."""
    parser.add_argument("--grid", type=int, default=2, metavar="N",
                        help="log-spaced probes on the bisection's range first (default 2: its ends)")
    parser.add_argument("--tolerance", type=float, default=0.05,
                        help="relative width at which bisection stops (default 0.05)")
    parser.add_argument("--workers", type=positive_int, help="local worker processes (default: cores)")
    parser.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="a running Dask scheduler")
    parser.add_argument("--out", type=Path, help=f"output folder (default results/{command}_<scenario>)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def _map(arguments: argparse.Namespace) -> int:
    from .stability import DEFAULT_VARIANTS, variants_named
    from .stability_map import MAP_CSV, MapSettings, make_map
    variants = variants_named(arguments.variants) if arguments.variants else DEFAULT_VARIANTS
    settings = MapSettings(t_min=arguments.t_min, t_max=arguments.t_max, tolerance=arguments.tolerance,
                           grid_points=arguments.grid, stop_time=arguments.stop, ssd_variant=arguments.variant)
    out = arguments.out or Path("results") / f"map_{arguments.scenario.stem}"
    lines = make_map(arguments.scenario, variants, settings, out, arguments.workers, arguments.scheduler,
                     progress=not arguments.quiet)
    for line in lines:
        bracket = line.bracket
        print(f"{line.variant.name}: docks up to T={bracket.largest_docking!r} s, fails from "
              f"T={bracket.smallest_failing!r} s ({bracket.failing_outcome}); {len(bracket.probes)} runs"
              + (f"; NOT MONOTONIC: docks at {[p.value for p in bracket.violations]}" if bracket.violations else ""))
    print(f"-> {out / MAP_CSV}")
    return EXIT_OK


def _add_sweep(commands, common) -> None:
    parser = commands.add_parser(
        "sweep", parents=[common], help="a grid of runs, or a bisection for where docking stops, on Dask",
        description="Run the scenario for every combination of the --vary values (each a bisection on "
                    "--bisect's key when given) on Dask and write sweep.csv, sweep.json and sweep.png. "
                    "A KEY is INSTANCE.PARAM, step, stop, algorithm, delay:INSTANCE or rate:INSTANCE; "
                    "the other options apply to every run.")
    add_scenario_options(parser)
    parser.add_argument("--vary", action="append", default=[], metavar="KEY=V1,V2,...",
                        help="values of one key; repeatable (the grid is their product)")
    parser.add_argument("--bisect", metavar="KEY=DOCKING:FAILING",
                        help="bisect KEY (log scale) from a value that docks to one that fails")
    parser.add_argument("--sample", action="append", default=[], metavar="KEY=DIST",
                        help="Monte Carlo: draw KEY from DIST, uniform:LO:HI, normal:MEAN:SD or choice:V1,V2,...; "
                             "repeatable (instead of --vary and --bisect; see docs/sweeps.md)")
    parser.add_argument("--runs", type=positive_int, default=100, help="Monte Carlo runs (default 100)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the Monte Carlo draws (default 0)")
    _add_search_options(parser, "sweep")
    parser.set_defaults(handler=_sweep)


def _sweep(arguments: argparse.Namespace) -> int:
    from .runs import RunRequest
    from .sweep import sweep
    from .sweep_files import SWEEP_CSV
    from .sweep_keys import parse_bisect, parse_vary
    base = RunRequest(arguments.scenario.resolve(), run_options(arguments))
    out = arguments.out or Path("results") / f"sweep_{arguments.scenario.stem}"
    if arguments.sample:
        return _monte_carlo(arguments, base, out)
    vary = [parse_vary(text) for text in arguments.vary]
    bisect = parse_bisect(arguments.bisect, arguments.tolerance, arguments.grid) if arguments.bisect else None
    lines = sweep(base, vary, bisect, out, arguments.workers, arguments.scheduler, progress=not arguments.quiet)
    for line in lines:
        bracket = line.search.result()
        if bracket is None:
            print(f"{line.name}: {line.runs[0]['outcome']}")
        else:
            print(f"{line.name}: docks at {bisect.key}={bracket.largest_docking!r}, fails at "
                  f"{bisect.key}={bracket.smallest_failing!r} ({bracket.failing_outcome}); {len(line.runs)} runs")
    print(f"-> {out / SWEEP_CSV}")
    return EXIT_OK


def _monte_carlo(arguments: argparse.Namespace, base, out: Path) -> int:
    from master.errors import Problem, SspError

    from .monte_carlo import monte_carlo, parse_sample
    from .sweep_files import SWEEP_CSV
    if arguments.vary or arguments.bisect:
        raise SspError([Problem("--sample", "a Monte Carlo samples its keys: give no --vary or --bisect")])
    samples = [parse_sample(text) for text in arguments.sample]
    estimate = monte_carlo(base, samples, arguments.runs, arguments.seed, out, arguments.workers,
                           arguments.scheduler, progress=not arguments.quiet)
    low, high = estimate["docking_probability_interval"]
    print(f"docked {estimate['docked']} of {estimate['runs']}: P(dock) = {estimate['docking_probability']:.4g}, "
          f"95 % interval [{low:.4g}, {high:.4g}]")
    print(f"-> {out / SWEEP_CSV}")
    return EXIT_OK


def _add_findings(commands, common) -> None:
    parser = commands.add_parser(
        "findings", parents=[common], help="run the findings' scenarios and write docs/findings.md",
        description="Run every scenario and study of docs/findings.md (and the stability map), then "
                    "write the document from their results (its tables, figures and the sensitivity "
                    "margins; the running text's other numbers are typed in docs/findings.template.md).")
    parser.add_argument("--repo", type=Path, default=Path.cwd(), help="repository root (default .)")
    parser.add_argument("--jobs", type=positive_int, default=2, help="runs at a time (default 2)")
    parser.add_argument("--out", type=Path, help="folder of the runs (default REPO/results/findings)")
    parser.add_argument("--skip-runs", action="store_true",
                        help="rewrite the document from the runs already in --out")
    parser.set_defaults(handler=_findings)


def _findings(arguments: argparse.Namespace) -> int:
    from .findings import write_findings
    repo = arguments.repo.resolve()
    print(write_findings(repo, arguments.out or repo / "results" / "findings", arguments.jobs,
                         run=not arguments.skip_runs))
    return EXIT_OK


EXTENSION = Extension(name="fsr-cosim", add_commands=add_commands, observers=study_observers,
                      run_context=blas_limits)
