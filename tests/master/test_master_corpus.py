"""Scenarios written the way other tools' suites write them (tests/master/corpus), run by the
master as they are: OSP's step annotation alone (so Jacobi, as libcosim), a variant .ssd next
to SystemStructure.ssd and files the SSD does not reference, inline and .ssv parameters,
linear transformations, C FMUs with and without declared dependencies, and FMI 1.0, 2.0 and
3.0 FMUs in one system.

Each run is checked against the equations its FMUs implement (tests/master/foreign), row by
row, and, where libcosim can run it (FMI 1.0 and 2.0), against libcosim at every step. The runs
go through the command line in a subprocess, as a user runs them."""
from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.master.foreign.builders import session_fmu_dir

CORPUS = Path(__file__).with_name("corpus")
FOREIGN_FMUS = {"osp_loop": ("C2GainNoDeps", "C2Gain"),
                "osp_chain": ("C2Ramp", "Fmi1Integrator", "C2Gain", "C2Integrator"),
                "mixed_fmi": ("C2Ramp", "Py3Gain", "Fmi1Integrator", "C2Gain", "Py3Integrator"),
                "stairs": ("Fmi1Stair", "C2Stair", "F3Stair", "C2StairLatin1", "C2StairUtf16")}


@pytest.fixture(scope="module")
def foreign_fmus(tmp_path_factory) -> dict[str, Path]:
    """{name: path} of the foreign test FMUs (built once per session)."""
    return {path.stem: path for path in session_fmu_dir(tmp_path_factory).glob("*.fmu")}


def corpus_scenario(name: str, fmus: dict[str, Path], folder: Path, archive: bool = False) -> Path:
    """The corpus scenario `name` with its FMUs in resources/, as a folder or an .ssp archive."""
    root = folder / name
    shutil.copytree(CORPUS / name, root)
    (root / "resources").mkdir()
    for fmu in FOREIGN_FMUS[name]:
        shutil.copy(fmus[fmu], root / "resources" / f"{fmu}.fmu")
    if not archive:
        return root
    return Path(shutil.make_archive(str(folder / name), "zip", root)).rename(folder / f"{name}.ssp")


def master(*arguments) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "master", *map(str, arguments)], capture_output=True,
                          text=True, timeout=300)


def run_master(scenario: Path, out: Path, *options) -> dict[str, list[float]]:
    """Columns of a completed `master run` (its summary under the key "summary")."""
    done = master("run", scenario, "--out", out, "--quiet", *options)
    assert done.returncode == 0, done.stderr
    with open(out / "results.csv", newline="") as file:
        header, *rows = list(csv.reader(file))
    columns = {name: [float(row[i]) for row in rows] for i, name in enumerate(header)}
    return columns | {"summary": json.loads((out / "summary.json").read_text())}


# ---------------------------------------------------------------------------- OSP loop
def test_osp_annotation_alone_runs_jacobi_as_libcosim_would(foreign_fmus, tmp_path):
    """The issue's archive: two FMUs that declare no dependencies feed each other, the step
    in OSP's annotation only, a variant and a README in the archive. It runs, with Jacobi:
    every output of step n+1 is its FMU's equation of the other's output at step n."""
    scenario = corpus_scenario("osp_loop", foreign_fmus, tmp_path, archive=True)
    r = run_master(scenario, tmp_path / "out")
    assert r["summary"]["algorithm"] == "jacobi"
    assert "osp:FixedStepAlgorithm" in r["summary"]["algorithm_reason"]
    a, b = r["a.y"], r["b.y"]
    assert len(a) == 10_001 and r["time"][-1] == 1.0
    for n in range(len(a) - 1):
        assert a[n + 1] == 0.5 * b[n] + 1 and b[n + 1] == -0.8 * a[n], n
        assert r["a.u"][n + 1] == b[n] and r["b.u"][n + 1] == a[n], n
    assert a[-1] == pytest.approx(1 / 1.4, rel=1e-12)  # the loop's fixed point, a = 0.5 (-0.8 a) + 1


