"""Mutations of the campaign's inputs: XML text and trees (SSD, .ssv, modelDescription.xml),
zip archives (the .ssp and each .fmu), scenario folders and command-line arguments.

Every function takes a random.Random, so that a run is reproducible from its seed."""
from __future__ import annotations

import codecs
import copy
import io
import random
import struct
import zipfile

from lxml import etree

SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"

# values that have broken readers before, or are at the edge of what one accepts
VALUES = ["", " ", "0", "-0", "1", "-1", "0.0", "1e-3", "1e309", "-1e309", "NaN", "nan", "inf", "-inf",
          "Infinity", "1_000", " 2 ", "0x10", "2147483647", "2147483648", "-2147483649",
          "9" * 5000, "1e-400", "true", "false", "TRUE", "yes", "1.0.0", "١٢", "\u00e9", "\u202e",
          "a" * 300, "a" * 70000, "../x", "/abs", "C:/x", "a\\b", "resources", "resources/",
          "./resources/MtGain.fmu", "resources//MtGain.fmu", "%2e%2e/x", "file:///etc/passwd",
          "x&#10;y", "x&#9;y", "x&#13;y", "&amp;", "gauss-seidel", "jacobi", "GAUSS-SEIDEL", "input",
          "output", "parameter", "calculatedParameter", "inout", "Real", "Integer",
          "application/x-fmu-sharedlibrary", "application/x-ssp-parameter-set", "text/plain",
          "SSD", "component", "CoSimulation", "ModelExchange", "any", "t", "u", "y", "k", "x0",
          "clock", "gain", "integrator", "F[5]", "q[1]", "SystemStructure.ssd"]

# fragments spliced into the text at random places
FRAGMENTS = ["<", ">", "/>", "</", "&", "&lt;", "&bogus;", "&#0;", "&#x110000;", "&#10;", '"', "'",
             "=", "<?pi data?>", "<?xml version=\"1.0\"?>", "<!-- c -->", "<!--", "-->",
             "<![CDATA[ x ]]>", "<![CDATA[", "]]>", "<!DOCTYPE a>", "<!DOCTYPE a [<!ENTITY e \"x\">]>",
             "<!ENTITY e SYSTEM \"file:///etc/passwd\">", "\0", "\x01", "\x7f", "\ufeff", "\ud800",
             "\U0001F600", "é", "\r\n", "\t", " xmlns=\"urn:x\"", " xmlns:ssd=\"urn:other\"",
             " ssd:name=\"x\"", " name=\"dup\"", " kind=\"inout\"", " bogus=\"1\"", "ssd:", "ssc:",
             "ssv:", "osp:", "master:", "<ssd:Component/>", "<ssd:Connector name=\"u\" kind=\"input\"/>",
             "<ssc:Real/>", "<ssc:Integer/>", "<ssd:Annotations><ssc:Annotation type=\"x\"/></ssd:Annotations>",
             "<ssv:Parameter name=\"k\"><ssv:Real value=\"1\"/></ssv:Parameter>", "NaN", "-1", "../"]

ENCODING_DECLARATIONS = ["UTF-8", "utf-8", "UTF8", "NaNUTF-8", "UTF-16", "UTF-16LE", "UTF-32", "ISO-8859-1",
                         "latin-1", "US-ASCII", "ascii", "cp1252", "EBCDIC-US", "x-unknown", "", "utf-8 ",
                         "UTF-7", "Shift_JIS", "rot13", "idna", "base64", "utf_8_sig", "undefined"]
BYTE_ORDER_MARKS = [codecs.BOM_UTF8, codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE, codecs.BOM_UTF32_LE,
                    codecs.BOM_UTF32_BE, codecs.BOM_UTF8 * 2, b"\xff", b"\xfe\xff\x00"]


def mutate_xml(rng: random.Random, data: bytes) -> bytes:
    """One to four mutations of an XML document, at the byte, text, encoding or tree level."""
    for _ in range(rng.randint(1, 4)):
        data = rng.choice(XML_MUTATIONS)(rng, data)
    return data


def _bytes_level(rng: random.Random, data: bytes) -> bytes:
    data = bytearray(data)
    for _ in range(rng.randint(1, 8)):
        if not data:
            break
        position = rng.randrange(len(data))
        choice = rng.random()
        if choice < 0.4:
            data[position] ^= 1 << rng.randrange(8)
        elif choice < 0.6:
            del data[position:position + rng.randint(1, 40)]
        elif choice < 0.8:
            data[position:position] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 6)))
        else:
            length = rng.randint(1, 200)
            data[position:position] = data[position:position + length]
    return bytes(data)


