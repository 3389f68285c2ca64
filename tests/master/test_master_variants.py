"""Scenarios as other SSP tools write them: variants (further .ssd files in the root), files the
chosen SSD does not reference (allowed, noted, not extracted), and the algorithm an SSD with
OSP's step annotation alone asks for (jacobi, as libcosim's fixed-step algorithm)."""
from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from master.api import RunOptions, prepare
from master.errors import SspError
from master.plan import algorithm_choice, read_scenario
from master.ssp import read_system_leniently

REPO = Path(__file__).resolve().parents[2]
VARIANT = "SystemStructure2.ssd"
README = "docs/readme.txt"
OLD_SSD = "docs/old.ssd"  # an .ssd file, but not in the root: no variant


def master_command(*arguments: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "master", *arguments], cwd=cwd, capture_output=True,
                          text=True, timeout=120)


def _twin(kit, fmu_dir, folder: Path) -> Path:
    """SystemStructure.ssd: clock -> gain (k = 2 inline), 10 steps; SystemStructure2.ssd:
    clock -> gain (k = 5 from gain5.ssv) -> integrator, 5 steps; plus a readme and an .ssd
    file in docs/."""
    (kit.Scenario().add("clock", "MtClock").add("gain", "MtGain", k=2.0).connect("clock.t", "gain.u")
     .write(folder, fmu_dir, files={README: "about the scenario", OLD_SSD: "<not even xml"}))
    variant = (kit.Scenario(stop=0.5).add("clock", "MtClock").add("gain", "MtGain").add("integrator", "MtIntegrator")
               .connect("clock.t", "gain.u").connect("gain.y", "integrator.u"))
    variant.ssv["gain"] = ("gain5.ssv", {"k": 5.0})
    return variant.write(folder, fmu_dir, ssd_name=VARIANT)


@pytest.fixture
def twin(kit, fmu_dir, tmp_path) -> Path:
    return _twin(kit, fmu_dir, tmp_path / "twin")


@pytest.fixture(params=["folder", "archive"])
def scenario(request, twin, kit, tmp_path) -> Path:
    """The twin scenario as a folder and as an .ssp archive."""
    return twin if request.param == "folder" else kit.zip_folder(twin, tmp_path / "twin.ssp")


def _files(folder: Path) -> set[str]:
    return {p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file()}


def _ssd_line(ssd: str, text: str) -> int:
    """The line number (1-based) of the first line of `ssd` that holds `text`."""
    return next(number for number, line in enumerate(ssd.splitlines(), start=1) if text in line)


# ------------------------------------------------------------------------------ variants
@pytest.mark.parametrize("variant", [None, "SystemStructure2", VARIANT])
def test_the_chosen_variant_runs_with_its_own_components_and_parameters(variant, scenario, kit, tmp_path):
    out = tmp_path / "out"
    outcome = kit.simulate(scenario, out, RunOptions(variant=variant))
    assert outcome.status == "completed"
    header, rows = kit.read_results(out / "results.csv")
    summary = kit.read_summary(out)
    gain, clock = kit.column(header, rows, "gain.y"), kit.column(header, rows, "clock.t")
    if variant is None:
        assert "integrator.x" not in header and len(rows) == 11
        assert summary["variant"] == "SystemStructure.ssd" and summary["parameters"] == {"gain.k": 2.0}
        k = 2.0
    else:
        assert "integrator.x" in header and len(rows) == 6
        assert summary["variant"] == VARIANT and summary["parameters"] == {"gain.k": 5.0}
        k = 5.0
    assert max(gain) > 0 and set(gain) <= {k * t for t in clock}  # the variant's gain, whatever the order


