"""The Dask side of the sweeps (fsr_cosim.sweep) and the map: workers that share nothing with
the client but the network (docs/cluster.md).

- **The scenario travels as data.** `ScenarioPayload` holds the scenario's bytes (the .ssp
  archive, or the scenario folder zipped on the fly) and their sha256. `scenarios_on_workers`
  registers a `ScenarioPlugin` per scenario: the scheduler hands it to every worker once, also
  to the workers that join or are restarted during the sweep, and each worker process unpacks
  it once per digest into a temporary folder of its own (`unpack`), where every later run of
  that process finds it (`scenario_folder`), until the last plugin carrying it is removed
  (`release`: at the end of the sweep, or when the worker closes). The runs return their
  summary as data; the client writes the files.
- **Nothing is left behind.** A local cluster's workers get a temporary folder of the
  client's as theirs (TMPDIR), removed with the cluster, so that even a worker that was
  killed in a run leaves nothing.
- **The workers are checked first.** `check_workers` compares every worker's environment
  (fsr_cosim.environment: the project's version and sources, the Python, the libraries) with
  the client's, and raises one ClusterError naming each worker that differs and how. A worker
  that joins later is checked by the plugin, and refuses the runs (ClusterError) if it differs.
- **A lost worker loses no run.** The scheduler re-runs the runs of a worker that dies on the
  other workers, up to `ALLOWED_FAILURES` deaths per run (Dask's
  ``distributed.scheduler.allowed-failures``, set here for the local cluster; a running
  scheduler has its own); a run whose own code raises is retried `RETRIES` times (Dask's
  ``retries``), for a worker that fails for a while (its temporary disk full, out of memory).
"""
from __future__ import annotations

import contextlib
import hashlib
import io
import os
import tempfile
import zipfile
from collections.abc import Collection, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import cloudpickle
import dask
from distributed import Client, LocalCluster, get_worker
from distributed.diagnostics.plugin import WorkerPlugin

from master.archive import unpack_archive
from master.errors import MasterError, Problem, SspError
from master.plan import read_scenario

from . import environment

SINGLE_THREAD_ENV = {name: "1" for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
#: worker deaths a run may see before the sweep stops (Dask's default is 3)
ALLOWED_FAILURES = 2
ALLOWED_FAILURES_KEY = "distributed.scheduler.allowed-failures"
#: re-runs of a run whose code raised on its worker
RETRIES = 1
ZIP_TIME = (1980, 1, 1, 0, 0, 0)  # one timestamp for every entry: a folder zips to the same bytes


class ClusterError(MasterError):
    """The cluster cannot run the sweep: no workers, a worker whose environment differs from
    the client's, a scenario a worker cannot unpack, or a run that killed its workers."""


@contextlib.contextmanager
def dask_client(workers: int | None, scheduler: str | None) -> Iterator[Client]:
    """A Dask client: of the running scheduler at `scheduler` (tcp://HOST:PORT), else of a
    LocalCluster of `workers` processes (default: cores), one thread each, BLAS on one thread,
    each run allowed ALLOWED_FAILURES worker deaths."""
    if scheduler:
        with Client(scheduler, set_as_default=False) as client:
            yield client
        return
    with tempfile.TemporaryDirectory(prefix="fsr-cluster-") as workers_temporary, \
            dask.config.set({ALLOWED_FAILURES_KEY: ALLOWED_FAILURES, "temporary-directory": workers_temporary}), \
            LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                         dashboard_address=":0", env=SINGLE_THREAD_ENV | {"TMPDIR": workers_temporary},
                         local_directory=workers_temporary) as cluster, \
            Client(cluster, set_as_default=False) as client:
        yield client


# ---------------------------------------------------------------------- the scenario as data
@dataclass(frozen=True)
class ScenarioPayload:
    """A scenario as bytes: `name` (the .ssp's stem or the folder's name, which the master
    takes as the system's name), `data` (an .ssp archive) and its sha256 `digest` (hex)."""

    name: str
    data: bytes
    digest: str

    @classmethod
    def of(cls, scenario: Path, variants: Collection[str | None] = (None,)) -> ScenarioPayload:
        """The payload of an .ssp archive (its bytes) or a scenario folder (zipped), each of
        its `variants` (None: SystemStructure.ssd) read here first, so that a scenario the
        master refuses stops here (SspError)."""
        if scenario.is_file():
            name, data = scenario.stem, scenario.read_bytes()
        elif scenario.is_dir():
            name, data = scenario.resolve().name, _zipped(scenario)
        else:
            raise SspError([Problem(str(scenario), "no such scenario file or folder")])
        for variant in variants:
            with tempfile.TemporaryDirectory(prefix="fsr-payload-") as workdir:
                read_scenario(scenario, Path(workdir), variant)
        return cls(name, data, hashlib.sha256(data).hexdigest())


