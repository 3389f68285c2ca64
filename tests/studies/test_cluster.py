"""Sweeps on a Dask cluster that shares nothing with the client but the network
(fsr_cosim.cluster): a worker that cannot see the client's scenario folder, a worker killed
during a map, workers whose environment differs. The scheduler and the workers are processes
started here on loopback, as `dask scheduler` and `dask worker`; the maps are of the decay
scenario, judged by its exact docking predicate (tests/studies/conftest.py)."""
from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import sysconfig
import threading
import time
import zipfile
from pathlib import Path

import pytest

import master
from fsr_cosim import environment
from fsr_cosim.build import Sources, package_name
from fsr_cosim.cluster import (ALLOWED_FAILURES, SINGLE_THREAD_ENV, ClusterError, ScenarioPayload, dask_client,
                               release, scenario_folder, scenarios_on_workers, unpack)
from fsr_cosim.runs import RunRequest
from master.api import Override, RunOptions
from fsr_cosim.stability import Variant
from fsr_cosim.stability_map import MAP_CSV, MAP_JSON, MapSettings, make_map
from fsr_cosim.sweep import run_probe, run_probe_on_worker
from master.cli import main
from master.errors import SspError

REPO = Path(__file__).resolve().parents[2]
LIMIT_S = 300  # each test, whole
START_S = 120  # a scheduler or a worker to come up on this shared machine
VARIANTS = (Variant("slow", "rate 10 /s", (Override("tracker", "rate", 10.0),)),
            Variant("fast", "rate 20 /s", (Override("tracker", "rate", 20.0),)))
MAP = MapSettings(t_min=0.01, t_max=0.3, tolerance=0.1, grid_points=2, stop_time=1.5)
# the same map with runs of 1.5 s to 30 000 steps at its small end, long enough to kill a worker during one
LONG_RUNS = MapSettings(t_min=1e-4, t_max=0.3, tolerance=0.1, grid_points=2, stop_time=3.0)


@pytest.fixture
def time_limit():
    """Fail the test (rather than hang the session) after LIMIT_S."""
    def expire(signum, frame):
        pytest.fail(f"the test ran over {LIMIT_S} s", pytrace=False)
    previous = signal.signal(signal.SIGALRM, expire)
    signal.alarm(LIMIT_S)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, previous)


class Processes:
    """A scheduler and workers as processes of their own (each in its own session, ended by
    its process group at the end of the test), their output in `logs`."""

    def __init__(self, logs: Path):
        self.logs = logs
        self.started: list[subprocess.Popen] = []

    def start(self, name: str, argv: list[str], settings: dict[str, str] | None = None) -> subprocess.Popen:
        """Start `argv` with this environment but PYTHONPATH, BLAS on one thread, a temporary
        folder in the test's (so that a killed worker's files go with it), and `settings`."""
        inherited = {key: value for key, value in os.environ.items() if key != "PYTHONPATH"}
        temporary = self.logs / f"{name}-tmp"
        temporary.mkdir(exist_ok=True)
        with open(self.logs / f"{name}.log", "w") as log:
            process = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, cwd=self.logs,
                                       env={**inherited, **SINGLE_THREAD_ENV, "TMPDIR": str(temporary),
                                            **(settings or {})},
                                       start_new_session=True)
        self.started.append(process)
        return process

    def scheduler(self, settings: dict[str, str] | None = None) -> str:
        """A scheduler on loopback (Dask settings as environment variables); -> its address."""
        file = self.logs / "scheduler.json"
        self.start("scheduler", [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                                 "--port", "0", "--no-dashboard", "--scheduler-file", str(file)], settings)
        deadline = time.monotonic() + START_S
        while not file.is_file() or not file.read_text():
            assert time.monotonic() < deadline, self.log("scheduler")
            time.sleep(0.1)
        return json.loads(file.read_text())["address"]

    def worker(self, address: str, name: str, python: str = sys.executable, prefix: tuple[str, ...] = ()) -> None:
        """A `dask worker` (with its nanny) of one thread named `name`, run by `python`, its
        command line after `prefix`."""
        self.start(name, [*prefix, python, "-m", "distributed.cli.dask_worker", address, "--name", name,
                          "--nthreads", "1", "--nworkers", "1", "--host", "127.0.0.1", "--no-dashboard",
                          "--local-directory", str(self.logs / f"{name}-scratch")])

    def log(self, name: str) -> str:
        return (self.logs / f"{name}.log").read_text()

    def stop(self) -> None:
        for process in self.started:
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGTERM)
        for process in self.started:
            try:
                process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                process.wait()


