"""ASCII mode: FlightGear's snprintf output, its strstr/atoi/strtod input parser and line buffer."""

from __future__ import annotations

import ctypes
import json
import math
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import LocalProtocolError, RemoteProtocolError, generic
from protocol.generic._printf import format_float, format_int, format_str, parse
from tests.protocol.test_generic_config import chunk, make

VECTORS = Path(__file__).resolve().parents[1] / "vectors" / "generic"
ASCII_VECTORS = [
    v for v in json.loads((VECTORS / "vectors.json").read_text())["vectors"] if "ascii" in v["protocol"]
]
COMMA = "<var_separator>,</var_separator><line_separator>newline</line_separator>"
LIBC = ctypes.CDLL("libc.so.6")


def c_snprintf(fmt: bytes, arg: int | float | bytes) -> bytes:
    """The real glibc snprintf(buf, 255, fmt, arg), as FlightGear calls it."""
    buf = ctypes.create_string_buffer(255)
    if isinstance(arg, bytes):
        c_arg: Any = ctypes.c_char_p(arg)
    elif isinstance(arg, float):
        c_arg = ctypes.c_double(arg)
    else:
        c_arg = ctypes.c_int(arg)
    LIBC.snprintf(buf, 255, fmt, c_arg)
    return buf.value


@pytest.mark.parametrize("vector", ASCII_VECTORS, ids=lambda v: v["protocol"])
def test_golden_ascii_vector(vector: dict[str, Any]) -> None:
    d = generic.load(VECTORS / vector["protocol"]).output
    assert d is not None
    data = bytes.fromhex(vector["hex"])
    assert d.encode(vector["values"]) == data
    assert d.decode(data) == {**vector["values"], "/test/int": 16777216}
    for bad in (data[:-1], data[1:], b"x" + data):
        with pytest.raises(RemoteProtocolError):
            d.decode(bad)


# -- output: every conversion agrees with glibc ------------------------------------------------------

int_formats = st.builds(
    lambda flags, width, prec, length, conv: f"%{flags}{width}{prec}{length}{conv}".encode(),
    st.text("-+ #0", max_size=3),
    st.sampled_from(["", "1", "5", "12"]),
    st.sampled_from(["", ".", ".0", ".3", ".8"]),
    st.sampled_from(["", "h", "hh"]),
    st.sampled_from(list("diouxX")),
)
float_formats = st.builds(
    lambda flags, width, prec, length, conv: f"%{flags}{width}{prec}{length}{conv}".encode(),
    st.text("-+ #0", max_size=3),
    st.sampled_from(["", "1", "8", "20"]),
    st.sampled_from(["", ".", ".0", ".3", ".12"]),
    st.sampled_from(["", "l"]),
    st.sampled_from(list("eEfFgG")),
)


@settings(max_examples=400, deadline=None)
@given(fmt=int_formats, value=st.integers(-(2**31), 2**31 - 1))
def test_integer_conversions_match_glibc(fmt: bytes, value: int) -> None:
    spec = parse(fmt).spec
    assert spec is not None
    assert format_int(spec, value)[:254] == c_snprintf(fmt, value)


@settings(max_examples=400, deadline=None)
@given(fmt=float_formats, value=st.floats(allow_nan=True, allow_infinity=True))
def test_float_conversions_match_glibc(fmt: bytes, value: float) -> None:
    spec = parse(fmt).spec
    assert spec is not None
    assert format_float(spec, value)[:254] == c_snprintf(fmt, value)


@settings(max_examples=200, deadline=None)
@given(
    fmt=st.sampled_from([b"%s", b"%10s", b"%-10s", b"%.2s", b"%5.1s", b"[%s]"]),
    value=st.binary(max_size=20).filter(lambda b: b"\0" not in b),
)
def test_string_conversion_matches_glibc(fmt: bytes, value: bytes) -> None:
    f = parse(fmt)
    assert f.spec is not None
    assert f.prefix + format_str(f.spec, value) + f.suffix == c_snprintf(fmt, value)


def test_char_conversion_and_literal_percent() -> None:
    d = make("output", COMMA, [chunk("/c", "int", format="%c"), chunk("/p", "float", format="%.0f%%")])
    assert d.encode({"/c": 65, "/p": 99.5}) == b"A,100%\n"


def test_default_format_is_percent_d_for_every_type() -> None:
    d = make(
        "output",
        COMMA,
        [chunk("/f", "float"), chunk("/d", "double"), chunk("/b", "bool"), chunk("/i", "int")],
    )
    # %d with a double argument is undefined in C; we print the truncated value (lint flags it).
    assert d.encode({"/f": -2.75, "/d": 7.9, "/b": True, "/i": 16777217}) == b"-2,7,1,16777216\n"


