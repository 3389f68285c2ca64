"""`master build`, first half: every FMU in fmus/<name>/ built from source with pythonfmu.

Each fmus/<name>/ holds one script fsr_<name>.py whose Fmi2Slave subclass is the FMU. The
FMU carries that script, the `fsr` package (the robot model and the FMU support) and
pythonfmu, so that it runs where only numpy, scipy and pythonfmu are installed. Every
built FMU is checked with fmpy.validation.validate_fmu; a problem fails the build.

The `fsr` package is first copied into a staging folder beside the output under a name of its
own, `fsr_<digest of its sources>`, and each script's imports of `fsr` are rewritten to it:
FMUs built from other sources never share a module in one process (a host that loads several
FMUs, or an FMU and the project itself, keeps each one's code apart). The plant's compiled
kernel (`fsr.native`: Eq. (19) and its time steps in C, generated from robot.py) is compiled
into that copy, so that the FMUs carry it and the source tree stays as it is. With no C
compiler the FMUs are built without it and run the same model in numpy (the plant about eight
times slower); `build_fmus` then warns, saying why.

A BuildError is a master.errors.MasterError: what fails a build is its input (a broken FMU
script, an invalid model description), so `master build` exits with the bad-input code 2.
"""
from __future__ import annotations

import hashlib
import os
import re
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

from fmpy.validation import validate_fmu
from pythonfmu.builder import FmuBuilder

from master.errors import MasterError

SHARED_PACKAGE = "fsr"


class BuildError(MasterError):
    """An FMU could not be built, or the built FMU is not valid; the message is one line."""

    def __init__(self, message: str):
        super().__init__(" | ".join(line.strip() for line in message.splitlines() if line.strip()))


def fmu_sources(fmus_dir: Path) -> dict[str, Path]:
    """{name: script} for every fmus/<name>/fsr_<name>.py, sorted by name."""
    sources = {}
    for folder in sorted(p for p in fmus_dir.iterdir() if p.is_dir()):
        script = folder / f"fsr_{folder.name}.py"
        if script.is_file():
            sources[folder.name] = script
    return sources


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


def stage_package(fmus_dir: Path, stage: Path) -> Path:
    """A copy of fmus_dir/fsr (sources only) in `stage` under its package_name; -> the copy."""
    source = fmus_dir / SHARED_PACKAGE
    copy = stage / package_name(source)
    shutil.copytree(source, copy, ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.so", "scalar_generated.h"))
    return copy


def stage_script(script: Path, package: str, stage: Path) -> Path:
    """A copy of the FMU script in `stage` (beside the staged package, so that the builder,
    which imports the script, finds it) importing the shared package as `package`."""
    copy = stage / script.name
    copy.write_text(SHARED_IMPORT.sub(rf"\g<1>{package}", script.read_text(encoding="utf-8")), encoding="utf-8")
    return copy


def build_kernel(package: Path) -> str | None:
    """Compile the plant's kernel into the staged shared package `package`, from its own
    sources (in a child process, so that those are the ones traced). -> None, or why it failed."""
    environment = {**os.environ, "PYTHONPATH": str(package.parent)}
    result = subprocess.run([sys.executable, "-c", f"from {package.name}.native import build_kernel; build_kernel()"],
                            capture_output=True, text=True, env=environment, check=False)
    if result.returncode == 0:
        return None
    last_line = (result.stderr.strip().splitlines() or ["no message"])[-1]
    return (f"the plant's compiled kernel was not built ({last_line}); the plant FMU will run "
            "the same model in numpy, about eight times slower")


def warn_on_stderr(message: str) -> None:
    print(f"master build: warning: {message}", file=sys.stderr)


def build_fmus(repo_root: Path, out_dir: Path, names: list[str] | None = None,
               warn: Callable[[str], None] = warn_on_stderr) -> list[Path]:
    """Build fmus/<name>/ into out_dir/<name>.fmu for every name (all when None); what the
    user should know (the kernel could not be compiled) goes to warn, one line."""
    fmus_dir = repo_root / "fmus"
    sources = fmu_sources(fmus_dir)
    unknown = sorted(set(names or []) - set(sources))
    if unknown:
        raise BuildError(f"no FMU source for {', '.join(unknown)} in {fmus_dir}")
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="fsr-build-", dir=out_dir) as stage:
        shared = stage_package(fmus_dir, Path(stage))
        kernel_problem = build_kernel(shared)
        if kernel_problem:
            warn(kernel_problem)
        return [_build_one(sources[name], shared, Path(stage), out_dir / f"{name}.fmu")
                for name in names or list(sources)]


def _build_one(script: Path, shared: Path, stage: Path, target: Path) -> Path:
    """Build one FMU from its script with the staged shared package, and validate it."""
    try:
        FmuBuilder.build_FMU(stage_script(script, shared.name, stage), dest=target, project_files=[shared])
    except Exception as error:  # pythonfmu raises whatever the script raised
        raise BuildError(f"building {script}: {error}") from error
    problems = validate_fmu(str(target))
    if problems:
        raise BuildError(f"{target}: " + "; ".join(problems))
    return target


def repository_root() -> Path:
    """The checkout this package was installed from (editable install)."""
    return Path(__file__).resolve().parent.parent