@pytest.fixture
def processes(tmp_path, time_limit):
    started = Processes(tmp_path)
    yield started
    started.stop()


def connected(address: str, workers: int):
    """A client of `address` once `workers` workers are connected."""
    from distributed import Client
    client = Client(address, set_as_default=False)
    client.wait_for_workers(workers, timeout=START_S)
    return client


def table(out: Path) -> tuple[str, dict]:
    """stability_map.csv as text, and each variant's probes (period, verdict, outcome) by period."""
    document = json.loads((out / MAP_JSON).read_text())
    probes = {line["variant"]: sorted((p["period"], p["docks"], p["outcome"]) for p in line["probes"])
              for line in document["variants"]}
    return (out / MAP_CSV).read_text(), probes


def assert_exact(out: Path, docks, stop: float) -> None:
    """Every probe of the map's two variants is the decay predicate's verdict."""
    _, probes = table(out)
    for variant, rate in (("slow", 10.0), ("fast", 20.0)):
        assert probes[variant], variant
        for period, docked, _ in probes[variant]:
            assert docked == docks(period, rate, stop), (variant, period)


# ---------------------------------------------------------------------- the scenario as data
def test_an_archive_travels_as_its_bytes_and_a_folder_zipped_the_same_each_time(decay_scenario, tmp_path):
    folder = ScenarioPayload.of(decay_scenario)
    assert folder.name == "decay" and folder.digest == hashlib.sha256(folder.data).hexdigest()
    assert ScenarioPayload.of(decay_scenario).data == folder.data  # the digest names the content
    with zipfile.ZipFile(tmp_path / "decay.ssp", "w") as archive:
        for path in sorted(p for p in decay_scenario.rglob("*") if p.is_file()):
            archive.write(path, path.relative_to(decay_scenario).as_posix())
    packed = ScenarioPayload.of(tmp_path / "decay.ssp")
    assert packed.name == "decay" and packed.data == (tmp_path / "decay.ssp").read_bytes()
    assert packed.digest != folder.digest
    with pytest.raises(SspError, match="no such scenario file or folder"):
        ScenarioPayload.of(tmp_path / "missing.ssp")
    (tmp_path / "broken.ssp").write_bytes(b"not a zip")
    with pytest.raises(SspError, match="not a readable zip archive"):
        ScenarioPayload.of(tmp_path / "broken.ssp")


def test_a_payload_checks_the_variants_the_runs_read(decay_scenario, tmp_path):
    """A sweep of a variant: its scenario is checked with that variant, not SystemStructure.ssd."""
    import shutil
    scenario = shutil.copytree(decay_scenario, tmp_path / "decay")
    (scenario / "Twin.ssd").write_text((scenario / "SystemStructure.ssd").read_text())
    (scenario / "SystemStructure.ssd").write_text("<not an ssd")
    with pytest.raises(SspError, match="SystemStructure.ssd:1"):
        ScenarioPayload.of(scenario)
    assert ScenarioPayload.of(scenario, ["Twin"]).name == "decay"
    with pytest.raises(SspError, match="SystemStructure.ssd:1"):
        ScenarioPayload.of(scenario, [None, "Twin"])


def test_a_payload_is_unpacked_once_per_digest_with_the_files_it_was_made_of(decay_scenario):
    payload = ScenarioPayload.of(decay_scenario)
    folder = unpack(payload)
    assert folder.name == "decay" and folder.parent.name.startswith(f"fsr-scenario-{payload.digest[:12]}")
    made_of = {p.relative_to(decay_scenario): p.read_bytes() for p in decay_scenario.rglob("*") if p.is_file()}
    assert {p.relative_to(folder): p.read_bytes() for p in folder.rglob("*") if p.is_file()} == made_of
    (folder / "marker").write_text("kept")
    assert unpack(payload) == folder and (folder / "marker").is_file()  # not unpacked again
    assert scenario_folder(payload.digest) == folder
    release(payload.digest)
    assert folder.is_dir()  # one holder left
    release(payload.digest)
    assert not folder.parent.exists()
    with pytest.raises(ClusterError, match="was not given scenario"):
        scenario_folder(payload.digest)


def test_differences_name_each_item_and_both_values():
    here = environment.describe()
    assert set(here) >= {"python", "project version", "master sources", "fsr_cosim sources", "fsr sources", "numpy"}
    assert here["fsr_cosim sources"].startswith("fsr_cosim_")
    assert here["fsr sources"] == package_name(Sources.installed().shared)  # the name of the FMUs' copy
    assert environment.differences(dict(here), here) == []
    there = {**here, "project version": "0.0.1", "numpy": "not installed"}
    assert environment.differences(there, here) == [f"project version 0.0.1 (here {here['project version']})",
                                                    f"numpy not installed (here {here['numpy']})"]