def test_output_factor_offset_and_type_rules() -> None:
    d = make(
        "output",
        COMMA,
        [
            chunk("/a", "float", format="%.3f", factor=0.3048),
            chunk("/w", "word"),
            chunk("/b", "byte"),
            chunk("/x", "fixed", format="%.2f"),
        ],
    )
    # ASCII byte and word print (int)val: no 8/16-bit narrowing as in binary mode.
    assert d.encode({"/a": 1000.0, "/w": 70000, "/b": 300, "/x": 1.5}) == b"304.800,70000,300,1.50\n"
    assert d.decode(b"304.800,70000,300,1.50\n") == pytest.approx(
        {"/a": 1000.0, "/w": 70000, "/b": 300, "/x": 1.5}
    )


def test_fields_are_cut_at_254_bytes() -> None:
    d = make("output", COMMA, [chunk("/s", "string", format="%s")])
    assert d.encode({"/s": "x" * 300}) == b"x" * 254 + b"\n"


def test_percent_n_formats_are_emptied_by_simgear() -> None:
    d = make("output", COMMA, [chunk("/a", "int", format="A%nB"), chunk("/b", "int")])
    assert d.encode({"/a": 1, "/b": 2}) == b",2\n"


def test_literal_and_const_chunks_need_no_value_and_are_checked_on_decode() -> None:
    d = make(
        "output",
        COMMA,
        [
            "<chunk><format>XGPS</format><node></node></chunk>",
            "<chunk><const>hello</const><type>string</type><format>%s</format></chunk>",
            chunk("/a", "int"),
        ],
    )
    assert d.encode({"/a": 3}) == b"XGPS,hello,3\n"
    assert d.decode(b"XGPS,hello,3\n") == {"/a": 3}
    with pytest.raises(RemoteProtocolError):
        d.decode(b"XGPT,hello,3\n")


@pytest.mark.parametrize(
    ("fmt", "type_", "match"),
    [
        ("%d %d", "int", "2 conversions"),
        ("%*d", "int", "second argument"),
        ("%a", "double", "cannot be reproduced"),
        ("%s", "int", "crash"),
        ("%d", "string", "pointer"),
        ("%ld", "int", "wider"),
    ],
)
def test_formats_we_cannot_reproduce_are_local_errors(fmt: str, type_: str, match: str) -> None:
    d = make("output", COMMA, [chunk("/a", type_, format=fmt)])
    with pytest.raises(LocalProtocolError, match=match):
        d.encode({"/a": "x" if type_ == "string" else 1})


def test_preamble_and_postamble_are_separate_datagrams() -> None:
    d = make(
        "output", COMMA + r"<preamble>start\n</preamble><postamble>end\x21</postamble>", [chunk("/a", "int")]
    )
    assert (d.preamble, d.postamble) == (b"start\n", b"end!")
    assert d.encode({"/a": 1}) == b"1\n"


def test_embedded_nul_in_a_separator_zeroes_the_rest_as_strncpy_does() -> None:
    d = make(
        "output",
        r"<var_separator>\x00</var_separator><line_separator>newline</line_separator>",
        [chunk("/a", "int"), chunk("/b", "int")],
    )
    assert d.encode({"/a": 12, "/b": 34}) == b"12\0\0\0\0"


# -- input: the parser ------------------------------------------------------------------------------


def test_input_factor_offset_clip_and_toggle() -> None:
    d = make(
        "input",
        COMMA,
        [
            chunk("/lin", "double", factor=2, offset=1),
            chunk("/clip", "float", min=0, max=10),
            chunk("/tog", "bool", relative="true"),
        ],
    )
    assert d.decode(b"3.5,15,1\n", current={"/tog": False}) == {"/lin": 8.0, "/clip": 10.0, "/tog": True}


def test_input_atoi_junk_fewer_and_extra_fields() -> None:
    d = make(
        "input",
        COMMA,
        [chunk("/i", "int"), chunk("/d", "double"), chunk("/s", "string"), chunk("/b", "bool")],
    )
    assert d.decode(b"7.9,junk,hi,0.5,extra\n") == {"/i": 7, "/d": 0.0, "/s": "hi", "/b": True}
    assert d.decode(b"-3,2e3\n") == {"/i": -3, "/d": 2000.0}  # the rest keep their values
    assert d.decode(b"\n") == {"/i": 0}


def test_input_line_separator_not_found_is_parsed_with_it_left_in() -> None:
    d = make(
        "input",
        r"<var_separator>,</var_separator><line_separator>\r\n</line_separator>",
        [chunk("/i", "int"), chunk("/s", "string")],
    )
    assert d.decode(b"1,a\r\n") == {"/i": 1, "/s": "a"}
    assert d.decode(b"1,a\n") == {"/i": 1, "/s": "a\n"}


