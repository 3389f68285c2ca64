"""Run a packed SSP with ecospy (ecos) and print, as JSON, the time and the given variables after
every step: {"times": [...], "instance.variable": [...]}. A subprocess of the interop tests, so
that ecos's FMU loading stays out of the test process.

usage: python ecos_run.py SSP STEPS STEP [--set instance.variable=VALUE ...] instance.variable ...

--set gives a parameter before initialization (Integer when VALUE is an integer literal);
ecos's init applies one named ParameterSet, and our .ssv files have one name per component,
so the test passes them this way. ecos needs libtbb loaded globally before it is imported.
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
    for setting in arguments.set:
        name, value = setting.split("=", 1)
        if value.lstrip("-").isdigit():
            simulation.set_integer(identifier(name), int(value))
        else:
            simulation.set_real(identifier(name), float(value))
    simulation.init(0.0)
    result = {"times": [], **{name: [] for name in arguments.names}}
    for _ in range(arguments.steps):
        simulation.step(1)
        result["times"].append(simulation.get_time())
        for name in arguments.names:
            result[name].append(simulation.get_real(identifier(name)))
    simulation.terminate()
    return result


def _arguments() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario")
    parser.add_argument("steps", type=int)
    parser.add_argument("step", type=float)
    parser.add_argument("--set", action="append", default=[], metavar="instance.variable=VALUE")
    parser.add_argument("names", nargs="+", metavar="instance.variable")
    return parser.parse_args()


if __name__ == "__main__":
    print(json.dumps(main(_arguments())))
