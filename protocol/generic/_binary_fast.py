"""The generated path of binary mode (``Direction`` speeds ``"generated"`` and ``"fastest"``).

A datagram of the testbed's state protocol has ~31 fields; a per-field Python loop with a call per
conversion costs several microseconds, while one ``struct.Struct`` call fed by inline expressions
costs about one. So each binary direction without strings gets functions generated from its chunk
list (as ``dataclasses`` and ``namedtuple`` generate theirs) by ``_speedups.codegen``. Only
``repr`` of strings and names bound in a private namespace reach the source text, never raw file
content.

Every generated function falls back to the reference path in ``_binary`` for anything unusual (a
missing or extra key, a str value, an overflow, a bad size or footer, a -0.0 to send), so results
and errors come from one place; the tests check the two paths against each other.

Where the optional C module ``_rawcodec`` is loaded and the speed is ``"fastest"``, a raw section
(every chunk a property sent unchanged, no wrapper: the testbed's state protocol) gets a
``RawCodec`` in front of these functions, which it falls back to for anything it does not take
itself (see ``_install_c``).

Costs measured on CPython 3.11 (bench/codec.py) shaped the code: decode fills a copy of a pre-sized
template dict with one store per chunk (a dict display over 15 items or ``dict(zip())`` is slower),
each key a literal of the generated function whose very object is the template's key; encode reads
the mapping with one ``itemgetter`` (rebuilt on the first call with the caller's own key strings)
and, where every chunk sends its value unchanged, checks types with one ``sum`` instead of an
addition per value.
"""

from __future__ import annotations

import re
import struct
from collections.abc import Callable, Mapping
from operator import itemgetter
from typing import Any

from protocol._speedups.codegen import define_function
from protocol._speedups.native import optional_c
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
from protocol.generic._config import MAX_MSG_SIZE, Chunk, ChunkType, FooterKind
from protocol.generic._values import ROOT_VALUE, Value, normalize_periodic

FAST_ERRORS = (KeyError, TypeError, ValueError, OverflowError, struct.error)

# Without the C module the generated functions below do the same work at about 3x struct's cost
# instead of about 2x (bench/codec.py).
RawCodec: Any = optional_c("protocol.generic._rawcodec", "RawCodec")


def compile_function(
    name: str, params: str, body: list[str], namespace: dict[str, Any]
) -> Callable[..., Any]:
    """``def name(params): body`` in ``namespace`` (see ``_speedups.codegen``), with the builtins the
    bodies here use bound."""
    namespace.update(len=len, float=float, bool=bool)
    return define_function(name, params, body, namespace)


def accelerate(codec: BinaryOutput | BinaryInput, native: bool = True) -> None:
    """Set generated ``encode``/``decode`` on a binary codec where its chunks allow, and with
    ``native`` the C codec in front of them where the section is raw and the module is loaded."""
    if isinstance(codec, BinaryOutput):
        if not codec.has_strings:
            _Output(codec).install(native)
    else:
        _Input(codec).install(native)


