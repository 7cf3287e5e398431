"""The C codec's input mode (``RawCodec(..., clip=..., min_size=...)``): what FlightGear sets from
a datagram sent to a raw ``<input>`` section (the testbed's controls protocol), against the
generated and the reference paths. See test_rawcodec.py for the output side."""

from __future__ import annotations

import math
import struct
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import generic, xml_path
from protocol.generic._rawcodec import RawCodec  # a failed build fails here, loudly
from tests.protocol.test_generic_config import BINARY, chunk, make
from tests.protocol.test_rawcodec import Pair, _both, _outcome, _pure_python

CTRLS = generic.load(xml_path("testbed-ctrls")).input
assert CTRLS is not None
with _pure_python():
    PURE_CTRLS = generic.load(xml_path("testbed-ctrls")).input
assert PURE_CTRLS is not None

INPUT_SECTIONS = {
    "ctrls": None,
    "host-padded-repeats": (BINARY + "<byte_order>host</byte_order><record_length>40</record_length>",
                            [chunk("/i/d", "double", min=-2.5, max=3), chunk("/i/b", "bool", min=0, max=1),
                             chunk("/i/f", "float", min=0.1, max=0.7), chunk("/i/d", "double"),
                             chunk("/i/g", "float", min=1, max=1)]),  # max == min: no clip
    "one-double": (BINARY, [chunk("/one", "double", min=-1e300, max=1e300)]),
}


def _input(name: str) -> Pair:
    spec = INPUT_SECTIONS[name]
    if spec is None:
        return CTRLS, PURE_CTRLS  # type: ignore[return-value]
    return _both("input", *spec)


def _decodes_in_c(d: generic.Direction) -> bool:
    return isinstance(getattr(d._codec.decode, "__self__", None), RawCodec)


@pytest.mark.parametrize("name", sorted(INPUT_SECTIONS))
def test_clipped_raw_input_sections_decode_in_c(name: str) -> None:
    d, pure = _input(name)
    assert _decodes_in_c(d) and not _decodes_in_c(pure)
    assert not isinstance(getattr(d._codec.encode, "__self__", None), RawCodec)  # encode stays generated


@pytest.mark.parametrize(
    "chunks",
    [
        [chunk("/a", "double", relative="true")],
        [chunk("/a", "double", min=0, max=360, wrap="true")],
        [chunk("/a", "float", factor=2)],
        [chunk("/a", "int")],
        [chunk("/a", "float"), chunk("/b", "string")],
    ],
)
def test_other_input_sections_keep_the_generated_decode(chunks: list[str]) -> None:
    assert not _decodes_in_c(make("input", BINARY, chunks))


@pytest.mark.parametrize("name", sorted(INPUT_SECTIONS))
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_input_decode_equals_the_generated_and_reference_paths(name: str, data: st.DataObject) -> None:
    """Random records (NaN, inf, -0.0, values beyond the clip), longer and shorter datagrams."""
    d, pure = _input(name)
    size = d._codec.record_size
    body = data.draw(st.binary(min_size=size, max_size=size))
    for payload in (body, body + data.draw(st.binary(max_size=9)), body[:-1], b""):
        got = _outcome(d.decode, payload)
        assert got == _outcome(pure.decode, payload) == _outcome(d._codec.reference_decode, payload)
        assert got == _outcome(d.decoder(), payload)  # the function decode ends in, bound once
        if isinstance(got, str):
            zeros = [v for v in d.decode(payload).values() if v == 0.0 and type(v) is float]
            assert all(math.copysign(1.0, v) > 0 for v in zeros)  # 0.0 + x: FlightGear reads +0.0


def test_input_decode_clips_like_flightgear_and_lets_nan_through() -> None:
    d, pure = _input("host-padded-repeats")
    record = struct.pack("<d?fdf", 9.0, True, 0.05, float("nan"), -0.0).ljust(40, b"\0")
    got = d.decode(record)
    # /i/d: the repeated node keeps its first place and its last value (NaN, unclipped there).
    assert list(got) == ["/i/d", "/i/b", "/i/f", "/i/g"]
    f32 = lambda x: struct.unpack("f", struct.pack("f", x))[0]  # noqa: E731
    assert math.isnan(got["/i/d"]) and got["/i/b"] is True and got["/i/f"] == f32(0.1)
    assert math.copysign(1.0, got["/i/g"]) == 1.0
    assert repr(got) == repr(pure.decode(record))
    clipped = d.decode(struct.pack("<d?fdf", 9.0, False, 0.9, -7.0, 5.0).ljust(40, b"\0"))
    assert clipped["/i/d"] == -7.0 and clipped["/i/f"] == f32(0.7)  # the repeat has no bounds
    one, _ = _input("one-double")
    assert one.decode(struct.pack(">d", -math.inf)) == {"/one": -1e300}


def test_input_mode_refuses_bad_specs_and_keeps_encode_generated() -> None:
    def build(**kw: Any) -> RawCodec:
        return RawCodec(("/a",), b"d", True, b"", lambda v: b"", lambda *a, **k: {}, **kw)

    with pytest.raises(ValueError, match="input mode needs"):
        build(min_size=4, clip=(None,))  # shorter than the chunk
    with pytest.raises(ValueError, match="input mode needs"):
        build(min_size=8)
    with pytest.raises(ValueError, match="clip needs input mode"):
        build(clip=(None,))
    with pytest.raises(ValueError, match=r"clip\[0\] is neither"):
        build(min_size=8, clip=((0, 1),))
    codec = build(min_size=8, clip=((0.0, 1.0),))
    assert codec.encode({"/a": 0.5}) == b""  # the fallback's
    with pytest.raises(TypeError, match="output sections"):
        codec.encode_sources((0,), (1.0,))
    assert codec.decode(struct.pack(">d", 3.0) + b"tail") == {"/a": 1.0}
