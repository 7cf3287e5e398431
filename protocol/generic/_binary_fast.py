"""The compiled fast path of binary mode.

A datagram of the testbed's state protocol has ~31 fields; a per-field Python loop with a call per
conversion costs several microseconds, while one ``struct.Struct`` call fed by inline expressions
costs about one. So each binary direction without strings gets functions generated from its chunk
list (as ``dataclasses`` and ``namedtuple`` generate theirs). Only ``repr`` of strings and names
bound in a private namespace reach the source text, never raw file content.

Every generated function falls back to the reference path in ``_binary`` for anything unusual (a
missing or extra key, a str value, an overflow, a bad size or footer), so results and errors come
from one place; the tests check the two paths against each other.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Mapping
from typing import Any

from protocol.generic._binary import (
    CODE,
    BinaryInput,
    BinaryOutput,
    in_item,
    is_identity,
    out_item,
    signed16,
    swap16,
)
from protocol.generic._cnum import cvtt_int32, f32
from protocol.generic._config import Chunk, ChunkType, FooterKind
from protocol.generic._values import ROOT_VALUE, Value, normalize_periodic

FAST_ERRORS = (KeyError, TypeError, ValueError, OverflowError, struct.error)


def compile_function(
    name: str, params: str, body: list[str], namespace: dict[str, Any]
) -> Callable[..., Any]:
    """Define ``def name(params): body`` in ``namespace`` and return the function."""
    source = f"def {name}({params}):\n" + "".join(f"    {line}\n" for line in body)
    code = compile(source, f"<protocol.generic {name}>", "exec")
    exec(code, namespace)  # source holds only repr() literals and names bound in namespace
    fn: Callable[..., Any] = namespace[name]
    return fn


def accelerate(codec: BinaryOutput | BinaryInput) -> None:
    """Install generated ``encode``/``decode`` on a binary codec where its chunks allow."""
    if isinstance(codec, BinaryOutput):
        if not codec.has_strings:
            _Output(codec).install()
    else:
        _Input(codec).install()


class _Output:
    def __init__(self, codec: BinaryOutput) -> None:
        self.codec = codec
        self.section = codec.section

    def install(self) -> None:
        section = self.section
        codes = "".join(
            ("H" if section.network_order else "h") if c.type is ChunkType.WORD else CODE[c.type]
            for c in section.chunks
        )
        record = struct.Struct(self.codec.e + codes)  # the one Struct both directions use
        ns: dict[str, Any] = {
            "_pack": record.pack,
            "_unpack_from": record.unpack_from,
            "_slow_encode": self.codec.encode_slow,
            "_slow_decode": self.codec.decode_slow,
            "_finish": self.codec.finish,
            "_f32": f32,
            "_swap16": swap16,
            "_signed16": signed16,
            "_unwrap": self.codec.unwrap,
            "_ERRORS": FAST_ERRORS,
        }
        self.codec.encode = self._compile_encode(ns)
        self.codec.decode = self._compile_decode(ns)

    def _compile_encode(self, ns: dict[str, Any]) -> Callable[[Mapping[str, Value]], bytes]:
        args = []
        for i, c in enumerate(self.section.chunks):
            ns[f"_o{i}"], ns[f"_f{i}"] = c.offset, c.factor
            ns[f"_c{i}"] = lambda v, c=c: out_item(c, v)
            # A const chunk or the root node reads a fixed value, not one from the mapping.
            ns[f"_v{i}"] = c.const if c.const is not None else ROOT_VALUE
            v = f"v[{c.node!r}]" if c.const is None and c.node != "" else f"_v{i}"
            args.append(_encode_expr(c, i, v, self.section.network_order))
        pack = f"_pack({', '.join(args)})" if args else "b''"
        body = [
            f"if len(v) == {len(self.codec.required)}:",
            "    try:",
            f"        payload = {pack}",
            "    except _ERRORS:",
            "        pass",
        ]
        if any(c.type is ChunkType.FLOAT for c in self.section.chunks):
            # A tiny negative double rounds to float32 -0.0, which FlightGear's "0 + x" makes +0.0;
            # such a datagram (or any holding the -0.0f pattern) takes the exact reference path.
            ns["_NEGZ"] = struct.pack(self.codec.e + "f", -0.0)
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
        if self.codec.has_footer:
            magic = self.section.footer is FooterKind.MAGIC
            ns["_FOOT"] = struct.pack(self.codec.e + "i", self.section.footer_value if magic else size)
            check = f"len(p) != {size + 4} or p[{size}:] != _FOOT"
        else:
            check = f"len(p) != {size}"
        body = [
            "p = _unwrap(d)" if self.codec.unwrap is not None else "p = d",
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


class _Input:
    def __init__(self, codec: BinaryInput) -> None:
        self.codec = codec
        self.section = codec.section

    def install(self) -> None:
        ns: dict[str, Any] = {
            "_pack": self.codec.struct.pack,
            "_unpack": self.codec.unpack,
            "_slow_encode": self.codec.encode_slow,
            "_slow_decode": self.codec.decode_slow,
            "_f32": f32,
            "_ERRORS": FAST_ERRORS,
        }
        args = []
        net = self.section.network_order
        for i, c in enumerate(self.codec.fields):
            ns[f"_c{i}"] = lambda v, c=c: in_item(c, v, net)
            ns[f"_v{i}"] = c.const if c.const is not None else ROOT_VALUE
            v = f"v[{c.node!r}]" if c.const is None and c.node != "" else f"_v{i}"
            if c.type in (ChunkType.DOUBLE, ChunkType.FLOAT) and is_identity(c) and c.const is None:
                args.append(v)  # FlightGear reads x back as 0 + 0 + 1*x
            else:
                args.append(f"_c{i}({v})")
        pack = f"_pack({', '.join(args)})"
        body = [
            f"if len(v) == {len(self.codec.required)}:",
            "    try:",
            f"        return {pack}",
            "    except _ERRORS:",
            "        pass",
            "return _slow_encode(v)",
        ]
        self.codec.encode = compile_function("encode", "v", body, ns)
        if not any(c.relative for c in self.section.chunks):
            self.codec.decode = self._compile_decode(ns)

    def _compile_decode(self, ns: dict[str, Any]) -> Callable[[bytes, Mapping[str, Value] | None], Any]:
        body = ["w = _unpack(d)"]
        items: dict[str, str] = {}
        for i, c in enumerate(self.codec.fields):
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
