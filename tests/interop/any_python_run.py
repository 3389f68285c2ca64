"""Run FMUs with fmpy.simulate_fmu in the Python that runs this script (any CPython from 3.10
on, with fmpy and numpy only) and save every run's rows.

usage: python any_python_run.py OUT.npz STOP STEP START_VALUES FMU...

START_VALUES: JSON {fmu stem: {variable: value}}. OUT.npz holds, for each FMU stem, the rows
(time first, then every variable FMPy recorded) and `<stem>.names`, and `numpy`: the version.
"""
import json
import sys
from pathlib import Path

import numpy as np
from fmpy import simulate_fmu

out, stop, step, start_values = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), json.loads(sys.argv[4])
saved = {"numpy": np.array(np.__version__)}
for path in sys.argv[5:]:
    stem = Path(path).stem
    result = simulate_fmu(path, stop_time=stop, step_size=step, output_interval=step,
                          start_values=start_values.get(stem, {}))
    saved[stem] = np.column_stack([result[name] for name in result.dtype.names])
    saved[f"{stem}.names"] = np.array(result.dtype.names)
np.savez(out, **saved)
