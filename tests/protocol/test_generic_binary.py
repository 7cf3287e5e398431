"""Binary mode against FlightGear 2020.3's captured bytes and its source rules."""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import LocalProtocolError, RemoteProtocolError, generic, xml_path
from protocol.generic import Direction
from tests.protocol.test_generic_config import BINARY, chunk, make

VECTORS = Path(__file__).resolve().parents[1] / "vectors" / "generic"
VECTOR_LIST = json.loads((VECTORS / "vectors.json").read_text())["vectors"]
BINARY_VECTORS = [v for v in VECTOR_LIST if v["protocol"].startswith("run-binary")]

ALL_TYPES = [
    chunk("/t/int", "int"),
    chunk("/t/bool", "bool"),
    chunk("/t/float", "float"),
    chunk("/t/double", "double"),
    chunk("/t/fixed", "fixed"),
    chunk("/t/byte", "byte"),
    chunk("/t/word", "word"),
]
SAMPLE = {
    "/t/int": -123456,
    "/t/bool": True,
    "/t/float": -2.75,
    "/t/double": 0.1,
    "/t/fixed": 1.5,
    "/t/byte": -5,
    "/t/word": 4660,
}


def vector_direction(vector: dict[str, Any]) -> Direction:
    d = generic.load(VECTORS / vector["protocol"]).output
    assert d is not None
    return d


@pytest.mark.parametrize("vector", BINARY_VECTORS, ids=lambda v: v["protocol"])
def test_golden_vectors_encode_byte_exact(vector: dict[str, Any]) -> None:
    d = vector_direction(vector)
    assert d.encode(vector["values"]) == bytes.fromhex(vector["hex"])


@pytest.mark.parametrize("vector", BINARY_VECTORS, ids=lambda v: v["protocol"])
def test_golden_vectors_decode_whole_and_reject_truncated_or_extended(vector: dict[str, Any]) -> None:
    d = vector_direction(vector)
    data = bytes.fromhex(vector["hex"])
    got = d.decode(data)
    expected = dict(vector["values"])
    expected["/test/int"] = 16777216  # FlightGear sent it through float32
    assert got == pytest.approx(expected)
    for bad in (data[:-1], data[1:], data + b"\0", b"\0" + data, b""):
        with pytest.raises(RemoteProtocolError):
            d.decode(bad)


def test_int_goes_through_float32_and_word_is_written_little_endian() -> None:
    d = make("output", BINARY, [chunk("/i", "int"), chunk("/w", "word")])
    assert d.encode({"/i": 16777217, "/w": 0x1234}) == bytes.fromhex("01000000 3412")


def test_word_input_reads_big_endian_unsigned_in_network_order() -> None:
    net = make("input", BINARY, [chunk("/w", "word")])
    host = make("input", BINARY + "<byte_order>host</byte_order>", [chunk("/w", "word")])
    assert net.decode(b"\x12\x34") == {"/w": 0x1234}
    assert net.decode(b"\xff\xff") == {"/w": 65535}  # sg_bswap_16 returns uint16_t
    assert host.decode(b"\xff\xff") == {"/w": -1}
    assert net.encode({"/w": 65535}) == b"\xff\xff"
    with pytest.raises(LocalProtocolError, match="uint16"):
        net.encode({"/w": -1})


def test_negative_zero_becomes_positive_as_offset_plus_value_does() -> None:
    d = make("output", BINARY, [chunk("/f", "float"), chunk("/d", "double")])
    assert d.encode({"/f": -0.0, "/d": -0.0}) == bytes(12)


def test_factor_and_offset_on_output_and_their_inverse() -> None:
    d = make(
        "output", BINARY, [chunk("/a", "double", factor=0.3048, offset=10), chunk("/b", "int", factor=2)]
    )
    data = d.encode({"/a": 100.0, "/b": 21})
    assert data == struct.pack(">di", 10 + 100.0 * 0.3048, 42)
    got = d.decode(data)
    assert got["/a"] == pytest.approx(100.0) and got["/b"] == 21.0


