"""`master build` end to end: every FMU of fmus/ built and valid, every ssp/ folder packed with
exactly the FMUs it names (the ones just built), each archive accepted by `master validate`; a
broken FMU script ends the build with one line on stderr and exit code 2."""
from __future__ import annotations

import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from fmpy.validation import validate_fmu
import pythonfmu
from lxml import etree

import master
from fsr_cosim.build import SHARED_IMPORT, fmu_sources, package_name, repository_root
from master.cli import main
from master.ssp import SSD_NAME
from tests.master.test_master_cli import master_command

REPO = repository_root()
SSD_NAMESPACE = "{http://ssp-standard.org/SSP1/SystemStructureDescription}"


def master_command_output(command: list[str]) -> str:
    """What `command` prints, run in a process of its own (this one must not import fsr:
    the FMUs run in it would share it)."""
    return subprocess.run(command, capture_output=True, text=True, check=True).stdout.strip()


def named_fmus(folder: Path) -> set[str]:
    """The FMU sources (resources/<name>.fmu) the folder's SSD names, read with lxml alone."""
    document = etree.parse(str(folder / SSD_NAME))
    return {component.get("source") for component in document.iter(f"{SSD_NAMESPACE}Component")}


@pytest.fixture(scope="module")
def built(session_build) -> Path:
    """The output folder of the session's `master build --repo REPO --out OUT` (tests/conftest)."""
    return Path(session_build.args[-1])


def test_the_build_is_silent_when_it_succeeds(session_build):
    assert session_build.stderr == ""


def repo_with(tmp_path: Path, fmu: str) -> Path:
    """A repository of the shared package, the FMUs' binary, one FMU source and no scenario,
    to build alone."""
    repo = tmp_path / "repo"
    for folder in ("fsr", "binary", fmu):
        shutil.copytree(REPO / "fmus" / folder, repo / "fmus" / folder,
                        ignore=shutil.ignore_patterns("__pycache__", "*.so", "scalar_generated.h"))
    (repo / "ssp").mkdir()
    return repo


def test_every_fmu_is_built_and_valid(built):
    names = set(fmu_sources(REPO / "fmus"))
    assert names >= {"plant", "target", "tracker", "lqr"}
    assert {path.stem for path in (built / "fmus").glob("*.fmu")} == names
    for name in names:
        assert validate_fmu(str(built / "fmus" / f"{name}.fmu")) == [], name


def test_every_scenario_is_packed_with_exactly_its_fmus(built):
    folders = sorted(p for p in (REPO / "ssp").iterdir() if (p / SSD_NAME).is_file())
    assert {"docking_case2", "docking_paper_T"} <= {folder.name for folder in folders}
    assert {path.stem for path in (built / "ssp").glob("*.ssp")} == {folder.name for folder in folders}
    for folder in folders:
        with zipfile.ZipFile(built / "ssp" / f"{folder.name}.ssp") as archive:
            members = set(archive.namelist())
            fmus = {name for name in members if name.endswith(".fmu")}
            assert fmus == named_fmus(folder), folder.name
            assert members - fmus == {SSD_NAME, *(p.name for p in folder.glob("*.ssv"))}, folder.name
            for member in fmus:
                assert archive.read(member) == (built / "fmus" / Path(member).name).read_bytes(), member


def test_every_archive_passes_master_validate(built, capsys):
    for archive in sorted((built / "ssp").glob("*.ssp")):
        assert main(["validate", str(archive)]) == 0, archive.name
        assert f"{archive.stem}: valid" in capsys.readouterr().out


def test_a_broken_fmu_script_fails_the_build_with_one_line_and_code_2(tmp_path):
    repo = repo_with(tmp_path, "tracker")
    script = repo / "fmus" / "tracker" / "fsr_tracker.py"
    script.write_text(script.read_text(encoding="utf-8") + "\ndef broken(:\n", encoding="utf-8")
    done = master_command("build", "--repo", str(repo), "--out", str(tmp_path / "out"), cwd=tmp_path)
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr
    assert done.stderr.startswith(f"master: building {script}: ")
    assert not (tmp_path / "out" / "fmus" / "tracker.fmu").exists()


def test_the_plant_fmu_carries_the_compiled_kernel_of_its_sources(built):
    with zipfile.ZipFile(built / "fmus" / "plant.fmu") as fmu:
        members = set(fmu.namelist())
        package = f"fsr_{fmu.read('resources/slavemodule.txt').decode().rsplit('_', 1)[1]}"  # fsr_cosim.fmi_binary
        assert {f"resources/{package}/native/libfsr_kernel.so", f"resources/{package}/native/kernel.c"} <= members
        header = fmu.read(f"resources/{package}/native/scalar_generated.h").decode()
    digest = master_command_output([sys.executable, "-c", "from fsr import native; print(native.source_digest())"])
    assert digest in header
    assert not list((REPO / "fmus" / "fsr" / "native").glob("*.so")), "the build writes into the source tree"