def _zipped(folder: Path) -> bytes:
    """Every file under `folder` as a zip archive (.ssp), the same bytes for the same files."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for path in sorted(p for p in folder.rglob("*") if p.is_file()):
            entry = zipfile.ZipInfo(path.relative_to(folder).as_posix(), date_time=ZIP_TIME)
            entry.compress_type = zipfile.ZIP_DEFLATED
            entry.external_attr = 0o644 << 16
            archive.writestr(entry, path.read_bytes())
    return buffer.getvalue()


@dataclass
class _Unpacked:
    """A scenario unpacked in this process: its temporary folder, the scenario's folder in
    it, and how many holders (unpack calls not yet released) use it."""

    holder: tempfile.TemporaryDirectory
    folder: Path
    holders: int = 0


#: digest -> the scenario unpacked in this process, while some holder uses it
_UNPACKED: dict[str, _Unpacked] = {}


def unpack(payload: ScenarioPayload) -> Path:
    """The folder of `payload`'s scenario in this process, unpacked at the first call for its
    digest (master.archive's safe unpacking) and kept until as many `release` calls as
    `unpack` calls; SspError or OSError if it cannot be."""
    if payload.digest not in _UNPACKED:
        holder = tempfile.TemporaryDirectory(prefix=f"fsr-scenario-{payload.digest[:12]}-")
        try:
            archive = Path(holder.name) / f"{payload.name}.ssp"
            archive.write_bytes(payload.data)
            folder = unpack_archive(archive, Path(holder.name) / payload.name)
            archive.unlink()
        except BaseException:
            holder.cleanup()
            raise
        _UNPACKED[payload.digest] = _Unpacked(holder, folder)
    unpacked = _UNPACKED[payload.digest]
    unpacked.holders += 1
    return unpacked.folder


def release(digest: str) -> None:
    """One holder of the scenario with this digest is done; the last removes its folder."""
    unpacked = _UNPACKED.get(digest)
    if unpacked is None:
        return
    unpacked.holders -= 1
    if unpacked.holders <= 0:
        del _UNPACKED[digest]
        unpacked.holder.cleanup()


#: digest -> why this process refused the scenario (ScenarioPlugin.setup), for the runs sent here
_REFUSED: dict[str, str] = {}


def scenario_folder(digest: str) -> Path:
    """In a worker: the folder of the scenario with this digest, which its ScenarioPlugin
    unpacked; ClusterError saying why if it did not."""
    if digest not in _UNPACKED:
        raise ClusterError(_REFUSED.get(digest, f"{_this_process()} was not given scenario {digest[:12]}"))
    return _UNPACKED[digest].folder


def _this_process() -> str:
    """"worker ADDRESS" in a Dask worker, else "this process"."""
    try:
        return f"worker {get_worker().address}"
    except ValueError:
        return "this process"


class ScenarioPlugin(WorkerPlugin):
    """Carries a ScenarioPayload and the client's environment (fsr_cosim.environment) to a
    worker. A worker with that environment unpacks the scenario; another (one that joined
    after check_workers) refuses it, and the runs sent to it raise ClusterError saying why."""

    def __init__(self, payload: ScenarioPayload, expected: dict[str, str]):
        self.payload = payload
        self.expected = expected
        self.holding = False

    def setup(self, worker) -> None:
        if reason := self._refusal():
            _REFUSED[self.payload.digest] = f"worker {worker.address} cannot run scenario {self.payload.name}: {reason}"
            raise ClusterError(_REFUSED[self.payload.digest])
        self.holding = True

    def teardown(self, worker) -> None:
        """The plugin is removed (the sweep ended) or the worker closes: let the scenario go."""
        if self.holding:
            self.holding = False
            release(self.payload.digest)

    def _refusal(self) -> str | None:
        if differences := environment.differences(environment.describe(), self.expected, "the client's"):
            return ", ".join(differences)
        try:
            unpack(self.payload)
        except (MasterError, OSError) as error:
            return str(error)
        return None


def plugin_name(client: Client, payload: ScenarioPayload) -> str:
    """One plugin per client and scenario: two clients' sweeps of one scenario stay apart."""
    return f"fsr-scenario-{payload.digest[:16]}-{client.id}"


@contextlib.contextmanager
def scenarios_on_workers(client: Client, scenarios: Iterable[tuple[Path, str | None]]) -> Iterator[dict[Path, str]]:
    """Check the workers (check_workers), then carry each scenario of the (scenario, variant)
    pairs to every worker, now and for the block's duration; -> {scenario: digest} for
    scenario_folder. The plugins are removed at the end, and with them the unpacked
    folders."""
    here = check_workers(client)
    variants: dict[Path, set[str | None]] = {}
    for scenario, variant in scenarios:
        variants.setdefault(scenario, set()).add(variant)
    payloads = {scenario: ScenarioPayload.of(scenario, sorted(named, key=str))
                for scenario, named in variants.items()}
    registered = []
    try:
        for payload in payloads.values():
            registered.append(plugin_name(client, payload))  # kept by the scheduler even if a worker refuses it
            client.register_plugin(ScenarioPlugin(payload, here), name=registered[-1])
        yield {scenario: payload.digest for scenario, payload in payloads.items()}
    finally:
        for name in registered:
            client.unregister_worker_plugin(name)


# ---------------------------------------------------------------------- the workers' environment
def worker_environments(client: Client) -> dict[str, dict[str, str] | Exception]:
    """{worker address: fsr_cosim.environment.describe() there, or the error it raised};
    the function is sent by value, so that it runs where the project is missing."""
    cloudpickle.register_pickle_by_value(environment)
    try:
        return client.run(environment.describe, on_error="return")
    finally:
        cloudpickle.unregister_pickle_by_value(environment)


def check_workers(client: Client) -> dict[str, str]:
    """This process's environment (fsr_cosim.environment.describe), once the cluster is known
    to have workers and each to have it; else ClusterError naming every worker that differs,
    and what differs."""
    there = worker_environments(client)
    if not there:
        raise ClusterError(f"the scheduler at {client.scheduler.address} has no workers")
    here = environment.describe()
    names = {address: info.get("name") for address, info in client.scheduler_info()["workers"].items()}
    problems = []
    for worker, described in sorted(there.items()):
        named = worker if names.get(worker) in (None, worker) else f"{worker} ({names[worker]})"
        if isinstance(described, Exception):
            problems.append(f"{named}: its environment could not be read ({described!r})")
        elif differences := environment.differences(described, here):
            problems.append(f"{named}: {', '.join(differences)}")
    if problems:
        raise ClusterError(f"{len(problems)} of {len(there)} workers cannot run this client's scenarios: "
                           + "; ".join(problems))
    return here
