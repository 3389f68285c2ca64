"""The bad-input corpus: each scenario is refused through the real command line, by both
`master validate` and `master run`, with exit code 2 and one line on stderr (no traceback)
that names the file (and line) or the option at fault; nothing is written outside the run's
own folders. Grouped by what is wrong: archives, encodings, XML, SSD content, parameters, the
FMUs' model descriptions, options. Cases marked "fuzz" reproduce inputs of the fuzz campaign
(tests/fuzz/campaign.py) that a library's own exception (zipfile, zlib, expat, ctypes) would
otherwise end."""
from __future__ import annotations

import codecs
import hashlib
import os
import re
import subprocess
import sys
import tempfile
import zipfile
import zlib
from pathlib import Path
from typing import NamedTuple

import fmpy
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
DECLARATION = '<?xml version="1.0" encoding="UTF-8"?>'
GAIN_INPUT = '<ssd:Connector name="u" kind="input"><ssc:Real/></ssd:Connector>'
SSV_HEADER = ('<?xml version="1.0"?><ssv:ParameterSet version="1.0" name="p" '
              'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues">')


class Case(NamedTuple):
    """build(kit, tmp_path, fmu_dir) -> scenario path; extra options; a regular expression
    the message must match; the file (or option) it must name."""

    build: object
    options: list[str]
    message: str
    names: str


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


def _archive_case(*entries):
    return lambda kit, t, f: _archive_with(kit, t, f, list(entries))


def _write(path, data: bytes):
    path.write_bytes(data)
    return path


def _symlink_entry():
    info = zipfile.ZipInfo("resources/link.fmu")
    info.external_attr = 0o120777 << 16
    return info, "/etc/passwd"


def _encrypted_archive(kit, tmp_path, fmu_dir):
    """A scenario archive with an entry flagged as encrypted in its local and central headers
    (zipfile resets the flag when it writes, so the bytes are patched)."""
    archive = _archive_with(kit, tmp_path, fmu_dir, [("notes.txt", "x")])
    data = bytearray(archive.read_bytes())
    with zipfile.ZipFile(archive) as zipped:
        local = zipped.getinfo("notes.txt").header_offset
    central = data.rindex(b"PK\1\2", 0, data.rindex(b"notes.txt"))
    data[local + 6] |= 0x1
    data[central + 8] |= 0x1
    return _write(archive, bytes(data))


def _non_utf8_name(headers):
    """A scenario archive with an entry whose name is flagged UTF-8 but is not (0xc3 0xa9, é,
    made 0x82 0xa9) in the given headers: "local", "central" or both."""
    def build(kit, tmp_path, fmu_dir):
        archive = _archive_with(kit, tmp_path, fmu_dir, [("notes-\u00e9.txt", "x")])
        data = bytearray(archive.read_bytes())
        name = "notes-\u00e9.txt".encode()
        with zipfile.ZipFile(archive) as zipped:
            local = zipped.getinfo("notes-\u00e9.txt").header_offset + 30
        central = data.rindex(name)
        for at in ([local] if "local" in headers else []) + ([central] if "central" in headers else []):
            assert data[at:at + len(name)] == name
            data[at + len(name) - 2] = 0x82
        return _write(archive, bytes(data))
    return build


def _bzip2_entry():
    info = zipfile.ZipInfo("notes.txt")
    info.compress_type = zipfile.ZIP_BZIP2
    return info, "x"


def _damaged_archive(damage, compression=zipfile.ZIP_DEFLATED):
    """A scenario archive whose SystemStructure.ssd entry is damaged by damage(data, start)
    (start: where its stored or compressed bytes begin)."""
    def build(kit, tmp_path, fmu_dir):
        folder = _chain(kit).write(tmp_path / "good", fmu_dir)
        archive = tmp_path / "bad.ssp"
        with zipfile.ZipFile(archive, "w", compression) as zipped:
            for path in sorted(p for p in folder.rglob("*") if p.is_file()):
                zipped.write(path, path.relative_to(folder).as_posix())
        with zipfile.ZipFile(archive) as zipped:
            info = zipped.getinfo("SystemStructure.ssd")
        data = bytearray(archive.read_bytes())
        start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
        damage(data, start)
        return _write(archive, bytes(data))
    return build


def _invalid_deflate_block(data, start):
    data[start] = 0xFF  # BFINAL 1, BTYPE 11: a block type deflate does not have


def _flipped_byte(data, start):
    data[start + 40] ^= 0x01  # a stored entry: other bytes, the same length, another CRC


def _chain_with_k(kit):
    return _chain(kit).add("gain", "MtGain", k=2.0)


def _ssd_case(ssd_edit, make=_chain):
    def build(kit, tmp_path, fmu_dir):
        scenario = make(kit)
        return scenario.write(tmp_path / "s", fmu_dir, ssd=ssd_edit(scenario.ssd()))
    return build


