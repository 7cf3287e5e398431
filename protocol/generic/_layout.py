"""A packet description per chunk, like FlightGear's ``generic-protocol-analyse`` script."""

from __future__ import annotations

from dataclasses import dataclass

from protocol.generic._config import WIRE_SIZE, ChunkType, FooterKind, Section

_WIRE = {
    ChunkType.INT: "i32",
    ChunkType.BOOL: "u8 0/1",
    ChunkType.FLOAT: "f32",
    ChunkType.DOUBLE: "f64",
    ChunkType.FIXED: "i32 = value*65536",
    ChunkType.BYTE: "i8",
}


@dataclass(frozen=True, slots=True)
class LayoutEntry:
    """One row of a packet description.

    ``byte_offset``/``size`` are None where they are not fixed (ASCII fields; anything after a
    binary string). ``wire`` says how the bytes are laid out, byte order included.
    """

    index: int | None
    name: str
    node: str
    type: str
    byte_offset: int | None
    size: int | None
    wire: str
    factor: float
    value_offset: float
    format: str | None


def _word_wire(section: Section) -> str:
    if section.direction == "output":
        return "i16 little-endian (never swapped)"
    return "u16 big-endian" if section.network_order else "i16 little-endian"


def _wire(section: Section, t: ChunkType) -> str:
    order = "big-endian" if section.network_order else "little-endian"
    if t is ChunkType.WORD:
        return _word_wire(section)
    if t is ChunkType.STRING:
        if section.direction == "input":
            return "not read (FlightGear skips binary string input)"
        return f"i32 {order} length + bytes"
    base = _WIRE[t]
    return base if t in (ChunkType.BOOL, ChunkType.BYTE) else f"{base} {order}"


def layout(section: Section) -> list[LayoutEntry]:
    """Rows for every chunk, then the footer (binary output) or padding (binary input)."""
    rows: list[LayoutEntry] = []
    pos: int | None = 0
    for c in section.chunks:
        fmt = None if section.binary_mode else c.format.decode("latin-1")
        if not section.binary_mode:
            rows.append(
                LayoutEntry(
                    c.index, c.name, c.node, c.type.value, None, None, "ASCII field", c.factor, c.offset, fmt
                )
            )
            continue
        size: int | None = WIRE_SIZE[c.type]
        if c.type is ChunkType.STRING and section.direction == "output":
            size = None
        rows.append(
            LayoutEntry(
                c.index,
                c.name,
                c.node,
                c.type.value,
                pos,
                size,
                _wire(section, c.type),
                c.factor,
                c.offset,
                fmt,
            )
        )
        pos = None if pos is None or size is None else pos + size
    if section.binary_mode and section.direction == "output" and section.footer is not FooterKind.NONE:
        what = (
            "payload length"
            if section.footer is FooterKind.LENGTH
            else f"magic 0x{section.footer_value & 0xFFFFFFFF:08x}"
        )
        order = "big-endian" if section.network_order else "little-endian"
        rows.append(LayoutEntry(None, "(footer)", "", "int", pos, 4, f"i32 {order} {what}", 1.0, 0.0, None))
    if section.binary_mode and section.direction == "input":
        pad = section.record_length - section.chunk_bytes
        if pad:
            rows.append(
                LayoutEntry(
                    None,
                    "(record_length padding)",
                    "",
                    "pad",
                    section.chunk_bytes,
                    pad,
                    "ignored bytes",
                    1.0,
                    0.0,
                    None,
                )
            )
    return rows


def describe(section: Section) -> str:
    """A printable table of :func:`layout` (for the CLI's ``protocol show``)."""
    lines = [f"{section.source} {section.direction} ({'binary' if section.binary_mode else 'ASCII'})"]
    lines.append(f"{'off':>5} {'size':>4}  {'type':<7} {'wire':<34} {'factor':>8} {'offset':>8}  node")
    for r in layout(section):
        off = "" if r.byte_offset is None else str(r.byte_offset)
        size = "" if r.size is None else str(r.size)
        wire = r.wire if r.format is None else f"format {r.format!r}"
        numbers = f"{r.factor:>8g} {r.value_offset:>8g}"
        lines.append(f"{off:>5} {size:>4}  {r.type:<7} {wire:<34} {numbers}  {r.node or r.name}")
    return "\n".join(lines)
