"""ASCII mode: FlightGear's ``gen_message_ascii`` / ``parse_message_ascii`` and their inverses."""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass

from protocol.errors import LocalProtocolError, RemoteProtocolError
from protocol.generic._cnum import INT32_MAX, INT32_MIN, atoi, f32, strtod, strtod_prefix, trunc_int
from protocol.generic._config import MAX_MSG_SIZE, Chunk, ChunkType, Section
from protocol.generic._printf import Format, Spec, format_float, format_int, format_str, parse, value_pattern
from protocol.generic._values import (
    Value,
    check_keys,
    decode_string,
    get_bool,
    get_double,
    get_float,
    get_string,
    lookup,
    update,
    value_keys,
)

FIELD_MAX = 254  # snprintf(tmp, 255, ...) keeps at most 254 bytes of a field

_INT_TYPES = (ChunkType.INT, ChunkType.BYTE, ChunkType.WORD)


def argument_kind(chunk: Chunk) -> str:
    """The C type FlightGear passes to snprintf for this chunk: ``int``, ``float`` (a double) or ``str``."""
    if chunk.type in _INT_TYPES or chunk.type is ChunkType.BOOL:
        return "int"
    return "str" if chunk.type is ChunkType.STRING else "float"


def chunk_format(chunk: Chunk) -> Format:
    """The chunk's format after SimGear's sanitizePrintfFormat (any ``%n`` empties it)."""
    return parse(b"" if b"%n" in chunk.format else chunk.format)


def _argument(chunk: Chunk, value: Value) -> int | float | bytes:
    """The snprintf argument FlightGear computes for one chunk (gen_message_ascii)."""
    kind = argument_kind(chunk)
    if chunk.type is ChunkType.BOOL:
        return int(get_bool(value, chunk))
    if kind == "str":
        return get_string(value, chunk)
    if chunk.type is ChunkType.DOUBLE:
        return chunk.offset + get_double(value, chunk) * chunk.factor
    x = chunk.offset + get_float(value, chunk) * chunk.factor
    if kind == "float":
        return f32(x)  # (float)val, promoted back to double by the varargs call
    v = trunc_int(x)  # (int)val: only int32 is defined; ASCII has no byte/word narrowing
    if v is None:
        raise LocalProtocolError(f"{chunk.label}: value {x!r} is outside the int range FlightGear can print")
    return v


def format_field(chunk: Chunk, fmt: Format, value: Value) -> bytes:
    """One field exactly as FlightGear's snprintf writes it (cut at 254 bytes and at a NUL)."""
    if fmt.problem:
        raise LocalProtocolError(f"{chunk.label}: format {chunk.format!r}: {fmt.problem}")
    spec = fmt.spec
    if spec is None:
        out = fmt.prefix  # no conversion: the property is read but nothing of it printed
    else:
        out = fmt.prefix + _convert(chunk, spec, _argument(chunk, value)) + fmt.suffix
    out = out[:FIELD_MAX]
    nul = out.find(b"\0")  # std::string += char* stops at a NUL (from %c of 0)
    return out if nul < 0 else out[:nul]


def _convert(chunk: Chunk, spec: Spec, arg: int | float | bytes) -> bytes:
    if isinstance(arg, bytes):
        if spec.kind != "str":
            raise LocalProtocolError(
                f"{chunk.label}: {spec.text!r} prints a string chunk's pointer "
                "(FlightGear's output is garbage)"
            )
        return format_str(spec, arg)
    if spec.kind == "str":
        raise LocalProtocolError(
            f"{chunk.label}: {spec.text!r} with a number makes FlightGear's snprintf crash"
        )
    if spec.kind == "int":
        # A float argument under an integer conversion is undefined in C (printf reads an integer
        # register holding no argument); we print the truncated value and lint flags it.
        if isinstance(arg, float):
            n = trunc_int(arg)
            if n is None:
                raise LocalProtocolError(f"{chunk.label}: {spec.text!r} cannot print {arg!r}")
            arg = n
        return format_int(spec, arg)
    # An int under a floating conversion is undefined too (printf reads an XMM register); we
    # print the value as a double, and lint flags it.
    return format_float(spec, float(arg))


