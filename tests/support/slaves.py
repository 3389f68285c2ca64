"""Drive a built FMU through FMPy as a user would, for the FMU tests of every component."""
from contextlib import contextmanager
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave


class Slave:
    """An initialised FMU2Slave with access by variable name."""

    def __init__(self, fmu: FMU2Slave, description):
        self.fmu = fmu
        self.description = description
        self.vr = {v.name: v.valueReference for v in description.modelVariables}

    def get(self, *names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def vector(self, name, size):
        return self.get(*(f"{name}[{i}]" for i in range(1, size + 1)))

    def set_vector(self, name, values):
        self.fmu.setReal([self.vr[f"{name}[{i}]"] for i in range(1, len(values) + 1)], list(values))


@contextmanager
def initialised(path: Path, tmp_dir: Path, instance="instance", start_values=None, start_time=0.0):
    """Instantiate, apply start values (Real and Integer by name), initialise, yield, free."""
    description = read_model_description(str(path))
    unzipped = extract(str(path), unzipdir=str(tmp_dir / instance))
    fmu = FMU2Slave(guid=description.guid, unzipDirectory=unzipped,
                    modelIdentifier=description.coSimulation.modelIdentifier, instanceName=instance)
    fmu.instantiate(loggingOn=True)  # FMPy prints the FMU's messages; tests read them
    try:
        slave = Slave(fmu, description)
        fmu.setupExperiment(startTime=start_time)
        fmu.enterInitializationMode()
        types = {v.name: v.type for v in description.modelVariables}
        for name, value in (start_values or {}).items():
            if types[name] == "Integer":
                fmu.setInteger([slave.vr[name]], [int(value)])
            else:
                fmu.setReal([slave.vr[name]], [float(value)])
        fmu.exitInitializationMode()
        yield slave
        fmu.terminate()
    finally:
        fmu.freeInstance()
