"""Run an SSP folder with libcosimpy and print the time series of the given variables as
JSON {"times_ns": [...], "instance.variable": [...]}. Used by test_master_libcosim.py in a
subprocess, so that libcosim's FMU loading stays out of the test process.

usage: python libcosim_run.py SSP_FOLDER STEPS instance.variable ...
"""
import json
import sys

from libcosimpy.CosimEnums import CosimVariableType
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver


def main(folder: str, steps: int, names: list[str]) -> dict:
    log_output_level(CosimLogLevel.ERROR)
    execution = CosimExecution.from_ssp_file(folder)
    series = CosimObserver.create_time_series()
    execution.add_observer(series)
    wanted = []
    for name in names:
        instance, variable = name.split(".", 1)
        index = execution.slave_index_from_instance_name(instance)
        reference = next(v.reference for v in execution.slave_variables(index)
                         if v.name.decode() == variable)
        series.start_time_series(index, reference, CosimVariableType.REAL)
        wanted.append((name, index, reference))
    execution.step(steps)
    result = {}
    for name, index, reference in wanted:
        times, _step_numbers, values = series.time_series_real_samples(index, reference, 0, steps + 1)
        result["times_ns"], result[name] = list(times), list(values)
    return result


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1], int(sys.argv[2]), sys.argv[3:])))