# ---------------------------------------------------------------------- on a cluster
def unshare_problem(folder: Path) -> str | None:
    """Why a process cannot be given a mount namespace with a tmpfs over `folder`, or None."""
    if not shutil.which("unshare"):
        return "no unshare command"
    done = subprocess.run(["unshare", "-m", "sh", "-c", 'mount -t tmpfs tmpfs "$0"', str(folder)],
                          capture_output=True, text=True, timeout=30)
    if done.returncode != 0:
        return f"unshare -m with a tmpfs mount is not permitted here ({done.stderr.strip()})"
    return None


@pytest.mark.slow
def test_a_worker_that_cannot_see_the_scenario_makes_the_local_map(decay_scenario, decay_docks, processes, tmp_path):
    hidden = decay_scenario.parent
    if problem := unshare_problem(hidden):
        pytest.skip(problem)
    address = processes.scheduler()
    processes.worker(address, "apart", prefix=("unshare", "-m", "sh", "-c", 'mount -t tmpfs tmpfs "$0" && exec "$@"',
                                               str(hidden)))
    with connected(address, 1) as client:
        assert list(client.run(os.path.exists, str(decay_scenario)).values()) == [False]
        assert list(client.run(os.path.exists, str(REPO)).values()) == [True]
        by_path = client.submit(run_probe, RunRequest(decay_scenario, RunOptions(step_size=0.05)),
                                pure=False).result()
        assert "no such scenario file or folder" in by_path.error  # what a path on the client's disk gets
    make_map(decay_scenario, VARIANTS, MAP, tmp_path / "cluster", scheduler=address, progress=False)
    make_map(decay_scenario, VARIANTS, MAP, tmp_path / "local", workers=2, progress=False)
    assert table(tmp_path / "cluster") == table(tmp_path / "local")
    assert_exact(tmp_path / "cluster", decay_docks, MAP.stop_time)
    summaries = sorted((tmp_path / "cluster" / "runs").rglob("summary.json"))
    assert len(summaries) == sum(len(p) for p in table(tmp_path / "cluster")[1].values())
    assert {json.loads(s.read_text())["scenario"] for s in summaries} == {"decay"}


class Killer(threading.Thread):
    """Watches the scheduler and SIGKILLs the first worker process found running a probe whose
    key ends with `suffix`; `victim` is then (worker address, its probes at that moment)."""

    def __init__(self, address: str, suffix: str):
        super().__init__(daemon=True)
        self.address, self.suffix = address, suffix
        self.victim: tuple[str, list[str]] | None = None

    def run(self) -> None:
        with connected(self.address, 2) as client:
            pids = client.run(os.getpid)
            deadline = time.monotonic() + START_S
            while self.victim is None and time.monotonic() < deadline:
                for worker, keys in client.processing().items():
                    if any(str(key).endswith(self.suffix) for key in keys):
                        os.kill(pids[worker], signal.SIGKILL)
                        self.victim = (worker, sorted(map(str, keys)))
                        break
                time.sleep(0.01)


def transitions(client, key: str) -> list[tuple[str, str]]:
    """(from, to) of every state change of task `key` on the scheduler, in order."""
    return [(entry[2], entry[3]) for entry in client.story(key) if entry[0] == "scheduler"]


@pytest.mark.slow
def test_a_worker_killed_during_a_map_loses_no_run(decay_scenario, decay_docks, processes, tmp_path):
    address = processes.scheduler()
    for name in ("one", "two"):
        processes.worker(address, name)
    with connected(address, 2) as client:
        make_map(decay_scenario, VARIANTS, LONG_RUNS, tmp_path / "whole", scheduler=address, progress=False)
        killer = Killer(address, f"-{LONG_RUNS.t_min!r}")
        killer.start()
        make_map(decay_scenario, VARIANTS, LONG_RUNS, tmp_path / "killed", scheduler=address, progress=False)
        killer.join()
        assert killer.victim is not None, "no worker was found running a long probe"
        worker, lost = killer.victim
        print(f"killed {worker} running {lost}")
        for key in lost:  # each started again after the kill, and finished
            changes = transitions(client, key)
            assert sum(1 for _, finish in changes if finish == "processing") >= 2, (key, changes)
            assert ("processing", "memory") in changes, (key, changes)
        assert worker not in client.scheduler_info()["workers"]
    assert table(tmp_path / "killed") == table(tmp_path / "whole")
    assert_exact(tmp_path / "killed", decay_docks, LONG_RUNS.stop_time)