def _ssd_bytes_case(ssd_edit):
    """The SSD's text as bytes, edited by ssd_edit(bytes) -> bytes."""
    def build(kit, tmp_path, fmu_dir):
        scenario = _chain(kit)
        folder = scenario.write(tmp_path / "s", fmu_dir)
        (folder / "SystemStructure.ssd").write_bytes(ssd_edit(scenario.ssd().encode()))
        return folder
    return build


def _scenario_case(make):
    def build(kit, tmp_path, fmu_dir):
        return make(kit).write(tmp_path / "s", fmu_dir)
    return build


def _folder_with_extra_file(kit, tmp_path, fmu_dir):
    folder = _chain(kit).write(tmp_path / "s", fmu_dir)
    (folder / "notes.txt").write_text("unexpected")
    return folder


def _folder_with_unreferenced_symlink(kit, tmp_path, fmu_dir):
    folder = _chain(kit).write(tmp_path / "s", fmu_dir)
    (folder / "docs").mkdir()
    os.symlink("/etc/hostname", folder / "docs" / "link.txt")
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


def _folder_with_broken_fmu(kit, tmp_path, fmu_dir):
    folder = _chain(kit).write(tmp_path / "s", fmu_dir)
    (folder / "resources" / "MtGain.fmu").write_bytes(b"PK\3\4garbage")
    return folder


def _ssv_case(data):
    def build(kit, tmp_path, fmu_dir):
        scenario = _chain(kit)
        scenario.ssv["gain"] = ("gain.ssv", {})
        folder = scenario.write(tmp_path / "s", fmu_dir)
        (folder / "gain.ssv").write_bytes(data.encode() if isinstance(data, str) else data)
        return folder
    return build


def _fmu_case(edit):
    """The chain with MtGain.fmu's entries {name: bytes} replaced by edit(entries)."""
    def build(kit, tmp_path, fmu_dir):
        folder = _chain(kit).write(tmp_path / "s", fmu_dir)
        fmu = folder / "resources" / "MtGain.fmu"
        with zipfile.ZipFile(fmu) as zipped:
            entries = {info.filename: zipped.read(info) for info in zipped.infolist()}
        with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as zipped:
            for name, data in edit(entries).items():
                zipped.writestr(name, data)
        return folder
    return build


def _fmu_appended(name: str, data_of):
    """The chain with MtGain.fmu holding one more entry `name`, its bytes data_of(entries)."""
    def build(kit, tmp_path, fmu_dir):
        folder = _chain(kit).write(tmp_path / "s", fmu_dir)
        fmu = folder / "resources" / "MtGain.fmu"
        with zipfile.ZipFile(fmu) as zipped:
            data = data_of({info.filename: zipped.read(info) for info in zipped.infolist()})
        with zipfile.ZipFile(fmu, "a", zipfile.ZIP_DEFLATED) as zipped:
            zipped.writestr(name, data)
        return folder
    return build


def crc_collision() -> tuple[bytes, bytes]:
    """Two different 8-byte strings with the same CRC-32: the first pair among the SHA-256
    prefixes of 0, 1, 2 ... (a birthday search; about 2**16 of them)."""
    seen: dict[int, bytes] = {}
    for i in range(1 << 20):
        text = hashlib.sha256(b"%d" % i).digest()[:8]
        other = seen.setdefault(zlib.crc32(text), text)
        if other != text:
            return other, text
    raise AssertionError("no collision below 2**20")


def _model_description(edit):
    """An _fmu_case editing the text of modelDescription.xml."""
    def entries(found):
        return {**found, "modelDescription.xml": edit(found["modelDescription.xml"].decode()).encode()}
    return _fmu_case(entries)


def _without(name):
    return _fmu_case(lambda entries: {k: v for k, v in entries.items() if k != name})


def _faulty(kit):
    return kit.Scenario().add("clock", "MtClock").add("faulty", "MtFaulty").connect("clock.t", "faulty.u")


DEEP = "<ssd:Annotations>" * 100_000 + "</ssd:Annotations>" * 100_000
ARCHIVE = "bad.ssp"
SSD = "SystemStructure.ssd"
MODEL = "resources/MtGain.fmu!modelDescription.xml"
LIBRARY = f"binaries/{fmpy.platform}/MtGain{fmpy.sharedLibraryExtension}"

