"""The bad-input corpus: each scenario is refused with its message and exit code 2, and
nothing is written outside the run's own folders."""
from __future__ import annotations

import os
import re
import tempfile
import zipfile
from pathlib import Path

import pytest

from master.archive import ArchiveLimits, unpack_archive
from master.cli import main
from master.errors import SspError

BILLION_LAUGHS = ('<?xml version="1.0"?>\n<!DOCTYPE lolz [<!ENTITY lol "lol">'
                  '<!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">'
                  '<!ENTITY lol3 "&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;">]>\n'
                  '<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/'
                  'SystemStructureDescription" name="&lol3;" version="1.0"/>')
EXTERNAL_ENTITY = ('<?xml version="1.0"?>\n<!DOCTYPE x [<!ENTITY secret SYSTEM "file:///etc/passwd">]>\n'
                   '<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/'
                   'SystemStructureDescription" name="&secret;" version="1.0"/>')


def _chain(kit):
    return (kit.Scenario().add("clock", "MtClock").add("gain", "MtGain")
            .connect("clock.t", "gain.u"))


def _archive_with(kit, tmp_path, fmu_dir, entries):
    """A valid scenario archive plus the given (ZipInfo or name, bytes) entries."""
    archive = kit.zip_folder(_chain(kit).write(tmp_path / "good", fmu_dir), tmp_path / "bad.ssp")
    with zipfile.ZipFile(archive, "a", compression=zipfile.ZIP_DEFLATED) as zipped:
        for info, data in entries:
            zipped.writestr(info, data)
    return archive


def _write(path, data: bytes):
    path.write_bytes(data)
    return path


def _symlink_entry():
    info = zipfile.ZipInfo("resources/link.fmu")
    info.external_attr = 0o120777 << 16
    return info, "/etc/passwd"


def _ssd_case(ssd_edit):
    def build(kit, tmp_path, fmu_dir):
        scenario = _chain(kit)
        return scenario.write(tmp_path / "s", fmu_dir, ssd=ssd_edit(scenario.ssd()))
    return build


def _scenario_case(make):
    def build(kit, tmp_path, fmu_dir):
        return make(kit).write(tmp_path / "s", fmu_dir)
    return build


def _folder_with_extra_file(kit, tmp_path, fmu_dir):
    folder = _chain(kit).write(tmp_path / "s", fmu_dir)
    (folder / "notes.txt").write_text("unexpected")
    return folder


def _folder_with_missing_fmu(kit, tmp_path, fmu_dir):
    folder = _chain(kit).write(tmp_path / "s", fmu_dir)
    (folder / "resources" / "MtGain.fmu").unlink()
    return folder


def _folder_with_symlink(kit, tmp_path, fmu_dir):
    folder = _chain(kit).write(tmp_path / "s", fmu_dir)
    target = folder / "resources" / "MtGain.fmu"
    target.rename(tmp_path / "outside.fmu")
    os.symlink(tmp_path / "outside.fmu", target)
    return folder


def _ssv_case(text):
    def build(kit, tmp_path, fmu_dir):
        scenario = _chain(kit)
        scenario.ssv["gain"] = ("gain.ssv", {})
        folder = scenario.write(tmp_path / "s", fmu_dir)
        (folder / "gain.ssv").write_text(text)
        return folder
    return build