def test_an_archive_extracts_only_what_the_chosen_ssd_references(twin, kit, tmp_path):
    archive = kit.zip_folder(twin, tmp_path / "twin.ssp")
    description = read_scenario(archive, tmp_path / "w1")
    assert _files(tmp_path / "w1" / "ssp") == {"SystemStructure.ssd", "resources/MtClock.fmu", "resources/MtGain.fmu"}
    assert description.variant == "SystemStructure.ssd" and description.variants == ("SystemStructure.ssd", VARIANT)
    assert [str(note) for note in description.notes] == [
        f"{note}: not referenced by SystemStructure.ssd (not extracted)"
        for note in (OLD_SSD, README, "gain5.ssv", "resources/MtIntegrator.fmu")]
    description = read_scenario(archive, tmp_path / "w2", "SystemStructure2")
    assert _files(tmp_path / "w2" / "ssp") == {VARIANT, "gain5.ssv", "resources/MtClock.fmu", "resources/MtGain.fmu",
                                               "resources/MtIntegrator.fmu"}
    assert description.variant == VARIANT and [c.name for c in description.components] == ["clock", "gain", "integrator"]
    assert [note.location for note in description.notes] == [OLD_SSD, README]
    prepare(archive, tmp_path / "w3", RunOptions())  # the run's own reading extracts no more
    assert _files(tmp_path / "w3" / "ssp") == _files(tmp_path / "w1" / "ssp")


def _symlink_entry():
    info = zipfile.ZipInfo("docs/link.txt")
    info.external_attr = 0o120777 << 16
    return info, "/etc/passwd"


def _bzip2_entry():
    info = zipfile.ZipInfo("docs/notes.txt")
    info.compress_type = zipfile.ZIP_BZIP2
    return info, "x"


@pytest.mark.filterwarnings("ignore:Duplicate name")
@pytest.mark.parametrize("entry, message", [
    (("../escaped.txt", "x"), "twin.ssp!../escaped.txt: path escapes the archive folder"),
    (("/tmp/absolute.txt", "x"), "twin.ssp!/tmp/absolute.txt: absolute path"),
    (_symlink_entry(), "twin.ssp!docs/link.txt: symbolic link"),
    (_bzip2_entry(), "twin.ssp!docs/notes.txt: compression method 12 is not supported"),
    (("docs/bomb.bin", b"\0" * (20 << 20)), "twin.ssp!docs/bomb.bin: inflates"),
    ((README, "again"), f"twin.ssp!{README}: entry appears twice, with different contents"),
], ids=["dot-dot", "absolute", "symlink", "bzip2", "zip bomb", "duplicate"])
def test_an_unsafe_unreferenced_entry_refuses_the_whole_archive(entry, message, twin, kit, tmp_path):
    archive = kit.zip_folder(twin, tmp_path / "twin.ssp")
    with zipfile.ZipFile(archive, "a", compression=zipfile.ZIP_DEFLATED) as zipped:
        zipped.writestr(*entry)
    for variant in (None, VARIANT):
        with pytest.raises(SspError) as raised:
            read_scenario(archive, tmp_path / "work", variant)
        assert message in str(raised.value)
        assert not (tmp_path / "work").exists()  # refused before anything is written


def test_a_symbolic_link_in_a_folder_is_refused_even_unreferenced(twin, tmp_path):
    (twin / "docs" / "link.txt").symlink_to(twin / "docs" / "readme.txt")
    with pytest.raises(SspError, match=r"docs/link\.txt: symbolic links are not allowed in a scenario"):
        read_scenario(twin, tmp_path / "w", VARIANT)


@pytest.mark.parametrize("variant, message", [
    ("nope", "--variant nope: scenario {scenario} has no variant nope.ssd (its variants: SystemStructure.ssd, "
             "SystemStructure2.ssd)"),
    ("old", "--variant old: scenario {scenario} has no variant old.ssd"),  # docs/old.ssd is not in the root
    ("docs/old.ssd", "--variant docs/old.ssd: must be the file name of an .ssd file in the scenario's root (no path)"),
    ("../x", "--variant ../x: must be the file name of an .ssd file in the scenario's root (no path)"),
    ("..", "--variant ..: must be the file name"),
    ("C:SystemStructure2.ssd", "--variant C:SystemStructure2.ssd: must be the file name"),
])
def test_a_bad_variant_is_refused_naming_the_scenario_and_its_variants(variant, message, scenario):
    with pytest.raises(SspError) as raised:
        read_scenario(scenario, scenario.parent / "work", variant)
    assert len(raised.value.problems) == 1 and str(raised.value).startswith("1 problem: " + message.format(
        scenario=scenario))
    assert not (scenario.parent / "work" / "ssp").exists()


