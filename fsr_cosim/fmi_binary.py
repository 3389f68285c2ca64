"""The project's own FMI 2.0 binary in every FMU that pythonfmu built.

`compile_binary(fmus/binary)` compiles fmus/binary/fsr_fmi2.c with the machine's C compiler
(`cc`, or $CC) against the FMI 2.0 headers that FMPy ships (or takes it from the build cache,
fsr.native.build_cache); `install(fmu, binary)` then
rewrites a built .fmu in place:

* isolation: every packed Python package (`fsr_<digest of its sources>` as fsr_cosim.build
  stages it, and `pythonfmu`) and the FMU script are renamed with a digest of all the FMU's
  sources (`fsr_<...>` -> `fsr_3f9a0c1b2d4e`, `pythonfmu` -> `pythonfmu_3f9a0c1b2d4e`,
  `fsr_plant` -> `fsr_plant_3f9a0c1b2d4e`) and the imports of every packed .py file rewritten
  to match, so that FMUs in one process, two builds of the same FMU from different sources
  included, never share a module (a module shared by two FMUs would also outlive the folder it
  was imported from when the host removes the first FMU's);
* with a binary: binaries/linux64/<modelIdentifier>.so is replaced by it, and the FMU gets
  its Python half (fmus/binary/fmi2_host.py, renamed the same way) and resources/fsr_fmi2.txt,
  which records the GUID, the module and class of the slave, and the python executable of
  this build: the second candidate (after $FSR_FMU_PYTHON, before python3 on PATH) of a host
  without Python, which the binary asks for its libpython, home and site-packages;
* the entries readable by every user (0644, the binary 0755), the Python sources with their
  bytecode as a cache checked against them.

Without a binary (no C compiler) the FMU keeps pythonfmu's (renamed modules all the same).
"""
from __future__ import annotations

import hashlib
import importlib.util
import os
import py_compile
import re
import sys
import tempfile
import time
import zipfile
from pathlib import Path
from xml.etree import ElementTree

SOURCE = "fsr_fmi2.c"
HOST = "fmi2_host.py"
CONFIGURATION = "resources/fsr_fmi2.txt"
DIGEST_LENGTH = 12
STAGED_DIGEST = re.compile(r"_[0-9a-f]{12}$")  # the suffix fsr_cosim.build gives the staged package


class BinaryBuildError(RuntimeError):
    """The C compiler is missing or failed; the message is one line saying which and why."""


def compile_binary(source_dir: Path) -> bytes:
    """The shared library compiled from source_dir/fsr_fmi2.c (bytes), or the one compiled before
    from the same sources and headers by the same compiler (fsr.native.compile_shared's cache)."""
    import fmpy
    from fsr.native import compile_shared

    headers = Path(fmpy.__file__).parent / "c-code"
    with tempfile.TemporaryDirectory(prefix="fsr_fmi2_") as folder:
        target = compile_shared(source_dir / SOURCE, Path(folder) / "fsr_fmi2.so",
                                ["-O2", "-Wall", "-fvisibility=hidden", "-Wl,-z,nodelete", "-I", str(headers)],
                                BinaryBuildError, "the FMI binary", headers=sorted(headers.glob("fmi2*.h")),
                                libraries=["-ldl", "-lpthread"])
        return target.read_bytes()


def sources_digest(entries: dict[str, bytes], source_dir: Path) -> str:
    """Digest of the FMU's Python and C sources and of the binary's sources."""
    digest = hashlib.sha256()
    texts = sorted((name, data) for name, data in entries.items()
                   if name.startswith("resources/") and name.endswith((".py", ".c", ".h")))
    texts += [(name, (source_dir / name).read_bytes()) for name in (SOURCE, HOST)]
    for name, data in texts:
        digest.update(name.encode() + b"\0" + data + b"\0")
    return digest.hexdigest()[:DIGEST_LENGTH]


def renamed_imports(text: str, names: dict[str, str]) -> str:
    """`text` with every `import X...` / `from X... import` of a name in `names` renamed."""
    pattern = re.compile(r"^(\s*(?:from|import)\s+)(" + "|".join(map(re.escape, names)) + r")(?=[\s.,;]|$)",
                         re.MULTILINE)
    return pattern.sub(lambda match: match.group(1) + names[match.group(2)], text)


