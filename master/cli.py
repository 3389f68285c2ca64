"""The ``master`` command line: run, validate, info, build.

Exit codes: 0 the run reached its stop time (or validate/info/build succeeded);
2 bad input or usage; 3 an FMU stopped the run (results kept); 4 an observer stopped the
run (e.g. divergence detected; results kept); 130 interrupted by the user; 1 anything else.
Failures print one line on stderr; --debug adds the traceback.
"""
from __future__ import annotations

import argparse
import logging
import os
import sys
import tempfile
import traceback
from pathlib import Path

import scipy.linalg  # noqa: F401 -- loads scipy's own OpenBLAS now, so that the one-thread
# limit below covers it too (the LQR FMU would load it later, outside the limit)
from threadpoolctl import threadpool_limits

from . import __version__
from .algorithms import ALGORITHMS
from .engine import COMPLETED, FMU_LOGGER, INTERRUPTED, STOPPED_BY_FMU, STOPPED_BY_OBSERVER, Outcome, run
from .errors import MasterError, SspError, Problem
from .metrics import metric_observers
from .observers import CsvWriter, PlotWriter, Progress, SummaryWriter
from .plan import Override, RunOptions, RunPlan, prepare, read_scenario

EXIT_OK, EXIT_FAILURE, EXIT_BAD_INPUT, EXIT_STOPPED_BY_FMU, EXIT_STOPPED_BY_OBSERVER = 0, 1, 2, 3, 4
EXIT_INTERRUPTED = 130
EXIT_OF_STATUS = {COMPLETED: EXIT_OK, STOPPED_BY_FMU: EXIT_STOPPED_BY_FMU,
                  STOPPED_BY_OBSERVER: EXIT_STOPPED_BY_OBSERVER, INTERRUPTED: EXIT_INTERRUPTED}
RESULTS_FILE, SUMMARY_FILE, FMU_LOG_FILE = "results.csv", "summary.json", "fmu.log"


def main(argv: list[str] | None = None) -> int:
    """Parse `argv` (default sys.argv[1:]), run the subcommand, return the exit code.

    Called as the program (argv None: the console script, ``python -m master``), it ends the
    process itself once every output is closed and flushed, skipping the interpreter's
    teardown: the Python FMUs' libraries stay loaded (see engine.Instance.free) and tearing
    the interpreter down under them occasionally aborts the process (observed about once in
    40 runs with --plot), which would turn a finished run's exit code into 134."""
    code = _command(argv)
    if argv is None:
        sys.stdout.flush()
        sys.stderr.flush()
        logging.shutdown()
        os._exit(code)
    return code


def _command(argv: list[str] | None) -> int:
    arguments = _parser().parse_args(argv)
    try:
        # the controllers' matrices are 10x10..30x30: multi-threaded OpenBLAS makes them
        # 25x slower on a 2-core machine (an LQR sample: 8 ms against 0.35 ms)
        with threadpool_limits(limits=1, user_api="blas"):
            return arguments.handler(arguments)
    except MasterError as error:
        return _fail(arguments, error, EXIT_BAD_INPUT)
    except KeyboardInterrupt as error:
        return _fail(arguments, error, EXIT_INTERRUPTED)
    except Exception as error:  # the CLI edge: every other failure still ends in one line
        return _fail(arguments, error, EXIT_FAILURE)


def _fail(arguments: argparse.Namespace, error: BaseException, code: int) -> int:
    if arguments.debug:
        traceback.print_exception(error)
    text = str(error) or type(error).__name__
    print(f"master: {text}", file=sys.stderr)
    return code


class _Parser(argparse.ArgumentParser):
    """argparse with usage errors on one line (exit code 2)."""

    def error(self, message: str):
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: {message} (see {self.prog} --help)\n")


