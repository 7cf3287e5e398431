"""Binary mode: FlightGear's ``gen_message_binary`` / ``parse_message_binary`` and their inverses.

This is the readable per-chunk reference path (``reference_encode`` / ``reference_decode``): each
function states FlightGear's rule for one type. A codec's ``encode`` / ``decode`` attributes are the
functions its ``Direction`` calls: the reference path, unless the ``Direction`` was built with a
faster ``speed`` and ``_binary_fast.accelerate`` set generated ones (checked against these by the
tests).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Mapping
from typing import Any

from protocol.errors import LocalProtocolError, RemoteProtocolError
from protocol.generic._cnum import f32, trunc_int
from protocol.generic._config import MAX_MSG_SIZE, WIRE_SIZE, Chunk, ChunkType, FooterKind, Section
from protocol.generic._values import (
    Value,
    check_keys,
    decode_string,
    get_bool,
    get_double,
    get_float,
    get_string,
    lookup,
    required_keys,
    update,
    value_keys,
)
from protocol.generic._wrappers import UNWRAP, WRAP

# struct codes; word is special-cased (host order on output, unsigned big-endian on network input).
CODE = {
    ChunkType.INT: "i",
    ChunkType.BOOL: "?",
    ChunkType.FLOAT: "f",
    ChunkType.DOUBLE: "d",
    ChunkType.FIXED: "i",
    ChunkType.BYTE: "b",
    ChunkType.WORD: "h",
}
INT_RANGE = {
    ChunkType.INT: (-(2**31), 2**31 - 1, "int32"),
    ChunkType.FIXED: (-(2**31), 2**31 - 1, "int32 (value*65536)"),
    ChunkType.BYTE: (-128, 127, "int8"),
    ChunkType.WORD: (-32768, 32767, "int16"),
}


def is_identity(chunk: Chunk) -> bool:
    """factor 1 and offset +0: FlightGear's arithmetic leaves the value alone (but -0.0 → +0.0)."""
    return chunk.factor == 1.0 and chunk.offset == 0.0 and math.copysign(1.0, chunk.offset) > 0


def swap16(v: int) -> int:
    """Byte-swap a 16-bit pattern (0..65535)."""
    return ((v & 0xFF) << 8) | ((v >> 8) & 0xFF)


def signed16(v: int) -> int:
    return v - 0x10000 if v >= 0x8000 else v


def wire_int(chunk: Chunk, x: float, scale: float = 1.0) -> int:
    """C's double-to-integer conversion (truncation) where it is defined; out of range is our misuse."""
    lo, hi, what = INT_RANGE[chunk.type]
    v = trunc_int(x * scale if scale != 1.0 else x, lo, hi)
    if v is None:
        raise LocalProtocolError(
            f"{chunk.label}: value {x!r} is outside the {what} range of a {chunk.type.value} chunk "
            f"(FlightGear's conversion is undefined there)"
        )
    return v


def out_item(chunk: Chunk, value: Value) -> float | int | bool:
    """The number FlightGear packs for one non-string chunk (gen_message_binary)."""
    t = chunk.type
    if t is ChunkType.BOOL:
        return get_bool(value, chunk)  # written as one byte 0/1, no factor or offset
    if t is ChunkType.DOUBLE:
        return chunk.offset + get_double(value, chunk) * chunk.factor
    # int, fixed, byte and word read the property through getFloatValue (float32).
    x = chunk.offset + get_float(value, chunk) * chunk.factor
    if t is ChunkType.FLOAT:
        return f32(x)
    if t is ChunkType.FIXED:
        return wire_int(chunk, x, 65536.0)
    return wire_int(chunk, x)


def _header(section: Section) -> str:
    return ">" if section.network_order else "<"