def test_fixed_is_value_times_65536_truncated() -> None:
    d = make("output", BINARY, [chunk("/x", "fixed")])
    assert d.encode({"/x": -1.00001}) == struct.pack(">i", int(-1.00001 * 65536))
    assert d.decode(struct.pack(">i", 98304)) == {"/x": 1.5}


@pytest.mark.parametrize(
    ("type_", "value"),
    [("byte", 128), ("byte", -129), ("word", 40000), ("int", 2**31), ("int", math.nan), ("fixed", 40000.0)],
)
def test_values_outside_the_wire_type_are_local_errors(type_: str, value: float) -> None:
    d = make("output", BINARY, [chunk("/v", type_)])
    with pytest.raises(LocalProtocolError, match="range"):
        d.encode({"/v": value})


def test_unknown_and_missing_properties_are_local_errors() -> None:
    d = generic.load(xml_path("testbed-state")).output
    assert d is not None
    values: dict[str, generic.Value] = dict.fromkeys(d.keys, 1.0)
    with pytest.raises(LocalProtocolError, match="unknown property '/nope'"):
        d.encode({**values, "/nope": 1.0})
    del values["/position/altitude-ft"]
    with pytest.raises(LocalProtocolError, match="missing value.*altitude-ft"):
        d.encode(values)
    with pytest.raises(LocalProtocolError, match="not a number"):
        d.encode({**values, "/position/altitude-ft": [1.0]})  # type: ignore[dict-item]


def test_string_values_read_through_simgear_getters() -> None:
    d = make("output", BINARY, [chunk("/d", "double"), chunk("/b", "bool"), chunk("/i", "int")])
    assert d.encode({"/d": "2.5x", "/b": "false", "/i": "7.9"}) == struct.pack(">d?i", 2.5, False, 7)
    assert d.encode({"/d": "junk", "/b": "true", "/i": True}) == struct.pack(">d?i", 0.0, True, 1)


def test_float_overflow_is_inf_as_the_fpu_gives() -> None:
    d = make("output", BINARY, [chunk("/f", "float")])
    assert d.encode({"/f": 1e39}) == struct.pack(">f", math.inf)


@pytest.mark.parametrize("footer", ["none", "length", "magic,0x53574D31"])
@pytest.mark.parametrize("order", ["network", "host"])
@pytest.mark.parametrize("wrapper", [None, "kiss", "stxetx"])
def test_every_type_round_trips_output(footer: str, order: str, wrapper: str | None) -> None:
    wrap = f"<wrapper>{wrapper}</wrapper>" if wrapper else ""
    d = make(
        "output",
        BINARY + f"<binary_footer>{footer}</binary_footer><byte_order>{order}</byte_order>{wrap}",
        ALL_TYPES,
    )
    data = d.encode(SAMPLE)
    assert d.decode(data) == SAMPLE
    assert d._codec.reference_encode(SAMPLE) == data  # type: ignore[union-attr]
    assert d._codec.reference_decode(data) == SAMPLE  # type: ignore[union-attr]


@pytest.mark.parametrize("order", ["network", "host"])
def test_every_type_round_trips_input(order: str) -> None:
    d = make("input", BINARY + f"<byte_order>{order}</byte_order>", ALL_TYPES)
    data = d.encode(SAMPLE)
    assert len(data) == d.record_size == 24
    assert d.decode(data) == SAMPLE


def test_wrappers_escape_their_special_bytes() -> None:
    kiss = make("output", BINARY + "<wrapper>kiss</wrapper>", [chunk("/a", "int")])
    stx = make("output", BINARY + "<wrapper>stxetx</wrapper>", [chunk("/a", "int")])
    value = {"/a": struct.unpack(">i", b"\xc0\xdb\x00\x00")[0]}  # exact in float32
    assert kiss.encode(value) == bytes.fromhex("c000 dbdc dbdd 00 00 c0")
    assert stx.encode(value) == bytes.fromhex("0002 c0 db 0000 0000 0003")
    assert kiss.decode(kiss.encode(value)) == value and stx.decode(stx.encode(value)) == value
    for bad in (b"\xc0\x00\xdb\x01\x00\x00\x00\xc0", b"\xc0\x00\x00\x00\x00\x01"):
        with pytest.raises(RemoteProtocolError):
            kiss.decode(bad)
    with pytest.raises(RemoteProtocolError):
        stx.decode(bytes.fromhex("0002 c0 db 00 01 0003"))