def install(fmu: Path, binary: bytes | None, source_dir: Path) -> None:
    """Rewrite the built `fmu` in place: unique module names, and the binary when given."""
    with zipfile.ZipFile(fmu) as archive:
        entries = {info.filename: archive.read(info) for info in archive.infolist() if not info.is_dir()}
    description = ElementTree.fromstring(entries["modelDescription.xml"])
    identifier = description.find("CoSimulation").get("modelIdentifier")
    script = entries["resources/slavemodule.txt"].decode().strip()
    digest = sources_digest(entries, source_dir)
    packages = {name.split("/")[1] for name in entries if name.startswith("resources/") and name.count("/") >= 2
                and f"resources/{name.split('/')[1]}/__init__.py" in entries}
    names = {old: f"{STAGED_DIGEST.sub('', old)}_{digest}" for old in (*sorted(packages), script)}
    rewritten: dict[str, bytes] = {}
    for name, data in entries.items():
        parts = name.split("/")
        if parts[0] == "resources" and len(parts) > 2 and parts[1] in names:
            parts[1] = names[parts[1]]
        elif name == f"resources/{script}.py":
            parts[1] = f"{names[script]}.py"
        if name.endswith(".py") and parts[0] == "resources":
            data = renamed_imports(data.decode(), names).encode()
        rewritten["/".join(parts)] = data
    rewritten["resources/slavemodule.txt"] = names[script].encode()
    rewritten.update(bytecode(rewritten))
    if binary is not None:
        host = f"fsr_fmi2_host_{digest}"
        rewritten[f"binaries/linux64/{identifier}.so"] = binary
        rewritten[f"resources/{host}.py"] = (source_dir / HOST).read_bytes()
        rewritten[CONFIGURATION] = configuration(description, names[script], host).encode()
    partial = fmu.with_name(f".{fmu.name}.{os.getpid()}")
    with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, data in rewritten.items():
            archive.writestr(entry(name), data)
    partial.replace(fmu)


def entry(name: str) -> zipfile.ZipInfo:
    """The archive entry of `name`: readable by every user who unpacks it (0644), the binaries
    executable (0755); zipfile's own default, 0600, would keep them from other users."""
    info = zipfile.ZipInfo(name, date_time=time.localtime()[:6])
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = (0o100755 if name.startswith("binaries/") else 0o100644) << 16
    return info


def bytecode(entries: dict[str, bytes]) -> dict[str, bytes]:
    """The compiled form of every Python file of the FMU's resources for the build's Python,
    as entries of its __pycache__ folders: a cache, checked against the source's hash (valid
    whatever the times of the unpacked files, ignored by other Python versions and when a
    source was edited), so that a host's first import of the FMU does not compile its sources
    again at every run (about 0.1 s for the robot's four FMUs)."""
    compiled = {}
    with tempfile.TemporaryDirectory(prefix="fsr-pyc-") as folder:
        root = Path(folder)
        for name, data in entries.items():
            if name.startswith("resources/") and name.endswith(".py"):
                source = root / name
                source.parent.mkdir(parents=True, exist_ok=True)
                source.write_bytes(data)
                target = Path(importlib.util.cache_from_source(str(source)))
                py_compile.compile(str(source), cfile=str(target), doraise=True,
                                   invalidation_mode=py_compile.PycInvalidationMode.CHECKED_HASH)
                compiled[target.relative_to(root).as_posix()] = target.read_bytes()
    return compiled


def configuration(description: ElementTree.Element, module: str, host: str) -> str:
    """resources/fsr_fmi2.txt: key=value lines read by fsr_fmi2.c."""
    values = {
        "guid": description.get("guid"),
        "module": module,
        "class": description.get("modelName"),
        "host": host,
        "python": sys.executable,
    }
    return "".join(f"{key}={value}\n" for key, value in values.items())


def binary_or_warning(source_dir: Path, warn) -> bytes | None:
    """compile_binary's library, or None after one line to `warn` saying why and what follows."""
    try:
        return compile_binary(source_dir)
    except BinaryBuildError as error:
        warn(f"the FMUs' FMI binary was not built ({error}); they carry pythonfmu's, which needs "
             "libpython loaded by the host and does not check the FMI call sequence")
        return None
