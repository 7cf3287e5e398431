"""Our C number parsing agrees with the real glibc (called through ctypes)."""

from __future__ import annotations

import ctypes
import math

from hypothesis import example, given, settings
from hypothesis import strategies as st

from protocol.generic._cnum import atoi, cvtt_int32, f32, strtod, strtol0

LIBC = ctypes.CDLL("libc.so.6")
LIBC.strtod.restype = ctypes.c_double
LIBC.strtod.argtypes = [ctypes.c_char_p, ctypes.c_void_p]
LIBC.atoi.restype = ctypes.c_int
LIBC.atoi.argtypes = [ctypes.c_char_p]
LIBC.strtol.restype = ctypes.c_long
LIBC.strtol.argtypes = [ctypes.c_char_p, ctypes.c_void_p, ctypes.c_int]

numberish = st.text(alphabet=" \t\n+-.0123456789eExXpPaAfFinInNtyY()_", max_size=30)


def same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or (a == b and math.copysign(1, a) == math.copysign(1, b))


@settings(max_examples=500, deadline=None)
@given(text=numberish)
@example("nan(abc)")
@example("-infinity")
@example("0x")
@example("1e-400")
@example("0x1.fffffffffffff8p1023")
@example(" +.5e+3x")
def test_strtod_matches_glibc(text: str) -> None:
    assert same(strtod(text), LIBC.strtod(text.encode(), None))


@settings(max_examples=500, deadline=None)
@given(text=numberish | st.from_regex(r"\A[ ]?[-+]?[0-9]{0,40}\Z"))
@example("9" * 5000)
@example("-2147483649")
def test_atoi_and_strtol_match_glibc(text: str) -> None:
    raw = text.encode()
    assert atoi(text) == LIBC.atoi(raw)
    assert strtol0(text) == LIBC.strtol(raw, None, 0)


def test_bytes_stop_at_nul() -> None:
    assert atoi(b"12\x0034") == 12 and strtod(b"1.5\x00e3") == 1.5


def test_float32_rounding_and_overflow() -> None:
    assert f32(16777217.0) == 16777216.0 and f32(0.1) != 0.1
    assert f32(1e39) == math.inf and f32(-1e39) == -math.inf and math.isnan(f32(math.nan))


def test_x86_conversion_of_undefined_doubles() -> None:
    assert cvtt_int32(math.nan) == cvtt_int32(1e10) == cvtt_int32(-1e10) == -(2**31)
    assert cvtt_int32(-2.9) == -2
