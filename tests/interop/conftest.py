"""Fixtures of the interoperability tests: the plain C host compiled once, and each built FMU
extracted once, driven by it (tests/interop/fmi2_host.c)."""
from __future__ import annotations

import os
import shutil
import subprocess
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

    def run(self, host: Path, *calls: str, guid: str | None = None, resources: str | None = None) -> HostRun:
        """The C host's run of `calls` on this FMU (its GUID and resources unless given)."""
        done = subprocess.run([str(host), str(self.binary), resources or (self.folder / "resources").as_uri(),
                               guid or self.md.guid, *calls], capture_output=True, text=True, timeout=300,
                              env=PLAIN_ENVIRONMENT)
        statuses, rows, values = [], [], []
        for line in done.stdout.splitlines():
            if line.startswith("row "):
                rows.append([float(x) for x in line.split()[1:]])
            elif line.startswith("values"):
                values.append(line.split()[1:])
            elif " -> " in line:
                statuses.append(tuple(line.rsplit(" -> ", 1)))
        return HostRun(done.returncode, statuses, rows, values, done.stderr)


@pytest.fixture(scope="session")
def extracted(built_fmus, tmp_path_factory) -> dict[str, Extracted]:
    folder = tmp_path_factory.mktemp("extracted")
    return {name: Extracted(path, folder / name) for name, path in built_fmus.items()}
