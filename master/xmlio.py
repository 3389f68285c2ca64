"""Reading untrusted XML: entity and DTD declarations refused, SSP XSD validation.

Every document first goes through defusedxml with DTDs forbidden (so billion-laughs and
external-entity documents are refused before any parser expands them); the accepted bytes
are then parsed by lxml with entity resolution and network access off, for line numbers
and validation against the SSP 1.0 schemas that FMPy ships (fmpy/ssp/schema).
"""
from __future__ import annotations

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


def read_xml(path: Path, shown_as: str) -> etree._Element:
    """Parse the file at `path` safely and return its root; `shown_as` names it in problems."""
    try:
        data = path.read_bytes()
    except OSError as error:
        raise SspError([Problem(shown_as, f"cannot read ({error.strerror})")]) from error
    if len(data) > MAX_XML_BYTES:
        raise SspError([Problem(shown_as, f"larger than {MAX_XML_BYTES} bytes")])
    try:
        defusedxml.ElementTree.fromstring(data, forbid_dtd=True)
    except defusedxml.DefusedXmlException as error:
        raise SspError([Problem(shown_as, f"refused: {type(error).__name__} ({error})")]) from error
    except (ParseError, ValueError) as error:
        raise SspError([Problem(shown_as, f"malformed XML ({error})")]) from error
    parser = etree.XMLParser(resolve_entities=False, no_network=True, load_dtd=False,
                             huge_tree=False, remove_comments=True)
    try:
        return etree.fromstring(data, parser)
    except etree.XMLSyntaxError as error:
        raise SspError([Problem(shown_as, f"malformed XML ({error})")]) from error


def schema_problems(root: etree._Element, schema_file: str, shown_as: str) -> list[Problem]:
    """Validate `root` against one of FMPy's SSP 1.0 schemas; one Problem per schema error."""
    schema = _schema(schema_file)
    if schema.validate(root):
        return []
    return [Problem(f"{shown_as}:{entry.line}", f"schema: {entry.message}")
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
