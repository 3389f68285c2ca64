"""`master build`, first half: every FMU in fmus/<name>/ built from source with pythonfmu.

Each fmus/<name>/ holds one script fsr_<name>.py whose Fmi2Slave subclass is the FMU. The
FMU carries that script, the `fsr` package (the robot model and the FMU support, with its
compiled kernels and the coefficients it would otherwise take from scipy) and pythonfmu, so
that it runs where only numpy is installed (scipy too, where a kernel could not be compiled). Every
built FMU is checked with fmpy.validation.validate_fmu; a problem fails the build.

The `fsr` package is first copied into a staging folder beside the output under a name of its
own, `fsr_<digest of its sources>`, and each script's imports of `fsr` are rewritten to it:
FMUs built from other sources never share a module in one process (a host that loads several
FMUs, or an FMU and the project itself, keeps each one's code apart). The plant's compiled
kernel (`fsr.native`: Eq. (19) and its time steps in C, generated from robot.py) is compiled
into that copy, so that the FMUs carry it and the source tree stays as it is. With no C
compiler the FMUs are built without it and run the same model in numpy (the plant alone about
twenty times slower); `build_fmus` then warns, saying why.

A BuildError is a master.errors.MasterError: what fails a build is its input (a broken FMU
script, an invalid model description), so `master build` exits with the bad-input code 2.
"""
from __future__ import annotations

import hashlib
import importlib.resources
import importlib.util
import os
import re
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from fmpy.validation import validate_fmu
from pythonfmu.builder import FmuBuilder

from master import __version__
from master.errors import MasterError

from . import fmi_binary

SHARED_PACKAGE = "fsr"
BUILD_MODULE = "_build"  # the module of the staged package that says which build it is


class BuildError(MasterError):
    """An FMU could not be built, or the built FMU is not valid; the message is one line."""

    def __init__(self, message: str):
        super().__init__(" | ".join(line.strip() for line in message.splitlines() if line.strip()))


@dataclass(frozen=True)
class Sources:
    """What a build reads: the folder of the FMU scripts (<name>/fsr_<name>.py), the shared
    package `fsr` and the folder of the scenario folders."""

    scripts: Path
    shared: Path
    scenarios: Path

    @classmethod
    def of_repository(cls, repo: Path) -> "Sources":
        """The sources of a checkout: fmus/, fmus/fsr, ssp/."""
        return cls(repo / "fmus", repo / "fmus" / SHARED_PACKAGE, repo / "ssp")

    @classmethod
    def installed(cls) -> "Sources":
        """The sources installed with this package (a wheel's package data, or the checkout
        of an editable install)."""
        shared = importlib.util.find_spec(SHARED_PACKAGE).submodule_search_locations[0]
        return cls(Path(str(importlib.resources.files("fsr_cosim.fmu_scripts"))), Path(shared),
                   Path(str(importlib.resources.files("fsr_cosim.scenarios"))))


def fmu_sources(scripts: Path) -> dict[str, Path]:
    """{name: script} for every <name>/fsr_<name>.py in `scripts`, sorted by name."""
    if not scripts.is_dir():
        raise BuildError(f"{scripts}: no such folder of FMU sources")
    found = {}
    for folder in sorted(p for p in scripts.iterdir() if p.is_dir()):
        script = folder / f"fsr_{folder.name}.py"
        if script.is_file():
            found[folder.name] = script
    return found


SOURCE_FILES = ("*.py", "*.c")
#: an import of the shared package in an FMU script: `from fsr...` or `import fsr...`
SHARED_IMPORT = re.compile(rf"^(\s*(?:from|import)\s+){SHARED_PACKAGE}(?=[.\s])", re.MULTILINE)


