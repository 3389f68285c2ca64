"""Drive a built FMU through FMPy as a user would, for the FMU tests of every component."""
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave


class Loaded:
    """One FMU instance, instantiated with logging on and left in initialization mode with
    `parameters` applied (Integer or Real by the variable's type, vectors as name[1..n]);
    the test calls fmu.exitInitializationMode() when it is ready. The FMU is extracted into
    `unzip_dir` (a folder of the test's, removed with it: never FMPy's own temporary one)."""

    def __init__(self, path: Path, parameters=None, start_time=0.0, instance="it", *, unzip_dir: Path):
        self.md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.types = {v.name: v.type for v in self.md.modelVariables}
        unzipped = extract(str(path), unzipdir=str(unzip_dir))
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=unzipped,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=instance)
        self.fmu.instantiate(loggingOn=True)  # FMPy prints the FMU's messages; tests read them
        self.fmu.setupExperiment(startTime=start_time)
        self.fmu.enterInitializationMode()
        for name, value in (parameters or {}).items():
            self.set(name, value)

    @staticmethod
    def names(name, n):
        return [f"{name}[{i}]" for i in range(1, n + 1)]

    def set(self, name, value):
        """Set a scalar variable, or the vector name[1..len(value)]."""
        values = np.atleast_1d(value)
        names = [name] if name in self.vr else self.names(name, values.size)
        refs = [self.vr[n] for n in names]
        if self.types[names[0]] == "Integer":
            self.fmu.setInteger(refs, [int(v) for v in values])
        else:
            self.fmu.setReal(refs, [float(v) for v in values])

    def get(self, name, n=None):
        """A scalar Real, or the vector name[1..n] as an array."""
        names = [name] if n is None else self.names(name, n)
        values = np.array(self.fmu.getReal([self.vr[k] for k in names]))
        return values[0] if n is None else values


@contextmanager
def initialised(path: Path, tmp_dir: Path, instance="instance", start_values=None, start_time=0.0):
    """A Loaded instance past exitInitializationMode; terminated and freed afterwards."""
    loaded = Loaded(path, start_values, start_time, instance, unzip_dir=tmp_dir / instance)
    try:
        loaded.fmu.exitInitializationMode()
        yield loaded
        loaded.fmu.terminate()
    finally:
        loaded.fmu.freeInstance()
