"""Binary mode: FlightGear's ``gen_message_binary`` / ``parse_message_binary`` and their inverses.

Each direction has a readable per-chunk reference path (``*_slow``), which states FlightGear's rule
for every type, and, when it has no string chunk, a generated fast path over one precompiled
``struct.Struct`` that the tests check against the reference path. The fast path falls back to the
reference path for anything unusual (a missing or extra key, a str value, an overflow), so errors
always come from one place.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Mapping
from typing import Any

from protocol.errors import LocalProtocolError, RemoteProtocolError
from protocol.generic._cnum import cvtt_int32, f32, trunc_int
from protocol.generic._codegen import compile_function
from protocol.generic._config import WIRE_SIZE, Chunk, ChunkType, FooterKind, Section
from protocol.generic._values import (
    Value,
    decode_string,
    get_bool,
    get_double,
    get_float,
    get_string,
    normalize_periodic,
    update,
)
from protocol.generic._wrappers import UNWRAP, WRAP

MAX_MSG_SIZE = 16384  # FG_MAX_MSG_SIZE: FlightGear's whole message buffer
FAST_ERRORS = (KeyError, TypeError, ValueError, OverflowError, struct.error)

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
_ROOT_VALUE = ""  # an empty <node/> is the root node: reads as 0, false or ""


def is_identity(chunk: Chunk) -> bool:
    """factor 1 and offset +0: FlightGear's arithmetic leaves the value alone (but -0.0 → +0.0)."""
    return chunk.factor == 1.0 and chunk.offset == 0.0 and math.copysign(1.0, chunk.offset) > 0


def swap16(v: int) -> int:
    """Byte-swap a 16-bit pattern (0..65535)."""
    return ((v & 0xFF) << 8) | ((v >> 8) & 0xFF)


def signed16(v: int) -> int:
    return v - 0x10000 if v >= 0x8000 else v


def value_keys(section: Section) -> frozenset[str]:
    """Property paths that encode accepts (every non-const chunk's node)."""
    return frozenset(c.node for c in section.chunks if c.const is None)


def required_keys(section: Section) -> frozenset[str]:
    """Property paths that encode needs (the root node ``""`` is optional: it reads as 0)."""
    return frozenset(k for k in value_keys(section) if k != "")


def lookup(section: Section, chunk: Chunk, values: Mapping[str, Value]) -> Value:
    """The value FlightGear's chunk reads: its const, the root's empty value, or the property."""
    if chunk.const is not None:
        return chunk.const
    if chunk.node == "":
        return values.get("", _ROOT_VALUE)
    try:
        return values[chunk.node]
    except KeyError:
        raise LocalProtocolError(f"{section.direction}: missing value for {chunk.label}") from None