def _sentence_bytes(sentence: bytes) -> bytes:
    """strncpy(buf, sentence.c_str(), length): bytes after an embedded NUL become zeros."""
    nul = sentence.find(b"\0")
    return sentence if nul < 0 else sentence[:nul] + bytes(len(sentence) - nul)


@dataclass(frozen=True, slots=True)
class _Field:
    chunk: Chunk
    fmt: Format
    needs_value: bool
    constant: bytes | None  # the field's text when it does not depend on any property


class AsciiOutput:
    """FlightGear's ASCII output: ``encode`` is the line it sends, ``decode`` a receiver's inverse."""

    record_size: int | None = None

    def __init__(self, section: Section) -> None:
        self.section = section
        self.keys = value_keys(section)
        fields = []
        for c in section.chunks:
            fmt = chunk_format(c)
            needs = c.const is None and c.node != "" and fmt.spec is not None
            constant = None
            if not needs and not fmt.problem:
                try:
                    constant = format_field(c, fmt, lookup(section, c, {}))
                except LocalProtocolError:
                    constant = None
            fields.append(_Field(c, fmt, needs, constant))
        self._fields = tuple(fields)
        self._line_re = self._line_pattern()

    def encode(self, values: Mapping[str, Value]) -> bytes:
        """The line FlightGear sends: fields joined by var_separator, then line_separator."""
        check_keys(self.section, values, self.keys)
        parts = []
        for f in self._fields:
            if f.constant is not None:
                parts.append(f.constant)
            else:
                value = (
                    lookup(self.section, f.chunk, values) if f.needs_value else values.get(f.chunk.node, "")
                )
                parts.append(format_field(f.chunk, f.fmt, value))
        sentence = self.section.var_separator.join(parts) + self.section.line_separator
        if len(sentence) > MAX_MSG_SIZE:
            raise LocalProtocolError(
                f"{self.section.source} output: a {len(sentence)}-byte line overflows FlightGear's buffer"
            )
        return _sentence_bytes(sentence)

    # -- receiver side --------------------------------------------------------------------------
    def _line_pattern(self) -> re.Pattern[bytes] | None:
        pieces = []
        for f in self._fields:
            if f.fmt.problem:
                return None
            if f.constant is not None:
                pieces.append(re.escape(f.constant))
            elif f.fmt.spec is None:
                pieces.append(re.escape(f.fmt.prefix))
            else:
                pieces.append(
                    re.escape(f.fmt.prefix)
                    + b"("
                    + value_pattern(f.fmt.spec)
                    + b")"
                    + re.escape(f.fmt.suffix)
                )
        return re.compile(re.escape(self.section.var_separator).join(pieces), re.DOTALL)

    def decode(self, data: bytes) -> dict[str, Value]:
        """Property values recovered from one line of FlightGear's output.

        The line separator must end the data; fields are matched against each chunk's format
        (literal text, padding, the conversion's characters), then factor/offset are inverted.
        Chunks whose text is constant are checked and left out; so are chunks with factor 0.
        """
        data = bytes(data)
        sep = self.section.line_separator
        if sep:
            if not data.endswith(sep):
                raise RemoteProtocolError(f"{self.section.source} output: line does not end with {sep!r}")
            data = data[: -len(sep)]
        if self._line_re is None:
            raise RemoteProtocolError(f"{self.section.source} output: its formats cannot be read back")
        m = self._line_re.fullmatch(data)
        if m is None:
            raise RemoteProtocolError(
                f"{self.section.source} output: line does not match the formats: {data[:80]!r}"
            )
        result: dict[str, Value] = {}
        groups = iter(m.groups())
        for f in self._fields:
            if f.constant is not None or f.fmt.spec is None:
                continue
            text = next(groups)
            if f.chunk.key is not None and f.chunk.factor != 0.0:
                result[f.chunk.key] = _read_field(f.chunk, f.fmt.spec, text)
        return result


