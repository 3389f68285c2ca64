"""Per-sample cost of the vibration controller, gains recomputed every sample.

Replays 300 samples (T = 1 ms) of the LQR on the plant from Eq. (67) and times each part of
the numpy path of fsr.vibration (design model, discretisation, Riccati, gain, compensation and
moments), the whole VibrationController.step on the numpy path and on the compiled kernel
(fsr.native.lqr, when built), and the FMU's doStep through FMPy (none of which computes the
closed loop's spectral radius rho: timed apart, as the first read of it); then replays the
first 0.5 s of the docking scenario (the robot manoeuvring: the design point moves every
sample) through VibrationController.step on both paths. Prints microseconds per sample, median
and mean of the wall time and the mean of the process's CPU time (which other processes on a
busy machine inflate less), the load average and the machine.
Run: .venv/bin/python benchmarks/lqr_step.py [--threads N]
(--threads sets OPENBLAS_NUM_THREADS for a child run; small matrices are much faster on one).
"""
import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SAMPLES = 300
T = 1e-3


def measure():
    import numpy as np
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from fsr import vibration as vib
    from fsr.plant import PlantModel
    from fsr.robot import Robot, paper_initial_state
    from fsr_cosim.build import Sources, build_fmus, repository_root

    robot = Robot()
    plant = PlantModel(robot)
    controller = vib.VibrationController(robot, vib.LqrSettings(state_source=1), native=False)
    q, qd = paper_initial_state()
    qdd = plant.acceleration(q, qd, np.zeros(16))
    states = []
    for k in range(SAMPLES):
        states.append((q, qd, qdd[:6]))
        out = controller.step(k * T, T, q, qd, qdd[:6], np.zeros(6), np.zeros(2))
        F = np.zeros(16)
        F[6:] = out.tau
        q, qd = plant.advance(q, qd, F, T)
        qdd = plant.acceleration(q, qd, F)

    parts = {name: [] for name in ("design model", "discretisation", "Riccati", "gain",
                                   "compensation", "total (parts)", "rho, when read")}
    fresh = vib.VibrationController(robot, vib.LqrSettings(state_source=1),
                                    design=controller.design, native=False)
    solver = fresh.riccati
    zero = np.zeros(6)
    for k, (q, qd, qdd_r) in enumerate(states):
        t0 = time.perf_counter()
        blocks = fresh.design.blocks(q[:6], qd[:6], fresh.design_acceleration(qdd_r, zero))
        matrices = vib.design_matrices(blocks, 1)
        t1 = time.perf_counter()
        Ahat, Bhat = vib.zero_order_hold(*vib.state_space(*matrices), T)
        t2 = time.perf_counter()
        solution = solver.solve(Ahat, Bhat, k * T)
        t3 = time.perf_counter()
        Q_ee = -solution.gain @ np.concatenate([q[6:], qd[6:]])
        t4 = time.perf_counter()
        fresh.collocation.moments(fresh.compensation(blocks, qdd_r, zero) + Q_ee, np.zeros(2))
        t5 = time.perf_counter()
        solution.rho  # computed on first use, then cached
        t6 = time.perf_counter()
        if k:  # the first sample is scipy's cold start
            for name, dt in zip(parts, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t5 - t0,
                                        t6 - t5)):
                parts[name].append(dt)
    cpu = {}
    for native, name in ((False, "step(), numpy"), (True, "step(), kernel")):
        whole = vib.VibrationController(robot, vib.LqrSettings(state_source=1),
                                        design=controller.design, native=native)
        if native and whole.native is None:
            print("the LQR's compiled kernel is not built (master build builds it): numpy only")
            continue
        parts[name], cpu[name] = timed(
            lambda k, state: whole.step(k * T, T, state[0], state[1], state[2], zero, np.zeros(2)),
            states)
    parts["FMU doStep"] = []

    with tempfile.TemporaryDirectory() as folder:
        path = build_fmus(Sources.of_repository(repository_root()), Path(folder), ["lqr"])[0]
        description = read_model_description(path)
        refs = {v.name: v.valueReference for v in description.modelVariables}
        slave = FMU2Slave(guid=description.guid, unzipDirectory=extract(path),
                          modelIdentifier=description.coSimulation.modelIdentifier,
                          instanceName="lqr")
        slave.instantiate()
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.setInteger([refs["state_source"]], [1])
        slave.exitInitializationMode()
        q_refs = [refs[f"q[{i}]"] for i in range(1, 17)] + [refs[f"qd[{i}]"] for i in range(1, 17)]
        for k, (q, qd, _) in enumerate(states):
            slave.setReal(q_refs, list(np.concatenate([q, qd])))
            t0 = time.perf_counter()
            slave.doStep(k * T, T)
            if k:
                parts["FMU doStep"].append(time.perf_counter() - t0)
        slave.terminate()
        slave.freeInstance()

    for native in (False, True):
        if native and "step(), kernel" not in parts:
            continue
        name = f"docking, {'kernel' if native else 'numpy'}"
        parts[name], cpu[name] = docking_replay(robot, controller.design, native)
    print(f"machine: {platform.node()} {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} cores, {_cpu_model()}; python {platform.python_version()}, "
          f"numpy {np.__version__}; OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}; "
          f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"{SAMPLES - 1} samples at T = {T} s, design model Eq. (64), compensation Eq. (59), "
          "gains every sample; microseconds per sample: median [mean] of the wall time, "
          "{mean of the CPU time}")
    for name, values in parts.items():
        cpu_figure = f"  {{{1e6 * cpu[name]:8.1f}}}" if name in cpu else ""
        print(f"  {name:17s} {1e6 * np.median(values):8.1f}  [{1e6 * np.mean(values):8.1f}]{cpu_figure}")