def test_a_variant_runs_its_own_system(foreign_fmus, tmp_path):
    """SystemStructure2.ssd: other FMUs (declared dependencies), another .ssv, a linear
    transformation on b.y -> a.u."""
    scenario = corpus_scenario("osp_loop", foreign_fmus, tmp_path, archive=True)
    r = run_master(scenario, tmp_path / "out", "--variant", "SystemStructure2")
    a, b = r["a.y"], r["b.y"]
    for n in range(len(a) - 1):
        assert r["a.u"][n + 1] == 2 * b[n] - 1, n
        assert a[n + 1] == 0.5 * (2 * b[n] - 1) + 1 and b[n + 1] == -0.3 * a[n] + 0.25, n
    assert r["summary"]["variant"] == "SystemStructure2.ssd"


def test_gauss_seidel_on_the_loop_names_the_fmus_without_dependencies(foreign_fmus, tmp_path):
    scenario = corpus_scenario("osp_loop", foreign_fmus, tmp_path)
    done = master("validate", scenario, "--algorithm", "gauss-seidel")
    assert done.returncode == 2
    assert ("connections: algebraic loop (every FMU on it has feedthrough): a -> b -> a; a, b declare no "
            "output dependencies, which FMI reads as depending on every input; use --algorithm jacobi or "
            "break the loop") in done.stdout
    declared = master("validate", scenario, "--algorithm", "gauss-seidel", "--variant", "SystemStructure2")
    assert declared.returncode == 2
    assert "algebraic loop (every FMU on it has feedthrough): a -> b -> a; use --algorithm jacobi" in declared.stdout


# ---------------------------------------------------------------------------- FMI 1.0 and 2.0 chain
def test_fmi1_and_fmi2_chain_follows_its_equations_with_jacobi(foreign_fmus, tmp_path):
    r = run_master(corpus_scenario("osp_chain", foreign_fmus, tmp_path), tmp_path / "out")
    assert r["summary"]["algorithm"] == "jacobi"
    h = 1e-3
    time = r["time"]
    assert len(time) == 501
    for n in range(len(time) - 1):
        assert r["ramp.y"][n] == pytest.approx(1 + 2 * time[n], rel=1e-14), n
        assert r["integ1.u"][n + 1] == 0.5 * r["ramp.y"][n] + 1, n
        assert r["integ1.x"][n + 1] == pytest.approx(r["integ1.x"][n] + 2 * r["integ1.u"][n + 1] * h, rel=1e-14)
        assert r["gain.y"][n + 1] == -1.5 * r["integ1.x"][n] + 0.2, n
        assert r["integ2.x"][n + 1] == pytest.approx(r["integ2.x"][n] + r["gain.y"][n] * h, rel=1e-14)
    assert r["integ2.x"][0] == 3.0


# ---------------------------------------------------------------------------- FMI 1.0, 2.0, 3.0
def test_fmi1_fmi2_and_fmi3_in_one_system_with_gauss_seidel(foreign_fmus, tmp_path):
    """Gauss-Seidel passes each sampled output on in the same step; the ramp (no inputs) is
    read at its own time, before it steps."""
    scenario = corpus_scenario("mixed_fmi", foreign_fmus, tmp_path)
    r = run_master(scenario, tmp_path / "out")
    h, time = 0.01, r["time"]
    assert len(time) == 101 and r["summary"]["algorithm"] == "gauss-seidel"
    for n in range(len(time) - 1):
        assert r["gain3.u"][n + 1] == r["ramp.y"][n] == pytest.approx(1 + 2 * time[n], rel=1e-14), n
        assert r["gain3.y"][n + 1] == 3 * r["gain3.u"][n + 1] + 0.5 + 1, n  # k u + b + n (Int32 from the .ssv)
        assert r["integ1.u"][n + 1] == 0.5 * r["gain3.y"][n + 1] + 1, n
        assert r["integ1.x"][n + 1] == pytest.approx(r["integ1.x"][n] + 2 * r["integ1.u"][n + 1] * h, rel=1e-14)
        assert r["c2.y"][n + 1] == -r["integ1.x"][n + 1], n
        assert r["integ3.x"][n + 1] == pytest.approx(r["integ3.x"][n] + 0.5 * r["c2.y"][n + 1] * h, rel=1e-14)
    assert r["integ3.x"][0] == 1.0