def _read_field(chunk: Chunk, spec: Spec, text: bytes) -> Value:
    """Invert one printed field: parse per its conversion, then undo offset + factor."""
    if spec.kind == "str":
        if spec.width:
            text = text.rstrip(b" ") if "-" in spec.flags else text.lstrip(b" ")
        return decode_string(text)
    body = text.strip(b" ")
    if spec.conv == "c":
        raw: float = float(text.strip(b" ")[:1][0]) if body else 32.0
    elif spec.kind == "int":
        base = {"o": 8, "x": 16, "X": 16}.get(spec.conv, 10)
        try:
            raw = int(body.replace(b" ", b""), base) if body.strip(b"+- ") else 0
        except ValueError:
            raise RemoteProtocolError(f"{chunk.label}: {text!r} is not a {spec.text!r} number") from None
        if spec.conv not in "di" and raw > INT32_MAX:
            raw -= 2**32  # %u/%o/%x print the int's bits unsigned
    else:
        value, used = strtod_prefix(body)
        if used != len(body) or not body:
            raise RemoteProtocolError(f"{chunk.label}: {text!r} is not a {spec.text!r} number")
        raw = value
    if chunk.type is ChunkType.BOOL:
        return raw != 0
    if chunk.factor == 1.0 and chunk.offset == 0.0:
        return int(raw) if chunk.type in _INT_TYPES and isinstance(raw, int) else float(raw)
    return (raw - chunk.offset) / chunk.factor


class AsciiInput:
    """FlightGear's ASCII input: ``decode`` is what it sets, ``encode`` a line it reads back."""

    record_size: int | None = None

    def __init__(self, section: Section) -> None:
        self.section = section
        self.keys = value_keys(section)
        # strstr() sees the separator only up to a NUL; the pointer then skips its full length.
        self._sep = section.var_separator.split(b"\0", 1)[0]
        self._sep_len = len(section.var_separator)

    def parse_line(
        self, line: bytes, state: dict[str, Value], current: Mapping[str, Value]
    ) -> dict[str, Value]:
        """One line (up to and including its newline) as parse_message_ascii reads it.

        ``state`` collects what this datagram set so far (FlightGear's property tree); the
        returned dict holds what this line set.
        """
        text = self._c_line(line)
        out: dict[str, Value] = {}
        rest: bytes | None = text
        for chunk in self.section.chunks:
            if rest is None:
                break  # fewer fields: the remaining chunks keep their values
            if self._sep:
                i = rest.find(self._sep)
                field, rest = (rest, None) if i < 0 else (rest[:i], rest[i + self._sep_len :])
            else:
                field, rest = rest, None  # empty separator (the carriagereturn bug): one field
            node = chunk.node
            if chunk.type is ChunkType.STRING:
                new: Value = decode_string(field)  # setStringValue: no factor, clip or relative
            else:
                before = chunk.const if chunk.const is not None else state.get(node, current.get(node))
                new = update(chunk, _received(chunk, field), before)
            if chunk.key is not None:
                state[node] = new
                out[node] = new
        return out

    def _c_line(self, line: bytes) -> bytes:
        """The C string parse_message_ascii works on: separator stripped only if it ends the line."""
        sep = self.section.line_separator
        nul = line.find(b"\0")
        if nul >= 0:
            return line[:nul]  # strncpy stopped there; the separator check then fails
        if sep and line.endswith(sep):
            return line[: -len(sep)]
        return line  # FlightGear warns and parses the line with the separator text left in

    def decode(self, data: bytes, current: Mapping[str, Value] | None = None) -> dict[str, Value]:
        """Every complete line of one datagram on a fresh line buffer, applied in order.

        A trailing piece without a newline is not parsed: FlightGear keeps it in its line buffer
        for the next datagram (use :meth:`Direction.reader` to follow that across datagrams).
        Chunks a line does not reach are absent from the result (FlightGear leaves them unchanged).
        """
        reader = LineReader(self, current)
        reader.feed(data)
        return reader.changed

    def encode(self, values: Mapping[str, Value]) -> bytes:
        """A line that FlightGear's parser reads back as ``values`` (shortest exact representations)."""
        check_keys(self.section, values, self.keys)
        if len(self.section.chunks) > 1 and not self._sep:
            raise LocalProtocolError(
                f"{self.section.source} input: with an empty var_separator "
                "FlightGear reads only the first chunk"
            )
        fields = [self._wire_text(c, lookup(self.section, c, values)) for c in self.section.chunks]
        line = self.section.var_separator.join(fields) + self.section.line_separator
        if len(line) > MAX_MSG_SIZE:
            raise LocalProtocolError(
                f"{self.section.source} input: a {len(line)}-byte line overflows FlightGear's buffer"
            )
        return line

    def _wire_text(self, chunk: Chunk, value: Value) -> bytes:
        if chunk.type is ChunkType.STRING:
            data = get_string(value, chunk)
            if (self._sep and self._sep in data) or b"\n" in data:
                raise LocalProtocolError(f"{chunk.label}: string {value!r} holds the separator or a newline")
            return data
        if chunk.type is ChunkType.BOOL:
            return b"1" if get_bool(value, chunk) else b"0"
        if chunk.factor == 0.0:
            return b"0"
        x = (get_double(value, chunk) - chunk.offset) / chunk.factor
        if chunk.type in _INT_TYPES:
            try:
                n = round(x)
            except (ValueError, OverflowError):
                n = INT32_MAX + 1
            if not INT32_MIN <= n <= INT32_MAX:
                raise LocalProtocolError(f"{chunk.label}: wire value {x!r} is outside atoi's int range")
            return str(n).encode()
        if chunk.type in (ChunkType.FLOAT, ChunkType.FIXED):
            x = f32(x)
        return (
            repr(x).encode()
            if math.isfinite(x)
            else (b"nan" if math.isnan(x) else b"%sinf" % (b"-" if x < 0 else b""))
        )