class _Output:
    def __init__(self, codec: BinaryOutput) -> None:
        self.codec = codec
        self.section = codec.section

    def install(self, native: bool) -> None:
        section = self.section
        codes = "".join(
            ("H" if section.network_order else "h") if c.type is ChunkType.WORD else CODE[c.type]
            for c in section.chunks
        )
        # Decode reads the footer as one more "i" of the record; encode appends its fixed bytes.
        footer = self.codec.has_footer
        record = struct.Struct(self.codec.e + codes + ("i" if footer else ""))
        magic = section.footer is FooterKind.MAGIC
        foot = (section.footer_value if magic else section.chunk_bytes) if footer else None
        ns: dict[str, Any] = {
            "_pack": record.pack,
            "_pack_body": struct.Struct(self.codec.e + codes).pack,
            "_unpack": record.unpack,
            "_reference_encode": self.codec.reference_encode,
            "_reference_decode": self.codec.reference_decode,
            "_f32": f32,
            "_swap16": swap16,
            "_signed16": signed16,
            "_unwrap": self.codec.unwrap,
            "_wrap": self.codec.wrap,
            "_FOOT": foot,
            "_ERRORS": FAST_ERRORS,
        }
        try:
            ns["_FOOT_BYTES"] = struct.pack(self.codec.e + "i", foot) if footer else b""
        except struct.error:
            return  # a footer value outside int32: the reference path says so on every call
        self.codec.encode = self._compile_encode(ns, record.size)
        self.codec.decode = self._compile_decode(ns, record.size)
        if native:
            self._install_c(ns["_FOOT_BYTES"], record.size)

    def _install_c(self, footer: bytes, size: int) -> None:
        """Put ``_rawcodec`` in front of the generated functions where the section is raw: every
        chunk a property sent unchanged (identity double/float, bool), no wrapper. The generated
        functions stay behind it as its fallback, so anything it does not take (a numpy scalar, a
        str, a missing key, a short datagram) is handled exactly as without it."""
        chunks = self.section.chunks
        raw = all(c.const is None and c.node != "" and _is_raw(c) for c in chunks)
        if RawCodec is None or not raw or self.codec.wrap is not None or size > MAX_MSG_SIZE:
            return
        kinds = "".join("?" if c.type is ChunkType.BOOL else CODE[c.type] for c in chunks).encode()
        codec = RawCodec(tuple(c.node for c in chunks), kinds, self.section.network_order, footer,
                         self.codec.encode, self.codec.decode)
        self.codec.encode, self.codec.decode = codec.encode, codec.decode
        self.codec.encode_sources, self.codec.decode_tuple = codec.encode_sources, codec.decode_tuple

    def _compile_encode(self, ns: dict[str, Any], size: int) -> Callable[[Mapping[str, Value]], bytes]:
        chunks = self.section.chunks
        args, looked_up = [], []
        for i, c in enumerate(chunks):
            ns[f"_o{i}"], ns[f"_f{i}"] = c.offset, c.factor
            ns[f"_c{i}"] = lambda v, c=c: out_item(c, v)
            # A const chunk or the root node reads a fixed value, not one from the mapping.
            ns[f"_v{i}"] = c.const if c.const is not None else ROOT_VALUE
            if c.const is None and c.node != "":
                looked_up.append((f"a{i}", c.node))
                v = f"a{i}"
            else:
                v = f"_v{i}"
            args.append(_encode_expr(c, i, v, self.section.network_order))
        if self.codec.has_footer:
            args.append("_FOOT")
        # One C-level itemgetter call reads every value (KeyError for a missing one, like v[k]);
        # the first call rebuilds it with the caller's own key strings (see _adopting_getter).
        if looked_up:
            ns["_get"] = _adopting_getter(tuple(node for _, node in looked_up), ns)
        if looked_up and len(looked_up) == len(chunks) and all(map(_is_raw, chunks)):
            # Every chunk sends its value unchanged (identity float/double, bool): the values go to
            # struct as they are, after one C-level sum whose TypeError on anything "0.0 + x"
            # rejects (a str, None, a list, a Decimal...) sends those to the reference path, which
            # reads strings through strtod and names everything else; struct alone would accept a
            # Decimal, and pack "false" into a bool chunk as true.
            # The footer goes on by concatenation: "_pack(*t, _FOOT)" builds a list and costs more.
            ns["_sum"] = sum
            tail = " + _FOOT_BYTES" if self.codec.has_footer else ""
            if len(chunks) > 1:
                fetch, pack = ["        t = _get(v)", "        _sum(t, 0.0)"], f"_pack_body(*t){tail}"
            else:  # itemgetter of one key returns the bare value
                fetch, pack = ["        t = _get(v)", "        _sum((t,), 0.0)"], f"_pack_body(t){tail}"
        else:
            names = ", ".join(name for name, _ in looked_up)
            fetch = [f"        {names} = _get(v)"] if looked_up else []  # one key: a bare value
            pack = f"_pack({', '.join(args)})" if args else "b''"
        # Only a wrapped datagram needs more than the one pack (wrap: after the -0.0 check).
        framed = "payload" if self.codec.wrap is None else "_wrap(payload)"
        if size > MAX_MSG_SIZE or (self.codec.wrap is not None and size * 2 + 4 > MAX_MSG_SIZE):
            framed = "_reference_encode(v)"  # the reference path names the overflow
        body = [
            f"if len(v) == {len(self.codec.required)}:",
            "    try:",
            *fetch,
            f"        payload = {pack}",
            "    except _ERRORS:",
            "        pass",
        ]
        if any(c.type in (ChunkType.FLOAT, ChunkType.DOUBLE) for c in chunks):
            # FlightGear sends "offset + x * factor", never -0.0: a -0.0, or a tiny negative double
            # that rounds to float32 -0.0, must go out as +0.0. Rather than an operation per value,
            # one C-level search for the -0.0f pattern (also the top half of a -0.0 double) sends
            # such a datagram, and the rare one merely holding that pattern, to the reference path.
            # A regex: its literal search skips on the leading 0x80 byte, where bytes.find keys
            # on the trailing 0x00 and crawls through zero-filled fields (3x slower measured).
            ns["_negz"] = re.compile(re.escape(struct.pack(self.codec.e + "f", -0.0))).search
            body += ["    else:", "        if _negz(payload) is None:", f"            return {framed}"]
        else:
            body += ["    else:", f"        return {framed}"]
        body.append("return _reference_encode(v)")
        return compile_function("encode", "v", body, ns)

    def _compile_decode(self, ns: dict[str, Any], size: int) -> Callable[..., dict[str, Value]]:
        chunks = self.section.chunks
        local = [f"w{i}" for i in range(len(chunks))] + (["foot"] if self.codec.has_footer else [])
        kept = [(i, c) for i, c in enumerate(chunks) if c.key is not None and c.factor != 0.0]
        p = "_unwrap(d)" if self.codec.unwrap is not None else "d"
        # unpack raises struct.error for any other size: cheaper than a len() call on every datagram.
        ns["_UNPACK_ERRORS"] = (struct.error, TypeError)
        body = [
            "try:",
            f"    {', '.join(local)}, = _unpack({p})" if local else f"    _unpack({p})",
            "except _UNPACK_ERRORS:",
            "    return _reference_decode(d)",  # says precisely what is wrong
        ]
        if self.codec.has_footer:
            body += ["if foot != _FOOT:", "    return _reference_decode(d)"]
        # A pre-sized copy filled by one store per chunk beats a dict display (over 15 items it
        # compiles to one MAP_ADD each, with resizes) and dict(zip()); a later chunk on the same
        # node overwrites an earlier one in the first one's place, as the display did. Each key is
        # a literal (LOAD_CONST, the cheapest load), and the template is built from the compiled
        # function's own constants below, so each store's lookup matches by identity.
        body.append("r = _copy()")
        body += [f"r[{c.key!r}] = {_decode_expr(c, i, self.section.network_order)}" for i, c in kept]
        body.append("return r")
        ns["_copy"] = None  # bound below, once the constants exist
        # ``current`` is accepted and ignored, as Direction.decode does for an output section.
        decode = compile_function("decode", "d, current=None", body, ns)
        consts = {k: k for k in decode.__code__.co_consts if isinstance(k, str)}
        template = dict.fromkeys(consts[c.key] for _, c in kept if c.key is not None)
        ns["_copy"] = template.copy  # bound: no method lookup per call
        return decode