CASES = {
    "dot-dot entry": (lambda kit, t, f: _archive_with(kit, t, f, [("../escaped.txt", "x")]),
                      [], r"\.\./escaped\.txt: path escapes the archive folder"),
    "absolute entry": (lambda kit, t, f: _archive_with(kit, t, f, [("/tmp/absolute.txt", "x")]),
                       [], r"absolute path"),
    "symlink entry": (lambda kit, t, f: _archive_with(kit, t, f, [_symlink_entry()]), [], r"symbolic link"),
    "zip bomb": (lambda kit, t, f: _archive_with(kit, t, f, [("bomb.bin", b"\0" * (20 << 20))]),
                 [], r"bomb\.bin: inflates \d+ to 20971520 bytes \(zip bomb\)"),
    "not a zip": (lambda kit, t, f: _write(t / "x.ssp", b"PK\3\4garbage"),
                  [], r"not a readable zip archive"),
    "billion laughs": (_ssd_case(lambda ssd: BILLION_LAUGHS), [], r"refused: (DTD|Entities)Forbidden"),
    "external entity": (_ssd_case(lambda ssd: EXTERNAL_ENTITY), [], r"refused: (DTD|Entities|ExternalReference)Forbidden"),
    "malformed xml": (_ssd_case(lambda ssd: ssd[:-40]), [], r"SystemStructure\.ssd: malformed XML"),
    "wrong namespace": (_ssd_case(lambda ssd: ssd.replace("SSP1/SystemStructureDescription", "SSP2/ssd", 1)),
                        [], r"root element is \{http://ssp-standard.org/SSP2/ssd\}SystemStructureDescription"),
    "schema violation": (_ssd_case(lambda ssd: ssd.replace('version="1.0">', 'version="1.0" bogus="1">', 1)),
                         [], r"schema: .*bogus"),
    "missing fmu": (_folder_with_missing_fmu, [], r"source 'resources/MtGain\.fmu' missing from the scenario"),
    "extra file": (_folder_with_extra_file, [], r"notes\.txt: unexpected file"),
    "symlink in folder": (_folder_with_symlink, [], r"is a symbolic link"),
    "unknown component": (_scenario_case(lambda kit: _chain(kit).connect("nobody.y", "gain.u")),
                          [], r"startElement 'nobody': unknown component"),
    "unknown variable": (_ssd_case(lambda ssd: ssd.replace('name="u" kind="input"', 'name="w" kind="input"')),
                         [], r"gain: the FMU has no variable 'w'"),
    "wrong causality": (_scenario_case(lambda kit: kit.Scenario().add("a", "MtGain").add("b", "MtGain")
                                       .connect("a.u", "b.u")),
                        [], r"a\.u is input, a connection start must be an output"),
    "input driven twice": (_scenario_case(lambda kit: _chain(kit).add("c2", "MtClock").connect("c2.t", "gain.u")),
                           [], r"input gain\.u is driven by 2 connections"),
    "algebraic loop": (_scenario_case(lambda kit: kit.Scenario().add("a", "MtGain").add("b", "MtGain")
                                      .connect("a.y", "b.u").connect("b.y", "a.u")),
                       [], r"algebraic loop"),
    "nan parameter": (_scenario_case(lambda kit: _chain(kit).add("gain", "MtGain", k="NaN")),
                      [], r"parameter k: 'NaN' is not a finite number"),
    "non-numeric parameter": (_scenario_case(lambda kit: _chain(kit).add("gain", "MtGain", k="fast")),
                              [], r"parameter k: 'fast' is not a number"),
    "unknown parameter": (_scenario_case(lambda kit: _chain(kit).add("gain", "MtGain", gain=1.0)),
                          [], r"gain: the FMU has no variable 'gain'"),
    "input as parameter": (_scenario_case(lambda kit: _chain(kit).add("gain", "MtGain", u=1.0)),
                           [], r"gain\.u is input .* not a parameter"),
    "nan in ssv file": (_ssv_case('<?xml version="1.0"?><ssv:ParameterSet version="1.0" name="p" '
                                  'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues">'
                                  '<ssv:Parameters><ssv:Parameter name="k"><ssv:Real value="INF"/>'
                                  '</ssv:Parameter></ssv:Parameters></ssv:ParameterSet>'),
                        [], r"gain\.ssv:1: parameter k: 'INF' is not a finite number"),
    "malformed ssv file": (_ssv_case("<ssv:ParameterSet"), [], r"gain\.ssv: malformed XML"),
    "set not a number": (_scenario_case(_chain), ["--set", "gain.k=abc"], r"--set gain\.k: 'abc' is not a number"),
    "set bad shape": (_scenario_case(_chain), ["--set", "k=1"], r"--set k=1: expected INSTANCE\.PARAM=VALUE"),
    "zero step in ssp": (_scenario_case(lambda kit: _chain(kit).__class__(**{**vars(_chain(kit)), "step": 0.0})),
                         [], r"stepSize 0\.0 must be > 0"),
    "negative step option": (_scenario_case(_chain), ["--step=-1e-3"], r"step size: -0\.001 must be"),
    "no step": (_scenario_case(lambda kit: _chain(kit).__class__(**{**vars(_chain(kit)), "step": None})),
                [], r"step size: none given"),
    "stop before start": (_scenario_case(_chain), ["--stop", "0"], r"stop time: 0\.0 must be finite and > start"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_input_is_refused_with_its_message_and_exit_code_2(case, kit, fmu_dir, tmp_path, capsys,
                                                               monkeypatch):
    build, options, message = CASES[case]
    scenario = build(kit, tmp_path, fmu_dir)
    monkeypatch.chdir(tmp_path)
    before = set(os.listdir(tmp_path))
    assert main(["run", str(scenario), "--out", str(tmp_path / "out"), "--quiet", *options]) == 2
    error = capsys.readouterr().err
    assert error.startswith("master: ") and error.count("\n") == 1
    assert re.search(message, error), error
    assert set(os.listdir(tmp_path)) == before  # nothing written, not even the output folder
    assert not (Path(tempfile.gettempdir()) / "escaped.txt").exists()


def test_every_problem_is_reported_at_once(kit, fmu_dir, tmp_path, capsys):
    scenario = (_chain(kit).add("gain", "MtGain", k="NaN", nothing=1.0).connect("nobody.y", "gain.u"))
    folder = scenario.write(tmp_path / "s", fmu_dir)
    assert main(["validate", str(folder), "--stop", "-1"]) == 2
    listed = capsys.readouterr().out
    for text in ("unknown component", "'NaN' is not a finite number", "no variable 'nothing'",
                 "driven by 2 connections", "stop time"):
        assert text in listed


def test_unpacking_refuses_entries_beyond_the_limits(tmp_path):
    archive = tmp_path / "many.zip"
    with zipfile.ZipFile(archive, "w") as zipped:
        for i in range(5):
            zipped.writestr(f"f{i}", "x" * 100)
    limits = ArchiveLimits(max_total_bytes=300, max_entries=3)
    with pytest.raises(SspError) as raised:
        unpack_archive(archive, tmp_path / "out", limits)
    assert [p.message for p in raised.value.problems] == [
        "5 entries, more than 3", "unpacks to 500 bytes, more than 300"]
    assert not (tmp_path / "out").exists()