def timed(step, states) -> tuple[list[float], float]:
    """step(k, states[k]) for every k: the wall seconds of each but the first (scipy's cold
    start) and the mean CPU seconds of those."""
    seconds, cpu = [], 0.0
    for k, state in enumerate(states):
        t0, c0 = time.perf_counter(), time.process_time()
        step(k, state)
        if k:
            seconds.append(time.perf_counter() - t0)
            cpu += time.process_time() - c0
    return seconds, cpu / max(len(seconds), 1)


def docking_replay(robot, design, native: bool) -> tuple[list[float], float]:
    """Seconds per VibrationController.step on the samples of docking_paper_T's first 0.5 s
    (see `timed`): the plant state of the row at t_k with the tracker commands computed at t_k
    (held in the row at t_k+1, docs/master.md)."""
    from fsr import vibration as vib
    from fsr_cosim.build import Sources, build_fmus, repository_root
    from master.cli import main as master
    from fsr_cosim.figures import read_run
    from master.pack import pack_scenario

    repo = repository_root()
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        build_fmus(Sources.of_repository(repo), folder / "fmus")
        archive = pack_scenario(repo / "ssp" / "docking_paper_T", folder / "fmus", folder / "docking.ssp")
        master(["run", str(archive), "--stop", "0.5", "--quiet", "--out", str(folder / "run"),
                "--output", "plant.q*", "--output", "tracker.u_r", "--output", "tracker.F"])
        run = read_run(folder / "run")
    q, qd, qdd = run.vector("plant.q", 16), run.vector("plant.qd", 16), run.vector("plant.qdd", 6)
    u_r, F = run.vector("tracker.u_r", 6), run.vector("tracker.F", 6)
    controller = vib.VibrationController(robot, vib.LqrSettings(state_source=1), design=design,
                                         native=native)
    # commands held in row k+1 were computed at t_k
    return timed(lambda k, _: controller.step(run.times[k], T, q[k], qd[k], qdd[k], u_r[k + 1],
                                              F[k + 1, 4:6]), range(len(run.times) - 1))


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown CPU"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", help="run in a child process with OPENBLAS_NUM_THREADS")
    args = parser.parse_args()
    if args.threads:
        env = dict(os.environ, OPENBLAS_NUM_THREADS=args.threads)
        sys.exit(subprocess.call([sys.executable, __file__], env=env))
    measure()


if __name__ == "__main__":
    main()