def test_fmi3_parameters_of_other_types_are_set_with_their_own_setters(foreign_fmus, tmp_path):
    scenario = corpus_scenario("mixed_fmi", foreign_fmus, tmp_path)
    r = run_master(scenario, tmp_path / "out", "--set", "gain3.negate=true", "--set", "gain3.n=-7", "--stop", "0.05")
    for n in range(len(r["time"]) - 1):
        assert r["gain3.y"][n + 1] == -(3 * r["gain3.u"][n + 1] + 0.5 - 7), n
    too_big = master("validate", scenario, "--set", "gain3.n=3000000000")
    assert too_big.returncode == 2
    assert "--set gain3.n: '3000000000' is outside the range [-2147483648, 2147483647]" in too_big.stdout


def test_mixed_versions_with_jacobi(foreign_fmus, tmp_path):
    r = run_master(corpus_scenario("mixed_fmi", foreign_fmus, tmp_path), tmp_path / "out",
                   "--algorithm", "jacobi", "--stop", "0.2")
    for n in range(len(r["time"]) - 1):
        assert r["gain3.y"][n + 1] == 3 * r["ramp.y"][n] + 1.5, n
        assert r["integ1.u"][n + 1] == 0.5 * r["gain3.y"][n] + 1, n
        assert r["c2.y"][n + 1] == -r["integ1.x"][n], n
        assert r["integ3.u"][n + 1] == r["c2.y"][n], n


# ---------------------------------------------------------------------------- libcosim
@pytest.mark.slow
@pytest.mark.parametrize("name, ssd, steps, shift, options", [
    ("osp_loop", "SystemStructure.ssd", 10_000, 0, ()),
    # libcosim makes a linear transformation a function of its own, and initializes with one
    # Jacobi pass per simulator and function: one more pass than ours around this loop
    ("osp_loop", "SystemStructure2.ssd", 10_000, 1, ()),
    # libcosim 0.0.6 does not set FMI 1.0 parameters (integ1.k = 2 from the SSD): k stays 1
    ("osp_chain", "SystemStructure.ssd", 500, 0, ("--set", "integ1.k=1"))])
def test_the_master_equals_libcosim(foreign_fmus, tmp_path, name, ssd, steps, shift, options):
    """libcosim reads the same files (an .ssd given by path picks the variant) with its own
    fixed-step algorithm; every value of every step it records is the master's to 1e-12, `shift`
    rows later where its initialization took more passes around a loop."""
    pytest.importorskip("libcosimpy")
    from tests.master.test_master_libcosim import run_libcosim
    scenario = corpus_scenario(name, foreign_fmus, tmp_path)
    ours = run_master(scenario, tmp_path / "out", "--variant", ssd, *options)
    names = [column for column in ours if "." in column]
    theirs = run_libcosim(scenario / ssd, steps, names)
    # libcosim keeps `steps` samples of the steps + 1 it took (its buffer's size)
    assert theirs["completed"] and len(theirs["times_ns"]) == steps
    row_at = {round(t * 1e9): row for row, t in enumerate(ours["time"])}
    for sample, time_ns in enumerate(theirs["times_ns"][:steps - shift]):
        row = row_at[time_ns] + shift
        for column in names:
            assert ours[column][row] == pytest.approx(theirs[column][sample], rel=1e-12, abs=1e-15), (column, time_ns)


