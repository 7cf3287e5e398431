"""C library number parsing and conversions, as FlightGear's generic protocol uses them.

FlightGear parses ASCII fields with ``atoi``/``atof``/``strtod``, protocol-file numbers with
SimGear's property getters (``strtod``, ``atoi``, ``strtol(…, 0)``) and converts doubles to C
integer and float types. Python's own parsers differ (``int("7.9")`` raises, C's ``atoi`` gives 7),
so the C rules are reproduced here, for glibc in the "C" locale on x86-64.
"""

from __future__ import annotations

import math
import re
import struct

INT32_MIN = -(2**31)
INT32_MAX = 2**31 - 1
LONG_MIN = -(2**63)
LONG_MAX = 2**63 - 1

# C isspace() in the "C" locale.
_C_SPACE = " \t\n\v\f\r"

_DEC_FLOAT = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_HEX_FLOAT = re.compile(r"[+-]?0[xX](?:[0-9a-fA-F]+(?:\.[0-9a-fA-F]*)?|\.[0-9a-fA-F]+)(?:[pP][+-]?[0-9]+)?")
_INF_NAN = re.compile(r"([+-]?)(infinity|inf|nan(?:\([0-9A-Za-z_]*\))?)", re.IGNORECASE)
_DEC_INT = re.compile(r"[+-]?[0-9]+")
_AUTO_INT = re.compile(r"([+-]?)(?:(0[xX])([0-9a-fA-F]+)|(0[0-7]*)|([1-9][0-9]*))")

_F32 = struct.Struct("<f")


def _text(s: str | bytes) -> str:
    """C functions stop at the first NUL; bytes are read one char per byte."""
    t = s.decode("latin-1") if isinstance(s, bytes) else s
    nul = t.find("\0")
    return t if nul < 0 else t[:nul]


def strtod_prefix(s: str | bytes) -> tuple[float, int]:
    """glibc ``strtod``: the value and the number of characters consumed (0 if none)."""
    t = _text(s)
    start = len(t) - len(t.lstrip(_C_SPACE))
    m = _INF_NAN.match(t, start)
    if m:
        sign = -1.0 if m.group(1) == "-" else 1.0
        word = m.group(2).lower()
        value = math.inf if word.startswith("inf") else math.nan
        return math.copysign(value, sign), m.end()
    m = _HEX_FLOAT.match(t, start)
    if m:
        try:
            return float.fromhex(m.group(0)), m.end()
        except OverflowError:  # strtod gives HUGE_VAL (and sets ERANGE)
            return (-math.inf if m.group(0).startswith("-") else math.inf), m.end()
    m = _DEC_FLOAT.match(t, start)
    if m:
        return float(m.group(0)), m.end()
    return 0.0, 0


def strtod(s: str | bytes) -> float:
    """glibc ``strtod(s, NULL)`` (also ``atof``): junk parses as 0, trailing junk is ignored."""
    return strtod_prefix(s)[0]


def _clamp_long(v: int) -> int:
    return LONG_MIN if v < LONG_MIN else LONG_MAX if v > LONG_MAX else v


def wrap_int32(v: int) -> int:
    """C conversion of a wider integer to ``int``: GCC keeps the low 32 bits (two's complement)."""
    return ((v + 2**31) & 0xFFFFFFFF) - 2**31


def _decimal(text: str) -> int:
    # Python refuses to parse more than 4300 digits; anything past 20 significant digits is
    # beyond long and clamps anyway.
    sign, digits = (text[0], text[1:]) if text[0] in "+-" else ("+", text)
    digits = digits.lstrip("0") or "0"
    v = int(digits) if len(digits) <= 20 else LONG_MAX + 1
    return -v if sign == "-" else v


def atoi(s: str | bytes) -> int:
    """glibc ``atoi``: ``(int) strtol(s, NULL, 10)``; strtol clamps to long, the cast wraps."""
    t = _text(s).lstrip(_C_SPACE)
    m = _DEC_INT.match(t)
    return wrap_int32(_clamp_long(_decimal(m.group(0)))) if m else 0


def strtol0(s: str | bytes) -> int:
    """glibc ``strtol(s, NULL, 0)``: auto base (``0x`` hex, leading ``0`` octal), clamped to long."""
    t = _text(s).lstrip(_C_SPACE)
    m = _AUTO_INT.match(t)
    if not m:
        return 0
    sign, _prefix, hex_digits, octal, decimal = m.groups()
    if hex_digits is not None:
        v = int(hex_digits, 16)
    elif octal is not None:
        v = int(octal, 8)
    else:
        v = _decimal(decimal)
    return _clamp_long(-v if sign == "-" else v)


def f32(x: float) -> float:
    """C ``(float) x`` on x86-64: round to nearest float32; overflow gives ±inf as the FPU does."""
    try:
        return float(_F32.unpack(_F32.pack(x))[0])
    except OverflowError:
        return math.copysign(math.inf, x)


def trunc_int(x: float, lo: int = INT32_MIN, hi: int = INT32_MAX) -> int | None:
    """C conversion of a double to an integer type: truncation; None where C leaves it undefined."""
    if math.isnan(x) or math.isinf(x):
        return None
    v = int(x)
    return v if lo <= v <= hi else None


def cvtt_int32(x: float) -> int:
    """What x86-64's ``cvttsd2si`` gives for ``(int) x``: INT_MIN for NaN and out-of-range values.

    Used where FlightGear itself converts peer data (input parsing): its undefined behaviour is
    the hardware's, which is deterministic here.
    """
    v = trunc_int(x)
    return INT32_MIN if v is None else v
