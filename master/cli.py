"""The ``master`` command line: run, validate, info and container, plus the subcommands of the
installed extensions (master.extensions; this project's: build, report, map, sweep, findings).

Exit codes: 0 the run reached its stop time, or an FMU ended it (or the command succeeded); 2 bad
input or usage;
3 an FMU stopped the run (results kept); 4 an observer stopped the run (e.g. divergence
detected; results kept); 128 + the signal's number when SIGINT (130) or SIGTERM (143)
interrupted it (results kept); 141 when the reader of the output went away; 1 anything else.
An error of the operating system on a path of the user's (a missing or unwritable folder, a
full disk) is bad input: 2, with the path and what is wrong. Failures print one line on
stderr; --debug adds the traceback.
"""
from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import tempfile
import traceback
from contextlib import ExitStack
from pathlib import Path

from . import __version__
from .errors import MasterError, printable

EXIT_OK, EXIT_FAILURE, EXIT_BAD_INPUT, EXIT_STOPPED_BY_FMU, EXIT_STOPPED_BY_OBSERVER = 0, 1, 2, 3, 4
EXIT_INTERRUPTED = 128 + signal.SIGINT
EXIT_BROKEN_PIPE = 128 + signal.SIGPIPE
RESULTS_FILE = "results.csv"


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


class _Warnings(logging.Handler):
    """The warnings of the ``master.input`` logger (what the reader read past, such as an
    archive entry repeated with identical bytes), one line each on the current stderr."""

    def emit(self, record: logging.LogRecord) -> None:
        print(f"master: warning: {printable(record.getMessage())}", file=sys.stderr)


def _show_input_warnings() -> None:
    logger = logging.getLogger("master.input")
    if not any(isinstance(handler, _Warnings) for handler in logger.handlers):
        logger.addHandler(_Warnings(logging.WARNING))
        logger.propagate = False


def _command(argv: list[str] | None) -> int:
    debug = "--debug" in (sys.argv[1:] if argv is None else argv)
    _show_input_warnings()
    try:
        from .extensions import entered, installed
        extensions = installed()
        arguments = _parser(extensions).parse_args(argv)
        with ExitStack() as stack:
            entered(stack, extensions)
            return arguments.handler(arguments)
    except MasterError as error:
        return _fail(debug, error, EXIT_BAD_INPUT)
    except BrokenPipeError:  # the reader of stdout went away (`| head`): nothing left to say
        return EXIT_BROKEN_PIPE
    except OSError as error:  # a folder or file of the user's: missing, unwritable, a full disk
        return _fail(debug, OsProblem(error), EXIT_BAD_INPUT)
    except KeyboardInterrupt as error:
        return _fail(debug, error, EXIT_INTERRUPTED)
    except Exception as error:  # the CLI edge: every other failure still ends in one line
        return _fail(debug, error, EXIT_FAILURE)


class OsProblem(MasterError):
    """An OSError as the user reads it: the path, then what is wrong with it."""

    def __init__(self, error: OSError):
        path = error.filename if error.filename is not None else "(no path)"
        target = f" -> {error.filename2}" if error.filename2 is not None else ""
        super().__init__(f"{path}{target}: {(error.strerror or str(error)).lower()}")


def _fail(debug: bool, error: BaseException, code: int) -> int:
    if debug:
        traceback.print_exception(error)
    text = str(error) or type(error).__name__
    print(f"master: {printable(text)}", file=sys.stderr)
    return code


class Parser(argparse.ArgumentParser):
    """argparse with usage errors on one line (exit code 2), and no abbreviated options: a
    prefix of one option must not quietly stand for another (map's --variant, an SSD, is a
    prefix of its --variants, the controller variants)."""

    def __init__(self, *arguments, **options):
        options.setdefault("allow_abbrev", False)
        super().__init__(*arguments, **options)

    def error(self, message: str):
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: {printable(message)} (see {self.prog} --help)\n")


