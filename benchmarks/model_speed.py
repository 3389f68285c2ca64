"""Cost of the robot model's dynamics (fsr.robot) and of the plant built on it.

Prints microseconds per evaluation of M(q), h(q, qd) and qdd (one configuration, 16 dof;
qdd in numpy and on the compiled kernel of fsr.native), per partition() (a batch of 61
configurations), the wall time of PlantModel.advance over 5 s at T = 1 ms with the default
internal step (two Dormand-Prince 8(5,3) steps a sample, 24 evaluations of qdd: 120,000), in
numpy and on the kernel, and, when fmus/plant builds (with its kernel), the wall time of the
plant FMU driven through fmpy for the same 5 s with F held, exchanging values as the master
does (ctypes arrays made once; FMPy's getReal builds them on every call, about 20 us for the
81 outputs); each also per 1 ms sample. The times are medians of REPEAT runs, wall and
process CPU (the machine is shared: CPU time is the steadier figure when other work competes
for the cores; the load average is printed). Run from the repository root:
.venv/bin/python benchmarks/model_speed.py [REPEAT]
"""
from __future__ import annotations

import ctypes
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
import timeit
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "fmus"), str(ROOT)]

from fsr import native  # noqa: E402
from fsr.partition import partition  # noqa: E402
from fsr.plant import DEFAULT_H_MAX, PlantModel, substeps  # noqa: E402
from fsr.robot import Robot, paper_initial_state  # noqa: E402

DURATION = 5.0  # [s] simulated
STEP = 1e-3  # [s] communication step T
F_HELD = np.r_[10.0, 5.0, 2.0, 1.0, 1.0, 0.5, np.zeros(10)]


def microseconds(function, number: int) -> float:
    """Best of five timings of `number` calls, per call [us]."""
    return min(timeit.repeat(function, number=number, repeat=5)) / number * 1e6


def machine() -> str:
    """nproc and the head of lscpu (the machine is shared: timings are noisy)."""
    lscpu = subprocess.run(["lscpu"], capture_output=True, text=True).stdout.splitlines()[:10]
    nproc = subprocess.run(["nproc"], capture_output=True, text=True).stdout.strip()
    versions = f"{platform.python_implementation()} {platform.python_version()}, numpy {np.__version__}"
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    return "\n".join([f"{versions}, nproc = {nproc}, load average {load}", *lscpu])


def model_costs(robot: Robot, plants: dict[str, PlantModel]) -> None:
    q, qd = paper_initial_state()
    qd = qd + 0.1
    print(f"M(q)            {microseconds(lambda: robot.mass_matrix(q), 5000):8.1f} us")
    print(f"h(q, qd)        {microseconds(lambda: robot.velocity_term(q, qd), 5000):8.1f} us")
    for name, plant in plants.items():
        print(f"qdd ({name:8s})  {microseconds(lambda: plant.acceleration(q, qd, F_HELD), 5000):8.1f} us")
    print(f"partition (61)  {microseconds(lambda: partition(robot, q[:6], qd[:6]), 200):8.1f} us")


def plant_wall_time(plant: PlantModel) -> tuple[float, float]:
    """PlantModel.advance over DURATION at STEP with the default h_max: (wall, CPU) [s]."""
    q, qd = paper_initial_state()
    start, cpu = time.perf_counter(), time.process_time()
    for _ in range(round(DURATION / STEP)):
        q, qd = plant.advance(q, qd, F_HELD, STEP)
    return time.perf_counter() - start, time.process_time() - cpu


def kernel_wall_time(plant: PlantModel) -> tuple[float, float]:
    """The kernel's fsr_advance alone (NativeDynamics.advance, one call per sample) over
    DURATION at STEP with the default h_max: (wall, CPU) [s]."""
    q, qd = paper_initial_state()
    n = substeps(STEP, DEFAULT_H_MAX)
    start, cpu = time.perf_counter(), time.process_time()
    for _ in range(round(DURATION / STEP)):
        q, qd, _ = plant.kernel.advance(q, qd, F_HELD, STEP, n)
    return time.perf_counter() - start, time.process_time() - cpu