class BinaryOutput:
    """FlightGear's binary output: ``encode`` is what it sends, ``decode`` what a receiver recovers."""

    def __init__(self, section: Section) -> None:
        self.section = section
        self.keys = value_keys(section)
        self.required = required_keys(section)
        self.e = _header(section)  # struct byte-order prefix
        self.has_footer = section.footer is not FooterKind.NONE
        self.wrap = WRAP.get(section.wrapper or "")
        self.unwrap = UNWRAP.get(section.wrapper or "")
        self.has_strings = any(c.type is ChunkType.STRING for c in section.chunks)
        self.record_size: int | None = None if self.has_strings else section.chunk_bytes
        self.encode: Callable[[Mapping[str, Value]], bytes] = self.reference_encode
        self.decode: Callable[[bytes], dict[str, Value]] = self.reference_decode
        self.encode_sources: Callable[[tuple[Any, ...], tuple[Value, ...]], bytes] | None = None
        """``RawCodec.encode_sources`` where the C codec fronts this section (``_binary_fast``)."""
        self.decode_tuple: Callable[[bytes], tuple[Value, ...] | None] | None = None
        """``RawCodec.decode_tuple``, likewise."""

    # -- reference path -------------------------------------------------------------------------
    def chunk_bytes(self, chunk: Chunk, value: Value) -> bytes:
        """One chunk's bytes exactly as FlightGear writes them."""
        if chunk.type is ChunkType.STRING:
            data = get_string(value, chunk)
            if self.section.network_order and data:
                raise LocalProtocolError(
                    f"{chunk.label}: FlightGear copies a byte-swapped length for a string in network "
                    f"byte order and overruns its buffer; use <byte_order>host</byte_order>"
                )
            return struct.pack(self.e + "i", len(data)) + data
        if chunk.type is ChunkType.WORD:
            return struct.pack("<h", out_item(chunk, value))  # never swapped: host order
        return struct.pack(self.e + CODE[chunk.type], out_item(chunk, value))

    def finish(self, payload: bytes) -> bytes:
        """Footer (same byte order as the chunks), then the wrapper, as gen_message_binary ends."""
        section = self.section
        if section.footer is FooterKind.LENGTH:
            payload += struct.pack(self.e + "i", len(payload))
        elif section.footer is FooterKind.MAGIC:
            payload += struct.pack(self.e + "i", section.footer_value)
        if self.wrap is not None:
            payload = self.wrap(payload)
        if len(payload) > MAX_MSG_SIZE:
            raise LocalProtocolError(
                f"{section.source} output: {len(payload)} bytes overflow "
                f"FlightGear's {MAX_MSG_SIZE}-byte buffer"
            )
        return payload

    def reference_encode(self, values: Mapping[str, Value]) -> bytes:
        """Reference path of :meth:`encode`."""
        check_keys(self.section, values, self.keys)
        parts = [self.chunk_bytes(c, lookup(self.section, c, values)) for c in self.section.chunks]
        return self.finish(b"".join(parts))

    def _unframe(self, data: bytes) -> bytes:
        if self.unwrap is not None:
            data = self.unwrap(data)
        if not self.has_footer:
            return data
        if len(data) < 4:
            raise RemoteProtocolError(
                f"{self.section.source} output: {len(data)} bytes cannot hold the footer"
            )
        payload, (footer,) = data[:-4], struct.unpack(self.e + "i", data[-4:])
        expected = len(payload) if self.section.footer is FooterKind.LENGTH else self.section.footer_value
        if footer != expected:
            what = "length footer" if self.section.footer is FooterKind.LENGTH else "magic"
            raise RemoteProtocolError(
                f"{self.section.source} output: bad {what} 0x{footer & 0xFFFFFFFF:08x}, "
                f"expected 0x{expected & 0xFFFFFFFF:08x}"
            )
        return payload

    def _size_error(self, got: int) -> RemoteProtocolError:
        assert self.record_size is not None
        footer = " + 4-byte footer" if self.has_footer else ""
        return RemoteProtocolError(
            f"{self.section.source} output: expected {self.record_size} bytes{footer}, received {got}"
        )

    def reference_decode(self, data: bytes) -> dict[str, Value]:
        """Reference path of :meth:`decode`."""
        payload = self._unframe(bytes(data))
        if self.record_size is not None and len(payload) != self.record_size:
            raise self._size_error(len(payload))
        pos, result = 0, {}
        for chunk in self.section.chunks:
            value, pos = self._read_chunk(chunk, payload, pos)
            if chunk.key is not None and chunk.factor != 0.0:
                result[chunk.key] = value
        if pos != len(payload):
            raise RemoteProtocolError(
                f"{self.section.source} output: {len(payload) - pos} bytes after the last chunk"
            )
        return result

    def _read_chunk(self, chunk: Chunk, payload: bytes, pos: int) -> tuple[Value, int]:
        if chunk.type is ChunkType.STRING:
            if pos + 4 > len(payload):
                raise RemoteProtocolError(f"{chunk.label}: datagram ends inside the string length")
            (n,) = struct.unpack_from(self.e + "i", payload, pos)
            if n < 0 or pos + 4 + n > len(payload):
                raise RemoteProtocolError(f"{chunk.label}: string length {n} overruns the datagram")
            return decode_string(payload[pos + 4 : pos + 4 + n]), pos + 4 + n
        size = WIRE_SIZE[chunk.type]
        if pos + size > len(payload):
            raise RemoteProtocolError(f"{chunk.label}: datagram ends inside this chunk")
        code = "<h" if chunk.type is ChunkType.WORD else self.e + CODE[chunk.type]
        (raw,) = struct.unpack_from(code, payload, pos)
        return invert_output(chunk, raw), pos + size


