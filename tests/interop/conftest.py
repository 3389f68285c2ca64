"""Fixtures of the interoperability tests: the plain C host compiled once, each built FMU
extracted once, driven by it (tests/interop/fmi2_host.c), and venvs of the other CPython
versions of this machine (fmpy and numpy only), made once and kept in a cache folder."""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import zipfile
from dataclasses import dataclass
from pathlib import Path

import fmpy
import pytest
from fmpy import read_model_description

HERE = Path(__file__).resolve().parent
#: the environment of the C host: nothing preloaded, no Python configured
PLAIN_ENVIRONMENT = {"PATH": "/usr/bin:/bin", "HOME": os.environ.get("HOME", "/root"), "OPENBLAS_NUM_THREADS": "1"}


@pytest.fixture(scope="session")
def c_host(tmp_path_factory) -> Path:
    """fmi2_host.c compiled with the machine's C compiler (libc and libdl only)."""
    compiler = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not compiler:
        pytest.skip("no C compiler for the C host")
    target = tmp_path_factory.mktemp("c_host") / "fmi2_host"
    subprocess.run([compiler, "-O2", "-Wall", "-I", str(Path(fmpy.__file__).parent / "c-code"), "-o", str(target),
                    str(HERE / "fmi2_host.c"), "-ldl", "-lpthread"], check=True)
    return target


@dataclass
class HostRun:
    """What one run of the C host printed: the status of every call, in order, and its rows."""
    returncode: int
    statuses: list[tuple[str, str]]
    rows: list[list[float]]
    values: list[list[str]]
    log: str

    def status(self, call: str) -> str:
        """The status printed for the first call spelled `call`."""
        return next(status for name, status in self.statuses if name == call)


def parsed(returncode: int, stdout: str, stderr: str) -> HostRun:
    """A HostRun from what the C host printed."""
    statuses, rows, values = [], [], []
    for line in stdout.splitlines():
        if line.startswith("row "):
            rows.append([float(x) for x in line.split()[1:]])
        elif line.startswith("values"):
            values.append(line.split()[1:])
        elif " -> " in line:
            statuses.append(tuple(line.rsplit(" -> ", 1)))
    return HostRun(returncode, statuses, rows, values, stderr)


def split_cases(text: str) -> dict[str, str]:
    """{case: its part of `text`}: what the C host printed after each `case:NAME` call, by NAME
    (its marker lines, "case:NAME -> begin" on stdout and "case:NAME" on stderr, dropped)."""
    parts = re.split(r"^case:(\S+?)(?: -> begin)?$\n?", text, flags=re.MULTILINE)
    return dict(zip(parts[1::2], parts[2::2]))


class Extracted:
    """A built FMU extracted to a folder: its binary, model description and value references."""

    def __init__(self, fmu: Path, folder: Path):
        with zipfile.ZipFile(fmu) as archive:
            archive.extractall(folder)
        self.folder = folder
        self.md = read_model_description(str(fmu))
        self.binary = folder / "binaries" / "linux64" / f"{self.md.coSimulation.modelIdentifier}.so"
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}

    def refs(self, *names: str) -> str:
        return ",".join(str(self.vr[name]) for name in names)

    @property
    def resources(self) -> str:
        return (self.folder / "resources").as_uri()

    def load(self) -> str:
        """The C host's argument that loads this FMU beside the first (fmu|BINARY|URI|GUID)."""
        return f"fmu|{self.binary}|{self.resources}|{self.md.guid}"

    def command(self, host: Path, *calls: str, guid: str | None = None, resources: str | None = None) -> list[str]:
        """The C host's command line running `calls` on this FMU (its GUID and resources unless given)."""
        return [str(host), str(self.binary), resources or self.resources, guid or self.md.guid, *calls]

    def run(self, host: Path, *calls: str, guid: str | None = None, resources: str | None = None) -> HostRun:
        """The C host's run of `calls` on this FMU (its GUID and resources unless given)."""
        done = subprocess.run(self.command(host, *calls, guid=guid, resources=resources), capture_output=True,
                              text=True, timeout=300, env=PLAIN_ENVIRONMENT)
        return parsed(done.returncode, done.stdout, done.stderr)

    def run_cases(self, host: Path, cases: dict[str, list[str]]) -> dict[str, HostRun]:
        """{case: its HostRun}: every case's calls in one C host process, one after another (each
        after a `case:NAME` call, so that its instances count from 0); each HostRun has the
        process's return code."""
        calls = [call for name, sequence in cases.items() for call in (f"case:{name}", *sequence)]
        done = subprocess.run(self.command(host, *calls), capture_output=True, text=True, timeout=600,
                              env=PLAIN_ENVIRONMENT)
        outputs, logs = split_cases(done.stdout), split_cases(done.stderr)
        return {name: parsed(done.returncode, outputs.get(name, ""), logs.get(name, "")) for name in cases}


