"""Reading a generic-protocol XML file the way FlightGear 2020.3's ``FGGeneric::read_config`` does.

Parsing is safe (defusedxml: no entity expansion, no external entities). Values are taken from
the first element of each name, text verbatim (SimGear does not trim), and converted with
SimGear's property getters (``getBoolValue``: "true" or strtod != 0; ``getDoubleValue``: strtod;
``getIntValue``: atoi). Every default and keyword rule below is FlightGear's.
"""

from __future__ import annotations

import enum
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import defusedxml.ElementTree as SafeET
from defusedxml import DefusedXmlException

from protocol.errors import LocalProtocolError
from protocol.generic._cnum import atoi, strtod, strtol0, wrap_int32

# strutils::unescape: single-character escapes.
_SIMPLE_ESCAPES = {"\\": "\\", "n": "\n", "r": "\r", "t": "\t", "v": "\v", "f": "\f", "a": "\a", "b": "\b"}
_HEX = "0123456789abcdefABCDEF"
_OCT = "01234567"

# read_config's whole-value separator keywords.
SEPARATOR_KEYWORDS = {
    b"newline": b"\n",
    b"tab": b"\t",
    b"space": b" ",
    b"formfeed": b"\f",
    b"carriagereturn": b"\r",
    b"verticaltab": b"\v",
}


class ChunkType(enum.Enum):
    """The chunk types FlightGear knows; anything else in ``<type>`` means INT."""

    INT = "int"
    BOOL = "bool"
    FLOAT = "float"
    DOUBLE = "double"
    STRING = "string"
    FIXED = "fixed"
    BYTE = "byte"
    WORD = "word"


_TYPE_NAMES = {t.value: t for t in ChunkType} | {"boolean": ChunkType.BOOL}

# Bytes each type adds to FlightGear's binary record length (strings count 0).
WIRE_SIZE = {
    ChunkType.INT: 4,
    ChunkType.BOOL: 1,
    ChunkType.FLOAT: 4,
    ChunkType.DOUBLE: 8,
    ChunkType.STRING: 0,
    ChunkType.FIXED: 4,
    ChunkType.BYTE: 1,
    ChunkType.WORD: 2,
}


MAX_MSG_SIZE = 16384  # FG_MAX_MSG_SIZE: FlightGear's whole message buffer


class FooterKind(enum.Enum):
    """``binary_footer``: none, the payload length, or a magic number."""

    NONE = "none"
    LENGTH = "length"
    MAGIC = "magic"


@dataclass(frozen=True, slots=True)
class Chunk:
    """One ``<chunk>`` as FlightGear reads it (defaults filled in, strings unescaped)."""

    index: int
    name: str
    node: str
    const: str | None
    type: ChunkType
    type_text: str
    format: bytes
    factor: float
    offset: float
    min: float
    max: float
    wrap: bool
    relative: bool
    source: str = "<string>"

    @property
    def key(self) -> str | None:
        """The property path a value is keyed by; None for a ``const`` chunk (it has no property)."""
        return None if self.const is not None else self.node

    @property
    def label(self) -> str:
        """How error messages name this chunk."""
        name = f" {self.name!r}" if self.name else ""
        return f"{self.source}: chunk {self.index}{name} (node {self.node!r})"


@dataclass(frozen=True, slots=True)
class Section:
    """One ``<output>`` or ``<input>`` section, with FlightGear's effective settings."""

    source: str
    direction: str
    binary_mode: bool
    chunks: tuple[Chunk, ...]
    # ASCII mode
    preamble: bytes = b""
    postamble: bytes = b""
    var_sep_string: bytes = b""
    var_separator: bytes = b""
    line_sep_string: bytes = b""
    line_separator: bytes = b""
    # binary mode
    footer_text: str | None = None
    footer: FooterKind = FooterKind.NONE
    footer_value: int = 0
    byte_order_text: str | None = None
    network_order: bool = True
    record_length_text: str | None = None
    wrapper_text: str | None = None
    wrapper: str | None = None
    rejected: str | None = None

    @property
    def chunk_bytes(self) -> int:
        """Sum of the chunks' binary sizes (FlightGear's computed record length)."""
        return sum(WIRE_SIZE[c.type] for c in self.chunks)

    @property
    def record_length(self) -> int:
        """Bytes FlightGear's binary input reads per record (``record_length`` raised to the chunks)."""
        size = self.chunk_bytes
        if self.record_length_text is None:
            return size
        configured = atoi(self.record_length_text)
        return size if configured == -1 or configured < size else configured


