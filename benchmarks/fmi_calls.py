"""Cost of one FMI call through the project's FMI binary (fmus/binary) and through pythonfmu's,
on the same FMUs, on this machine.

usage: python benchmarks/fmi_calls.py [--repeat N]

Builds the FMUs (`master build`'s build_fmus) into a temporary folder and makes a twin of each
with pythonfmu's binary in place of ours (the Python inside is the same). Each FMU is driven
through the ctypes functions of FMPy's low-level FMU2Slave, with the arrays made once, so that
what is timed is the call into the binary (the first row: a call that does nothing): fmi2GetReal of the plant's 81 outputs, fmi2SetReal of 81 values (the
plant's 16 inputs F, cycled), and fmi2DoStep of 1 ms on the target (little model work) and on
the plant. Prints the median over N rounds (default 5) of the mean time per call (us).
"""
from __future__ import annotations

import argparse
import ctypes
import os
import statistics
import tempfile
import time
import zipfile
from pathlib import Path

import pythonfmu
import scipy.linalg  # noqa: F401 -- scipy's OpenBLAS loaded before the thread limit below
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from threadpoolctl import threadpool_limits

from fsr_cosim.build import Sources, build_fmus, repository_root

T = 1e-3
N_VALUES = 81
PYTHONFMU_BINARY = Path(pythonfmu.__file__).parent / "resources" / "binaries" / "linux64" / "libpythonfmu-export.so"


def with_pythonfmu_binary(fmu: Path, out: Path) -> Path:
    """A copy of `fmu` whose linux64 binary is pythonfmu's."""
    with zipfile.ZipFile(fmu) as source, zipfile.ZipFile(out, "w") as target:
        for info in source.infolist():
            data = source.read(info)
            if info.filename.startswith("binaries/linux64/"):
                data = PYTHONFMU_BINARY.read_bytes()
            target.writestr(info, data)
    return out


class Driven:
    """One instance past exitInitializationMode, with the arrays of the timed calls."""

    def __init__(self, fmu: Path, folder: Path, instance: str):
        md = read_model_description(str(fmu))
        self.slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu), unzipdir=str(folder)),
                               modelIdentifier=md.coSimulation.modelIdentifier, instanceName=instance)
        self.slave.instantiate()
        self.slave.setupExperiment(startTime=0.0)
        self.slave.enterInitializationMode()
        self.slave.exitInitializationMode()
        self.time = 0.0
        outputs = [v.valueReference for v in md.modelVariables if v.causality == "output"][:N_VALUES]
        inputs = [v.valueReference for v in md.modelVariables if v.causality == "input"]
        self.outputs = (ctypes.c_uint * len(outputs))(*outputs)
        self.inputs = (ctypes.c_uint * N_VALUES)(*[inputs[i % len(inputs)] for i in range(N_VALUES)]) if inputs else None
        self.values = (ctypes.c_double * N_VALUES)()
        self.dll = self.slave.dll  # its functions as FMPy declared them, without FMPy's wrapper

    def get(self):
        return self.dll.fmi2GetReal(self.slave.component, self.outputs, len(self.outputs), self.values)

    def set(self):
        return self.dll.fmi2SetReal(self.slave.component, self.inputs, N_VALUES, self.values)

    def platform(self):
        return self.dll.fmi2GetTypesPlatform()

    def step(self):
        status = self.dll.fmi2DoStep(self.slave.component, self.time, T, 1)
        self.time += T
        return status

    def close(self):
        self.slave.terminate()
        self.slave.freeInstance()


def per_call_us(call, count: int) -> float:
    start = time.perf_counter()
    for _ in range(count):
        call()
    return (time.perf_counter() - start) / count * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    arguments = parser.parse_args()
    threadpool_limits(limits=1, user_api="blas")
    with tempfile.TemporaryDirectory(prefix="fmi_calls_") as temporary:
        folder = Path(temporary)
        built = build_fmus(Sources.of_repository(repository_root()), folder / "ours", ["plant", "target"])
        ours = dict(zip(("plant", "target"), built))
        theirs = {name: with_pythonfmu_binary(path, folder / f"{name}_pythonfmu.fmu") for name, path in ours.items()}
        rows = []
        for label, fmus, key in (("pythonfmu's binary", theirs, "theirs"), ("fmus/binary", ours, "ours")):
            # pythonfmu's binary does not decode the resource URI: plain folder names only
            plant = Driven(fmus["plant"], folder / f"{key}_plant", "plant")
            target = Driven(fmus["target"], folder / f"{key}_target", "target")
            figures = {
                "fmi2GetTypesPlatform (the ctypes call alone)": (plant.platform, 20000),
                "fmi2GetReal, 81 values": (plant.get, 20000),
                "fmi2SetReal, 81 values": (plant.set, 20000),
                "fmi2DoStep, target": (target.step, 3000),
                "fmi2DoStep, plant": (plant.step, 1000),
            }
            results = {name: statistics.median(per_call_us(call, count) for _ in range(arguments.repeat))
                       for name, (call, count) in figures.items()}
            plant.close()
            target.close()
            rows.append((label, results))
        print(f"FMI call cost (us per call, median of {arguments.repeat}), {os.cpu_count()} CPUs, "
              f"load average {os.getloadavg()[0]:.2f}")
        names = list(rows[0][1])
        print(f"| call | {' | '.join(label for label, _ in rows)} |")
        print(f"|---|{'---|' * len(rows)}")
        for name in names:
            print(f"| {name} | {' | '.join(f'{results[name]:.2f}' for _, results in rows)} |")


if __name__ == "__main__":
    main()