def test_without_a_c_compiler_the_build_warns_and_packs_no_kernel(tmp_path, monkeypatch):
    repo = repo_with(tmp_path, "plant")
    monkeypatch.setenv("CC", str(tmp_path / "no-compiler"))
    done = master_command("build", "--repo", str(repo), "--out", str(tmp_path / "out"), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    kernel, binary = done.stderr.splitlines()  # one line each, nothing else
    assert kernel.startswith("master build: warning: the plant's compiled kernel was not built (")
    assert "no-compiler" in kernel and "numpy" in kernel
    assert binary.startswith("master build: warning: the FMUs' FMI binary was not built (")
    assert "no-compiler" in binary and "pythonfmu's" in binary
    pythonfmu_binary = Path(pythonfmu.__file__).parent / "resources" / "binaries" / "linux64" / "libpythonfmu-export.so"
    with zipfile.ZipFile(tmp_path / "out" / "fmus" / "plant.fmu") as fmu:
        assert not [name for name in fmu.namelist() if name.endswith(".so") and "/native/" in name]
        assert "resources/fsr_fmi2.txt" not in fmu.namelist()
        assert fmu.read("binaries/linux64/Plant.so") == pythonfmu_binary.read_bytes()
    assert validate_fmu(str(tmp_path / "out" / "fmus" / "plant.fmu")) == []


def test_each_fmu_imports_the_shared_package_under_the_name_of_its_sources(built, tmp_path):
    """Two FMUs built from other sources never share a module in one process."""
    package = package_name(REPO / "fmus" / "fsr")
    assert package.startswith("fsr_") and len(package) == len("fsr_") + 12
    digests = set()
    for name in fmu_sources(REPO / "fmus"):
        with zipfile.ZipFile(built / "fmus" / f"{name}.fmu") as fmu:
            # fsr_cosim.fmi_binary renames the staged package and the script once more, with a
            # digest of all the FMU's sources: no two FMUs share a module
            module = fmu.read("resources/slavemodule.txt").decode()
            assert re.fullmatch(rf"fsr_{name}_[0-9a-f]{{12}}", module), module
            digest = module.rsplit("_", 1)[1]
            script = fmu.read(f"resources/{module}.py").decode()
            assert f"from fsr_{digest}." in script and not SHARED_IMPORT.search(script), name
            assert {n.split("/")[1] for n in fmu.namelist() if n.startswith("resources/fsr")} == \
                {f"fsr_{digest}", f"{module}.py", f"fsr_fmi2_host_{digest}.py", "fsr_fmi2.txt"}, name
            digests.add(digest)
    assert len(digests) == len(fmu_sources(REPO / "fmus"))
    changed = shutil.copytree(REPO / "fmus" / "fsr", tmp_path / "fsr", ignore=shutil.ignore_patterns("__pycache__"))
    (changed / "filters.py").write_text((changed / "filters.py").read_text() + "\n# another build\n")
    assert package_name(changed) != package


def test_the_same_sources_give_the_same_guid_and_others_another(built, tmp_path):
    """The GUID is a function of the sources' digest: a build of the same sources anywhere
    gives the same one, a build of changed sources another (version and digest stated)."""
    def identity(fmu: Path) -> tuple[str, str]:
        with zipfile.ZipFile(fmu) as archive:
            root = etree.fromstring(archive.read("modelDescription.xml"))
        build = root.find("VendorAnnotations/Tool[@name='fsr-cosim']/Build")
        assert root.get("version") == build.get("version") == master.__version__
        return root.get("guid"), build.get("digest")
    repo = repo_with(tmp_path / "same", "target")
    done = master_command("build", "--repo", str(repo), "--out", str(tmp_path / "same" / "out"), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert identity(tmp_path / "same" / "out" / "fmus" / "target.fmu") == identity(built / "fmus" / "target.fmu")
    other = repo_with(tmp_path / "other", "target")
    (other / "fmus" / "fsr" / "filters.py").write_text((other / "fmus" / "fsr" / "filters.py").read_text() + "\n# changed\n")
    done = master_command("build", "--repo", str(other), "--out", str(tmp_path / "other" / "out"), cwd=tmp_path)
    guid, digest = identity(tmp_path / "other" / "out" / "fmus" / "target.fmu")
    assert guid != identity(built / "fmus" / "target.fmu")[0] and digest == package_name(other / "fmus" / "fsr")[4:]


@pytest.mark.slow  # a whole second build of every FMU and scenario
def test_master_build_from_any_folder_takes_the_installed_sources(tmp_path):
    done = master_command("build", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert {p.name for p in (tmp_path / "build" / "fmus").glob("*.fmu")} == {f"{n}.fmu" for n in fmu_sources(REPO / "fmus")}
    assert (tmp_path / "build" / "ssp" / "docking_case2.ssp").is_file()
