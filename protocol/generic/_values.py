"""Property values as SimGear stores and converts them, and FlightGear's input update rule.

A value handed to ``encode`` stands for a property node's value; FlightGear reads it through a
typed getter (``getFloatValue`` rounds to float32, ``getBoolValue`` of a string is "true" or
strtod != 0, …). On input, ``FGGeneric::updateValue<T>`` computes
``(relative ? current : 0) + offset + factor * received`` in double, converts to T, then wraps
(``normalizePeriodic``) or clips when ``max > min``, and stores through the typed setter.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Mapping

from protocol.errors import LocalProtocolError
from protocol.generic._cnum import atoi, cvtt_int32, f32, strtod, wrap_int32
from protocol.generic._config import Chunk, ChunkType, Section

Value = float | int | bool | str

STRING_ENCODING = "utf-8"
STRING_ERRORS = "surrogateescape"  # lossless for any byte string a peer sends
ROOT_VALUE = ""  # an empty <node/> is the root node: reads as 0, false or ""


def _check(value: object, chunk: Chunk) -> None:
    # numbers.Real admits numpy's float and int scalars; its bool scalar is admitted by shape.
    numpy_scalar = getattr(value, "ndim", None) == 0 and hasattr(value, "dtype")
    if not isinstance(value, (bool, int, float, str, numbers.Real)) and not numpy_scalar:
        raise LocalProtocolError(
            f"{chunk.label}: value {value!r} is a {type(value).__name__}, not a number, bool or str"
        )


def get_double(value: Value, chunk: Chunk) -> float:
    """SimGear ``getDoubleValue``: bools and ints convert, strings go through strtod."""
    _check(value, chunk)
    if isinstance(value, str):
        return strtod(value)
    try:
        return float(value)
    except OverflowError:
        raise LocalProtocolError(f"{chunk.label}: value {value!r} does not fit a double") from None


def get_float(value: Value, chunk: Chunk) -> float:
    """SimGear ``getFloatValue``: the double rounded to float32 (±inf on overflow, as the FPU)."""
    return f32(get_double(value, chunk))


def get_bool(value: Value, chunk: Chunk) -> bool:
    """SimGear ``getBoolValue``: non-zero numbers (NaN too) are true; strings "true" or strtod != 0."""
    _check(value, chunk)
    if isinstance(value, str):
        return value == "true" or strtod(value) != 0.0
    return bool(value)


def get_int(value: Value, chunk: Chunk) -> int:
    """SimGear ``getIntValue`` (what a relative int chunk adds to): truncation, strings via atoi."""
    _check(value, chunk)
    if isinstance(value, str):
        return atoi(value)
    if isinstance(value, int):
        return wrap_int32(int(value))
    return cvtt_int32(value)


def get_string(value: Value, chunk: Chunk) -> bytes:
    """SimGear ``getStringValue`` as the bytes FlightGear writes (cut at NUL, as strlen does)."""
    _check(value, chunk)
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, int):
        text = str(value)
    elif isinstance(value, str):
        text = value
    else:
        raise LocalProtocolError(f"{chunk.label}: a string chunk needs a str, not {value!r}")
    data = text.encode(STRING_ENCODING, STRING_ERRORS)
    nul = data.find(b"\0")
    return data if nul < 0 else data[:nul]


def decode_string(data: bytes) -> str:
    """Peer bytes to a str without loss (``surrogateescape`` keeps undecodable bytes)."""
    return data.decode(STRING_ENCODING, STRING_ERRORS)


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
        return values.get("", ROOT_VALUE)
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


def normalize_periodic(lo: float, hi: float, value: float) -> float:
    """SimGear ``SGMisc<double>::normalizePeriodic``: value into [lo, hi[."""
    span = hi - lo
    if span < 2.2250738585072014e-308:  # SGLimits<double>::min()
        return lo
    q = (value - lo) / span
    normalized = value - span * (float(math.floor(q)) if math.isfinite(q) else q)  # C floor keeps inf/NaN
    if normalized <= lo or hi <= normalized:
        return lo
    return normalized


def clip(value: float, lo: float, hi: float) -> float:
    """SimGear ``SGMisc<T>::clip`` = ``max(lo, min(hi, value))`` with C comparisons (NaN passes)."""
    low = hi if hi < value else value
    return lo if lo > low else low


def _current(current: Value | None, chunk: Chunk, getter: Callable[[Value, Chunk], float]) -> float:
    # A property FlightGear has not seen yet is created on first use and reads as 0.
    return 0.0 if current is None or not chunk.relative else getter(current, chunk)


def update_int(chunk: Chunk, received: int, current: Value | None) -> int:
    """``updateValue<int>``: int/byte/word chunks (the typed setter stores an int)."""
    base = float(get_int(current, chunk)) if chunk.relative and current is not None else 0.0
    new = cvtt_int32(base + chunk.offset + chunk.factor * received)
    if chunk.max > chunk.min:
        if chunk.wrap:
            return cvtt_int32(normalize_periodic(chunk.min, chunk.max, float(new)))
        return int(clip(new, cvtt_int32(chunk.min), cvtt_int32(chunk.max)))
    return new


def update_float(chunk: Chunk, received: float, current: Value | None) -> float:
    """``updateValue<float>``: float/fixed chunks (computed in double, stored as float32)."""
    new = f32(_current(current, chunk, get_float) + chunk.offset + chunk.factor * received)
    if chunk.max > chunk.min:
        if chunk.wrap:
            return f32(normalize_periodic(chunk.min, chunk.max, new))
        return clip(new, f32(chunk.min), f32(chunk.max))
    return new


def update_double(chunk: Chunk, received: float, current: Value | None) -> float:
    """``updateValue<double>``: double chunks."""
    new = _current(current, chunk, get_double) + chunk.offset + chunk.factor * received
    if chunk.max > chunk.min:
        if chunk.wrap:
            return normalize_periodic(chunk.min, chunk.max, new)
        return clip(new, chunk.min, chunk.max)
    return new


def update_bool(chunk: Chunk, received: bool, current: Value | None) -> bool:
    """``updateValue(bool)``: no factor, offset, min/max or wrap; relative toggles on true."""
    if chunk.relative:
        now = False if current is None else get_bool(current, chunk)
        return (not now) if received else now
    return received


def update(chunk: Chunk, received: float | int | bool, current: Value | None) -> Value:
    """Apply FlightGear's update rule for ``chunk``'s type to one received value."""
    t = chunk.type
    if t is ChunkType.BOOL:
        return update_bool(chunk, bool(received), current)
    if t in (ChunkType.INT, ChunkType.BYTE, ChunkType.WORD):
        return update_int(chunk, int(received), current)
    if t is ChunkType.DOUBLE:
        return update_double(chunk, float(received), current)
    return update_float(chunk, float(received), current)
