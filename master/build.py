"""`master build`, first half: every FMU in fmus/<name>/ built from source with pythonfmu.

Each fmus/<name>/ holds one script fsr_<name>.py whose Fmi2Slave subclass is the FMU. The
FMU carries that script, the `fsr` package (the robot model and the FMU support) and
pythonfmu, so that it runs where only numpy, scipy and pythonfmu are installed. Every
built FMU is checked with fmpy.validation.validate_fmu; a problem fails the build.

Before packing, the plant's compiled kernel (`fsr.native`: Eq. (19) and its RK4 steps in C,
generated from robot.py) is compiled into fmus/fsr/native/, so that the FMUs carry it. With
no C compiler the FMUs are built without it and run the same model in numpy, about eight
times slower; `build_fmus` then warns, saying why.

A BuildError is a master.errors.MasterError: what fails a build is its input (a broken FMU
script, an invalid model description), so `master build` exits with the bad-input code 2.
"""
from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

from fmpy.validation import validate_fmu
from fsr import lqr_native
from pythonfmu.builder import FmuBuilder

from .errors import MasterError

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


def build_kernel(fmus_dir: Path) -> str | None:
    """Compile the plant's kernel from fmus_dir's own `fsr` package (in a child process, so
    that the sources of that checkout are the ones traced). -> None, or why it failed."""
    environment = {**os.environ, "PYTHONPATH": str(fmus_dir)}
    result = subprocess.run([sys.executable, "-c", "from fsr.native import build_kernel; build_kernel()"],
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
    shared = fmus_dir / SHARED_PACKAGE
    sources = fmu_sources(fmus_dir)
    unknown = sorted(set(names or []) - set(sources))
    if unknown:
        raise BuildError(f"no FMU source for {', '.join(unknown)} in {fmus_dir}")
    out_dir.mkdir(parents=True, exist_ok=True)
    built = []
    kernel_problem = lqr_native.build_in(fmus_dir, build_kernel(fmus_dir))
    if kernel_problem:
        warn(kernel_problem)
    for name in names or list(sources):
        target = out_dir / f"{name}.fmu"
        try:
            FmuBuilder.build_FMU(sources[name], dest=target, project_files=[shared])
        except Exception as error:  # pythonfmu raises whatever the script raised
            raise BuildError(f"building {sources[name]}: {error}") from error
        problems = validate_fmu(str(target))
        if problems:
            raise BuildError(f"{target}: " + "; ".join(problems))
        built.append(target)
    return built


def repository_root() -> Path:
    """The checkout this package was installed from (editable install)."""
    return Path(__file__).resolve().parent.parent