def check_keys(section: Section, values: Mapping[str, Value], known: frozenset[str]) -> None:
    """Unknown property paths are our misuse: say which, and what the direction carries."""
    extra = sorted(str(k) for k in values if k not in known)
    if extra:
        raise LocalProtocolError(
            f"{section.source} {section.direction}: unknown propert{'ies' if len(extra) > 1 else 'y'} "
            f"{', '.join(map(repr, extra))}; this direction carries {sorted(known)}"
        )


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
        self._required = required_keys(section)
        self._e = _header(section)
        self._footer = section.footer is not FooterKind.NONE
        self._wrap = WRAP.get(section.wrapper or "")
        self._unwrap = UNWRAP.get(section.wrapper or "")
        self.has_strings = any(c.type is ChunkType.STRING for c in section.chunks)
        self.record_size: int | None = None if self.has_strings else section.chunk_bytes
        self.encode: Callable[[Mapping[str, Value]], bytes] = self.encode_slow
        self.decode: Callable[[bytes], dict[str, Value]] = self.decode_slow
        if not self.has_strings:
            self._compile()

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
            return struct.pack(self._e + "i", len(data)) + data
        if chunk.type is ChunkType.WORD:
            return struct.pack("<h", out_item(chunk, value))  # never swapped: host order
        return struct.pack(self._e + CODE[chunk.type], out_item(chunk, value))

    def finish(self, payload: bytes) -> bytes:
        """Footer (same byte order as the chunks), then the wrapper, as gen_message_binary ends."""
        section = self.section
        if section.footer is FooterKind.LENGTH:
            payload += struct.pack(self._e + "i", len(payload))
        elif section.footer is FooterKind.MAGIC:
            payload += struct.pack(self._e + "i", section.footer_value)
        if self._wrap is not None:
            payload = self._wrap(payload)
        if len(payload) > MAX_MSG_SIZE:
            raise LocalProtocolError(
                f"{section.source} output: {len(payload)} bytes overflow "
                f"FlightGear's {MAX_MSG_SIZE}-byte buffer"
            )
        return payload

    def encode_slow(self, values: Mapping[str, Value]) -> bytes:
        """Reference path of :meth:`encode`."""
        check_keys(self.section, values, self.keys)
        parts = [self.chunk_bytes(c, lookup(self.section, c, values)) for c in self.section.chunks]
        return self.finish(b"".join(parts))

    def _unframe(self, data: bytes) -> bytes:
        if self._unwrap is not None:
            data = self._unwrap(data)
        if not self._footer:
            return data
        if len(data) < 4:
            raise RemoteProtocolError(
                f"{self.section.source} output: {len(data)} bytes cannot hold the footer"
            )
        payload, (footer,) = data[:-4], struct.unpack(self._e + "i", data[-4:])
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
        footer = " + 4-byte footer" if self._footer else ""
        return RemoteProtocolError(
            f"{self.section.source} output: expected {self.record_size} bytes{footer}, received {got}"
        )

    def decode_slow(self, data: bytes) -> dict[str, Value]:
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
            (n,) = struct.unpack_from(self._e + "i", payload, pos)
            if n < 0 or pos + 4 + n > len(payload):
                raise RemoteProtocolError(f"{chunk.label}: string length {n} overruns the datagram")
            return decode_string(payload[pos + 4 : pos + 4 + n]), pos + 4 + n
        size = WIRE_SIZE[chunk.type]
        if pos + size > len(payload):
            raise RemoteProtocolError(f"{chunk.label}: datagram ends inside this chunk")
        code = "<h" if chunk.type is ChunkType.WORD else self._e + CODE[chunk.type]
        (raw,) = struct.unpack_from(code, payload, pos)
        return invert_output(chunk, raw), pos + size

    # -- fast path ------------------------------------------------------------------------------
    def _compile(self) -> None:
        section = self.section
        codes = "".join(
            ("H" if section.network_order else "h") if c.type is ChunkType.WORD else CODE[c.type]
            for c in section.chunks
        )
        ns: dict[str, Any] = {
            "_pack": struct.Struct(self._e + codes).pack,
            "_unpack_from": struct.Struct(self._e + codes).unpack_from,
            "_slow_encode": self.encode_slow,
            "_slow_decode": self.decode_slow,
            "_finish": self.finish,
            "_f32": f32,
            "_swap16": swap16,
            "_signed16": signed16,
            "_unwrap": self._unwrap,
            "_ERRORS": FAST_ERRORS,
        }
        self.encode = self._compile_encode(ns)
        self.decode = self._compile_decode(ns)

    def _compile_encode(self, ns: dict[str, Any]) -> Callable[[Mapping[str, Value]], bytes]:
        args = []
        for i, c in enumerate(self.section.chunks):
            ns[f"_o{i}"], ns[f"_f{i}"] = c.offset, c.factor
            ns[f"_c{i}"] = lambda v, c=c: out_item(c, v)
            # A const chunk or the root node reads a fixed value, not one from the mapping.
            ns[f"_v{i}"] = c.const if c.const is not None else _ROOT_VALUE
            v = f"v[{c.node!r}]" if c.const is None and c.node != "" else f"_v{i}"
            args.append(_encode_expr(c, i, v, self.section.network_order))
        pack = f"_pack({', '.join(args)})" if args else "b''"
        body = [
            f"if len(v) == {len(self._required)}:",
            "    try:",
            f"        payload = {pack}",
            "    except _ERRORS:",
            "        pass",
        ]
        if any(c.type is ChunkType.FLOAT for c in self.section.chunks):
            # A tiny negative double rounds to float32 -0.0, which FlightGear's "0 + x" makes +0.0;
            # such a datagram (or any holding the -0.0f pattern) takes the exact reference path.
            ns["_NEGZ"] = struct.pack(self._e + "f", -0.0)
            body += ["    else:", "        if _NEGZ not in payload:", "            return _finish(payload)"]
        else:
            body += ["    else:", "        return _finish(payload)"]
        body.append("return _slow_encode(v)")
        return compile_function("encode", "v", body, ns)

    def _compile_decode(self, ns: dict[str, Any]) -> Callable[[bytes], dict[str, Value]]:
        size = self.section.chunk_bytes
        items = [
            f"{c.key!r}: {_decode_expr(c, i, self.section.network_order)}"
            for i, c in enumerate(self.section.chunks)
            if c.key is not None and c.factor != 0.0
        ]
        if self._footer:
            magic = self.section.footer is FooterKind.MAGIC
            ns["_FOOT"] = struct.pack(self._e + "i", self.section.footer_value if magic else size)
            check = f"len(p) != {size + 4} or p[{size}:] != _FOOT"
        else:
            check = f"len(p) != {size}"
        body = [
            "p = _unwrap(d)" if self._unwrap is not None else "p = d",
            f"if {check}:",
            "    return _slow_decode(d)",  # says precisely what is wrong
            "w = _unpack_from(p)",
            "return {" + ", ".join(items) + "}",
        ]
        return compile_function("decode", "d", body, ns)