# ---------------------------------------------------------------------------- refused, and why
REFUSED_SSD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription version="1.0" name="refused"
    xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon">
  <ssd:System name="refused">
    <ssd:Elements>
      <ssd:Component name="arr" source="resources/F3Array.fmu">
        <ssd:Connectors>
          <ssd:Connector name="u" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="v" kind="output"><ssc:Real/></ssd:Connector>
        </ssd:Connectors>
      </ssd:Component>
      <ssd:Component name="clk" source="resources/F3Clock.fmu">
        <ssd:Connectors>
          <ssd:Connector name="u" kind="input"><ssc:Real/></ssd:Connector>
        </ssd:Connectors>
      </ssd:Component>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="arr" startConnector="v" endElement="clk" endConnector="u"/>
    </ssd:Connections>
  </ssd:System>
  <ssd:DefaultExperiment startTime="0" stopTime="1"/>
</ssd:SystemStructureDescription>
"""


def test_fmi3_arrays_and_clocks_are_refused_with_where(foreign_fmus, tmp_path):
    root = tmp_path / "refused"
    (root / "resources").mkdir(parents=True)
    (root / "SystemStructure.ssd").write_text(REFUSED_SSD)
    for fmu in ("F3Array", "F3Clock"):
        shutil.copy(foreign_fmus[fmu], root / "resources")
    done = master("validate", root, "--step", "0.1")
    assert done.returncode == 2 and "Traceback" not in done.stderr
    problems = done.stdout.splitlines()
    assert any(line.startswith("SystemStructure.ssd:10: arr.v is an array (Float64[3]): FMI 3.0 arrays are "
                               "not supported, only scalars") for line in problems), problems
    assert any(line.startswith("resources/F3Clock.fmu!modelDescription.xml:") and line.endswith(
        ": FMI 3.0 clocks are not supported (they need event mode): tick") for line in problems), problems


def test_a_container_takes_no_fmi1_fmu(foreign_fmus, tmp_path):
    done = master("container", corpus_scenario("osp_chain", foreign_fmus, tmp_path), "--out", tmp_path / "c")
    assert done.returncode == 2
    assert done.stderr.strip().endswith("integ1: an FMI 1.0 FMU (a container embeds FMI 2.0 and 3.0 FMUs)")


@pytest.mark.parametrize("fmu, version, identity", [("Fmi1Integrator", "1.0", "GUID"),
                                                     ("C2Gain", "2.0", "GUID"),
                                                     ("Py3Gain", "3.0", "instantiation token")])
def test_info_tells_each_fmi_version(foreign_fmus, fmu, version, identity):
    done = master("info", foreign_fmus[fmu])
    assert done.returncode == 0, done.stderr
    assert f"FMI: {version}" in done.stdout.splitlines() and f"\n{identity}: " in "\n" + done.stdout


def _with_guid(fmu: Path, out: Path, guid: str) -> None:
    """A copy of `fmu` whose model description names another GUID than its library."""
    import re
    import zipfile
    with zipfile.ZipFile(fmu) as source, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as target:
        for entry in source.infolist():
            data = source.read(entry)
            if entry.filename == "modelDescription.xml":
                data = re.sub(rb'guid="[^"]*"', f'guid="{guid}"'.encode(), data, count=1)
            target.writestr(entry, data)


@pytest.mark.parametrize("component, fmu, call", [("integ1", "Fmi1Integrator", "fmi1InstantiateSlave"),
                                                  ("gain", "C2Gain", "fmi2Instantiate")])
def test_an_fmu_that_refuses_to_instantiate_stops_the_run_with_its_message(foreign_fmus, tmp_path, component,
                                                                           fmu, call):
    scenario = corpus_scenario("osp_chain", foreign_fmus, tmp_path)
    _with_guid(foreign_fmus[fmu], scenario / "resources" / f"{fmu}.fmu", "{not-its-guid}")
    done = master("run", scenario, "--out", tmp_path / "out", "--quiet")
    assert done.returncode == 3
    line = done.stderr.strip()
    assert line.startswith(f"master: {component}: {call} returned Error at t=0.0 s: ") and "\n" not in line
    assert "not-its-guid" in line  # the FMU's own log message, quoted
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["status"] == "stopped by FMU"


@pytest.mark.parametrize("fmu", ["Fmi1Integrator", "C2Integrator", "Py3Integrator"])
def test_a_failing_step_is_an_fmi_error_in_every_version(foreign_fmus, tmp_path, fmu):
    """A step from a time that is not the FMU's own: the C FMUs return an error status, which
    FMI 1.0 through FMPy would read as a string pointer (and crash on) without master.fmi's
    fix. pythonfmu3's FMU checks the time in its own Python code (tests/master/foreign)."""
    from fmpy.fmi1 import FMICallException
    from master.fmi import open_binary, shared_fmu_log
    from master.fmus import load_fmu
    interface = load_fmu(foreign_fmus[fmu], fmu, tmp_path / "unpacked")
    binary = open_binary(interface, "wrong_time")
    binary.instantiate(shared_fmu_log())
    binary.setup(0.0, 1.0)
    binary.enter_initialization()
    binary.exit_initialization()
    assert binary.do_step(0.0, 0.1) is None  # a step that does not end the run
    with pytest.raises(FMICallException) as raised:
        binary.do_step(0.5, 0.1)
    assert raised.value.status in (3, 4) and raised.value.function.endswith("DoStep")
    assert shared_fmu_log().take("wrong_time")  # it said why
    binary.terminate()
    binary.free()


