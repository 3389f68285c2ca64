"""Run FMUs one after another with fmpy.simulate_fmu in one process whose Python cannot import
the project, and print, as JSON, the last row of every run and the FMU modules loaded.

usage: python -I -S project_less_run.py SITE_PACKAGES STOP STEP FMU...

-I -S: no site processing, so the editable install of the project (a .pth file) is not on
sys.path; SITE_PACKAGES (numpy, scipy, fmpy, pythonfmu) is appended as a plain folder.
"""
import importlib.util
import json
import sys

sys.path.append(sys.argv[1])
stop, step = float(sys.argv[2]), float(sys.argv[3])
missing = [name for name in ("fsr", "master", "fsr_cosim") if importlib.util.find_spec(name) is None]
import fmpy  # noqa: E402

runs = []
for path in sys.argv[4:]:
    result = fmpy.simulate_fmu(path, stop_time=stop, step_size=step, output_interval=step)
    runs.append({name: float(result[name][-1]) for name in result.dtype.names})
print(json.dumps({"missing": missing, "runs": runs,
                  "modules": sorted(m for m in sys.modules if m.startswith(("fsr", "pythonfmu")) and "." not in m)}))