def test_bad_magic_and_bad_length_footer_are_remote_errors() -> None:
    magic = make("output", BINARY + "<binary_footer>magic,7</binary_footer>", [chunk("/a", "int")])
    length = make("output", BINARY + "<binary_footer>length</binary_footer>", [chunk("/a", "int")])
    with pytest.raises(RemoteProtocolError, match="magic"):
        magic.decode(bytes.fromhex("00000001 00000008"))
    with pytest.raises(RemoteProtocolError, match="length"):
        length.decode(bytes.fromhex("00000001 00000005"))


def test_string_output_host_order_and_network_order_refusal() -> None:
    host = make(
        "output", BINARY + "<byte_order>host</byte_order>", [chunk("/s", "string"), chunk("/b", "bool")]
    )
    assert host.record_size is None
    assert host.encode({"/s": "héllo\0tail", "/b": False}) == b"\x06\0\0\0h\xc3\xa9llo\0"
    assert host.decode(host.encode({"/s": "héllo", "/b": True})) == {"/s": "héllo", "/b": True}
    net = make("output", BINARY, [chunk("/s", "string")])
    assert net.encode({"/s": ""}) == bytes(4)
    with pytest.raises(LocalProtocolError, match="byte_order"):
        net.encode({"/s": "hi"})


def test_input_short_datagram_is_rejected_naming_sizes_and_long_is_truncated() -> None:
    d = make("input", BINARY, [chunk("/a", "int"), chunk("/b", "int"), chunk("/c", "word")])
    with pytest.raises(RemoteProtocolError, match="expected: 10 but received: 5"):
        d.decode(bytes(5))
    assert d.decode(struct.pack(">iih", 1, 2, 3) + b"tail") == {"/a": 1, "/b": 2, "/c": 3}


def test_input_ignores_footer_wrapper_and_string_chunks() -> None:
    d = make(
        "input",
        BINARY + "<binary_footer>magic,1</binary_footer><wrapper>kiss</wrapper>",
        [chunk("/s", "string"), chunk("/a", "int")],
    )
    assert d.record_size == 4
    assert d.decode(struct.pack(">i", 9)) == {"/a": 9}
    assert d.encode({"/s": "ignored", "/a": 9}) == struct.pack(">i", 9)


def test_input_record_length_pads_and_is_required() -> None:
    d = make("input", BINARY + "<record_length>8</record_length>", [chunk("/a", "int")])
    assert d.encode({"/a": 3}) == struct.pack(">i", 3) + bytes(4)
    with pytest.raises(RemoteProtocolError, match="expected: 8"):
        d.decode(struct.pack(">i", 3))


def test_input_rules_forward_factor_offset_clip_wrap_relative() -> None:
    d = make(
        "input",
        BINARY,
        [
            chunk("/lin", "double", factor=2, offset=1),
            chunk("/clip", "float", min=0, max=10),
            chunk("/wrap", "double", min=0, max=360, wrap="true"),
            chunk("/rel", "int", relative="true"),
            chunk("/tog", "bool", relative="true"),
            chunk("/int", "int", factor=0.5),
        ],
    )
    data = struct.pack(">dfdi?i", 3.5, 15.0, 370.0, 5, True, 7)
    got = d.decode(data, current={"/rel": 10, "/tog": True})
    assert got == {"/lin": 8.0, "/clip": 10.0, "/wrap": 10.0, "/rel": 15, "/tog": False, "/int": 3}
    assert d.decode(data)["/rel"] == 5 and d.decode(data)["/tog"] is True


