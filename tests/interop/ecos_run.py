"""Run a packed SSP with ecospy (ecos) and print, as JSON, the time and the given variables after
every step: {"times": [...], "instance.variable": [...]}. A subprocess of the interop tests, so
that ecos's FMU loading stays out of the test process.

usage: python ecos_run.py SSP STEPS STEP [--parameter-set NAME] [--integer NAME]... instance.variable ...

--parameter-set: the name of the ParameterSet ecos's init applies (one name for all
components); --integer: a variable to read as an Integer. ecos needs libtbb loaded globally
before it is imported.
"""
import argparse
import ctypes
import json
import sys
from pathlib import Path

ctypes.CDLL(str(Path(sys.prefix) / "lib" / "libtbb.so.12"), mode=ctypes.RTLD_GLOBAL)
from ecospy import EcosLib, EcosSimulation  # noqa: E402


def identifier(name: str) -> str:
    instance, variable = name.split(".", 1)
    return f"{instance}::{variable}"


def main(arguments: argparse.Namespace) -> dict:
    EcosLib.set_log_level("warn")
    simulation = EcosSimulation(ssp_path=arguments.scenario, step_size=arguments.step)
    simulation.init(0.0, parameter_set=arguments.parameter_set)
    result = {"times": [], **{name: [] for name in arguments.names}}
    for _ in range(arguments.steps):
        simulation.step(1)
        result["times"].append(simulation.get_time())
        for name in arguments.names:
            read = simulation.get_integer if name in arguments.integer else simulation.get_real
            result[name].append(read(identifier(name)))
    simulation.terminate()
    return result


def _arguments() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario")
    parser.add_argument("steps", type=int)
    parser.add_argument("step", type=float)
    parser.add_argument("--parameter-set", help="the ParameterSet name ecos's init applies")
    parser.add_argument("--integer", action="append", default=[], metavar="instance.variable",
                        help="a name to read as an Integer; repeatable (it is also read when named)")
    parser.add_argument("names", nargs="+", metavar="instance.variable")
    return parser.parse_args()


if __name__ == "__main__":
    print(json.dumps(main(_arguments())))