@pytest.mark.parametrize("command", ["run", "validate", "info", "container"])
def test_a_missing_variant_is_one_line_exit_2_for_every_command(command, twin, tmp_path):
    extra = ["--out", "out"] if command in ("run", "container") else []
    done = master_command(command, str(twin), "--variant", "nope", *extra, cwd=tmp_path)
    assert done.returncode == 2
    assert done.stderr == (f"master: 1 problem: --variant nope: scenario {twin} has no variant nope.ssd "
                           "(its variants: SystemStructure.ssd, SystemStructure2.ssd)\n")
    assert not (tmp_path / "out").exists()


def test_a_root_without_systemstructure_ssd_lists_its_ssd_files(kit, fmu_dir, tmp_path):
    folder = tmp_path / "other"
    kit.Scenario().add("clock", "MtClock").write(folder, fmu_dir, ssd_name="Other.ssd")
    kit.Scenario().add("gain", "MtGain").write(folder, fmu_dir, ssd_name="Third.ssd")
    done = master_command("validate", str(folder), cwd=tmp_path)
    assert done.returncode == 2
    assert done.stderr == (f"master: 1 problem: {folder}: no SystemStructure.ssd in the scenario's root, but other "
                           ".ssd files: Other.ssd, Third.ssd (choose one with --variant)\n")
    done = master_command("validate", str(folder), "--variant", "Third", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "other: valid; 1 components, 0 connections" in done.stdout and "variant: Third.ssd\n" in done.stdout
    assert "note: resources/MtClock.fmu: not referenced by Third.ssd (not read)" in done.stdout


def test_problem_locations_name_the_ssd_file_read(kit, fmu_dir, twin, tmp_path):
    broken = (kit.Scenario().add("clock", "MtClock").add("gain", "MtGain", k="NaN")
              .connect("nobody.y", "gain.u").connect("clock.t", "gain.u"))
    broken.write(twin, fmu_dir, ssd_name="Broken.ssd")
    ssd = broken.ssd()
    done = master_command("validate", str(twin), "--variant", "Broken", cwd=tmp_path)
    assert done.returncode == 2
    connection = _ssd_line(ssd, 'startElement="nobody"')
    component = _ssd_line(ssd, 'name="gain"')
    for text in (f"Broken.ssd:{connection}: startElement 'nobody': unknown component",
                 f"Broken.ssd:{component}: parameter k: 'NaN' is not a finite number",
                 f"Broken.ssd:{_ssd_line(ssd, 'endConnector')}: input gain.u is driven by 2 connections"):
        assert text in done.stdout and text in done.stderr
    assert "SystemStructure" not in done.stdout + done.stderr
    description = read_scenario(twin, tmp_path / "w", VARIANT)
    located = [c.location for c in description.components] + [c.location for c in description.connections] + \
              [c.location for component in description.components for c in component.connectors] + \
              [description.step.location]
    assert all(location.startswith(f"{VARIANT}:") for location in located), located
    assert [p.location for p in description.parameters] == ["gain5.ssv:2"]


# ------------------------------------------------------------------------------ the texts
def test_info_lists_the_variants_marking_the_one_shown(twin, tmp_path):
    done = master_command("info", str(twin), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("system twin (SystemStructure.ssd)\nvariants:\n  SystemStructure.ssd (shown)\n"
                                  "  SystemStructure2.ssd\ncomponents:\n")
    assert "integrator" not in done.stdout and "gain.k = 2.0" in done.stdout
    done = master_command("info", str(twin), "--variant", "SystemStructure2", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("system twin (SystemStructure2.ssd)\nvariants:\n  SystemStructure.ssd\n"
                                  "  SystemStructure2.ssd (shown)\ncomponents:\n")
    assert "integrator: resources/MtIntegrator.fmu" in done.stdout and "gain.k = 5.0 (gain5.ssv:" in done.stdout
    assert done.stdout.endswith("experiment: start 0.0 s, stop 0.5 s, step 0.1 s, algorithm gauss-seidel\n"
                                "algorithm: gauss-seidel (default)\n"
                                "other files:\n"
                                f"  {OLD_SSD}: not referenced by SystemStructure2.ssd (not read)\n"
                                f"  {README}: not referenced by SystemStructure2.ssd (not read)\n")


def test_validate_notes_other_files_and_says_which_variant(twin, kit, tmp_path):
    archive = kit.zip_folder(twin, tmp_path / "twin.ssp")
    done = master_command("validate", str(archive), "--variant", VARIANT, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == [
        f"note: {OLD_SSD}: not referenced by SystemStructure2.ssd (not extracted)",
        f"note: {README}: not referenced by SystemStructure2.ssd (not extracted)",
        "twin: valid; 3 components, 2 connections, 5 steps of 0.1 s with gauss-seidel "
        "in the order gain -> clock -> integrator",
        "variant: SystemStructure2.ssd",
        "algorithm: gauss-seidel (default)"]
    done = master_command("validate", str(archive), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[:4] == [
        f"note: {name}: not referenced by SystemStructure.ssd (not extracted)"
        for name in (OLD_SSD, README, "gain5.ssv", "resources/MtIntegrator.fmu")]
    assert done.stdout.splitlines()[4:] == [
        "twin: valid; 2 components, 1 connections, 10 steps of 0.1 s with gauss-seidel in the order gain -> clock",
        "variant: SystemStructure.ssd", "algorithm: gauss-seidel (default)"]


def test_a_variants_run_goes_to_its_own_folder_by_default(twin, kit, tmp_path):
    archive = kit.zip_folder(twin, tmp_path / "twin.ssp")
    done = master_command("run", str(archive), "--variant", "SystemStructure2", "--quiet", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    out = tmp_path / "results" / "twin-SystemStructure2"
    assert done.stdout.startswith("twin-SystemStructure2: completed") and done.stdout.endswith(f"-> {out.relative_to(tmp_path)}\n")
    summary = kit.read_summary(out)
    assert summary["scenario"] == "twin" and summary["variant"] == VARIANT
    assert summary["algorithm"] == "gauss-seidel" and summary["algorithm_reason"] == "default"
    assert list((tmp_path / "results").iterdir()) == [out]
    done = master_command("run", str(archive), "--quiet", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert kit.read_summary(tmp_path / "results" / "twin")["variant"] == "SystemStructure.ssd"


def test_a_container_of_a_variant_has_its_fmus(twin, tmp_path):
    done = master_command("container", str(twin), "--variant", VARIANT, "--out", "c", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    document = json.loads((tmp_path / "c" / "twin-SystemStructure2.json").read_text())
    assert document["name"] == "twin-SystemStructure2.fmu"  # not the default variant's container
    assert document["fmu"] == ["MtClock.fmu", "MtGain.fmu", "MtIntegrator.fmu"]
    assert ["MtGain.fmu", "k", "5.0"] in document["start"]


# ------------------------------------------------------------------------------ the algorithm
def _osp_chain(chain, **changes):
    for name, value in {"annotation": "osp", **changes}.items():
        setattr(chain, name, value)
    return chain


def test_an_osp_only_ssd_runs_jacobi_as_libcosim_does(chain, kit, fmu_dir, tmp_path):
    """clock -> gain -> integrator: in Jacobi the integrator sees gain.y one step late, in
    Gauss-Seidel in the same step, so the two differ; the OSP-only default equals jacobi."""
    folder = _osp_chain(chain).write(tmp_path / "osp", fmu_dir)
    line = _ssd_line(chain.ssd(), "osp:FixedStepAlgorithm")
    runs = {}
    for name, algorithm in (("default", None), ("jacobi", "jacobi"), ("gauss-seidel", "gauss-seidel")):
        kit.simulate(folder, tmp_path / name, RunOptions(algorithm=algorithm))
        header, rows = kit.read_results(tmp_path / name / "results.csv")
        runs[name] = {column: kit.column(header, rows, column) for column in header}  # in the stepping order
    assert runs["default"] == runs["jacobi"]
    assert runs["default"].keys() == runs["gauss-seidel"].keys()
    assert runs["default"]["integrator.x"] != runs["gauss-seidel"]["integrator.x"]
    summary = kit.read_summary(tmp_path / "default")
    assert summary["algorithm"] == "jacobi"
    assert summary["algorithm_reason"] == (f"SystemStructure.ssd:{line} osp:FixedStepAlgorithm: OSP's fixed-step "
                                           "algorithm is Jacobi-style")
    assert kit.read_summary(tmp_path / "jacobi")["algorithm_reason"] == "--algorithm"


PRECEDENCE = [  # annotation, its algorithm attribute, --algorithm -> algorithm, reason
    ("osp", None, None, "jacobi", "{line} osp:FixedStepAlgorithm: OSP's fixed-step algorithm is Jacobi-style"),
    ("osp", None, "gauss-seidel", "gauss-seidel", "--algorithm"),
    ("master", "jacobi", None, "jacobi", '{line} master:FixedStep algorithm="jacobi"'),
    ("master", "jacobi", "gauss-seidel", "gauss-seidel", "--algorithm"),
    ("master", None, None, "gauss-seidel", "default"),
    ("master", None, "jacobi", "jacobi", "--algorithm"),
    ("both", None, None, "gauss-seidel", "default"),  # the master's annotation is there: no OSP default
    ("both", "jacobi", None, "jacobi", '{line} master:FixedStep algorithm="jacobi"'),
    ("both", "gauss-seidel", None, "gauss-seidel", '{line} master:FixedStep algorithm="gauss-seidel"'),
    ("none", None, None, "gauss-seidel", "default"),
]


@pytest.mark.parametrize("annotation, attribute, option, algorithm, reason", PRECEDENCE)
def test_which_algorithm_a_run_uses(annotation, attribute, option, algorithm, reason, chain, fmu_dir, tmp_path):
    chain.annotation, chain.algorithm = annotation, attribute
    folder = chain.write(tmp_path / "s", fmu_dir)
    line = f"SystemStructure.ssd:{_ssd_line(chain.ssd(), '<ssd:DefaultExperiment')}"
    plan = prepare(folder, tmp_path / "w", RunOptions(algorithm=option, step_size=0.1 if annotation == "none" else None))
    assert (plan.experiment.algorithm, plan.experiment.algorithm_reason) == (algorithm, reason.format(line=line))
    assert algorithm_choice(plan.description, option) == (algorithm, reason.format(line=line))


def test_the_osp_default_holds_with_a_step_option(chain, fmu_dir, tmp_path):
    """The SSD was written for OSP's tool: --step changes the step, not the algorithm."""
    folder = _osp_chain(chain).write(tmp_path / "osp", fmu_dir)
    plan = prepare(folder, tmp_path / "w", RunOptions(step_size=0.05))
    assert plan.experiment.algorithm == "jacobi" and plan.experiment.steps == 20
    assert plan.experiment.algorithm_reason.endswith("osp:FixedStepAlgorithm: OSP's fixed-step algorithm is Jacobi-style")


def test_the_osp_default_in_validate_and_info(chain, fmu_dir, tmp_path):
    folder = _osp_chain(chain).write(tmp_path / "osp", fmu_dir)
    reason = f"SystemStructure.ssd:{_ssd_line(chain.ssd(), 'osp:')} osp:FixedStepAlgorithm: OSP's fixed-step " \
             "algorithm is Jacobi-style"
    done = master_command("validate", str(folder), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == [
        "osp: valid; 3 components, 2 connections, 10 steps of 0.1 s with jacobi in the order "
        "clock -> gain -> integrator", "variant: SystemStructure.ssd", f"algorithm: jacobi ({reason})"]
    done = master_command("info", str(folder), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert f"algorithm jacobi\nalgorithm: jacobi ({reason})\n" in done.stdout
    done = master_command("validate", str(folder), "--algorithm", "gauss-seidel", cwd=tmp_path)
    assert done.stdout.splitlines()[-1] == "algorithm: gauss-seidel (--algorithm)"


@pytest.mark.parametrize("name", sorted(p.parent.name for p in (REPO / "ssp").glob("*/SystemStructure.ssd")))
def test_the_projects_scenarios_keep_their_own_algorithm(name):
    """ssp/ carries both annotations, the master's naming gauss-seidel: no OSP default there."""
    description, _problems = read_system_leniently(REPO / "ssp" / name, name)  # the FMUs are not built here
    algorithm, reason = algorithm_choice(description)
    assert algorithm == "gauss-seidel" and reason.endswith('master:FixedStep algorithm="gauss-seidel"'), reason