def _adopting_getter(nodes: tuple[str, ...], ns: dict[str, Any]) -> Callable[[Any], Any]:
    """A one-shot ``_get`` that installs ``itemgetter(*nodes)`` built from the first caller's keys.

    A dict lookup whose key is the very object stored in the dict skips the string comparison; a
    caller that builds each datagram's dict from a fixed list of paths (the server does) passes the
    same key objects every time, so looking up with those objects saves ~0.1 us of the ~0.37 us
    itemgetter call for 31 chunks (CPython 3.11, bench/codec.py). Only exact ``str`` keys equal to
    a node are taken, so every later lookup, by any caller, finds exactly what it found before:
    only the speed differs (a caller with other key objects pays the comparison, as before).
    """

    def adopt(values: Any) -> Any:
        own = {k: k for k in values if type(k) is str} if type(values) is dict else {}
        getter = itemgetter(*(own.get(node, node) for node in nodes))
        ns["_get"] = getter
        return getter(values)

    return adopt


def _is_raw(c: Chunk) -> bool:
    """True when the chunk's wire value is its property value unchanged but for -0.0."""
    return c.type is ChunkType.BOOL or (c.type in (ChunkType.FLOAT, ChunkType.DOUBLE) and is_identity(c))


def _encode_expr(c: Chunk, i: int, v: str, network: bool) -> str:
    """Inline expression for one chunk's packed value; equal to :func:`out_item` (tests check)."""
    if c.const is None and c.type is ChunkType.DOUBLE:
        # 0 + x * 1 is x + 0.0 exactly (for ints and bools too, and both reject a str).
        return f"{v} + 0.0" if is_identity(c) else f"_o{i} + {v} * _f{i}"
    if c.const is None and c.type is ChunkType.FLOAT:
        # float32(0 + float32(x) * 1) is float32(x) but for -0.0; the struct's 'f' does the rounding.
        return f"{v} + 0.0" if is_identity(c) else f"_o{i} + _f32({v}) * _f{i}"
    if c.const is None and c.type is ChunkType.BOOL:
        return f"({v} if {v}.__class__ is bool else _c{i}({v}))"
    if c.type is ChunkType.WORD and network:
        return f"_swap16(_c{i}({v}) & 0xFFFF)"  # FlightGear never swaps a word: write host order
    return f"_c{i}({v})"


