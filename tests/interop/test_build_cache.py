"""The build cache (fsr.native.build_cache): the compiled FMI binary and kernels of a build are
kept, keyed by the digest of their sources, headers, options and compiler; a later build of the
same sources takes them, a build of changed sources compiles again."""
import shutil
import zipfile

import pytest

from fsr_cosim.build import Sources, build_fmus
from tests.conftest import REPO

pytestmark = pytest.mark.slow  # three builds


def build(sources: Sources, out, cache, monkeypatch) -> bytes:
    """Build the target FMU (every compiled artefact is made for it) -> its binary."""
    monkeypatch.setenv("FSR_BUILD_CACHE", str(cache))
    [fmu] = build_fmus(sources, out, names=["target"], warn=pytest.fail)
    with zipfile.ZipFile(fmu) as archive:
        return archive.read("binaries/linux64/Target.so")


def entries(cache) -> dict[str, int]:
    """{library: its modification time in ns} of the cache."""
    return {path.name: path.stat().st_mtime_ns for path in cache.glob("*.so")}


def test_a_build_takes_what_an_earlier_build_of_the_same_sources_compiled(tmp_path, monkeypatch):
    if not shutil.which("cc") and not shutil.which("gcc"):
        pytest.skip("no C compiler")
    cache, sources = tmp_path / "cache", Sources.of_repository(REPO)
    first = build(sources, tmp_path / "first", cache, monkeypatch)
    compiled = entries(cache)
    assert len(compiled) == 3  # the FMI binary, the plant's kernel, the LQR's kernel
    assert build(sources, tmp_path / "second", cache, monkeypatch) == first
    assert entries(cache) == compiled  # taken, neither compiled nor written again

    changed = tmp_path / "fmus"
    shutil.copytree(REPO / "fmus", changed, ignore=shutil.ignore_patterns("__pycache__", "*.so", "*.npz"))
    for source in (changed / "fsr" / "native" / "lqr_kernel.c", changed / "binary" / "fsr_fmi2.c"):
        source.write_text(source.read_text() + "/* changed */\n")
    build(Sources(changed, changed / "fsr", REPO / "ssp"), tmp_path / "third", cache, monkeypatch)
    after = entries(cache)
    assert len(after) == 5 and {name: after[name] for name in compiled} == compiled  # two compiled anew