def _parser(extensions) -> argparse.ArgumentParser:
    common = Parser(add_help=False)
    common.add_argument("--debug", action="store_true", help="print the traceback of a failure")
    parser = Parser(
        prog="master",
        description="Fixed-step co-simulation master for FMI 1.0, 2.0 and 3.0 co-simulation FMUs "
                    "described by SSP 1.0.",
        epilog="exit codes: 0 done, 2 bad input or usage, 3 stopped by an FMU (results kept), "
               "4 stopped by an observer (results kept), 130/143 interrupted by SIGINT/SIGTERM "
               "(results kept), 1 other failure")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.set_defaults(handler=lambda _: parser.print_help() or EXIT_BAD_INPUT, debug=False)
    commands = parser.add_subparsers(title="commands", parser_class=Parser)

    run_parser = commands.add_parser("run", parents=[common], help="run a scenario",
                                     description="Run an SSP scenario (.ssp archive or unpacked folder).")
    add_scenario_options(run_parser)
    run_parser.add_argument("--out", type=Path, help="output folder (default results/<scenario>, for a "
                                                      "variant results/<scenario>-<variant>)")
    run_parser.add_argument("--output", action="append", default=[], metavar="PATTERN",
                            help="CSV column(s) instance.variable, * and ? as wildcards; repeatable "
                                 "(default: every Real output and input)")
    run_parser.add_argument("--every", type=positive_int, default=1, metavar="N",
                            help="write every N-th row (the last row is always written)")
    run_parser.add_argument("--plot", action="append", default=[], metavar="PATTERN",
                            help="draw the matching variables into plot_<n>.png; repeatable")
    run_parser.add_argument("--quiet", action="store_true", help="no progress bar")
    run_parser.set_defaults(handler=lambda arguments: _run(arguments, extensions))

    validate_parser = commands.add_parser("validate", parents=[common], help="check a scenario",
                                          description="Check a scenario against the SSP schemas and "
                                                      "its FMUs, without running it.")
    add_scenario_options(validate_parser)
    validate_parser.set_defaults(handler=_validate)

    info_parser = commands.add_parser("info", parents=[common], help="describe a scenario or an FMU",
                                      description="Print a scenario's components (with each FMU's version "
                                                  "and build), connections, parameters and experiment, or "
                                                  "what an FMU says of itself.")
    info_parser.add_argument("scenario", type=Path, help=".ssp archive, unpacked folder or .fmu")
    add_variant_option(info_parser)
    info_parser.set_defaults(handler=_info)
    container_parser = commands.add_parser(
        "container", parents=[common], help="a scenario as an fmucontainer description",
        description="Write the scenario's FMUs and a JSON description for fmu-manipulation-toolbox's "
                    "fmucontainer (its connections and the SSD's and .ssv parameter values), then build "
                    "the container with: fmucontainer -container NAME.json -no-auto-link -no-auto-input "
                    "-no-auto-output (run in OUT).")
    add_scenario_options(container_parser)
    container_parser.add_argument("--out", type=Path, required=True, help="output folder")
    container_parser.add_argument("--output", action="append", default=[], metavar="INSTANCE.VARIABLE",
                                  help="expose this variable as a container output; repeatable")
    container_parser.set_defaults(handler=_container)
    for extension in extensions:
        if extension.add_commands:
            extension.add_commands(commands, common)
    return parser


def add_scenario_options(parser: argparse.ArgumentParser) -> None:
    """The options that choose how a scenario runs: variant, step, stop, algorithm, --set,
    --delay, --rate."""
    parser.add_argument("scenario", type=Path, help=".ssp archive or unpacked folder")
    add_variant_option(parser)
    parser.add_argument("--step", type=float, help="communication step T (s); default from the SSP")
    parser.add_argument("--stop", type=float, help="stop time (s); default DefaultExperiment stopTime")
    from .algorithms import ALGORITHMS
    parser.add_argument("--algorithm", choices=sorted(ALGORITHMS),
                        help="gauss-seidel (default: no added delay) or jacobi (one sample of delay)")
    parser.add_argument("--set", action="append", default=[], metavar="INSTANCE.PARAM=VALUE",
                        dest="overrides", help="set a parameter; repeatable")
    parser.add_argument("--delay", action="append", default=[], metavar="INSTANCE=D",
                        help="INSTANCE's outputs reach their readers D samples later (computation "
                             "delay); repeatable")
    parser.add_argument("--rate", action="append", default=[], metavar="INSTANCE=M",
                        help="INSTANCE steps every M-th step with step M*T, its outputs held in "
                             "between (multi-rate); repeatable")


def add_variant_option(parser: argparse.ArgumentParser) -> None:
    """--variant NAME: which SSD of the scenario's root to read."""
    parser.add_argument("--variant", metavar="NAME",
                        help="read this .ssd file of the scenario's root (file name or stem) instead of "
                             "SystemStructure.ssd (SSP variants; `master info` lists them)")


def positive_int(text: str) -> int:
    """An argparse type: an integer >= 1."""
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text} is not a positive integer")
    return value


def run_options(arguments: argparse.Namespace):
    """The RunOptions of the options add_scenario_options declared."""
    from .plan import RunOptions, parse_coupling_option, parse_override
    return RunOptions(step_size=arguments.step, stop_time=arguments.stop, algorithm=arguments.algorithm,
                      overrides=tuple(parse_override(text) for text in arguments.overrides),
                      delays=tuple(parse_coupling_option("--delay", text) for text in arguments.delay),
                      rates=tuple(parse_coupling_option("--rate", text) for text in arguments.rate),
                      variant=arguments.variant)