def _decode_expr(c: Chunk, i: int, network: bool) -> str:
    """Inline expression for one chunk's recovered value (local ``w{i}`` holds the wire value);
    equal to :func:`invert_output`."""
    raw = f"w{i}"
    if c.type is ChunkType.WORD and network:
        raw = f"_signed16(_swap16(w{i}))"
    elif c.type is ChunkType.FIXED:
        raw = f"w{i} / 65536.0"
    if c.type is ChunkType.BOOL or is_identity(c):
        return raw
    return f"({raw} - _o{i}) / _f{i}"


class _Input:
    def __init__(self, codec: BinaryInput) -> None:
        self.codec = codec
        self.section = codec.section

    def install(self, native: bool) -> None:
        ns: dict[str, Any] = {
            "_pack": self.codec.struct.pack,
            "_unpack": self.codec.unpack,
            "_reference_encode": self.codec.reference_encode,
            "_reference_decode": self.codec.reference_decode,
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
            "return _reference_encode(v)",
        ]
        self.codec.encode = compile_function("encode", "v", body, ns)
        if not any(c.relative for c in self.section.chunks):
            self.codec.decode = self._compile_decode(ns)
            if native:
                self._install_c()

    def _install_c(self) -> None:
        """Put ``_rawcodec``'s input mode in front of the generated decode where every chunk is a
        property read unchanged but for the clip (identity double/float, bool; nothing relative,
        wrapping or const): the testbed's controls protocol. Decode only; the generated function
        stays behind it for anything it does not take (a short datagram, a bytearray)."""
        chunks = self.section.chunks
        raw = all(c.const is None and c.node != "" and not c.relative and _is_raw(c)
                  and not (c.wrap and c.max > c.min) for c in chunks)
        if RawCodec is None or not raw or len(chunks) != len(self.codec.fields):
            return
        kinds = "".join("?" if c.type is ChunkType.BOOL else CODE[c.type] for c in chunks).encode()
        clip = tuple(
            None if c.type is ChunkType.BOOL or not c.max > c.min
            else (f32(c.min), f32(c.max)) if c.type is ChunkType.FLOAT else (float(c.min), float(c.max))
            for c in chunks
        )  # the bounds _update_lines compares with
        codec = RawCodec(tuple(c.node for c in chunks), kinds, self.section.network_order, b"",
                         self.codec.encode, self.codec.decode, clip=clip,
                         min_size=self.codec.record_size)
        self.codec.decode = codec.decode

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