def _encode_expr(c: Chunk, i: int, v: str, network: bool) -> str:
    """Inline expression for one chunk's packed value; equal to :func:`out_item` (tests check)."""
    if c.const is None and c.type is ChunkType.DOUBLE:
        return f"_o{i} + {v} * _f{i}"
    if c.const is None and c.type is ChunkType.FLOAT:
        # float32(0 + float32(x) * 1) is float32(x) but for -0.0; the struct's 'f' does the rounding.
        return f"{v} + 0.0" if is_identity(c) else f"_o{i} + _f32({v}) * _f{i}"
    if c.const is None and c.type is ChunkType.BOOL:
        return f"({v} if {v}.__class__ is bool else _c{i}({v}))"
    if c.type is ChunkType.WORD and network:
        return f"_swap16(_c{i}({v}) & 0xFFFF)"  # FlightGear never swaps a word: write host order
    return f"_c{i}({v})"


def _decode_expr(c: Chunk, i: int, network: bool) -> str:
    """Inline expression for one chunk's recovered value; equal to :func:`invert_output`."""
    raw = f"w[{i}]"
    if c.type is ChunkType.WORD and network:
        raw = f"_signed16(_swap16(w[{i}]))"
    elif c.type is ChunkType.FIXED:
        raw = f"w[{i}] / 65536.0"
    if c.type is ChunkType.BOOL or is_identity(c):
        return raw
    return f"({raw} - _o{i}) / _f{i}"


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
        self._required = required_keys(section)
        self._e = _header(section)
        self.record_size = section.record_length
        self._fields = tuple(c for c in section.chunks if c.type is not ChunkType.STRING)
        pad = self.record_size - section.chunk_bytes
        codes = "".join(self._code(c) for c in self._fields) + (f"{pad}x" if pad else "")
        self._struct = struct.Struct(self._e + codes)
        self._relative = any(c.relative for c in section.chunks)
        self.encode: Callable[[Mapping[str, Value]], bytes] = self.encode_slow
        self.decode: Callable[[bytes, Mapping[str, Value] | None], dict[str, Value]] = self.decode_slow
        self._compile()

    def _code(self, chunk: Chunk) -> str:
        if chunk.type is ChunkType.WORD and self.section.network_order:
            return "H"  # sg_bswap_16 returns uint16_t: a network-order word reads unsigned
        return CODE[chunk.type]

    def encode_slow(self, values: Mapping[str, Value]) -> bytes:
        """Reference path of :meth:`encode` (string chunks carry nothing: FlightGear skips them)."""
        check_keys(self.section, values, self.keys)
        net = self.section.network_order
        items = [in_item(c, lookup(self.section, c, values), net) for c in self._fields]
        return self._struct.pack(*items)

    def decode_slow(self, data: bytes, current: Mapping[str, Value] | None = None) -> dict[str, Value]:
        """Reference path of :meth:`decode`: ``parse_message_binary`` then ``updateValue`` per chunk."""
        raw = self._unpack(data)
        state: dict[str, Value] = {}
        cur = current or {}
        for chunk, wire in zip(self._fields, raw, strict=True):
            received: float | int | bool = wire
            if chunk.type is ChunkType.FIXED:
                received = f32(float(wire)) / 65536.0  # (float)tmp32 / 65536.0f
            node = chunk.node
            before = chunk.const if chunk.const is not None else state.get(node, cur.get(node))
            new = update(chunk, received, before)
            if chunk.key is not None:
                state[node] = new
        return state

    def _unpack(self, data: bytes) -> tuple[Any, ...]:
        n = len(data)
        if n < self.record_size:
            raise RemoteProtocolError(
                f"{self.section.source} input: received binary record of unexpected size, "
                f"expected: {self.record_size} but received: {n}"
            )
        # A longer UDP datagram is cut to the record length by recv() and accepted.
        return self._struct.unpack_from(data)

    def _compile(self) -> None:
        ns: dict[str, Any] = {
            "_pack": self._struct.pack,
            "_unpack": self._unpack,
            "_slow_encode": self.encode_slow,
            "_slow_decode": self.decode_slow,
            "_f32": f32,
            "_ERRORS": FAST_ERRORS,
        }
        args = []
        net = self.section.network_order
        for i, c in enumerate(self._fields):
            ns[f"_c{i}"] = lambda v, c=c: in_item(c, v, net)
            ns[f"_v{i}"] = c.const if c.const is not None else _ROOT_VALUE
            v = f"v[{c.node!r}]" if c.const is None and c.node != "" else f"_v{i}"
            if c.type in (ChunkType.DOUBLE, ChunkType.FLOAT) and is_identity(c) and c.const is None:
                args.append(v)  # FlightGear reads x back as 0 + 0 + 1*x
            else:
                args.append(f"_c{i}({v})")
        pack = f"_pack({', '.join(args)})"
        body = [
            f"if len(v) == {len(self._required)}:",
            "    try:",
            f"        return {pack}",
            "    except _ERRORS:",
            "        pass",
            "return _slow_encode(v)",
        ]
        self.encode = compile_function("encode", "v", body, ns)
        if not self._relative:
            self.decode = self._compile_decode(ns)

    def _compile_decode(self, ns: dict[str, Any]) -> Callable[[bytes, Mapping[str, Value] | None], Any]:
        body = ["w = _unpack(d)"]
        items: dict[str, str] = {}
        for i, c in enumerate(self._fields):
            body += _update_lines(c, i, ns)
            if c.key is not None:
                items[c.key] = f"r{i}"  # a later chunk on the same node wins, as in FlightGear
        body.append("return {" + ", ".join(f"{k!r}: {r}" for k, r in items.items()) + "}")
        return compile_function("decode", "d, current=None", body, ns)


