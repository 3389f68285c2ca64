"""The committed scenario folders are what ssp/make_scenarios.py writes, they validate, and
they are what other SSP tools (libcosim, ecos, FMPy) take as they are."""
import json
import os
import subprocess
import sys

import pytest
from lxml import etree

from tests.conftest import REPO
from tests.scenarios.generator import make_scenarios

SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP = "http://opensimulationplatform.com/SSP/OSPAnnotations"



def test_committed_scenarios_are_what_the_generator_writes(tmp_path):
    for scenario in make_scenarios.SCENARIOS:
        for name, text in make_scenarios.scenario_files(scenario).items():
            assert (REPO / "ssp" / scenario.name / name).read_text() == text, f"{scenario.name}/{name}"
        committed = {p.name for p in (REPO / "ssp" / scenario.name).iterdir()}
        assert committed == set(make_scenarios.scenario_files(scenario)), scenario.name


def test_every_scenario_validates(archives):
    for name, archive in archives.items():
        done = subprocess.run([sys.executable, "-m", "master", "validate", str(archive)],
                              capture_output=True, text=True)
        assert done.returncode == 0, (name, done.stdout, done.stderr)


def _documents(suffix: str):
    """(scenario name, file name, root element) of every committed file ending in `suffix`."""
    for scenario in make_scenarios.SCENARIOS:
        for path in sorted((REPO / "ssp" / scenario.name).glob(f"*{suffix}")):
            yield scenario.name, path.name, etree.parse(str(path)).getroot()


def test_every_component_declares_each_connector_once():
    """SSP: connector names are unique per component (libcosim, ecos and FMPy key them by name)."""
    for scenario, _, root in _documents(".ssd"):
        for component in root.iter(f"{{{SSD}}}Component"):
            names = [c.get("name") for c in component.iter(f"{{{SSD}}}Connector")]
            repeated = sorted({n for n in names if names.count(n) > 1})
            assert not repeated, (scenario, component.get("name"), repeated)
            connected = {(e.get(f"{side}Element"), e.get(f"{side}Connector"))
                         for e in root.iter(f"{{{SSD}}}Connection") for side in ("start", "end")}
            assert {n for element, n in connected if element == component.get("name")} <= set(names)


def test_the_step_is_in_the_osp_annotation_as_libcosim_reads_it():
    """libcosim reads osp:Algorithm/osp:FixedStepAlgorithm@baseStepSize from the annotations of
    ssd:DefaultExperiment, matching the prefix osp literally; it equals the master's step."""
    for scenario in make_scenarios.SCENARIOS:
        text = (REPO / "ssp" / scenario.name / "SystemStructure.ssd").read_text()
        experiment = etree.fromstring(text.encode()).find(f"{{{SSD}}}DefaultExperiment")
        annotations = {a.get("type"): a for a in experiment.iter(f"{{{SSC}}}Annotation")}
        algorithm = annotations["com.opensimulationplatform"].find(f"{{{OSP}}}Algorithm")
        steps = [float(e.get("baseStepSize")) for e in algorithm.iter(f"{{{OSP}}}FixedStepAlgorithm")]
        ours = annotations["org.fsr-cosim.master"].find("{urn:fsr-cosim:master:1}FixedStep")
        assert steps == [scenario.step] == [float(ours.get("stepSize"))], scenario.name
        assert "<osp:Algorithm" in text and "<osp:FixedStepAlgorithm" in text


def test_one_parameter_set_name_applies_every_ssv_file():
    """ecos collects the .ssv sets of all components by their ParameterSet name and applies one
    name per init: every scenario's sets share the one name docs/master.md gives."""
    names = {}
    for scenario, file_name, root in _documents(".ssv"):
        assert root.tag == f"{{{SSV}}}ParameterSet", (scenario, file_name)
        names.setdefault(scenario, set()).add(root.get("name"))
    assert names and all(found == {"initialValues"} for found in names.values()), names
    assert "`initialValues`" in (REPO / "docs" / "master.md").read_text()


def test_fmpy_reads_every_packed_scenario(archives):
    """FMPy's own SSP reader (fmpy.ssp.ssd.read_ssd, schema-validating) takes every archive that
    `master build` packs: the components, one connector per name, every connection."""
    from fmpy.ssp.ssd import read_ssd
    for name, archive in archives.items():
        scenario = next(s for s in make_scenarios.SCENARIOS if s.name == name)
        system = read_ssd(str(archive)).system
        assert [c.name for c in system.elements] == list(scenario.components), name
        for component in system.elements:
            names = [c.name for c in component.connectors]
            assert len(names) == len(set(names)), (name, component.name)
        wires = make_scenarios.closed_loop(scenario.ahead) if scenario.components == make_scenarios.LOOP else []
        assert len(system.connections) == len(wires), name


def test_libcosim_takes_a_packed_scenario_as_it_is(archives):
    """libcosimpy with no step of its own: the step comes from the OSP annotation (1 ms) and the
    .ssv values are applied (tracker.case = 2; the FMU's default is 1)."""
    pytest.importorskip("libcosimpy", reason="libcosimpy (pip install libcosimpy==0.0.6) is not installed")
    done = subprocess.run([sys.executable, str(REPO / "tests" / "master" / "libcosim_run.py"),
                           str(archives["docking_paper_T"]), "3", "tracker.case"],
                          capture_output=True, text=True, timeout=300, env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout.splitlines()[-1])
    assert result["completed"] and result["times_ns"] == [0, 1_000_000, 2_000_000]
    assert result["tracker.case"] == [2, 2, 2]