def package_name(package: Path) -> str:
    """`fsr_<12 hex digits>`: the name of the shared package in the FMUs built from the sources
    in `package` (a digest of every source file, with its path)."""
    digest = hashlib.sha256()
    for path in sorted(p for pattern in SOURCE_FILES for p in package.rglob(pattern)):
        digest.update(path.relative_to(package).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return f"{SHARED_PACKAGE}_{digest.hexdigest()[:12]}"


def stage_package(source: Path, stage: Path) -> Path:
    """A copy of the shared package `source` (sources only) in `stage` under its package_name,
    with the build's identity (BUILD_MODULE: the version and the digest); -> the copy."""
    name = package_name(source)
    copy = stage / name
    shutil.copytree(source, copy, ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.so", "scalar_generated.h", "*.npz"))
    (copy / f"{BUILD_MODULE}.py").write_text(
        f'"""This build of the FMUs: written by `master build`."""\nTOOL = "fsr-cosim"\n'
        f'VERSION = "{__version__}"\nDIGEST = "{name.removeprefix(SHARED_PACKAGE + "_")}"\n', encoding="utf-8")
    return copy


def stage_script(script: Path, package: str, stage: Path) -> Path:
    """A copy of the FMU script in `stage` (beside the staged package, so that the builder,
    which imports the script, finds it) importing the shared package as `package`."""
    copy = stage / script.name
    copy.write_text(SHARED_IMPORT.sub(rf"\g<1>{package}", script.read_text(encoding="utf-8")), encoding="utf-8")
    return copy


def run_in(package: Path, code: str, *arguments: str) -> tuple[str | None, str]:
    """Run `code` (with `arguments` in sys.argv[1:]) in a child Python that imports the staged
    shared `package`, so that its own sources are the ones run. -> (None, its output), or
    (the last line of its error output, "") when it failed."""
    environment = {**os.environ, "PYTHONPATH": str(package.parent)}
    result = subprocess.run([sys.executable, "-c", code.format(package=package.name), *arguments],
                            capture_output=True, text=True, env=environment, check=False)
    if result.returncode == 0:
        return None, result.stdout
    return (result.stderr.strip().splitlines() or ["no message"])[-1], ""


def build_lqr_in(package: Path, problem: str | None) -> str | None:
    """The LQR's kernel and saved design model in the staged `package` (fsr.native.lqr.build_in,
    from the package's own sources, in a child process); -> the warning of both kernels."""
    failure, warning = run_in(package, "import sys; from pathlib import Path; "
                                       "from {package}.native.lqr import build_in; "
                                       "print(build_in(Path(sys.argv[1]), sys.argv[2] or None) or '', end='')",
                              str(package), problem or "")
    if failure:
        return "; ".join(filter(None, [problem, f"the LQR's kernel was not built ({failure})"]))
    return warning or None


def build_kernel(package: Path) -> str | None:
    """Compile the plant's kernel into the staged shared package `package`, from its own
    sources (in a child process, so that those are the ones traced). -> None, or why it failed."""
    failure, _ = run_in(package, "from {package}.native import build_kernel; build_kernel()")
    if failure is None:
        return None
    return (f"the plant's compiled kernel was not built ({failure}); the plant FMU will run "
            "the same model in numpy, about twenty times slower")


def save_tableau(package: Path) -> None:
    """The plant's Runge-Kutta coefficients saved in the staged `package` (fsr.runge_kutta.
    save_tableau), so that the FMUs need no scipy to read them."""
    failure, _ = run_in(package, "from {package}.runge_kutta import save_tableau; save_tableau()")
    if failure:
        raise BuildError(f"the plant's Runge-Kutta coefficients could not be saved: {failure}")


def warn_on_stderr(message: str) -> None:
    print(f"master build: warning: {message}", file=sys.stderr)


def build_fmus(sources: Sources, out_dir: Path, names: list[str] | None = None,
               warn: Callable[[str], None] = warn_on_stderr) -> list[Path]:
    """Build every <name>/fsr_<name>.py of sources.scripts into out_dir/<name>.fmu (all when
    `names` is None); what the user should know (the kernel could not be compiled) goes to
    warn, one line."""
    scripts = fmu_sources(sources.scripts)
    unknown = sorted(set(names or []) - set(scripts))
    if unknown:
        raise BuildError(f"no FMU source for {', '.join(unknown)} in {sources.scripts}")
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="fsr-build-", dir=out_dir) as stage:
        shared = stage_package(sources.shared, Path(stage))
        save_tableau(shared)
        kernel_problem = build_lqr_in(shared, build_kernel(shared))
        if kernel_problem:
            warn(kernel_problem)
        binary = fmi_binary.binary_or_warning(sources.scripts / "binary", warn)
        return [_build_one(scripts[name], shared, Path(stage), out_dir / f"{name}.fmu", binary, sources.scripts / "binary")
                for name in names or list(scripts)]


def _build_one(script: Path, shared: Path, stage: Path, target: Path, binary: bytes | None, binary_dir: Path) -> Path:
    """Build one FMU from its script with the staged shared package, give it the project's
    FMI binary (fsr_cosim.fmi_binary), and validate it."""
    try:
        FmuBuilder.build_FMU(stage_script(script, shared.name, stage), dest=target, project_files=[shared])
    except Exception as error:  # pythonfmu raises whatever the script raised
        raise BuildError(f"building {script}: {error}") from error
    fmi_binary.install(target, binary, binary_dir)
    problems = validate_fmu(str(target))
    if problems:
        raise BuildError(f"{target}: " + "; ".join(problems))
    return target


def repository_root() -> Path:
    """The checkout this package was installed from (editable install)."""
    return Path(__file__).resolve().parent.parent