def built_plant_fmu(out: Path) -> Path | None:
    """The plant FMU built into out by a child process, as `master build` builds it; None,
    saying why, if it does not build. (Built in this process, the FMU's staged package would
    stay imported from the build's temporary folder, gone when the FMU runs: it would find
    no kernel there and run in numpy.)"""
    build = ("import sys; from pathlib import Path; from fsr_cosim.build import Sources, build_fmus; "
             "build_fmus(Sources.of_repository(Path(sys.argv[1])), Path(sys.argv[2]), ['plant'])")
    done = subprocess.run([sys.executable, "-c", build, str(ROOT), str(out)], capture_output=True, text=True)
    if done.stderr.strip():
        print(f"plant FMU build: {' '.join(done.stderr.split())[-300:]}")
    return out / "plant.fmu" if done.returncode == 0 else None


def fmu_wall_time(fmu: str, unzipped: str) -> tuple[float, float]:
    """The plant FMU `fmu`, extracted in `unzipped`, through fmpy's FMU2Slave over DURATION at
    STEP: (wall, CPU) [s] (the FMU runs in this process). Every run instantiates the same
    extracted FMU: a second extraction would not be used (the FMU's package, once imported,
    stays imported from the first)."""
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave

    description = read_model_description(fmu)
    refs = {v.name: v.valueReference for v in description.modelVariables}
    inputs = [refs[f"F[{k}]"] for k in range(1, 17)]
    outputs = [v.valueReference for v in description.modelVariables if v.causality == "output"]
    slave = FMU2Slave(guid=description.guid, unzipDirectory=unzipped,
                      modelIdentifier=description.coSimulation.modelIdentifier, instanceName="plant")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    slave.setReal(inputs, list(F_HELD))
    refs_array = (ctypes.c_uint * len(outputs))(*outputs)
    values = np.zeros(len(outputs))
    values_pointer = values.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
    start, cpu = time.perf_counter(), time.process_time()
    for k in range(round(DURATION / STEP)):
        slave.doStep(currentCommunicationPoint=k * STEP, communicationStepSize=STEP)
        slave.fmi2GetReal(slave.component, refs_array, len(outputs), values_pointer)
    elapsed = time.perf_counter() - start, time.process_time() - cpu
    slave.terminate()
    slave.freeInstance()
    return elapsed


def median_of(runs: list) -> str:
    """The medians of the wall and CPU times [s] of (wall, CPU) runs, the same per sample
    [us], and the wall times."""
    wall, cpu = zip(*runs)
    wall_median, cpu_median, samples = statistics.median(wall), statistics.median(cpu), round(DURATION / STEP)
    return (f"{wall_median:.2f} s wall, {cpu_median:.2f} s CPU; per sample "
            f"{wall_median / samples * 1e6:.1f} us wall, {cpu_median / samples * 1e6:.1f} us CPU "
            f"(wall of each run: {', '.join(f'{r:.2f}' for r in wall)})")


def main(repeat: int = 3) -> None:
    print(machine(), "\n")
    robot = Robot()
    with tempfile.TemporaryDirectory(prefix="fsr-benchmark-") as tmp:
        # the kernel compiled as `master build` compiles it, outside the source tree
        kernel = native.load(robot, folder=native.build_kernel(Path(tmp) / "kernel").parent)
        if kernel is None:
            raise SystemExit("the compiled kernel was built but does not load")
        plants = {"numpy": PlantModel(robot, compiled=False), "compiled": PlantModel(robot, compiled=False)}
        plants["compiled"].kernel = kernel
        model_costs(robot, plants)
        runs = [kernel_wall_time(plants["compiled"]) for _ in range(repeat)]
        print(f"kernel alone, {DURATION:g} s at T = {STEP:g} s: {median_of(runs)}")
        for name, plant in plants.items():
            runs = [plant_wall_time(plant) for _ in range(repeat)]
            print(f"plant, {DURATION:g} s at T = {STEP:g} s ({name}): {median_of(runs)}")
        built = built_plant_fmu(Path(tmp) / "fmu")
        if built is not None:
            from fmpy import extract
            unzipped = extract(str(built), os.path.join(tmp, "unzipped"))
            runs = [fmu_wall_time(str(built), unzipped) for _ in range(repeat)]
            print(f"plant FMU, {DURATION:g} s at T = {STEP:g} s (fmpy FMU2Slave): {median_of(runs)}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 3)
