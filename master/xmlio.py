"""Reading untrusted XML: any encoding Python's codecs know, entity and DTD declarations
refused, SSP XSD validation.

Every document is first decoded as XML 1.0 (section 4.3.3 and appendix F) says, as libxml2 and
expat do: a byte-order mark (UTF-8, UTF-16 or UTF-32) names its encoding; otherwise the XML
declaration's `encoding` (read from the ASCII bytes it is written in), and UTF-8 without one.
Refused, each one Problem with the file and line: a declared name that is no encoding name or
that Python's codec registry does not know as a text encoding, a declaration that contradicts
the byte-order mark or the bytes it is written in (`UTF-16` over single bytes), a NUL byte in a
document without a byte-order mark (UTF-16 or UTF-32 without one), and bytes that are invalid in
the encoding. The decoded text goes on as UTF-8 (its declaration saying so, on the same line),
so that neither parser below ever meets an encoding of its own choosing. It then goes through
defusedxml with DTDs forbidden (so billion-laughs and external-entity documents are refused
before any parser expands them); the accepted bytes are parsed by lxml with entity resolution
and network access off, comments and processing instructions dropped (the tree holds elements
only), nesting and text sizes within libxml2's default limits, for line numbers and validation
against the SSP 1.0 schemas that FMPy ships (fmpy/ssp/schema).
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
# longest first: the UTF-32 LE mark begins with the UTF-16 LE one; each with the codec that
# reads the text after it and the encoding names a declaration after it may give
BYTE_ORDER_MARKS = ((codecs.BOM_UTF32_LE, "utf-32-le", ("utf-32", "utf-32-le")),
                    (codecs.BOM_UTF32_BE, "utf-32-be", ("utf-32", "utf-32-be")),
                    (codecs.BOM_UTF8, "utf-8", ("utf-8", "utf-8-sig")),
                    (codecs.BOM_UTF16_LE, "utf-16-le", ("utf-16", "utf-16-le")),
                    (codecs.BOM_UTF16_BE, "utf-16-be", ("utf-16", "utf-16-be")))
# the XML declaration's encoding (XML 1.0, production 23); \s is wider than XML's S, so that
# nothing a parser would take for an encoding declaration escapes this check
DECLARATION = r"<\?xml\s+version\s*=\s*(['\"])[^'\"]*\1\s+encoding\s*=\s*(['\"])([^'\"]*)\2"
DECLARED_ENCODING = re.compile(DECLARATION.encode())
DECLARED_ENCODING_TEXT = re.compile(DECLARATION)
ENCODING_NAME = re.compile(r"[A-Za-z][A-Za-z0-9._-]*")  # XML 1.0 production 81, EncName


def read_xml(path: Path, shown_as: str) -> etree._Element:
    """Parse the file at `path` safely and return its root; `shown_as` names it in problems."""
    try:
        if path.stat().st_size > MAX_XML_BYTES:
            raise SspError([Problem(shown_as, f"larger than {MAX_XML_BYTES} bytes")])
        data = path.read_bytes()
    except OSError as error:
        raise SspError([Problem(shown_as, f"cannot read ({error.strerror})")]) from error
    data = as_utf8(data, shown_as)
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


def as_utf8(data: bytes, shown_as: str) -> bytes:
    """The document `data` (bytes in any encoding its byte-order mark or declaration names)
    as UTF-8 bytes, its declaration naming UTF-8 on the same line; SspError (one Problem
    with the line) for an encoding refused as the module docstring says."""
    codec, allowed, text = _decoded(data, shown_as)
    if text.startswith("\ufeff"):  # the parsers would read what follows as a document's start
        raise SspError([Problem(f"{shown_as}:1", "a second byte-order mark (U+FEFF) before the document")])
    declaration = DECLARED_ENCODING_TEXT.match(text)
    if declaration is None:
        return text.encode("utf-8")
    name = declaration[3]
    if allowed is not None and _codec_name(name, shown_as) not in allowed:
        raise SspError([Problem(f"{shown_as}:1", f"declares encoding {name!r} but begins with the "
                                f"byte-order mark of {codec.upper()}")])
    return (text[:declaration.start(3)] + "UTF-8" + text[declaration.end(3):]).encode("utf-8")


def _decoded(data: bytes, shown_as: str) -> tuple[str, tuple[str, ...] | None, str]:
    """(codec, the codec names a declaration may give or None when any, text): `data`
    decoded with the codec its byte-order mark or, without one, its declaration names."""
    for mark, codec, allowed in BYTE_ORDER_MARKS:
        if data.startswith(mark):
            return codec, allowed, _decode(data[len(mark):], codec, len(mark), shown_as)
    nul = data.find(b"\0")
    if nul >= 0:  # never in XML; where UTF-16 or UTF-32 without a byte-order mark has its zeros
        raise SspError([Problem(f"{shown_as}:{_line_of(data, nul)}", f"NUL byte at offset {nul}: "
                                "not XML in a single-byte encoding (UTF-16 or UTF-32 without a byte-order mark?)")])
    declaration = DECLARED_ENCODING.match(data)
    if declaration is None:
        return "utf-8", None, _decode(data, "utf-8", 0, shown_as)
    name = declaration[3].decode("ascii", "replace")
    codec = _codec_name(name, shown_as)
    try:
        again = DECLARED_ENCODING_TEXT.match(data[:declaration.end()].decode(codec, "replace"))
    except UnicodeError:  # a codec without the "replace" handler (idna)
        again = None
    if again is None or again[3] != name:  # UTF-16 over single bytes, EBCDIC over ASCII ...
        raise SspError([Problem(f"{shown_as}:1", f"declares encoding {name!r}, in which its own "
                                "declaration does not read (the bytes are in another encoding)")])
    return codec, None, _decode(data, codec, 0, shown_as)


def _codec_name(name: str, shown_as: str) -> str:
    """The codec registry's name of the text encoding `name` (an XML EncName); SspError
    for another name."""
    try:
        if not ENCODING_NAME.fullmatch(name):
            raise LookupError(name)
        "".encode(name)  # LookupError also for base64, rot13 ... (not text encodings); UnicodeError: undefined
    except (LookupError, UnicodeError) as error:
        raise SspError([Problem(f"{shown_as}:1", f"declares encoding {name!r}, which is not "
                                "a known text encoding")]) from error
    return codecs.lookup(name).name


def _decode(data: bytes, codec: str, skipped: int, shown_as: str) -> str:
    """`data` decoded with `codec`; SspError at the line of the first byte it cannot decode
    (`skipped` bytes of byte-order mark precede `data` in the file)."""
    try:
        return data.decode(codec)
    except UnicodeDecodeError as error:
        offset = skipped + error.start
        line = data[:error.start].decode(codec, "replace").count("\n") + 1
        raise SspError([Problem(f"{shown_as}:{line}", f"not {codec.upper()} (byte 0x{data[error.start]:02x} "
                                f"at offset {offset})")]) from error
    except UnicodeError as error:  # a codec that refuses as a whole (idna, undefined)
        raise SspError([Problem(f"{shown_as}:1", f"not {codec.upper()} ({error})")]) from error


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