def _splice(rng: random.Random, data: bytes) -> bytes:
    text = data.decode("utf-8", "surrogateescape")
    for _ in range(rng.randint(1, 5)):
        position = rng.randint(0, len(text))
        cut = rng.choice([0, 0, 1, rng.randint(0, 30)])
        text = text[:position] + rng.choice(FRAGMENTS + VALUES) + text[position + cut:]
    return text.encode("utf-8", "surrogatepass")


def _encoding(rng: random.Random, data: bytes) -> bytes:
    head, declared, body = data.partition(b"?>")
    if not (declared and head.lstrip(codecs.BOM_UTF8).startswith(b"<?xml")):
        body = data
    choice = rng.random()
    if choice < 0.5:
        quote = rng.choice(['"', "'"])
        declaration = (f"<?xml version={quote}1.0{quote}{rng.choice([' ', '  ', chr(9), chr(10)])}"
                       f"encoding {rng.choice(['=', ' = '])} {quote}{rng.choice(ENCODING_DECLARATIONS)}{quote}?>")
        data = declaration.encode() + body
    elif choice < 0.75:
        data = rng.choice(BYTE_ORDER_MARKS) + data
    else:
        codec = rng.choice(["utf-16", "utf-16-le", "utf-32", "latin-1", "cp1252", "utf-8-sig"])
        data = data.decode("utf-8", "replace").encode(codec, "replace")
    return data


