"""What a process needs to run this project's scenarios as another does: the Python and the
machine the FMUs' code runs on, the project's version and sources, and the versions of the
libraries the engine and the FMUs compute with.

Written with the standard library only and importing nothing of the project at import time:
`describe` is sent by value to Dask workers (fsr_cosim.cluster), so that it also runs where
the project is missing or another version, and says so.
"""
from __future__ import annotations

import hashlib
import importlib
import importlib.metadata
import platform
from pathlib import Path

#: the project's packages and the files that identify each: the engine's modules, the studies'
#: modules (not the FMU scripts and scenario folders that a wheel installs beneath them), and
#: the FMUs' shared package with the plant's C kernel, as `master build` names the FMUs' copy
#: of it (fsr_<digest>, fsr_cosim.build.package_name)
SOURCES = {"master": ("**/*.py",), "fsr_cosim": ("*.py",), "fsr": ("**/*.py", "**/*.c")}
#: the libraries whose versions decide the numbers: the metrics' and the FMUs' numpy and scipy,
#: the FMUs' runtime and the engine's FMI layer
LIBRARIES = ("numpy", "scipy", "pythonfmu", "fmpy")
VERSION = "project version"


def describe() -> dict[str, str]:
    """This process's environment as {item: text}, every item always present."""
    description = {"python": ".".join(platform.python_version_tuple()[:2]), "machine": platform.machine()}
    try:
        description[VERSION] = importlib.import_module("master").__version__
    except ImportError as error:
        description[VERSION] = f"not importable ({error})"
    for name, patterns in SOURCES.items():
        description[f"{name} sources"] = _sources(name, patterns)
    for name in LIBRARIES:
        try:
            description[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            description[name] = "not installed"
    return description


def _sources(package: str, patterns: tuple[str, ...]) -> str:
    """``<package>_<12 hex>``: the sha256 of the package's files matching `patterns`, each with
    its path in the package (the same in an editable and a regular install), or why there are none."""
    try:
        module = importlib.import_module(package)
    except ImportError as error:
        return f"not importable ({error})"
    folder = Path(module.__file__).parent
    digest = hashlib.sha256()
    for path in sorted({path for pattern in patterns for path in folder.glob(pattern)}):
        digest.update(path.relative_to(folder).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return f"{package}_{digest.hexdigest()[:12]}"


def differences(there: dict[str, str], here: dict[str, str], ours: str = "here") -> list[str]:
    """Each item of `here` that `there` has otherwise, as ``item X (<ours> Y)``."""
    return [f"{item} {there.get(item, 'unknown')} ({ours} {value})"
            for item, value in here.items() if there.get(item) != value]
