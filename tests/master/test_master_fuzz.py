"""Fuzzing the reader: whatever the bytes, it returns a description or raises SspError."""
from __future__ import annotations

import codecs
import io
import tempfile
import zipfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from master.errors import SspError
from master.plan import read_scenario

SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def test_the_examples_are_the_same_on_every_run():
    """tests/conftest.py loads the repository's profile: no random seed, no example database."""
    assert SETTINGS.derandomize and SETTINGS.database is None


def _read_folder_with_ssd(data: bytes) -> None:
    with tempfile.TemporaryDirectory() as folder:
        Path(folder, "SystemStructure.ssd").write_bytes(data)
        try:
            read_scenario(Path(folder), Path(folder) / "work")
        except SspError:
            pass


def _valid_ssd() -> str:
    from tests.master.conftest import Scenario  # the kit; importable as the tests package
    scenario = (Scenario().add("clock", "MtClock").add("gain", "MtGain", k=2.0)
                .connect("clock.t", "gain.u", factor=2.0, offset=1.0))
    return scenario.ssd()


@SETTINGS
@given(st.binary(max_size=2000))
def test_arbitrary_bytes_as_ssd(data):
    _read_folder_with_ssd(data)


@SETTINGS
@given(st.data())
def test_mutated_valid_ssd(data):
    text = _valid_ssd()
    for _ in range(data.draw(st.integers(1, 5))):
        position = data.draw(st.integers(0, len(text)))
        cut = data.draw(st.integers(0, 20))
        insert = data.draw(st.sampled_from(["", "<", ">", "&", '"', "ssd:", "NaN", "-1", "../", "\0",
                                            "<!DOCTYPE a>", "]]>", "é", "<ssd:Component/>"]))
        text = text[:position] + insert + text[position + cut:]
    _read_folder_with_ssd(text.encode("utf-8", "surrogatepass"))


BYTE_ORDER_MARKS = [b"", codecs.BOM_UTF8, codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE, codecs.BOM_UTF32_LE,
                    codecs.BOM_UTF32_BE]


@SETTINGS
@given(st.text(max_size=20), st.sampled_from(BYTE_ORDER_MARKS), st.sampled_from(["utf-8", "utf-16-le"]))
@example("NaNUTF-8", b"", "utf-8")  # expat raises LookupError for an unknown encoding
@example("EBCDIC-US", b"", "utf-16-le")  # the same, reached through UTF-16 without a byte-order mark
@example("rot13", codecs.BOM_UTF8 * 2, "utf-8")  # a declaration after a second mark (fuzz campaign)
def test_any_declared_encoding_byte_order_mark_and_codec(encoding, mark, codec):
    ssd = _valid_ssd().replace('encoding="UTF-8"', f'encoding="{encoding}"', 1)
    _read_folder_with_ssd(mark + ssd.encode(codec, "surrogatepass"))


NAMES = st.one_of(st.sampled_from(["SystemStructure.ssd", "resources/a.fmu", "../x", "/abs", "a/../../b",
                                   "C:/x", "a\\..\\b", "resources/", "x.ssv"]),
                  st.text(min_size=1, max_size=30))


@pytest.mark.filterwarnings("ignore:Duplicate name")
@SETTINGS
@given(st.lists(st.tuples(NAMES, st.binary(max_size=300)), max_size=6))
def test_arbitrary_archives(entries):
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as zipped:
        for name, content in entries:
            try:
                zipped.writestr(name, content)
            except (ValueError, UnicodeEncodeError, IndexError):  # names zipfile cannot write
                pass
    with tempfile.TemporaryDirectory() as folder:
        archive = Path(folder, "fuzz.ssp")
        archive.write_bytes(buffer.getvalue())
        try:
            read_scenario(archive, Path(folder) / "work")
        except SspError:
            pass