def unescape(text: str) -> bytes:
    """SimGear 2020.3 ``strutils::unescape`` of the file's UTF-8 text, giving the bytes FlightGear uses.

    ``\\\\ \\n \\r \\t \\v \\f \\a \\b``; ``\\x`` takes any number of hex digits (low byte kept; none
    gives NUL); ``\\o`` takes up to three octal digits; any other ``\\c`` gives ``c``; a trailing
    backslash (or ``\\x`` at the end) is dropped.
    """
    src = text.encode("utf-8", "surrogateescape")
    out = bytearray()
    i, n = 0, len(src)
    while i < n:
        c = src[i]
        i += 1
        if c != 0x5C:  # backslash
            out.append(c)
            continue
        if i >= n:
            break
        c = src[i]
        if chr(c) in _SIMPLE_ESCAPES:
            out += _SIMPLE_ESCAPES[chr(c)].encode("latin-1")
            i += 1
        elif c == 0x78:  # x
            i += 1
            if i >= n:
                break
            j = i
            while j < n and chr(src[j]) in _HEX:
                j += 1
            out.append(int(src[i:j], 16) & 0xFF if j > i else 0)
            i = j
        elif chr(c) in _OCT:
            j = i + 1
            while j < n and j < i + 3 and chr(src[j]) in _OCT:
                j += 1
            out.append(int(src[i:j], 8) & 0xFF)
            i = j
        else:
            out.append(c)
            i += 1
    return bytes(out)


def separator(raw_text: str) -> bytes:
    """Unescape, then map a whole-value keyword (``newline``, ``tab`` …) to its character."""
    text = unescape(raw_text)
    return SEPARATOR_KEYWORDS.get(text, text)


def sg_bool(text: str) -> bool:
    """SimGear ``getBoolValue`` of a string node: exactly "true", or a non-zero number."""
    return text == "true" or strtod(text) != 0.0


def _child(elem: ET.Element, name: str) -> ET.Element | None:
    return elem.find(name)


def _text(elem: ET.Element | None) -> str:
    # A leaf's text, verbatim; an element with child elements has no string value in SimGear.
    if elem is None or len(elem):
        return ""
    return elem.text or ""


def _opt_text(elem: ET.Element, name: str) -> str | None:
    child = _child(elem, name)
    return None if child is None else _text(child)


def _number(elem: ET.Element, name: str, default: float) -> float:
    text = _opt_text(elem, name)
    return default if text is None else strtod(text)


def _flag(elem: ET.Element, name: str) -> bool:
    text = _opt_text(elem, name)
    return False if text is None else sg_bool(text)


def _read_chunk(elem: ET.Element, index: int, source: str) -> Chunk:
    type_text = _opt_text(elem, "type") or ""
    fmt = _opt_text(elem, "format")
    node = _opt_text(elem, "node")
    return Chunk(
        index=index,
        name=_opt_text(elem, "name") or "",
        node="/null" if node is None else node,
        const=_opt_text(elem, "const"),
        type=_TYPE_NAMES.get(type_text, ChunkType.INT),
        type_text=type_text,
        format=unescape("%d" if fmt is None else fmt),
        factor=_number(elem, "factor", 1.0),
        offset=_number(elem, "offset", 0.0),
        min=_number(elem, "min", 0.0),
        max=_number(elem, "max", 0.0),
        wrap=_flag(elem, "wrap"),
        relative=_flag(elem, "relative"),
        source=source,
    )


