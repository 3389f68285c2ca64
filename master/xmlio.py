"""Reading untrusted XML: UTF-8 only, entity and DTD declarations refused, SSP XSD validation.

Every document is first checked to be UTF-8 (a UTF-8 byte-order mark is accepted; another
byte-order mark, a declaration naming another encoding, or bytes that do not decode are each
one Problem with the line), so that neither parser below ever meets an encoding of its own
choosing. It then goes through defusedxml with DTDs forbidden (so billion-laughs and
external-entity documents are refused before any parser expands them); the accepted bytes
are parsed by lxml with entity resolution and network access off, comments and processing
instructions dropped (the tree holds elements only), nesting and text sizes within libxml2's
default limits, for line numbers and validation against the SSP 1.0 schemas that FMPy ships
(fmpy/ssp/schema).
"""
from __future__ import annotations

import codecs
import re
from functools import cache
from pathlib import Path
from xml.etree.ElementTree import ParseError

import defusedxml
import defusedxml.ElementTree
import fmpy.ssp
from lxml import etree

from .errors import Problem, SspError

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
}
SCHEMA_FOLDER = Path(fmpy.ssp.__file__).parent / "schema"
MAX_XML_BYTES = 64 << 20
# longest first: the UTF-32 LE mark begins with the UTF-16 LE one
OTHER_BYTE_ORDER_MARKS = ((codecs.BOM_UTF32_LE, "UTF-32"), (codecs.BOM_UTF32_BE, "UTF-32"),
                          (codecs.BOM_UTF16_LE, "UTF-16"), (codecs.BOM_UTF16_BE, "UTF-16"))
# the XML declaration's encoding (XML 1.0, production 23); \s is wider than XML's S, so that
# nothing a parser would take for an encoding declaration escapes this check
DECLARED_ENCODING = re.compile(rb"<\?xml\s+version\s*=\s*(['\"])[^'\"]*\1\s+encoding\s*=\s*(['\"])([^'\"]*)\2")


def read_xml(path: Path, shown_as: str) -> etree._Element:
    """Parse the file at `path` safely and return its root; `shown_as` names it in problems."""
    try:
        if path.stat().st_size > MAX_XML_BYTES:
            raise SspError([Problem(shown_as, f"larger than {MAX_XML_BYTES} bytes")])
        data = path.read_bytes()
    except OSError as error:
        raise SspError([Problem(shown_as, f"cannot read ({error.strerror})")]) from error
    _check_utf8(data, shown_as)
    try:
        defusedxml.ElementTree.fromstring(data, forbid_dtd=True)
    except defusedxml.DefusedXmlException as error:
        raise SspError([Problem(shown_as, f"refused: {type(error).__name__} ({error})")]) from error
    except ParseError as error:
        line, _column = error.position
        raise SspError([Problem(f"{shown_as}:{line}", f"malformed XML ({error})")]) from error
    parser = etree.XMLParser(resolve_entities=False, no_network=True, load_dtd=False,
                             huge_tree=False, remove_comments=True, remove_pis=True)
    try:
        return etree.fromstring(data, parser)
    except etree.XMLSyntaxError as error:
        raise SspError([Problem(f"{shown_as}:{error.lineno}",
                                f"malformed XML ({one_line(error.msg)})")]) from error


def _check_utf8(data: bytes, shown_as: str) -> None:
    """SspError unless `data` is UTF-8 (optionally with its byte-order mark) and its XML
    declaration, if it names an encoding, names UTF-8."""
    for mark, encoding in OTHER_BYTE_ORDER_MARKS:
        if data.startswith(mark):
            raise SspError([Problem(f"{shown_as}:1", f"{encoding} byte-order mark: only UTF-8 is read")])
    nul = data.find(b"\0")
    if nul >= 0:  # never in XML; where UTF-16 or UTF-32 without a byte-order mark has its zeros
        raise SspError([Problem(f"{shown_as}:{_line_of(data, nul)}",
                                f"NUL byte at offset {nul}: not UTF-8 XML (UTF-16 or UTF-32?)")])
    try:
        data.decode("utf-8")
    except UnicodeDecodeError as error:
        raise SspError([Problem(f"{shown_as}:{_line_of(data, error.start)}",
                                f"not UTF-8 (byte 0x{data[error.start]:02x} at offset {error.start})")]) from error
    declaration = DECLARED_ENCODING.match(data.removeprefix(codecs.BOM_UTF8))
    if declaration and declaration[3].decode().upper() != "UTF-8":
        raise SspError([Problem(f"{shown_as}:1", f"declares encoding {declaration[3].decode()!r}: "
                                "only UTF-8 is read")])


def _line_of(data: bytes, offset: int) -> int:
    return data.count(b"\n", 0, offset) + 1


def one_line(text: str) -> str:
    """`text` with every run of white space (line breaks included) as one space."""
    return " ".join(text.split())


def schema_problems(root: etree._Element, schema_file: str, shown_as: str) -> list[Problem]:
    """Validate `root` (a document's root or an element inside it) against one of FMPy's
    SSP 1.0 schemas; one Problem per schema error."""
    schema = _schema(schema_file)
    if schema.validate(root):
        return []
    return [Problem(f"{shown_as}:{entry.line}", f"schema: {one_line(entry.message)}")
            for entry in schema.error_log]


@cache
def _schema(schema_file: str) -> etree.XMLSchema:
    return etree.XMLSchema(file=str(SCHEMA_FOLDER / schema_file))


def tag(prefix: str, local: str) -> str:
    """The Clark name ``{namespace}local`` of an SSP element."""
    return f"{{{NS[prefix]}}}{local}"


def where(shown_as: str, element: etree._Element) -> str:
    """Location of `element` as ``file:line``."""
    return f"{shown_as}:{element.sourceline}"