CASES = {
    # ------------------------------------------------------------------ archives
    "dot-dot entry": Case(_archive_case(("../escaped.txt", "x")), [],
                          r"\.\./escaped\.txt: path escapes the archive folder", ARCHIVE),
    "absolute entry": Case(_archive_case(("/tmp/absolute.txt", "x")), [], r"absolute path", ARCHIVE),
    "symlink entry": Case(_archive_case(_symlink_entry()), [], r"symbolic link", ARCHIVE),
    "zip bomb": Case(_archive_case(("bomb.bin", b"\0" * (20 << 20))), [],
                     r"bomb\.bin: inflates \d+ to 20971520 bytes \(zip bomb\)", ARCHIVE),
    "not a zip": Case(lambda kit, t, f: _write(t / "x.ssp", b"PK\3\4garbage"), [],
                      r"not a readable zip archive", "x.ssp"),
    "encrypted entry (fuzz)": Case(_encrypted_archive, [],
                                   r"bad\.ssp!notes\.txt: encrypted \(not supported\)", ARCHIVE),
    "entry name flagged UTF-8 that is not (fuzz)": Case(
        _non_utf8_name(("local", "central")), [],
        r"bad\.ssp: not a readable zip archive \('utf-8' codec can't decode byte 0x82", ARCHIVE),
    "local entry name flagged UTF-8 that is not (fuzz)": Case(
        _non_utf8_name(("local",)), [],
        r"bad\.ssp!notes-\u00e9\.txt: cannot be unpacked \('utf-8' codec can't decode", ARCHIVE),
    "bzip2 entry": Case(_archive_case(_bzip2_entry()), [],
                        r"bad\.ssp!notes\.txt: compression method 12 is not supported", ARCHIVE),
    "corrupt deflate data (fuzz)": Case(_damaged_archive(_invalid_deflate_block), [],
                                        r"bad\.ssp!SystemStructure\.ssd: cannot be unpacked \(Error -3 "
                                        r"while decompressing data: invalid block type\)", ARCHIVE),
    "bad CRC": Case(_damaged_archive(_flipped_byte, zipfile.ZIP_STORED), [],
                    r"bad\.ssp!SystemStructure\.ssd: cannot be unpacked \(Bad CRC-32", ARCHIVE),
    "entry repeated with other bytes": Case(
        _fmu_appended("modelDescription.xml", lambda entries: entries["modelDescription.xml"] + b" "), [],
        r"resources/MtGain\.fmu!modelDescription\.xml: entry appears twice, with different contents",
        "resources/MtGain.fmu"),
    "entry repeated with other bytes of the same CRC": Case(
        _archive_case(("notes.txt", crc_collision()[0]), ("notes.txt", crc_collision()[1])), [],
        r"bad\.ssp!notes\.txt: entry appears twice, with different contents", ARCHIVE),
    "corrupt FMU": Case(_folder_with_broken_fmu, [], r"resources/MtGain\.fmu: not a readable zip archive",
                        "resources/MtGain.fmu"),
    # ------------------------------------------------------------------ encodings (the read ones: ACCEPTED)
    "unknown encoding declared": Case(_ssd_case(lambda ssd: ssd.replace('"UTF-8"', '"NaNUTF-8"', 1)), [],
                                      r"SystemStructure\.ssd:1: declares encoding 'NaNUTF-8', which is not a known "
                                      r"text encoding", SSD),
    "a codec that is not a text encoding declared": Case(
        _ssd_case(lambda ssd: ssd.replace('"UTF-8"', '"rot13"', 1)), [],
        r"SystemStructure\.ssd:1: declares encoding 'rot13', which is not a known text encoding", SSD),
    "not an encoding name declared": Case(_ssd_case(lambda ssd: ssd.replace('"UTF-8"', '"utf-8 "', 1)), [],
                                          r"SystemStructure\.ssd:1: declares encoding 'utf-8 ', which is not", SSD),
    "UTF-16 declared over UTF-8 bytes": Case(_ssd_case(lambda ssd: ssd.replace('"UTF-8"', '"UTF-16"', 1)), [],
                                             r"SystemStructure\.ssd:1: declares encoding 'UTF-16', in which its own "
                                             r"declaration does not read", SSD),
    "EBCDIC declared over ASCII bytes": Case(_ssd_case(lambda ssd: ssd.replace('"UTF-8"', '"cp037"', 1)), [],
                                             r"SystemStructure\.ssd:1: declares encoding 'cp037', in which", SSD),
    "UTF-8 declared after a UTF-16 byte-order mark": Case(
        _ssd_bytes_case(lambda ssd: ssd.decode().encode("utf-16")), [],
        r"SystemStructure\.ssd:1: declares encoding 'UTF-8' but begins with the byte-order mark of UTF-16-LE", SSD),
    "UTF-16 declared after a UTF-8 byte-order mark": Case(
        _ssd_bytes_case(lambda ssd: codecs.BOM_UTF8 + ssd.replace(b'"UTF-8"', b'"UTF-16"', 1)), [],
        r"SystemStructure\.ssd:1: declares encoding 'UTF-16' but begins with the byte-order mark of UTF-8", SSD),
    "two byte-order marks before a declaration (fuzz)": Case(
        _ssd_bytes_case(lambda ssd: codecs.BOM_UTF8 * 2 + ssd.replace(b'"UTF-8"', b'"rot13"', 1)), [],
        r"SystemStructure\.ssd:1: a second byte-order mark \(U\+FEFF\) before the document", SSD),
    "UTF-16 without byte-order mark (fuzz)": Case(
        _ssd_bytes_case(lambda ssd: ssd.decode().replace('"UTF-8"', '"EBCDIC-US"', 1).encode("utf-16-le")), [],
        r"SystemStructure\.ssd:1: NUL byte at offset 1: not XML in a single-byte encoding", SSD),
    "Latin-1 bytes": Case(_ssd_bytes_case(lambda ssd: ssd.replace(b'name="test"', b'name="t\xe9st"')), [],
                          r"SystemStructure\.ssd:2: not UTF-8 \(byte 0xe9 at offset \d+\)", SSD),
    "Latin-1 bytes in an ssv file": Case(_ssv_case(SSV_HEADER.encode() + b"\n<!-- \xff -->"
                                                    b"</ssv:ParameterSet>"), [],
                                         r"gain\.ssv:2: not UTF-8 \(byte 0xff", "gain.ssv"),
    "bytes invalid in the declared encoding": Case(
        _ssd_bytes_case(lambda ssd: ssd.replace(b'"UTF-8"', b'"US-ASCII"', 1).replace(b'name="test"', b'name="t\xe9st"')),
        [], r"SystemStructure\.ssd:2: not ASCII \(byte 0xe9 at offset \d+\)", SSD),
    "an unpaired surrogate in UTF-16": Case(
        _ssd_bytes_case(lambda ssd: ssd.replace(b'"UTF-8"', b'"UTF-16"', 1).decode().replace(
            'name="test"', 'name="t\ud800st"').encode("utf-16", "surrogatepass")), [],
        r"SystemStructure\.ssd:2: not UTF-16-LE \(byte 0x00 at offset \d+\)", SSD),
    # ------------------------------------------------------------------ XML
    "billion laughs": Case(_ssd_case(lambda ssd: BILLION_LAUGHS), [], r"refused: (DTD|Entities)Forbidden", SSD),
    "external entity": Case(_ssd_case(lambda ssd: EXTERNAL_ENTITY), [],
                            r"refused: (DTD|Entities|ExternalReference)Forbidden", SSD),
    "malformed xml": Case(_ssd_case(lambda ssd: ssd[:-40]), [], r"SystemStructure\.ssd:\d+: malformed XML", SSD),
    "deep nesting": Case(_ssd_case(lambda ssd: ssd.replace("<ssd:Elements>", "<ssd:Elements>" + DEEP, 1)), [],
                         r"SystemStructure\.ssd:4: malformed XML \(Excessive depth in document: 256", SSD),
    "huge attribute value": Case(_ssd_case(lambda ssd: ssd.replace('name="test"', f'name="{"x" * (11 << 20)}"')),
                                 [], r"SystemStructure\.ssd:2: malformed XML \(.*Buffer size limit exceeded", SSD),
    "duplicate attribute": Case(_ssd_case(lambda ssd: ssd.replace('name="gain"', 'name="gain" name="again"')), [],
                                r"SystemStructure\.ssd:6: malformed XML \(duplicate attribute", SSD),
    "missing attribute": Case(_ssd_case(lambda ssd: ssd.replace(GAIN_INPUT, GAIN_INPUT.replace(' kind="input"', ''))),
                              [], r"SystemStructure\.ssd:6: schema: .*Connector.*'kind' is required", SSD),
    "character data in a structure element": Case(
        _ssd_case(lambda ssd: ssd.replace("<ssd:Elements>", "<ssd:Elements><![CDATA[text]]>")), [],
        r"SystemStructure\.ssd:4: schema: .*Character content other than whitespace", SSD),
    "processing instruction before the declaration": Case(_ssd_case(lambda ssd: "<?pi data?>" + ssd), [],
                                                          r"SystemStructure\.ssd:1: malformed XML", SSD),
    "character reference to NUL": Case(_ssd_case(lambda ssd: ssd.replace('name="test"', 'name="&#0;"')), [],
                                       r"SystemStructure\.ssd:2: malformed XML \(reference to invalid character", SSD),
    "wrong namespace": Case(_ssd_case(lambda ssd: ssd.replace("SSP1/SystemStructureDescription", "SSP2/ssd", 1)),
                            [], r"root element is \{http://ssp-standard.org/SSP2/ssd\}SystemStructureDescription",
                            SSD),
    "schema violation": Case(_ssd_case(lambda ssd: ssd.replace('version="1.0">', 'version="1.0" bogus="1">', 1)),
                             [], r"schema: .*bogus", SSD),
    # ------------------------------------------------------------------ SSD content
    "missing fmu": Case(_folder_with_missing_fmu, [], r"source 'resources/MtGain\.fmu' missing from the scenario",
                        SSD),
    "unreferenced symlink in folder": Case(_folder_with_unreferenced_symlink, [],
                                           r"docs/link\.txt: symbolic links are not allowed in a scenario",
                                           "docs/link.txt"),
    "symlink in folder": Case(_folder_with_symlink, [], r"is a symbolic link", SSD),
    "source name too long": Case(_ssd_case(lambda ssd: ssd.replace("resources/MtGain.fmu", "a" * 300 + ".fmu")),
                                 [], r"SystemStructure\.ssd:6: component gain source 'a+\.fmu' cannot be looked "
                                     r"up \(File name too long\)", SSD),
    "unknown component": Case(_scenario_case(lambda kit: _chain(kit).connect("nobody.y", "gain.u")), [],
                              r"SystemStructure\.ssd:\d+: startElement 'nobody': unknown component", SSD),
    "unknown variable": Case(_ssd_case(lambda ssd: ssd.replace('name="u" kind="input"', 'name="w" kind="input"')),
                             [], r"SystemStructure\.ssd:6: gain: the FMU has no variable 'w'", SSD),
    "duplicate connector name": Case(_ssd_case(lambda ssd: ssd.replace(GAIN_INPUT, GAIN_INPUT * 2)), [],
                                     r"SystemStructure\.ssd:6: component gain: connector 'u' declared twice "
                                     r"\(first at SystemStructure\.ssd:6\)", SSD),
    "connector kind contradicts the FMU": Case(
        _ssd_case(lambda ssd: ssd.replace(GAIN_INPUT, GAIN_INPUT.replace("input", "output"))), [],
        r"SystemStructure\.ssd:6: gain\.u: connector kind output but the FMU says input", SSD),
    "connector kind inout": Case(
        _ssd_case(lambda ssd: ssd.replace(GAIN_INPUT, GAIN_INPUT.replace("input", "inout"))), [],
        r"SystemStructure\.ssd:6: gain\.u: connector kind inout matches no FMI causality", SSD),
    "connector type contradicts the FMU": Case(
        _ssd_case(lambda ssd: ssd.replace(GAIN_INPUT, GAIN_INPUT.replace("ssc:Real", "ssc:Integer"))), [],
        r"SystemStructure\.ssd:6: gain\.u: connector type Integer but the FMU says Real", SSD),
    "line break in a name": Case(
        _ssd_case(lambda ssd: ssd.replace('name="gain" source', 'name="ga&#10;in" type="text/plain" source')), [],
        r"SystemStructure\.ssd:6: component ga\\nin: type 'text/plain' is not supported", SSD),
    "wrong causality": Case(_scenario_case(lambda kit: kit.Scenario().add("a", "MtGain").add("b", "MtGain")
                                           .connect("a.u", "b.u")),
                            [], r"SystemStructure\.ssd:\d+: a\.u is input, a connection start must be an output", SSD),
    "input driven twice": Case(_scenario_case(lambda kit: _chain(kit).add("c2", "MtClock").connect("c2.t", "gain.u")),
                               [], r"SystemStructure\.ssd:\d+: input gain\.u is driven by 2 connections", SSD),
    "algebraic loop": Case(_scenario_case(lambda kit: kit.Scenario().add("a", "MtGain").add("b", "MtGain")
                                          .connect("a.y", "b.u").connect("b.y", "a.u")),
                           [], r"connections: .*algebraic loop", "connections"),
    # ------------------------------------------------------------------ parameters
    "nan parameter": Case(_scenario_case(lambda kit: _chain(kit).add("gain", "MtGain", k="NaN")), [],
                          r"SystemStructure\.ssd:\d+: parameter k: 'NaN' is not a finite number", SSD),
    "non-numeric parameter": Case(_scenario_case(lambda kit: _chain(kit).add("gain", "MtGain", k="fast")), [],
                                  r"SystemStructure\.ssd:\d+: schema: .*'fast' is not a valid value of the atomic "
                                  r"type 'xs:double'", SSD),
    "inline parameter without a name": Case(
        _ssd_case(lambda ssd: ssd.replace('<ssv:Parameter name="k">', "<ssv:Parameter>"), _chain_with_k), [],
        r"SystemStructure\.ssd:6: schema: .*Parameter': The attribute 'name' is required", SSD),
    "unknown parameter": Case(_scenario_case(lambda kit: _chain(kit).add("gain", "MtGain", gain=1.0)), [],
                              r"SystemStructure\.ssd:\d+: gain: the FMU has no variable 'gain'", SSD),
    "input as parameter": Case(_scenario_case(lambda kit: _chain(kit).add("gain", "MtGain", u=1.0)), [],
                               r"SystemStructure\.ssd:\d+: gain\.u is input .* not a parameter", SSD),
    "binding with a source and inline values": Case(
        _ssd_case(lambda ssd: ssd.replace("<ssd:ParameterBinding>", '<ssd:ParameterBinding source="x.ssv">'),
                  _chain_with_k), [],
        r"SystemStructure\.ssd:6: ParameterBinding has both a source and ssd:ParameterValues", SSD),
    "binding relative to the component": Case(
        _ssd_case(lambda ssd: ssd.replace("<ssd:ParameterBinding>", '<ssd:ParameterBinding sourceBase="component">'),
                  _chain_with_k), [],
        r"SystemStructure\.ssd:6: ParameterBinding sourceBase 'component' is not supported", SSD),
    "parameter twice in one set": Case(_ssv_case(SSV_HEADER + '<ssv:Parameters>\n' + '<ssv:Parameter name="k">'
                                                 '<ssv:Real value="2"/></ssv:Parameter>\n' * 2 +
                                                 '</ssv:Parameters></ssv:ParameterSet>'), [],
                                       r"gain\.ssv:3: parameter 'k' given twice in one set \(first at gain\.ssv:2\)",
                                       "gain.ssv"),
    "nan in ssv file": Case(_ssv_case(SSV_HEADER + '<ssv:Parameters><ssv:Parameter name="k"><ssv:Real value="INF"/>'
                                      '</ssv:Parameter></ssv:Parameters></ssv:ParameterSet>'),
                            [], r"gain\.ssv:1: parameter k: 'INF' is not a finite number", "gain.ssv"),
    "malformed ssv file": Case(_ssv_case("<ssv:ParameterSet"), [], r"gain\.ssv:1: malformed XML", "gain.ssv"),
    # ------------------------------------------------------------------ the FMUs' model descriptions
    "model description with an unknown encoding": Case(
        _model_description(lambda text: text.replace('encoding="UTF-8"', 'encoding="NaNUTF-8"', 1)), [],
        r"resources/MtGain\.fmu!modelDescription\.xml:1: declares encoding 'NaNUTF-8', which is not", MODEL),
    "model description of FMI 4.0": Case(
        _model_description(lambda text: text.replace('fmiVersion="2.0"', 'fmiVersion="4.0"', 1)), [],
        r"resources/MtGain\.fmu!modelDescription\.xml:2: <fmiModelDescription fmiVersion='4\.0'>: not an FMI "
        r"1\.0, 2\.0, 3\.0 model description", MODEL),
    "FMI 2.0 model description labelled 3.0": Case(
        _model_description(lambda text: text.replace('fmiVersion="2.0"', 'fmiVersion="3.0"', 1)), [],
        r"resources/MtGain\.fmu!modelDescription\.xml:2: ERROR \(line 2, column 0\): Element 'fmiModelDescription'",
        MODEL),
    "model description against its schema": Case(
        _model_description(lambda text: re.sub(r'valueReference="\d+"', 'valueReference="abc"', text, count=1)), [],
        r"resources/MtGain\.fmu!modelDescription\.xml:\d+: ERROR \(line \d+, column \d+\): .*'abc' is not a valid "
        r"value", MODEL),
    "modelIdentifier that is a path": Case(
        _model_description(lambda text: text.replace('modelIdentifier="MtGain"', 'modelIdentifier="../../../x"')), [],
        r"resources/MtGain\.fmu!modelDescription\.xml: modelIdentifier '\.\./\.\./\.\./x' is not a C identifier",
        MODEL),
    "no model description": Case(_without("modelDescription.xml"), [],
                                 r"resources/MtGain\.fmu!modelDescription\.xml: cannot read \(No such file", MODEL),
    "no library for this platform": Case(_without(LIBRARY), [],
                                         rf"resources/MtGain\.fmu!{LIBRARY}: missing: the FMU has no binary for this "
                                         r"platform", f"resources/MtGain.fmu!{LIBRARY}"),
    "library that is not one (fuzz)": Case(_fmu_case(lambda entries: {**entries, LIBRARY: b""}), [],
                                           rf"resources/MtGain\.fmu!{LIBRARY}: not a shared library of this platform",
                                           f"resources/MtGain.fmu!{LIBRARY}"),
    # ------------------------------------------------------------------ options
    "set not a number": Case(_scenario_case(_chain), ["--set", "gain.k=abc"], r"--set gain\.k: 'abc' is not a number",
                             "--set gain.k"),
    "set bad shape": Case(_scenario_case(_chain), ["--set", "k=1"], r"--set k=1: expected INSTANCE\.PARAM=VALUE",
                          "--set k=1"),
    "set an integer beyond 32 bits": Case(_scenario_case(_faulty), ["--set", "faulty.mode=99999999999"],
                                          r"--set faulty\.mode: '99999999999' is outside the range \[-2147483648, 2147483647\]",
                                          "--set faulty.mode"),
    "zero step in ssp": Case(_scenario_case(lambda kit: _chain(kit).__class__(**{**vars(_chain(kit)), "step": 0.0})),
                             [], r"SystemStructure\.ssd:\d+: stepSize 0\.0 must be > 0", SSD),
    "negative step option": Case(_scenario_case(_chain), ["--step=-1e-3"], r"step size: -0\.001 must be", "step size"),
    "no step": Case(_scenario_case(lambda kit: _chain(kit).__class__(**{**vars(_chain(kit)), "step": None})),
                    [], r"step size: none given", "step size"),
    "more steps than a count holds": Case(_scenario_case(_chain), ["--stop", "1e300", "--step", "1e-300"],
                                          r"step size: 1e-300 s from 0\.0 to 1e\+300 s: more steps than can be "
                                          r"counted", "step size"),
    "stop before start": Case(_scenario_case(_chain), ["--stop", "0"], r"stop time: 0\.0 must be finite and > start",
                              "stop time"),
}