def _nesting(rng: random.Random, data: bytes) -> bytes:
    depth = rng.choice([255, 256, 300, 1000, 1000, 1000, 10_000, 100_000])
    name = rng.choice([b"a", b"ssd:Annotations", b"ssc:Annotation"])
    deep = (b"<" + name + b">") * depth + (b"</" + name + b">") * depth
    position = data.find(b"</", len(data) // 2)
    return data[:max(position, 0)] + deep + data[max(position, 0):]


def _huge_attribute(rng: random.Random, data: bytes) -> bytes:
    size = rng.choice([1000, 100_000, 100_000, 100_000, 9_999_000, 10_000_001, 11 << 20])
    position = data.find(b' name="')
    if position < 0:
        return data
    return data[:position] + b' description="' + b"x" * size + b'"' + data[position:]


def _tree_level(rng: random.Random, data: bytes) -> bytes:
    try:
        root = etree.fromstring(data, etree.XMLParser(resolve_entities=False, no_network=True))
    except (etree.XMLSyntaxError, ValueError):
        return _splice(rng, data)
    elements = [e for e in root.iter() if isinstance(e.tag, str)]
    for _ in range(rng.randint(1, 3)):
        element = rng.choice(elements)
        choice = rng.random()
        parent = element.getparent()
        if choice < 0.2 and element.attrib:
            del element.attrib[rng.choice(list(element.attrib))]
        elif choice < 0.45 and element.attrib:
            element.set(rng.choice(list(element.attrib)), _value(rng))
        elif choice < 0.55:
            element.set(rng.choice(["name", "kind", "source", "type", "value", "factor", "offset",
                                    "stepSize", "baseStepSize", "algorithm", "startTime", "stopTime",
                                    "sourceBase", "prefix", "implementation", "fmiVersion",
                                    "valueReference", "causality", "modelIdentifier"]), _value(rng))
        elif choice < 0.65 and parent is not None:
            parent.remove(element)
        elif choice < 0.8 and parent is not None:
            parent.insert(rng.randint(0, len(parent)), _copy(element))
        elif choice < 0.85:
            element.tag = rng.choice([f"{{{SSD}}}Component", f"{{{SSD}}}System", f"{{{SSC}}}Real",
                                      f"{{{SSC}}}Integer", f"{{{SSV}}}Parameter", f"{{{SSD}}}Bogus",
                                      "plain", f"{{{SSC}}}LinearTransformation",
                                      f"{{{SSC}}}BooleanMappingTransformation", "ScalarVariable"])
        elif choice < 0.9:
            element.addprevious(etree.ProcessingInstruction("pi", "data"))
        elif choice < 0.95:
            element.addnext(etree.Comment(" fuzz "))
        else:
            element.text = rng.choice([" x ", "\n", etree.CDATA(" y ")])
    return etree.tostring(root, xml_declaration=rng.random() < 0.8, encoding="UTF-8")


def _copy(element):
    return copy.deepcopy(element)


def _value(rng: random.Random) -> str:
    value = rng.choice(VALUES)
    return value.replace("&#10;", "\n").replace("&#9;", "\t").replace("&#13;", "\r")


XML_MUTATIONS = [_bytes_level] * 4 + [_splice] * 8 + [_encoding] * 4 + [_tree_level] * 12 + \
                [_nesting, _huge_attribute]


# ---------------------------------------------------------------------------------- archives
def write_zip(entries: dict[str, bytes]) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as zipped:
        for name, content in entries.items():
            zipped.writestr(name, content)
    return buffer.getvalue()


def mutate_zip(rng: random.Random, entries: dict[str, bytes]) -> bytes:
    """A zip of `entries` with its entry list or its bytes mutated."""
    choice = rng.random()
    if choice < 0.45:
        return _zip_entries(rng, dict(entries))
    data = write_zip(entries)
    if choice < 0.75:
        return _zip_headers(rng, data)
    return _bytes_level(rng, data)


def _zip_entries(rng: random.Random, entries: dict[str, bytes]) -> bytes:
    buffer = io.BytesIO()
    names = list(entries)
    with zipfile.ZipFile(buffer, "w") as zipped:
        for name in names:
            content = entries[name]
            info = zipfile.ZipInfo(name)
            info.compress_type = rng.choice([zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED, zipfile.ZIP_DEFLATED])
            roll = rng.random()
            if roll < 0.05:
                info.filename = rng.choice(["../" + name, "/" + name, "a/../../" + name, name.replace("/", "\\"),
                                            "C:" + name, name + "/", "./" + name, name.upper(), name + "\0",
                                            "x" * 300 + name, ("d" * 200 + "/") * 30 + name, name + "\u00e9"])
            elif roll < 0.08:
                info.external_attr = rng.choice([0o120777 << 16, 0o040755 << 16, 0o010644 << 16])
            elif roll < 0.1:
                info.flag_bits |= rng.choice([0x1, 0x800, 0x8, 0x40])
            try:
                zipped.writestr(info, content)
            except (ValueError, UnicodeEncodeError, OSError):
                continue
            if roll > 0.97:
                zipped.writestr(zipfile.ZipInfo(name), b"duplicate")
        if rng.random() < 0.3:
            extra = rng.choice(["notes.txt", "resources/extra.fmu", "extra/org.x/y", "SystemStructure.ssd/x",
                                "resources", "dir/", "x.ssv"])
            zipped.writestr(extra, rng.choice([b"", b"x", b"\0" * (2 << 20)]))
    return buffer.getvalue()


def _zip_headers(rng: random.Random, data: bytes) -> bytes:
    """Lie in a local or central header field: sizes, method, flags, name length, offsets."""
    data = bytearray(data)
    signatures = [(b"PK\x03\x04", {6: 2, 8: 2, 18: 4, 22: 4, 26: 2, 28: 2}),
                  (b"PK\x01\x02", {8: 2, 10: 2, 20: 4, 24: 4, 28: 2, 30: 2, 38: 4, 42: 4}),
                  (b"PK\x05\x06", {8: 2, 10: 2, 12: 4, 16: 4, 20: 2})]
    for _ in range(rng.randint(1, 3)):
        signature, fields = rng.choice(signatures)
        positions = [i for i in range(len(data)) if data.startswith(signature, i)]
        if not positions:
            continue
        at = rng.choice(positions)
        offset, width = rng.choice(list(fields.items()))
        if at + offset + width > len(data):
            continue
        value = rng.choice([0, 1, 99, 0xFFFF, 0xFFFFFFFF, 1 << 31, rng.randrange(1 << (8 * width))])
        data[at + offset:at + offset + width] = struct.pack("<I" if width == 4 else "<H",
                                                            value & ((1 << (8 * width)) - 1))
    if rng.random() < 0.2:
        del data[rng.randrange(len(data)):]
    return bytes(data)


# ------------------------------------------------------------------------- command line
def arguments(rng: random.Random) -> list[str]:
    """Options after the scenario of `master validate` or `master run`."""
    numbers = ["0", "-1", "1e-3", "0.1", "nan", "inf", "-inf", "1e309", "1e-320", "abc", "", "1,5", "0x1",
               "1e-300", "1e300", "-1e300", "5e-324", "5"]
    options = []
    for _ in range(rng.randint(0, 4)):
        choice = rng.random()
        if choice < 0.2:
            options += ["--step", rng.choice(numbers)]
        elif choice < 0.35:
            options += ["--stop", rng.choice(numbers)]
        elif choice < 0.45:
            options += ["--algorithm", rng.choice(["jacobi", "gauss-seidel", "newton", ""])]
        elif choice < 0.8:
            target = rng.choice(["gain.k", "clock.t", "gain.u", "faulty.mode", "nobody.k", "gain", "=",
                                 "gain.", ".k", "gain.k.x", "tracker.case", "lqr.enabled", "gain.k\nx",
                                 "gain.\u00e9"])
            options += ["--set", f"{target}={rng.choice(VALUES[:30])}"]
        else:
            options.append(rng.choice(["--quiet", "--every", "--output", "--bogus", "-x", "--",
                                       "--set", "--step=", "--stop=1e-3"]))
    return options