def _fmi3_fmu(*variables) -> "FmuInterface":
    from master.fmus import FmuInterface
    return FmuInterface(unzip_dir=Path("unused"), guid="{token}", model_identifier="f3",
                        variables={v.name: v for v in variables}, fmi_version="3.0")


def _fmi3_parameter(name: str, fmi_type: str, **fields):
    from master.fmus import TYPE_CLASS, Variable
    return Variable(name=name, value_reference=len(name), type=TYPE_CLASS.get(fmi_type, fmi_type),
                    causality="parameter", variability="fixed", feedthrough=False, fmi_type=fmi_type, **fields)


def test_fmi3_parameter_values_are_checked_against_their_own_types():
    """SSV values and --set values on FMI 3.0 parameters: each integer type its own range, an
    array or a Binary refused, an Integer accepted for a Float32 and an Enumeration."""
    from master.description import Component, Parameter, SystemDescription
    from master.plan import Override, _parameters
    fmu = _fmi3_fmu(_fmi3_parameter("small", "Int8"), _fmi3_parameter("count", "UInt16"),
                    _fmi3_parameter("gain", "Float32"), _fmi3_parameter("mode", "Enumeration"),
                    _fmi3_parameter("blob", "Binary"), _fmi3_parameter("table", "Float64", dimensions=("3",)))
    description = SystemDescription(
        name="f3", root=Path("unused"), components=(Component("f", "resources/f3.fmu", Path("f3.fmu"), (), "here"),),
        connections=(), start_time=0.0, stop_time=1.0, step=None,
        parameters=tuple(Parameter("f", name, kind, value, f"f.ssv:{line}") for line, (name, kind, value) in enumerate(
            [("small", "Integer", 200), ("count", "Integer", 65535), ("gain", "Integer", 3),
             ("mode", "Integer", 2), ("table", "Real", 1.0)], start=1)))
    problems = []
    overrides = (Override("f", "count", "-1"), Override("f", "small", "-128"), Override("f", "blob", "00"))
    parameters = _parameters(description, {"f": fmu}, overrides, problems)
    assert [str(p) for p in problems] == [
        "f.ssv:1: f.small is Int8: '200' is outside the range [-128, 127]",
        "f.ssv:5: f.table is an array (Float64[3]): FMI 3.0 arrays are not supported, only scalars",
        "--set f.count: '-1' is outside the range [0, 65535]",
        "--set f.blob: f.blob is Binary: parameters of type Binary are not supported"]
    assert {(p.name, p.value) for p in parameters} >= {("small", -128), ("count", 65535), ("gain", 3), ("mode", 2)}