def _ascii_section(elem: ET.Element, direction: str, source: str, chunks: tuple[Chunk, ...]) -> Section:
    var_sep_string = unescape(_opt_text(elem, "var_separator") or "")
    # FlightGear bug: the carriagereturn keyword is assigned to var_sep_string, so var_separator
    # keeps its initial empty value (the emptiness check below still sees "\r" and passes).
    if var_sep_string == b"carriagereturn":
        var_sep_string, var_separator = b"\r", b""
    else:
        var_separator = SEPARATOR_KEYWORDS.get(var_sep_string, var_sep_string)
    line_sep_string = unescape(_opt_text(elem, "line_separator") or "")
    line_separator = SEPARATOR_KEYWORDS.get(line_sep_string, line_sep_string)
    if direction == "input" and not line_separator.endswith(b"\n"):
        # FGGeneric::reinit appends a newline to an input line separator that lacks one.
        line_separator += b"\n"
    rejected = None
    if len(chunks) > 1 and not var_sep_string:
        rejected = "'var_separator' must not be empty for protocols with more than one chunk per line"
    return Section(
        source=source,
        direction=direction,
        binary_mode=False,
        chunks=chunks,
        preamble=unescape(_opt_text(elem, "preamble") or ""),
        postamble=unescape(_opt_text(elem, "postamble") or ""),
        var_sep_string=var_sep_string,
        var_separator=var_separator,
        line_sep_string=line_sep_string,
        line_separator=line_separator,
        rejected=rejected,
    )


def _footer(text: str | None, source: str) -> tuple[FooterKind, int]:
    if text is None or text == "none":
        return FooterKind.NONE, 0
    if text == "length":
        return FooterKind.LENGTH, 0
    if text[:5] == "magic":
        if len(text) < 6:
            # std::string::substr(6) on "magic" throws out_of_range: FlightGear aborts.
            raise LocalProtocolError(f"{source}: binary_footer 'magic' needs ',N' (FlightGear aborts on it)")
        return FooterKind.MAGIC, wrap_int32(strtol0(text[6:]))
    return FooterKind.NONE, 0  # FlightGear: alert "Unknown ... footer", no footer


def _binary_section(elem: ET.Element, direction: str, source: str, chunks: tuple[Chunk, ...]) -> Section:
    footer_text = _opt_text(elem, "binary_footer")
    footer, footer_value = _footer(footer_text, source)
    byte_order_text = _opt_text(elem, "byte_order")
    wrapper_text = _opt_text(elem, "wrapper")
    return Section(
        source=source,
        direction=direction,
        binary_mode=True,
        chunks=chunks,
        footer_text=footer_text,
        footer=footer,
        footer_value=footer_value,
        byte_order_text=byte_order_text,
        # Only "host" switches the swap off; any unknown value keeps network order.
        network_order=byte_order_text != "host",
        record_length_text=_opt_text(elem, "record_length"),
        wrapper_text=wrapper_text,
        wrapper=wrapper_text if wrapper_text in ("kiss", "stxetx") else None,
    )


def read_section(elem: ET.Element, direction: str, source: str) -> Section:
    """One ``<output>``/``<input>`` element to a :class:`Section` (FlightGear's read_config)."""
    chunks = tuple(_read_chunk(c, i, source) for i, c in enumerate(elem.findall("chunk")))
    if _flag(elem, "binary_mode"):
        return _binary_section(elem, direction, source, chunks)
    return _ascii_section(elem, direction, source, chunks)


def parse_root(text: str | bytes, source: str) -> ET.Element:
    """Parse XML safely; the root must be a ``PropertyList`` as SimGear's readProperties demands."""
    try:
        root: ET.Element = SafeET.fromstring(text)
    except DefusedXmlException as exc:
        raise LocalProtocolError(f"{source}: forbidden XML construct ({exc})") from exc
    except (ET.ParseError, LookupError, ValueError) as exc:  # LookupError: unknown declared encoding
        raise LocalProtocolError(f"{source}: not well-formed XML ({exc})") from exc
    if root.tag != "PropertyList":
        raise LocalProtocolError(f"{source}: root element is <{root.tag}>, expected <PropertyList>")
    return root