def _master(command: str, scenario: Path, options: list[str], cwd: Path) -> subprocess.Popen:
    extra = ["--out", str(cwd / "out"), "--quiet"] if command == "run" else []
    return subprocess.Popen([sys.executable, "-m", "master", command, str(scenario), *options, *extra],
                            cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_input_is_refused_by_validate_and_run_on_one_line(case, kit, fmu_dir, tmp_path):
    build, options, message, names = CASES[case]
    scenario = build(kit, tmp_path, fmu_dir)
    before = set(os.listdir(tmp_path))
    runs = {command: _master(command, scenario, options, tmp_path) for command in ("validate", "run")}
    for command, process in runs.items():
        _stdout, error = process.communicate(timeout=120)
        assert process.returncode == 2, (command, error)
        assert error.startswith("master: ") and error.count("\n") == 1, (command, error)
        assert "Traceback" not in error
        assert re.search(message, error), (command, error)
        assert names in error, (command, error)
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


ACCEPTED = {
    "UTF-8 byte-order mark": lambda ssd: codecs.BOM_UTF8.decode() + ssd,
    "UTF-8 byte-order mark and declaration": lambda ssd: codecs.BOM_UTF8 + ssd.encode(),
    "ISO-8859-1 with a non-ASCII name": lambda ssd: ssd.replace('"UTF-8"', '"ISO-8859-1"', 1).replace(
        'name="test"', 'name="t\u00e9st \u00b5s"').encode("latin-1"),
    "windows-1252 with a euro sign": lambda ssd: ssd.replace('"UTF-8"', '"windows-1252"', 1).replace(
        'name="test"', 'name="\u20ac"').encode("cp1252"),
    "UTF-16 with its byte-order mark": lambda ssd: ssd.replace('"UTF-8"', '"UTF-16"', 1).encode("utf-16"),
    "UTF-16 big-endian with its byte-order mark": lambda ssd: codecs.BOM_UTF16_BE + ssd.replace(
        '"UTF-8"', '"UTF-16"', 1).encode("utf-16-be"),
    "UTF-16 byte-order mark without a declaration": lambda ssd: ssd.removeprefix(DECLARATION).encode("utf-16"),
    "UTF-32 with its byte-order mark": lambda ssd: ssd.replace('"UTF-8"', '"UTF-32"', 1).encode("utf-32"),
    "no XML declaration": lambda ssd: ssd.removeprefix(DECLARATION),
    "declared utf-8 in lower case": lambda ssd: ssd.replace('"UTF-8"', '"utf-8"', 1),
    "processing instructions and comments everywhere": lambda ssd: re.sub(
        r"(<ssd:(?:Elements|Connectors|Connector [^>]*|Connections|Annotations)>)", r"\1<?pi data?><!-- c -->",
        ssd).replace("</ssd:SystemStructureDescription>", "</ssd:SystemStructureDescription><?pi end?>"),
    "whitespace as character data": lambda ssd: ssd.replace("<ssd:Elements>", "<ssd:Elements><![CDATA[ \n ]]>"),
}


@pytest.mark.parametrize("case", sorted(ACCEPTED))
def test_what_xml_allows_around_the_elements_is_read(case, kit, fmu_dir, tmp_path):
    """Byte-order mark, declarations, comments, processing instructions (lxml's QName raises
    ValueError on one: the reader's tree holds elements only), whitespace CDATA: the same
    scenario, valid."""
    scenario = _chain_with_k(kit).write(tmp_path / "s", fmu_dir)
    ssd = ACCEPTED[case](_chain_with_k(kit).ssd())
    (scenario / "SystemStructure.ssd").write_bytes(ssd if isinstance(ssd, bytes) else ssd.encode())
    done = subprocess.run([sys.executable, "-m", "master", "validate", str(scenario)], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "valid; 2 components, 1 connections" in done.stdout


@pytest.mark.parametrize("encoding, mark, declared", [
    ("latin-1", b"", "ISO-8859-1"), ("cp1252", b"", "windows-1252"), ("utf-8", b"", "UTF-8"),
    ("utf-8", codecs.BOM_UTF8, "UTF-8"), ("utf-16-le", codecs.BOM_UTF16_LE, "UTF-16"),
    ("utf-16-be", codecs.BOM_UTF16_BE, "UTF-16"), ("utf-32-le", codecs.BOM_UTF32_LE, "UTF-32"),
    ("utf-16-le", codecs.BOM_UTF16_LE, "UTF-16LE"), ("utf-8", b"", "utf_8_sig")])
def test_a_known_encoding_is_read_as_it_declares(encoding, mark, declared, tmp_path):
    """The text of the attributes and the line numbers are the document's, whatever its
    encoding (Latin-1 and windows-1252 from their declaration, UTF-16/32 from the mark)."""
    from master.xmlio import read_xml
    text = (f'<?xml version="1.0" encoding="{declared}"?>\n<a>\n  <b d="Verst\u00e4rkung \u00b5s"/>\n</a>\n')
    path = _write(tmp_path / "d.xml", mark + text.encode(encoding))
    root = read_xml(path, "d.xml")
    assert root[0].get("d") == "Verst\u00e4rkung \u00b5s" and root[0].sourceline == 3


@pytest.mark.filterwarnings("ignore:Duplicate name")
@pytest.mark.parametrize("where", ["fmu", "ssp"])
def test_an_entry_repeated_with_identical_bytes_is_read_once_with_one_warning(where, kit, fmu_dir, tmp_path):
    """A build script that adds a folder twice: the FMU (or the scenario archive) holds the
    same entry twice, byte for byte. Read once; validate and run say so on one stderr line and
    the run's results are the scenario's."""
    if where == "fmu":
        scenario = _fmu_appended("modelDescription.xml", lambda entries: entries["modelDescription.xml"])(
            kit, tmp_path, fmu_dir)
        repeated = "resources/MtGain.fmu!modelDescription.xml"
    else:
        scenario = kit.zip_folder(_chain_with_k(kit).write(tmp_path / "s", fmu_dir), tmp_path / "twice.ssp")
        with zipfile.ZipFile(scenario, "a") as zipped:
            zipped.writestr("SystemStructure.ssd", zipped.read("SystemStructure.ssd"))
        repeated = "twice.ssp!SystemStructure.ssd"
    warning = f"master: warning: {repeated}: the entry appears again with identical bytes: read once\n"
    for command in ("validate", "run"):
        process = _master(command, scenario, [], tmp_path)
        out, error = process.communicate(timeout=120)
        assert process.returncode == 0, (command, out, error)
        assert error == warning, (command, error)
    header, rows = kit.read_results(tmp_path / "out" / "results.csv")
    # the gain steps first, on the clock's time at t_k (a state output)
    assert len(rows) == 11
    assert kit.column(header, rows, "gain.u")[1:] == pytest.approx([row[0] for row in rows[:-1]], rel=1e-15)


@pytest.mark.parametrize("packed", [False, True])
def test_an_extra_file_is_accepted_and_noted(packed, kit, fmu_dir, tmp_path):
    """A file the SSD does not reference (SSP allows any, e.g. documentation) is read past:
    validate notes it, one line, and says the scenario is valid."""
    scenario = _folder_with_extra_file(kit, tmp_path, fmu_dir)
    if packed:
        scenario = kit.zip_folder(scenario, tmp_path / "extra.ssp")
    done = subprocess.run([sys.executable, "-m", "master", "validate", str(scenario)], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    unread = "not extracted" if packed else "not read"
    assert done.stdout.splitlines()[0] == f"note: notes.txt: not referenced by SystemStructure.ssd ({unread})"
    assert f"{scenario.stem}: valid; 2 components, 1 connections" in done.stdout
    assert "variant: SystemStructure.ssd\n" in done.stdout
    assert done.stderr == ""


def test_a_usage_error_about_an_argument_with_a_line_break_is_one_line(kit, fmu_dir, tmp_path):
    scenario = _chain(kit).write(tmp_path / "s", fmu_dir)
    done = subprocess.run([sys.executable, "-m", "master", "validate", str(scenario), "--", "--set", "gain.k\nx=1"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1, done.stderr



@pytest.mark.parametrize("kind", ["too long for a file name", "a path out of the run's folder"])
def test_component_names_never_reach_the_file_system(kind, kit, fmu_dir, tmp_path):
    """Each FMU is unpacked into a folder named by its index, so that a component name too long
    for a file name (OSError) or that is a path (out of the run's folder) is just a name (fuzz)."""
    escaped = tmp_path / "escaped"
    name = "a" * 300 if kind.startswith("too long") else "x/" + "../" * 40 + str(escaped).lstrip("/")
    ssd = _chain(kit).ssd().replace('name="gain"', f'name="{name}"').replace('Element="gain"', f'Element="{name}"')
    scenario = _chain(kit).write(tmp_path / "s", fmu_dir, ssd=ssd)
    done = subprocess.run([sys.executable, "-m", "master", "validate", str(scenario)], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    assert not escaped.exists()
