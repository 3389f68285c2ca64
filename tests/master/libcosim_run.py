"""Run an SSP (folder or .ssp archive) with libcosimpy and print, as JSON, whether every step
succeeded and the time series of the given Real or Integer variables:
{"completed": bool, "times_ns": [...], "instance.variable": [...]}. Used by the libcosim tests
in a subprocess, so that libcosim's FMU loading stays out of the test process.

usage: python libcosim_run.py SSP STEPS [--step-ns NS] instance.variable ...

--step-ns gives libcosim the step (ns) of an SSP without osp:FixedStepAlgorithm: libcosim 0.0.6
has no default there and cosim_ssp_execution_create then crashes (SIGSEGV) instead of failing.
"""
import argparse
import json

from libcosimpy.CosimEnums import CosimVariableType
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver

SAMPLERS = {CosimVariableType.REAL: CosimObserver.time_series_real_samples,
            CosimVariableType.INTEGER: CosimObserver.time_series_integer_samples}


def main(scenario: str, steps: int, names: list[str], step_ns: int | None = None) -> dict:
    """Step `scenario` `steps` times (of `step_ns` ns when given, else the OSP annotation's)."""
    log_output_level(CosimLogLevel.ERROR)
    execution = CosimExecution.from_ssp_file(scenario, step_size=step_ns)
    series = CosimObserver.create_time_series()
    execution.add_observer(series)
    wanted = []
    for name in names:
        instance, variable = name.split(".", 1)
        index = execution.slave_index_from_instance_name(instance)
        found = next(v for v in execution.slave_variables(index) if v.name.decode() == variable)
        kind = CosimVariableType(found.type)
        series.start_time_series(index, found.reference, kind)
        wanted.append((name, index, found.reference, SAMPLERS[kind]))
    result = {"completed": execution.step(steps)}
    for name, index, reference, sampler in wanted:
        times, _step_numbers, values = sampler(series, index, reference, 0, steps + 1)
        result["times_ns"], result[name] = list(times), list(values)
    return result


def _arguments() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario")
    parser.add_argument("steps", type=int)
    parser.add_argument("--step-ns", type=int, help="communication step (ns)")
    parser.add_argument("names", nargs="+", metavar="instance.variable")
    return parser.parse_args()


if __name__ == "__main__":
    arguments = _arguments()
    print(json.dumps(main(arguments.scenario, arguments.steps, arguments.names, arguments.step_ns)))
