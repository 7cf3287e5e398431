"""The part of glibc ``snprintf`` that a generic-protocol ``<format>`` can reach.

FlightGear formats each ASCII output field with ``snprintf(tmp, 255, format, arg)`` and exactly one
argument: an ``int`` (int, byte, word, bool chunks), a ``double`` (float, fixed — rounded to float32
first — and double chunks) or a ``char*`` (string chunks). Python's ``%`` operator agrees with glibc
for finite floats with the flags ``-+ #0``; integers, ``%c``, ``%s``, inf and NaN (glibc writes
``-nan``) are formatted here by hand because Python's ``%`` differs (``%#o``, ``%u`` of negatives,
``%c`` of a code point, ``%.0d`` of 0 …).

A format that reads a second argument, uses ``*`` or ``$``, or a conversion we cannot reproduce
(``%a``, ``%p``, ``%m``, ``%L…``, ``%l`` with an integer) is kept as ``problem`` text: ``lint``
reports it and formatting it raises LocalProtocolError.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

INT_CONVS = "diouxXc"
FLOAT_CONVS = "eEfFgG"
_SPEC = re.compile(rb"%([-+ #0'I]*)([0-9]+|\*)?(?:\.([0-9]*|\*))?(hh|h|ll|l|L|q|j|z|Z|t)?(.?)", re.DOTALL)
_MAX_WIDTH = 4096  # beyond this we refuse rather than build a huge string FlightGear cuts at 254 bytes


@dataclass(frozen=True, slots=True)
class Spec:
    """One conversion specification, e.g. ``%-08.3f``."""

    text: bytes
    flags: str
    width: int
    precision: int | None
    length: str
    conv: str
    python: str = ""  # the equivalent Python %-format for finite floats

    @property
    def kind(self) -> str:
        """``int``, ``float`` or ``str``: which C argument type the conversion reads."""
        if self.conv in INT_CONVS:
            return "int"
        return "float" if self.conv in FLOAT_CONVS else "str"


@dataclass(frozen=True, slots=True)
class Format:
    """A parsed format: literal byte strings around at most one conversion."""

    source: bytes
    prefix: bytes
    spec: Spec | None
    suffix: bytes
    problem: str | None = None


def parse(fmt: bytes) -> Format:
    """Parse an (unescaped, sanitised) format as snprintf sees it: up to the first NUL."""
    fmt = fmt.split(b"\0", 1)[0]
    literal: list[bytes] = [b""]
    specs: list[Spec] = []
    problem = None
    pos = 0
    while True:
        i = fmt.find(b"%", pos)
        if i < 0:
            literal[-1] += fmt[pos:]
            break
        literal[-1] += fmt[pos:i]
        m = _SPEC.match(fmt, i)
        assert m is not None  # the pattern matches any "%" (every group is optional)
        flags, width, precision, length, conv = (
            g.decode("latin-1") if g is not None else None for g in m.groups()
        )
        pos = m.end()
        if conv == "%" and not (flags or width or precision is not None or length):
            literal[-1] += b"%"
            continue
        spec = Spec(
            text=m.group(0),
            flags=flags or "",
            width=int(width) if width and width != "*" else 0,
            precision=None if precision is None else (int(precision or "0") if precision != "*" else -1),
            length=length or "",
            conv=conv or "",
        )
        if spec.conv in FLOAT_CONVS:
            spec = _with_python_format(spec)
        problem = problem or _spec_problem(spec, width, precision)
        specs.append(spec)
        literal.append(b"")
    if len(specs) > 1:
        problem = (
            problem or f"{len(specs)} conversions, but FlightGear passes one argument (the rest is garbage)"
        )
    return Format(
        source=fmt,
        prefix=literal[0],
        spec=specs[0] if specs else None,
        suffix=b"".join(literal[1:]) if len(specs) <= 1 else b"",
        problem=problem,
    )


def _with_python_format(spec: Spec) -> Spec:
    flags = "".join(f for f in "-+ #0" if f in spec.flags)
    width = str(spec.width) if spec.width else ""
    precision = "" if spec.precision is None else f".{spec.precision}"
    return Spec(
        spec.text,
        spec.flags,
        spec.width,
        spec.precision,
        spec.length,
        spec.conv,
        f"%{flags}{width}{precision}{spec.conv}",
    )


def _spec_problem(spec: Spec, width: str | None, precision: str | None) -> str | None:
    text = spec.text.decode("latin-1")
    if "*" in (width, precision):
        return f"{text!r} reads its width or precision from a second argument FlightGear does not pass"
    if spec.conv == "$" or "$" in text:
        return f"{text!r}: positional arguments are not supported"
    if spec.conv == "":
        return f"{text!r}: format ends inside a conversion"
    if spec.conv not in INT_CONVS + FLOAT_CONVS + "s":
        return f"{text!r}: conversion %{spec.conv} cannot be reproduced"
    if spec.kind == "int" and spec.length not in ("", "h", "hh"):
        return f"{text!r}: length {spec.length!r} reads a wider integer than the int FlightGear passes"
    if spec.kind == "float" and spec.length not in ("", "l"):
        return f"{text!r}: length {spec.length!r} reads a long double FlightGear does not pass"
    if spec.kind == "str" and spec.length:
        return f"{text!r}: wide strings are not supported"
    if spec.width > _MAX_WIDTH or (spec.precision or 0) > _MAX_WIDTH:
        return f"{text!r}: width or precision above {_MAX_WIDTH}"
    return None


def _pad(spec: Spec, prefix: str, body: str, zero_ok: bool) -> str:
    """Apply width: left-justify with '-', zero-fill between sign/prefix and digits with '0'."""
    fill = spec.width - len(prefix) - len(body)
    if fill <= 0:
        return prefix + body
    if "-" in spec.flags:
        return prefix + body + " " * fill
    if "0" in spec.flags and zero_ok:
        return prefix + "0" * fill + body
    return " " * fill + prefix + body


def format_int(spec: Spec, value: int) -> bytes:
    """An integer conversion of a C ``int`` (``%d %i %u %o %x %X %c``, with ``h``/``hh``)."""
    bits = 8 if spec.length == "hh" else 16 if spec.length == "h" else 32
    mask = (1 << bits) - 1
    unsigned = value & mask
    if spec.conv == "c":
        return _pad(spec, "", "\0", False).encode("latin-1").replace(b"\0", bytes([value & 0xFF]))
    if spec.conv in "di":
        signed = unsigned - (1 << bits) if unsigned >> (bits - 1) else unsigned
        negative, magnitude = signed < 0, abs(signed)
        digits = str(magnitude)
    else:
        negative, magnitude = False, unsigned
        base = {"u": "d", "o": "o", "x": "x", "X": "X"}[spec.conv]
        digits = format(magnitude, base)
    if spec.precision is not None:
        digits = "" if spec.precision == 0 and magnitude == 0 else digits.zfill(spec.precision)
    prefix = ""
    if spec.conv in "di":
        prefix = "-" if negative else "+" if "+" in spec.flags else " " if " " in spec.flags else ""
    elif "#" in spec.flags:
        if spec.conv == "o" and not digits.startswith("0"):
            digits = "0" + digits
        elif spec.conv in "xX" and magnitude:
            prefix = "0" + spec.conv
    return _pad(spec, prefix, digits, spec.precision is None).encode("ascii")


def format_float(spec: Spec, value: float) -> bytes:
    """A floating conversion of a C ``double`` (``%e %E %f %F %g %G``)."""
    if math.isfinite(value):
        return (spec.python % value).encode("ascii")
    negative = math.copysign(1.0, value) < 0
    word = "nan" if math.isnan(value) else "inf"
    if spec.conv in "EFG":
        word = word.upper()
    sign = "-" if negative else "+" if "+" in spec.flags else " " if " " in spec.flags else ""
    return _pad(spec, sign, word, False).encode("ascii")


def format_str(spec: Spec, value: bytes) -> bytes:
    """``%s`` of a C string (precision counts bytes)."""
    if spec.precision is not None:
        value = value[: spec.precision]
    fill = spec.width - len(value)
    if fill <= 0:
        return value
    return value + b" " * fill if "-" in spec.flags else b" " * fill + value


# -- reading FlightGear's output back ------------------------------------------------------------------

_PAD = rb"[ ]*"
_INT_BODY = {
    "d": rb"[-+ ]?[0-9]*",
    "i": rb"[-+ ]?[0-9]*",
    "u": rb"[0-9]*",
    "o": rb"[0-7]*",
    "x": rb"(?:0[xX])?[0-9a-fA-F]*",
    "X": rb"(?:0[xX])?[0-9a-fA-F]*",
}
_FLOAT_BODY = rb"[-+ ]?(?:[0-9]*\.?[0-9]*(?:[eE][-+]?[0-9]+)?|inf|nan|INF|NAN)"


def value_pattern(spec: Spec) -> bytes:
    """A regex (bytes) for what one conversion can print, padding included."""
    if spec.conv == "c":
        return _PAD + rb"[\x00-\xff]" + _PAD
    if spec.kind == "int":
        return _PAD + _INT_BODY[spec.conv] + _PAD
    if spec.kind == "float":
        return _PAD + _FLOAT_BODY + _PAD
    if spec.precision is not None:
        return rb"[\x00-\xff]{0,%d}?" % spec.precision
    return rb"[\x00-\xff]*?"