def _parser() -> argparse.ArgumentParser:
    common = _Parser(add_help=False)
    common.add_argument("--debug", action="store_true", help="print the traceback of a failure")
    parser = _Parser(
        prog="master",
        description="Fixed-step co-simulation master for FMI 2.0 FMUs described by SSP 1.0.",
        epilog="exit codes: 0 done, 2 bad input or usage, 3 stopped by an FMU (results kept), "
               "4 stopped by an observer (results kept), 130 interrupted, 1 other failure")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.set_defaults(handler=lambda _: parser.print_help() or EXIT_BAD_INPUT, debug=False)
    commands = parser.add_subparsers(title="commands", parser_class=_Parser)

    run_parser = commands.add_parser("run", parents=[common], help="run a scenario",
                                     description="Run an SSP scenario (.ssp archive or unpacked folder).")
    _add_scenario_options(run_parser)
    run_parser.add_argument("--out", type=Path, help="output folder (default results/<scenario>)")
    run_parser.add_argument("--output", action="append", default=[], metavar="PATTERN",
                            help="CSV column(s) instance.variable, * and ? as wildcards; repeatable "
                                 "(default: every Real output and input)")
    run_parser.add_argument("--every", type=_positive_int, default=1, metavar="N",
                            help="write every N-th row (the last row is always written)")
    run_parser.add_argument("--plot", action="append", default=[], metavar="PATTERN",
                            help="draw the matching variables into plot_<n>.png; repeatable")
    run_parser.add_argument("--quiet", action="store_true", help="no progress bar")
    run_parser.set_defaults(handler=_run)

    validate_parser = commands.add_parser("validate", parents=[common], help="check a scenario",
                                          description="Check a scenario against the SSP schemas and "
                                                      "its FMUs, without running it.")
    _add_scenario_options(validate_parser)
    validate_parser.set_defaults(handler=_validate)

    info_parser = commands.add_parser("info", parents=[common], help="describe a scenario",
                                      description="Print components, connections, parameters, experiment.")
    info_parser.add_argument("scenario", type=Path, help=".ssp archive or unpacked folder")
    info_parser.set_defaults(handler=_info)

    report_parser = commands.add_parser("report", parents=[common], help="draw the paper's figures",
                                        description="Figures like the paper's Figs. 3-9 (PNG) from "
                                                    "the folders of `master run` (docs/figures.md).")
    report_parser.add_argument("runs", type=Path, nargs="*", metavar="RUN_DIR",
                               help="folders with results.csv and summary.json")
    report_parser.add_argument("--bursting", type=Path, nargs=2, metavar=("DISCRETE_DIR", "FINE_DIR"),
                               help="Fig. 3: Fx of a discrete run over a fine-step run")
    report_parser.add_argument("--out", type=Path, default=Path("results") / "figures",
                               help="output folder (default results/figures)")
    report_parser.set_defaults(handler=_report)

    build_parser = commands.add_parser("build", parents=[common], help="build FMUs and pack scenarios",
                                       description="Build fmus/<name>/ into build/fmus/<name>.fmu, then "
                                                   "pack ssp/<name>/ into build/ssp/<name>.ssp.")
    build_parser.add_argument("--repo", type=Path, default=Path.cwd(), help="repository root (default .)")
    build_parser.add_argument("--out", type=Path, help="output folder for fmus/ and ssp/ (default REPO/build)")
    build_parser.set_defaults(handler=_build)

    map_parser = commands.add_parser(
        "map", parents=[common], help="largest sampling period that docks, per variant",
        description="Stability map: for each variant, the largest T at which the scenario still docks "
                    "(bisection on a log scale; runs in parallel on Dask). See docs/stability.md.")
    map_parser.add_argument("scenario", type=Path, help=".ssp archive or unpacked folder")
    map_parser.add_argument("--variants", type=lambda text: text.split(","), metavar="NAMES",
                            help="comma-separated variant names (default: all; see docs/stability.md)")
    map_parser.add_argument("--t-min", type=float, default=1e-4, help="bracket's small end (s), default 1e-4")
    map_parser.add_argument("--t-max", type=float, default=1e-2, help="bracket's large end (s), default 1e-2")
    map_parser.add_argument("--grid", type=int, default=2, metavar="N",
                            help="log-spaced probes on the bracket before bisecting (default 2: its ends)")
    map_parser.add_argument("--tolerance", type=float, default=0.05,
                            help="relative width at which bisection stops (default 0.05)")
    map_parser.add_argument("--stop", type=float,
                            help="stop time of each run (s); default the scenario's: a slow divergence "
                                 "can start after 2 s (docs/stability.md)")
    map_parser.add_argument("--workers", type=_positive_int, help="local worker processes (default: cores)")
    map_parser.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="a running Dask scheduler")
    map_parser.add_argument("--out", type=Path, help="output folder (default results/map_<scenario>)")
    map_parser.add_argument("--quiet", action="store_true", help="no progress bar")
    map_parser.set_defaults(handler=_map)
    return parser


def _add_scenario_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", type=Path, help=".ssp archive or unpacked folder")
    parser.add_argument("--step", type=float, help="communication step T (s); default from the SSP")
    parser.add_argument("--stop", type=float, help="stop time (s); default DefaultExperiment stopTime")
    parser.add_argument("--algorithm", choices=sorted(ALGORITHMS),
                        help="gauss-seidel (default: no added delay) or jacobi (one sample of delay)")
    parser.add_argument("--set", action="append", default=[], metavar="INSTANCE.PARAM=VALUE",
                        dest="overrides", help="set a parameter; repeatable")


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text} is not a positive integer")
    return value


def _options(arguments: argparse.Namespace) -> RunOptions:
    return RunOptions(step_size=arguments.step, stop_time=arguments.stop, algorithm=arguments.algorithm,
                      overrides=tuple(parse_override(text) for text in arguments.overrides))


def parse_override(text: str) -> Override:
    """``INSTANCE.PARAM=VALUE`` as an Override; SspError when it has another shape."""
    target, equals, value = text.partition("=")
    component, dot, name = target.partition(".")
    if not (equals and dot and component and name):
        raise SspError([Problem(f"--set {text}", "expected INSTANCE.PARAM=VALUE")])
    return Override(component=component, name=name, text=value)


