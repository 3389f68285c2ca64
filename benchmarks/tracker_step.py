"""Work of the tracker per sample, in microseconds: the numpy law (`TrackingLaw.step`) and the
tracker FMU through FMPy (doStep alone, and a whole sample: set the 27 inputs, doStep, get the
22 outputs), medians per sample. Usage: python benchmarks/tracker_step.py [samples]"""
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from fsr.robot import Robot, paper_initial_state
from fsr.target import Eq66Trajectory
from fsr.tracking import Measurement, TrackerSettings, TrackingLaw
from fsr_cosim.build import Sources, build_fmus, repository_root

INPUTS = (("yt", 3), ("ytd", 3), ("ytdd", 3), ("q", 6), ("qd", 6), ("u_tip", 2), ("u_tip_d", 2),
          ("u_tip_dd", 2))
OUTPUTS = (("F", 6), ("u_r", 6), ("e", 3), ("ed", 3), ("V_i", 3))


def sample_inputs():
    q0, qd0 = paper_initial_state()
    yt, ytd, ytdd = Eq66Trajectory()(0.0)
    return [yt, ytd, ytdd, q0[:6], qd0[:6], np.full(2, 1e-3), np.zeros(2), np.zeros(2)]


def per_sample_us(function, n):
    """Median over n calls of function(k) [us] (the machine is shared: the mean carries the
    other engineers' load)."""
    function(0)
    times = np.empty(n)
    for k in range(n):
        start = time.perf_counter()
        function(k)
        times[k] = time.perf_counter() - start
    return float(np.median(times)) * 1e6


def main(n=2000, T=1e-3):
    values = sample_inputs()
    for algorithm in (1, 2):
        law = TrackingLaw(Robot(), TrackerSettings(algorithm=algorithm))
        m = Measurement(*values)
        print(f"numpy law, algorithm {algorithm}: {per_sample_us(lambda k: law.step(k * T, m), n):8.1f} us/sample")
    with tempfile.TemporaryDirectory() as tmp:
        path = build_fmus(Sources.of_repository(repository_root()), Path(tmp), ["tracker"])[0]
        md = read_model_description(str(path))
        vr = {v.name: v.valueReference for v in md.modelVariables}
        refs = lambda spec: [vr[f"{name}[{i}]"] for name, size in spec for i in range(1, size + 1)]  # noqa: E731
        in_refs, out_refs = refs(INPUTS), refs(OUTPUTS)
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path), os.path.join(tmp, "x")),
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        flat = [float(v) for v in np.concatenate(values)]
        fmu.setReal(in_refs, flat)
        step_only = per_sample_us(lambda k: fmu.doStep(k * T, T), n)

        def whole(k):
            fmu.setReal(in_refs, flat)
            fmu.doStep(k * T, T)
            fmu.getReal(out_refs)

        print(f"FMU doStep via FMPy, algorithm 2: {step_only:8.1f} us/sample")
        print(f"FMU set inputs + doStep + get outputs: {per_sample_us(whole, n):8.1f} us/sample")
        fmu.terminate()
        fmu.freeInstance()
    print(f"(machine: {os.cpu_count()} cores, {n} samples)")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 2000)