@pytest.fixture(scope="session")
def extracted(built_fmus, tmp_path_factory) -> dict[str, Extracted]:
    folder = tmp_path_factory.mktemp("extracted")
    return {name: Extracted(path, folder / name) for name, path in built_fmus.items()}


#: what the venvs of the other CPython versions hold: FMPy and numpy (and FMPy's own
#: dependencies), no scipy: what a user who runs the FMUs needs
FMPY = "fmpy==0.3.32"
_VALID_VENV = ("import importlib.util, fmpy, numpy; "
               "assert fmpy.__version__ == '0.3.32' and importlib.util.find_spec('scipy') is None")


def cache_folder() -> Path:
    """Where the suite keeps what is slow to make: $FSR_TEST_CACHE, else fsr-cosim in
    $XDG_CACHE_HOME (~/.cache)."""
    if os.environ.get("FSR_TEST_CACHE"):
        return Path(os.environ["FSR_TEST_CACHE"])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "fsr-cosim"


def minor_of(python: str) -> str | None:
    """"3.X" of the python executable at `python`, or None if it does not run."""
    try:
        done = subprocess.run([python, "-I", "-c", "import sys; print('%d.%d' % sys.version_info[:2])"],
                              capture_output=True, text=True, timeout=60)
    except OSError:
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def other_cpythons() -> dict[str, str]:
    """{"3.X": its python} of every CPython from 3.10 on installed on this machine (pyenv's
    versions, python3.X on PATH) but the version running the tests."""
    versions = Path(os.environ.get("PYENV_ROOT") or Path.home() / ".pyenv") / "versions"
    candidates = [str(p) for p in sorted(versions.glob("3.*/bin/python3"))]
    candidates += filter(None, (shutil.which(f"python3.{minor}") for minor in range(10, 30)))
    found: dict[str, str] = {}
    for python in candidates:
        minor = minor_of(python)
        if minor and tuple(map(int, minor.split("."))) >= (3, 10) and minor != "%d.%d" % sys.version_info[:2]:
            found.setdefault(minor, python)
    return found


def venv_with_fmpy(python: str, folder: Path, numpy: str) -> Path | None:
    """The python of folder's venv of `python` with FMPY and `numpy` (a requirement), made when
    there is no valid one (in folder.partial, renamed when complete: a half-made venv is never
    taken); None when pip cannot install them (remembered in folder.unavailable)."""
    target, unavailable = folder / "bin" / "python", folder.with_name(folder.name + ".unavailable")
    if target.exists() and subprocess.run([str(target), "-c", _VALID_VENV], capture_output=True).returncode == 0:
        return target
    if unavailable.exists():
        return None
    partial = folder.with_name(folder.name + ".partial")
    shutil.rmtree(partial, ignore_errors=True)
    subprocess.run([python, "-m", "venv", str(partial)], check=True, capture_output=True)
    installed = subprocess.run([str(partial / "bin" / "python"), "-m", "pip", "install", "-q", FMPY, numpy],
                               capture_output=True, text=True, timeout=1800)
    if installed.returncode != 0 and "No matching distribution found for numpy" in installed.stderr:
        unavailable.write_text(installed.stderr)
        shutil.rmtree(partial)
        return None
    assert installed.returncode == 0, installed.stderr
    shutil.rmtree(folder, ignore_errors=True)
    partial.rename(folder)
    return target


@pytest.fixture(scope="session")
def other_pythons() -> dict[str, Path]:
    """{"3.X": the python of a venv with fmpy and numpy only} of every other CPython version of
    this machine (from 3.10 on), made once in cache_folder()/interop-venvs: the build's numpy
    version where that Python has it, else the newest it has."""
    import numpy

    found = other_cpythons()
    if not found:
        pytest.skip("no other CPython version from 3.10 on is installed")
    folder = cache_folder() / "interop-venvs"
    return {minor: venv_with_fmpy(python, folder / f"{minor}-numpy{numpy.__version__}", f"numpy=={numpy.__version__}")
            or venv_with_fmpy(python, folder / f"{minor}-numpy", "numpy") for minor, python in found.items()}