def _update_lines(c: Chunk, i: int, ns: dict[str, Any]) -> list[str]:
    """Inline ``updateValue`` for a non-relative chunk; equal to :func:`_values.update`."""
    t = c.type
    if t is ChunkType.BOOL:
        return [f"r{i} = w[{i}]"]
    base = 0.0 + c.offset  # (relative ? current : 0) + offset, computed once
    ns[f"_b{i}"], ns[f"_f{i}"], ns["_norm"] = base, c.factor, normalize_periodic
    if t is ChunkType.DOUBLE:
        lines = [f"x = _b{i} + _f{i} * w[{i}]"]
        lo, hi = c.min, c.max
    elif t is ChunkType.FLOAT and is_identity(c):
        lines = [f"x = 0.0 + w[{i}]"]  # exact: w is already a float32
        lo, hi = f32(c.min), f32(c.max)
    elif t in (ChunkType.FLOAT, ChunkType.FIXED):
        received = f"_f32(float(w[{i}])) / 65536.0" if t is ChunkType.FIXED else f"w[{i}]"
        lines = [f"x = _f32(_b{i} + _f{i} * {received})"]
        lo, hi = f32(c.min), f32(c.max)
    else:
        ns["_cvtt"] = cvtt_int32
        lines = [f"x = w[{i}]" if is_identity(c) else f"x = _cvtt(_b{i} + _f{i} * w[{i}])"]
        lo, hi = cvtt_int32(c.min), cvtt_int32(c.max)
    if c.max > c.min:
        ns[f"_lo{i}"], ns[f"_hi{i}"], ns[f"_mn{i}"], ns[f"_mx{i}"] = lo, hi, c.min, c.max
        if c.wrap:
            conv = {ChunkType.DOUBLE: "", ChunkType.FLOAT: "_f32", ChunkType.FIXED: "_f32"}.get(t, "_cvtt")
            lines.append(f"x = {conv}(_norm(_mn{i}, _mx{i}, float(x)))")
        else:
            # SGMisc::clip = max(lo, min(hi, x)) with C's ?: comparisons, so NaN passes through.
            lines += [f"if _hi{i} < x: x = _hi{i}", f"if _lo{i} > x: x = _lo{i}"]
    lines.append(f"r{i} = x")
    return lines