def invert_output(chunk: Chunk, raw: float | int | bool) -> Value:
    """A receiver's inverse of FlightGear's ``offset + factor * value`` for one wire value."""
    if chunk.type is ChunkType.BOOL:
        return bool(raw)
    if chunk.type is ChunkType.FIXED:
        raw = raw / 65536.0
    if is_identity(chunk):
        return raw
    return (raw - chunk.offset) / chunk.factor


def in_item(chunk: Chunk, value: Value, network: bool) -> float | int | bool:
    """The wire number that FlightGear's input rule ``offset + factor * x`` turns into ``value``."""
    if chunk.type is ChunkType.BOOL:
        return get_bool(value, chunk)
    if chunk.factor == 0.0:
        return 0  # FlightGear sets the offset whatever arrives
    x = (get_double(value, chunk) - chunk.offset) / chunk.factor
    if chunk.type is ChunkType.DOUBLE:
        return x
    if chunk.type is ChunkType.FLOAT:
        return f32(x)
    return _round_wire(chunk, x, network)


def _round_wire(chunk: Chunk, x: float, network: bool) -> int:
    scale = 65536.0 if chunk.type is ChunkType.FIXED else 1.0
    lo, hi, what = INT_RANGE[chunk.type]
    if chunk.type is ChunkType.WORD and network:
        lo, hi, what = 0, 65535, "uint16 (FlightGear reads a network-order word unsigned)"
    try:
        n = round(x * scale)
    except (OverflowError, ValueError):
        n = None
    if n is None or not lo <= n <= hi:
        raise LocalProtocolError(f"{chunk.label}: value needs wire value {x!r}, outside the {what} range")
    return n


class BinaryInput:
    """FlightGear's binary input: ``decode`` is what it sets, ``encode`` a record it reads back."""

    def __init__(self, section: Section) -> None:
        self.section = section
        self.keys = value_keys(section)
        self.required = required_keys(section)
        self.e = _header(section)  # struct byte-order prefix
        self.record_size = section.record_length
        self.fields = tuple(c for c in section.chunks if c.type is not ChunkType.STRING)
        pad = self.record_size - section.chunk_bytes
        codes = "".join(self._code(c) for c in self.fields) + (f"{pad}x" if pad else "")
        self.struct = struct.Struct(self.e + codes)
        self.encode: Callable[[Mapping[str, Value]], bytes] = self.reference_encode
        self.decode: Callable[[bytes, Mapping[str, Value] | None], dict[str, Value]] = self.reference_decode

    def _code(self, chunk: Chunk) -> str:
        if chunk.type is ChunkType.WORD and self.section.network_order:
            return "H"  # sg_bswap_16 returns uint16_t: a network-order word reads unsigned
        return CODE[chunk.type]

    def reference_encode(self, values: Mapping[str, Value]) -> bytes:
        """Reference path of :meth:`encode` (string chunks carry nothing: FlightGear skips them)."""
        check_keys(self.section, values, self.keys)
        net = self.section.network_order
        items = [in_item(c, lookup(self.section, c, values), net) for c in self.fields]
        return self.struct.pack(*items)

    def reference_decode(self, data: bytes, current: Mapping[str, Value] | None = None) -> dict[str, Value]:
        """Reference path of :meth:`decode`: ``parse_message_binary`` then ``updateValue`` per chunk."""
        raw = self.unpack(data)
        state: dict[str, Value] = {}
        cur = current or {}
        for chunk, wire in zip(self.fields, raw, strict=True):
            received: float | int | bool = wire
            if chunk.type is ChunkType.FIXED:
                received = f32(float(wire)) / 65536.0  # (float)tmp32 / 65536.0f
            node = chunk.node
            before = chunk.const if chunk.const is not None else state.get(node, cur.get(node))
            new = update(chunk, received, before)
            if chunk.key is not None:
                state[node] = new
        return state

    def unpack(self, data: bytes) -> tuple[Any, ...]:
        n = len(data)
        if n < self.record_size:
            raise RemoteProtocolError(
                f"{self.section.source} input: received binary record of unexpected size, "
                f"expected: {self.record_size} but received: {n}"
            )
        # A longer UDP datagram is cut to the record length by recv() and accepted.
        return self.struct.unpack_from(data)