def _received(chunk: Chunk, field: bytes) -> float | int | bool:
    """The C parse of one field, as handed to updateValue."""
    if chunk.type in _INT_TYPES:
        return atoi(field)
    if chunk.type is ChunkType.BOOL:
        return strtod(field) != 0.0  # atof(p1) != 0.0, so "nan" is true
    if chunk.type is ChunkType.DOUBLE:
        return strtod(field)
    return f32(strtod(field))  # (float)strtod(p1, 0) for float and fixed


class LineReader:
    """FlightGear's line buffer for ASCII input across datagrams (SGSocket::readline).

    Datagrams are appended to one buffer (each cut to the buffer's free space, as recv() does);
    every complete ``\\n``-terminated line is parsed in order. ``feed`` returns one dict per line
    parsed; ``state`` holds every property set so far (used as the current value for ``relative``
    chunks, falling back to ``current``); ``changed`` what the last ``feed`` call set.
    """

    def __init__(self, codec: AsciiInput, current: Mapping[str, Value] | None = None) -> None:
        self._codec = codec
        self._current: Mapping[str, Value] = current or {}
        self._buffer = b""
        self.state: dict[str, Value] = {}
        self.changed: dict[str, Value] = {}

    @property
    def pending(self) -> bytes:
        """Bytes waiting for their newline."""
        return self._buffer

    def feed(self, data: bytes) -> list[dict[str, Value]]:
        """Add one datagram; parse and return every line it completes."""
        free = MAX_MSG_SIZE - len(self._buffer)
        self._buffer += bytes(data[:free])
        lines = []
        self.changed = {}
        while True:
            end = self._buffer.find(b"\n")
            if end < 0:
                break
            line, self._buffer = self._buffer[: end + 1], self._buffer[end + 1 :]
            parsed = self._codec.parse_line(line, self.state, self._current)
            self.changed.update(parsed)
            lines.append(parsed)
        if len(self._buffer) >= MAX_MSG_SIZE:
            self._buffer = b""
            raise RemoteProtocolError(
                f"{self._codec.section.source} input: {MAX_MSG_SIZE} bytes without a newline "
                "(FlightGear's line buffer would stay full and stall); buffer dropped"
            )
        return lines