def _run(arguments: argparse.Namespace, extensions) -> int:
    from .api import simulate
    from .extensions import run_observers
    from .observers import CsvWriter, PlotWriter, Progress
    from .outcome import COMPLETED, INTERRUPTED, STOPPED_BY_FMU, STOPPED_BY_OBSERVER, TERMINATED

    def observers(plan, out: Path):
        chosen = [CsvWriter(out / RESULTS_FILE, arguments.output, arguments.every),
                  Progress(quiet=arguments.quiet), *run_observers(plan, extensions)]
        if arguments.plot:
            chosen.append(PlotWriter(out, arguments.plot, arguments.every))
        return chosen

    result = simulate(arguments.scenario, run_options(arguments), observers=observers,
                      out=lambda plan: arguments.out or Path("results") / plan.description.run_name)
    outcome, out = result.outcome, result.out
    print(f"{result.run_name}: {outcome.status}: {outcome.message} -> {out}")
    if outcome.status not in (COMPLETED, TERMINATED):
        print(f"master: {outcome.message}", file=sys.stderr)
    if outcome.status == INTERRUPTED:
        return 128 + signal.Signals[outcome.signal].value
    return {COMPLETED: EXIT_OK, TERMINATED: EXIT_OK, STOPPED_BY_FMU: EXIT_STOPPED_BY_FMU,
            STOPPED_BY_OBSERVER: EXIT_STOPPED_BY_OBSERVER}[outcome.status]


def _container(arguments: argparse.Namespace) -> int:
    from .container import write_container_folder
    from .plan import prepare
    with tempfile.TemporaryDirectory(prefix="master-") as workdir:
        plan = prepare(arguments.scenario, Path(workdir), run_options(arguments))
        print(write_container_folder(plan, arguments.out, tuple(arguments.output)))
    return EXIT_OK


def _validate(arguments: argparse.Namespace) -> int:
    from .errors import SspError
    from .plan import prepare
    with tempfile.TemporaryDirectory(prefix="master-") as workdir:
        try:
            plan = prepare(arguments.scenario, Path(workdir), run_options(arguments))
        except SspError as error:
            for problem in error.problems:
                print(problem)
            raise
    experiment, description = plan.experiment, plan.description
    for note in description.notes:
        print(f"note: {note}")
    print(f"{description.name}: valid; {len(plan.order)} components, {len(plan.couplings)} "
          f"connections, {experiment.steps} steps of {experiment.step_size} s with "
          f"{experiment.algorithm} in the order {' -> '.join(plan.order)}")
    print(printable(f"variant: {description.variant}"))
    print(f"algorithm: {experiment.algorithm} ({experiment.algorithm_reason})")
    return EXIT_OK


def _info(arguments: argparse.Namespace) -> int:
    from .fmus import fmu_identity
    from .plan import algorithm_choice, read_scenario
    with tempfile.TemporaryDirectory(prefix="master-") as workdir:
        if arguments.scenario.suffix == ".fmu" and arguments.scenario.is_file():
            for line in fmu_identity(arguments.scenario, arguments.scenario.name, Path(workdir)):
                print(line)
            return EXIT_OK
        description = read_scenario(arguments.scenario, Path(workdir), arguments.variant)
        print(printable(f"system {description.name} ({description.variant})"))
        print("variants:")
        for variant in description.variants:
            print(printable(f"  {variant}{' (shown)' if variant == description.variant else ''}"))
        print("components:")
        for index, component in enumerate(description.components):
            print(f"  {component.name}: {component.source} ({len(component.connectors)} connectors)")
            if component.fmu_path.is_file():
                for line in fmu_identity(component.fmu_path, component.source, Path(workdir) / f"fmu{index}"):
                    print(f"    {line}")
    print("connections:")
    for connection in description.connections:
        transform = "" if (connection.factor, connection.offset) == (1.0, 0.0) else \
            f" (x {connection.factor!r} + {connection.offset!r})"
        print(f"  {connection.start} -> {connection.end}{transform}")
    print("parameters:")
    for parameter in description.parameters:
        print(f"  {parameter.component}.{parameter.name} = {parameter.value!r} ({parameter.location})")
    step = description.step
    algorithm, reason = algorithm_choice(description)
    print(f"experiment: start {description.start_time!r} s, stop {description.stop_time!r} s, "
          f"step {step.step_size if step else None!r} s, algorithm {algorithm}")
    print(f"algorithm: {algorithm} ({reason})")
    if description.notes:
        print("other files:")
        for note in description.notes:
            print(f"  {note}")
    return EXIT_OK