def test_input_float_nan_passes_clipping_as_in_simgear() -> None:
    d = make("input", BINARY, [chunk("/a", "float", min=-1, max=1)])
    assert math.isnan(float(d.decode(struct.pack(">f", math.nan))["/a"]))


def test_input_int_overflow_is_what_x86_gives() -> None:
    d = make("input", BINARY, [chunk("/a", "int", factor=1e10)])
    assert d.decode(struct.pack(">i", 5)) == {"/a": -(2**31)}


# -- fast path agrees with the reference path ----------------------------------------------------------

finite = st.floats(allow_nan=False, allow_infinity=False, width=32)
anyfloat = st.floats(allow_nan=True, allow_infinity=True)


def _state_values(draw: st.DrawFn, d: Direction) -> dict[str, generic.Value]:
    out: dict[str, generic.Value] = {}
    for c in d.chunks:
        out[c.node] = draw(st.booleans()) if c.type.value == "bool" else draw(anyfloat)
    return out


@st.composite
def state_values(draw: st.DrawFn) -> dict[str, generic.Value]:
    return _state_values(draw, STATE)


STATE = generic.load(xml_path("testbed-state")).output
CTRLS = generic.load(xml_path("testbed-ctrls")).input
assert STATE is not None and CTRLS is not None


@settings(max_examples=200, deadline=None)
@given(values=state_values())
def test_state_fast_path_equals_reference(values: dict[str, generic.Value]) -> None:
    assert STATE is not None
    codec: Any = STATE._codec
    data = STATE.encode(values)
    assert data == codec.reference_encode(values)
    assert repr(STATE.decode(data)) == repr(codec.reference_decode(data))


@settings(max_examples=200, deadline=None)
@given(data=st.binary(min_size=64, max_size=80))
def test_ctrls_fast_decode_equals_reference(data: bytes) -> None:
    assert CTRLS is not None
    codec: Any = CTRLS._codec
    assert repr(CTRLS.decode(data)) == repr(codec.reference_decode(data))
    for key, value in CTRLS.decode(data).items():
        if not math.isnan(float(value)):
            assert CTRLS.decode(CTRLS.encode({**dict.fromkeys(CTRLS.keys, 0.0), key: value}))[key] == value


@settings(max_examples=200, deadline=None)
@given(data=st.binary(min_size=24, max_size=30))
def test_all_types_input_fast_decode_equals_reference(data: bytes) -> None:
    for order in ("network", "host"):
        d = make(
            "input",
            BINARY + f"<byte_order>{order}</byte_order>",
            [
                c.replace(
                    "</chunk>", "<factor>0.5</factor><offset>3</offset><min>-9</min><max>99</max></chunk>"
                )
                for c in ALL_TYPES
            ],
        )
        codec: Any = d._codec
        assert repr(d.decode(data)) == repr(codec.reference_decode(data))


def test_numpy_scalars_are_property_values_too() -> None:
    import numpy as np

    assert STATE is not None
    values: dict[str, Any] = {k: np.float32(1.5) for k in STATE.keys}
    values["/engines/engine/running"] = np.bool_(True)
    data = STATE.encode(values)
    assert data == STATE._codec.reference_encode(values)  # type: ignore[union-attr]
    assert STATE.decode(data)["/engines/engine/running"] is True
    with pytest.raises(LocalProtocolError, match="not a number"):
        STATE.encode({k: np.zeros(2) for k in STATE.keys})


def test_const_chunks_read_their_text_through_the_type_getter() -> None:
    d = make(
        "output",
        BINARY,
        [
            "<chunk><const>42.9</const><type>int</type></chunk>",
            chunk("/a", "byte"),
            "<chunk><const>true</const><type>bool</type><node>/ignored</node></chunk>",
        ],
    )
    assert d.keys == {"/a"}
    assert d.encode({"/a": 1}) == struct.pack(">ib?", 42, 1, True)
    assert d._codec.reference_encode({"/a": 1}) == d.encode({"/a": 1})  # type: ignore[union-attr]
    assert d.decode(struct.pack(">ib?", 42, 1, True)) == {"/a": 1}