@pytest.mark.slow
def test_a_run_that_outlives_the_allowed_failures_stops_the_map_naming_its_worker(decay_scenario, processes,
                                                                                 tmp_path):
    address = processes.scheduler({"DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "0"})
    for name in ("one", "two"):
        processes.worker(address, name)
    connected(address, 2).close()
    killer = Killer(address, f"-{LONG_RUNS.t_min!r}")
    killer.start()
    lost = r"at step=0\.0001: lost: 1 worker\(s\) died running it, the last "
    with pytest.raises(ClusterError, match=lost) as raised:
        make_map(decay_scenario, VARIANTS, LONG_RUNS, tmp_path, scheduler=address, progress=False)
    killer.join()
    assert killer.victim is not None and str(raised.value).endswith(killer.victim[0])


@pytest.mark.slow
def test_the_local_cluster_allows_each_run_its_worker_deaths():
    with dask_client(1, None) as client:
        assert client.run_on_scheduler(lambda dask_scheduler: dask_scheduler.allowed_failures) == ALLOWED_FAILURES


def venv_with(folder: Path, packages: dict[str, Path]) -> str:
    """A Python environment in `folder` with this one's dependencies but not the project
    (its editable install is not taken over), and `packages` {name: source folder} installed
    as copies; -> its python."""
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(folder)], check=True, timeout=120)
    site = folder / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / "site-packages"
    (site / "dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    for name, source in packages.items():
        shutil.copytree(source, site / name, ignore=shutil.ignore_patterns("__pycache__"))
    return str(folder / "bin" / "python")


def another_version(folder: Path) -> str:
    python = venv_with(folder, {"master": REPO / "master", "fsr_cosim": REPO / "fsr_cosim",
                                "fsr": REPO / "fmus" / "fsr"})
    init = next(folder.rglob("site-packages/master/__init__.py"))
    init.write_text(init.read_text().replace(f'__version__ = "{master.__version__}"', '__version__ = "0.0.1"'))
    return python


@pytest.mark.slow
@pytest.mark.parametrize("make, differs", [
    (another_version, [f"project version 0.0.1 (here {master.__version__})", "master sources master_"]),
    (lambda folder: venv_with(folder, {}), ["project version not importable (No module named 'master')",
                                            "fsr_cosim sources not importable (No module named 'fsr_cosim')"]),
], ids=["another version", "no project"])
def test_a_worker_with_another_environment_stops_the_map_with_one_line(make, differs, decay_scenario, processes,
                                                                      tmp_path, capsys):
    address = processes.scheduler()
    processes.worker(address, "good")
    processes.worker(address, "other", python=make(tmp_path / "venv"))
    with connected(address, 2) as client:
        other = next(a for a, w in client.scheduler_info()["workers"].items() if w["name"] == "other")
    out = tmp_path / "map"
    code = main(["map", str(decay_scenario), "--variants", "base", "--t-min", "0.01", "--t-max", "0.3",
                 "--scheduler", address, "--out", str(out), "--quiet"])
    error = capsys.readouterr().err
    assert code == 2, error
    assert error.count("\n") == 1 and error.startswith(f"master: 1 of 2 workers cannot run this client's scenarios: "
                                                       f"{other} (other): "), error
    for text in differs:
        assert text in error
    assert "good" not in error and not (out / "runs").exists()  # no run was submitted


@pytest.mark.slow
def test_a_worker_with_another_environment_joining_later_refuses_its_runs(decay_scenario, processes, tmp_path):
    address = processes.scheduler()
    processes.worker(address, "good")
    request = RunRequest(decay_scenario, RunOptions(step_size=0.05))
    with connected(address, 1) as client, scenarios_on_workers(client, [(decay_scenario, None)]) as digests:
        processes.worker(address, "late", python=another_version(tmp_path / "venv"))
        client.wait_for_workers(2, timeout=START_S)
        workers = {w["name"]: a for a, w in client.scheduler_info()["workers"].items()}

        def run_on(name):
            return client.submit(run_probe_on_worker, digests[decay_scenario], request, workers=[workers[name]],
                                 allow_other_workers=False, pure=False).result()
        refused = (rf"^worker {workers['late']} cannot run scenario decay: project version 0\.0\.1 "
                   rf"\(the client's {re.escape(master.__version__)}\), master sources")
        with pytest.raises(ClusterError, match=refused):
            run_on("late")
        assert run_on("good").docks