def test_input_nul_ends_the_line_for_c_string_functions() -> None:
    d = make("input", COMMA, [chunk("/i", "int"), chunk("/j", "int")])
    assert d.decode(b"12\x003,4\n") == {"/i": 12}


def test_input_carriagereturn_bug_reads_only_the_first_field() -> None:
    d = make(
        "input", "<var_separator>carriagereturn</var_separator>", [chunk("/a", "int"), chunk("/b", "int")]
    )
    assert d.decode(b"5\r6\n") == {"/a": 5}
    with pytest.raises(LocalProtocolError, match="first chunk"):
        d.encode({"/a": 5, "/b": 6})


def test_several_lines_in_one_datagram_apply_in_order() -> None:
    d = make("input", COMMA, [chunk("/a", "int", relative="true")])
    assert d.decode(b"1\n2\n3\npartial", current={"/a": 10}) == {"/a": 16}


def test_reader_joins_datagrams_without_newline() -> None:
    d = make("input", COMMA, [chunk("/a", "int"), chunk("/b", "double")])
    reader = d.reader()
    assert reader.feed(b"1,") == []
    assert reader.pending == b"1,"
    assert reader.feed(b"2.5\n3,") == [{"/a": 1, "/b": 2.5}]
    assert reader.feed(b"4\n5,6\n") == [{"/a": 3, "/b": 4.0}, {"/a": 5, "/b": 6.0}]
    assert reader.state == {"/a": 5, "/b": 6.0}


def test_reader_drops_a_full_buffer_with_a_remote_error() -> None:
    reader = make("input", COMMA, [chunk("/a", "int")]).reader()
    reader.feed(b"x" * 10000)
    with pytest.raises(RemoteProtocolError, match="without a newline"):
        reader.feed(b"y" * 10000)
    assert reader.feed(b"7\n") == [{"/a": 7}]


def test_reader_is_only_for_ascii_input() -> None:
    with pytest.raises(LocalProtocolError):
        make("output", COMMA, [chunk("/a", "int")]).reader()


# -- round trips --------------------------------------------------------------------------------------

EVERY_TYPE = [
    chunk("/int", "int"),
    chunk("/bool", "bool"),
    chunk("/float", "float", format="%.9g"),
    chunk("/double", "double", format="%.17g"),
    chunk("/string", "string", format="%s"),
    chunk("/fixed", "fixed", format="%.9g"),
    chunk("/byte", "byte"),
    chunk("/word", "word"),
]
VALUES: dict[str, generic.Value] = {
    "/int": -42,
    "/bool": True,
    "/float": -2.75,
    "/double": 0.1,
    "/string": "héllo",
    "/fixed": 1.5,
    "/byte": -5,
    "/word": 4660,
}


@pytest.mark.parametrize("direction", ["output", "input"])
def test_every_type_round_trips(direction: str) -> None:
    d = make(direction, r"<var_separator>\t</var_separator><line_separator>\r\n</line_separator>", EVERY_TYPE)
    assert d.decode(d.encode(VALUES)) == VALUES


@settings(max_examples=200, deadline=None)
@given(
    i=st.integers(-(2**31), 2**31 - 1),
    f=st.floats(width=32, allow_nan=False),
    x=st.floats(allow_nan=False),
    b=st.booleans(),
    s=st.text(
        alphabet=st.characters(blacklist_characters="\t\n\0", blacklist_categories=("Cs",)), max_size=30
    ),
)
def test_input_encode_is_read_back_exactly(i: int, f: float, x: float, b: bool, s: str) -> None:
    d = make("input", r"<var_separator>\t</var_separator>", EVERY_TYPE[:5])
    values: dict[str, generic.Value] = {"/int": i, "/bool": b, "/float": f, "/double": x, "/string": s}
    got = d.decode(d.encode(values))
    assert got == values or (math.isnan(float(got["/float"])) and math.isnan(f))


@settings(max_examples=300, deadline=None)
@given(data=st.binary(max_size=300))
def test_input_decode_of_any_bytes_is_total(data: bytes) -> None:
    d = make("input", COMMA, EVERY_TYPE)
    got = d.decode(data + b"\n")
    assert set(got) <= d.keys


def test_huge_numbers_parse_as_glibc_clamps_them() -> None:
    d = make("input", COMMA, [chunk("/i", "int"), chunk("/d", "double")])
    assert d.decode(b"9" * 5000 + b"," + b"9" * 5000 + b"\n") == {"/i": -1, "/d": math.inf}
    out = make("output", COMMA, [chunk("/i", "int")])
    with pytest.raises(RemoteProtocolError):
        out.decode(b"9" * 5000 + b"\n")