def _run(arguments: argparse.Namespace) -> int:
    with tempfile.TemporaryDirectory(prefix="master-") as workdir:
        plan = prepare(arguments.scenario, Path(workdir), _options(arguments))
        out = arguments.out or Path("results") / plan.description.name
        outcome = _run_with_outputs(plan, out, arguments)
    print(f"{plan.description.name}: {outcome.status}: {outcome.message} -> {out}")
    if outcome.status != COMPLETED:
        print(f"master: {outcome.message}", file=sys.stderr)
    return EXIT_OF_STATUS[outcome.status]


def _run_with_outputs(plan: RunPlan, out: Path, arguments: argparse.Namespace) -> Outcome:
    out.mkdir(parents=True, exist_ok=True)
    csv = CsvWriter(out / RESULTS_FILE, arguments.output, arguments.every)
    observers = [csv, Progress(quiet=arguments.quiet), *metric_observers()]
    if arguments.plot:
        observers.append(PlotWriter(out, arguments.plot, arguments.every))
    observers.append(SummaryWriter(out / SUMMARY_FILE, observers))
    handler = logging.FileHandler(out / FMU_LOG_FILE, mode="w", encoding="utf-8")
    handler.setFormatter(logging.Formatter("%(levelname)s %(message)s"))
    FMU_LOGGER.addHandler(handler)
    FMU_LOGGER.setLevel(logging.INFO)
    FMU_LOGGER.propagate = False
    try:
        return run(plan, observers)
    finally:
        FMU_LOGGER.removeHandler(handler)
        handler.close()


def _validate(arguments: argparse.Namespace) -> int:
    with tempfile.TemporaryDirectory(prefix="master-") as workdir:
        try:
            plan = prepare(arguments.scenario, Path(workdir), _options(arguments))
        except SspError as error:
            for problem in error.problems:
                print(problem)
            raise
    experiment = plan.experiment
    print(f"{plan.description.name}: valid; {len(plan.order)} components, {len(plan.couplings)} "
          f"connections, {experiment.steps} steps of {experiment.step_size} s with "
          f"{experiment.algorithm} in the order {' -> '.join(plan.order)}")
    return EXIT_OK


def _info(arguments: argparse.Namespace) -> int:
    with tempfile.TemporaryDirectory(prefix="master-") as workdir:
        description = read_scenario(arguments.scenario, Path(workdir))
    print(f"system {description.name}")
    print("components:")
    for component in description.components:
        print(f"  {component.name}: {component.source} ({len(component.connectors)} connectors)")
    print("connections:")
    for connection in description.connections:
        transform = "" if (connection.factor, connection.offset) == (1.0, 0.0) else \
            f" (x {connection.factor!r} + {connection.offset!r})"
        print(f"  {connection.start} -> {connection.end}{transform}")
    print("parameters:")
    for parameter in description.parameters:
        print(f"  {parameter.component}.{parameter.name} = {parameter.value!r} ({parameter.location})")
    step = description.step
    print(f"experiment: start {description.start_time!r} s, stop {description.stop_time!r} s, "
          f"step {step.step_size if step else None!r} s, algorithm {step.algorithm if step else None}")
    return EXIT_OK


def _map(arguments: argparse.Namespace) -> int:
    from .stability import DEFAULT_VARIANTS, variants_named
    from .stability_map import MAP_CSV, MapSettings, make_map
    variants = variants_named(arguments.variants) if arguments.variants else DEFAULT_VARIANTS
    settings = MapSettings(t_min=arguments.t_min, t_max=arguments.t_max, tolerance=arguments.tolerance,
                           grid_points=arguments.grid, stop_time=arguments.stop)
    out = arguments.out or Path("results") / f"map_{arguments.scenario.stem}"
    lines = make_map(arguments.scenario, variants, settings, out, arguments.workers, arguments.scheduler,
                     progress=not arguments.quiet)
    for line in lines:
        bracket = line.bracket
        print(f"{line.variant.name}: docks up to T={bracket.largest_docking!r} s, fails from "
              f"T={bracket.smallest_failing!r} s ({bracket.failing_outcome}); {len(bracket.probes)} runs"
              + (f"; NOT MONOTONIC: docks at {[p.period for p in bracket.violations]}" if bracket.violations else ""))
    print(f"-> {out / MAP_CSV}")
    return EXIT_OK


def _report(arguments: argparse.Namespace) -> int:
    from .figures import bursting_figure, read_run, run_figures
    paths = [path for folder in arguments.runs for path in run_figures(read_run(folder), arguments.out)]
    if arguments.bursting:
        discrete, fine = (read_run(folder) for folder in arguments.bursting)
        paths.append(bursting_figure(discrete, fine, arguments.out / "fig3_bursting.png"))
    for path in paths:
        print(path)
    return EXIT_OK


def _build(arguments: argparse.Namespace) -> int:
    from .build import build_fmus  # written with the FMU build (foundation issue)
    from .pack import pack_scenarios
    repo = arguments.repo.resolve()
    out = arguments.out.resolve() if arguments.out else repo / "build"
    fmus = build_fmus(repo, out / "fmus")  # BuildError is a MasterError: exit 2
    packed = pack_scenarios(repo / "ssp", out / "fmus", out / "ssp")
    for path in [*fmus, *packed]:
        print(path)
    return EXIT_OK
