"""The C codec (``protocol.generic._rawcodec``) for raw binary output sections.

It stands in front of the generated Python path (``_binary_fast``) and hands it everything it does
not take itself, so for every input the three paths (C, generated, reference) give the same bytes,
the same dict or the same error. CI builds the module (setup.py); if the build failed this file
fails rather than skip: without it the codec benchmark misses its goal.
"""

from __future__ import annotations

import math
import struct
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from decimal import Decimal
from types import MappingProxyType
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import LocalProtocolError, RemoteProtocolError, generic, xml_path
from protocol.generic import _binary_fast
from protocol.generic._rawcodec import RawCodec  # a failed build fails here, loudly
from tests.protocol.test_generic_config import BINARY, chunk, make


@contextmanager
def _pure_python() -> Iterator[None]:
    saved, _binary_fast.RawCodec = _binary_fast.RawCodec, None
    try:
        yield
    finally:
        _binary_fast.RawCodec = saved


Pair = tuple[generic.Direction, generic.Direction]


def _both(direction: str, settings_xml: str, chunks: list[str]) -> Pair:
    """The section with the C codec, and the same section on the generated path alone."""
    with_c = make(direction, settings_xml, chunks)
    with _pure_python():
        pure = make(direction, settings_xml, chunks)
    return with_c, pure


def _uses_c(d: generic.Direction) -> bool:
    return isinstance(getattr(d.encoder(), "__self__", None), RawCodec) and isinstance(
        getattr(d.decoder(), "__self__", None), RawCodec
    )


def _outcome(fn: Callable[..., Any], *args: Any) -> Any:
    """Bytes, or repr of a dict (so NaN and -0.0 compare), or the error type and message."""
    try:
        got = fn(*args)
    except (LocalProtocolError, RemoteProtocolError, TypeError) as exc:
        return type(exc), str(exc)
    return repr(got) if isinstance(got, dict) else got


STATE = generic.load(xml_path("testbed-state")).output
assert STATE is not None
with _pure_python():
    PURE_STATE = generic.load(xml_path("testbed-state")).output
assert PURE_STATE is not None
STATE_VALUES: dict[str, Any] = {
    c.node: (True if c.type.value == "bool" else (i - 15) * 0.37) for i, c in enumerate(STATE.chunks)
}

SECTIONS = {
    "state": None,
    "dup-network-magic": (BINARY + "<binary_footer>magic,0x7e11</binary_footer>",
                          [chunk("/r/d", "double"), chunk("/r/b", "bool"), chunk("/r/f", "float"),
                           chunk("/r/d", "double")]),
    "host-length": (BINARY + "<binary_footer>length</binary_footer><byte_order>host</byte_order>",
                    [chunk("/h/f", "float"), chunk("/h/d", "double"), chunk("/h/b", "bool")]),
    "one-float": (BINARY, [chunk("/one", "float")]),
    "one-bool": (BINARY, [chunk("/one", "bool")]),
}


def _section(name: str) -> Pair:
    spec = SECTIONS[name]
    if spec is None:
        return STATE, PURE_STATE  # type: ignore[return-value]
    return _both("output", *spec)


def test_the_module_is_built_and_the_state_protocol_runs_on_it() -> None:
    assert _uses_c(STATE)
    assert not _uses_c(PURE_STATE)
    assert STATE.encoder().__self__.size == len(STATE.encode(STATE_VALUES)) == 149  # type: ignore[attr-defined]


@pytest.mark.parametrize("name", sorted(SECTIONS))
def test_raw_sections_run_on_it(name: str) -> None:
    assert _uses_c(_section(name)[0])


@pytest.mark.parametrize(
    "chunks",
    [
        [chunk("/a", "double", factor=2)],  # arithmetic on the way out
        [chunk("/a", "float", offset=1)],
        [chunk("/a", "int")],
        [chunk("/a", "float"), chunk("/b", "string")],
        [chunk("/a", "double"), "<chunk><name>k</name><type>float</type><const>2</const></chunk>"],
    ],
)
def test_sections_with_other_chunks_keep_the_generated_path(chunks: list[str]) -> None:
    assert not _uses_c(make("output", BINARY, chunks))


def test_wrapped_sections_and_input_sections_keep_the_generated_path() -> None:
    assert not _uses_c(make("output", BINARY + "<wrapper>kiss</wrapper>", [chunk("/a", "double")]))
    assert not _uses_c(make("input", BINARY, [chunk("/a", "double")]))


SPECIAL = [-0.0, 0.0, -1e-50, 1e-50, -1e-300, -5e-324, float("nan"), -float("nan"), float("inf"),
           -float("inf"), 3.4028235e38, 3.5e38, -3.5e38, 1.7e308, 2**53 + 1, -(2**63), 2**1100, 7, 0,
           True, False, np.float64(-0.0), np.float32(1.5), "2.5", "-0", "true", None,
           Decimal("1.5")]
VALUE = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from(SPECIAL), st.integers(),
                  st.booleans())


@pytest.mark.parametrize("name", sorted(SECTIONS))
@settings(max_examples=150, deadline=None)
@given(data=st.data())
@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # numpy scalars warn of overflow and NaN
def test_encode_equals_the_generated_and_reference_paths(name: str, data: st.DataObject) -> None:
    d, pure = _section(name)
    nodes = sorted({c.node for c in d.chunks})
    values = {n: data.draw(VALUE) for n in nodes}
    got = _outcome(d.encode, values)
    assert got == _outcome(pure.encode, values)
    assert got == _outcome(d._codec.reference_encode, values)
    if isinstance(got, bytes):
        decoded = _outcome(d.decode, got)
        assert decoded == _outcome(pure.decode, got) == _outcome(d._codec.reference_decode, got)
        zeros = [v for v in d.decode(got).values() if v == 0.0 and type(v) is float]
        assert all(math.copysign(1.0, v) > 0 for v in zeros)  # FlightGear's "0 + x" never sends -0.0


@pytest.mark.parametrize("name", sorted(SECTIONS))
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_decode_equals_the_reference_on_random_bytes(name: str, data: st.DataObject) -> None:
    d, pure = _section(name)
    size = d.encoder().__self__.size  # type: ignore[attr-defined]
    good = d.encode({c.node: (True if c.type.value == "bool" else 1.0) for c in d.chunks})
    body = data.draw(st.binary(min_size=size, max_size=size))
    for payload in (body[: size - (len(good) - d.record_size)] + good[d.record_size:],  # type: ignore[operator]
                    body, body[:-1], body + b"\0", b""):
        got = _outcome(d.decode, payload)
        assert got == _outcome(pure.decode, payload) == _outcome(d._codec.reference_decode, payload)


def test_inputs_it_does_not_take_go_to_the_generated_path_unchanged() -> None:
    expected = PURE_STATE.encode(STATE_VALUES)
    data = STATE.encode(STATE_VALUES)
    assert data == expected

    class Sub(dict[str, Any]):
        pass

    assert STATE.encode(Sub(STATE_VALUES)) == expected  # not an exact dict
    assert STATE.encode(MappingProxyType(STATE_VALUES)) == expected  # not a dict at all
    as_numpy = {k: (np.float64(v) if type(v) is float else v) for k, v in STATE_VALUES.items()}
    assert STATE.encode(as_numpy) == expected
    as_str = {k: (repr(v) if type(v) is float else v) for k, v in STATE_VALUES.items()}
    assert STATE.encode(as_str) == PURE_STATE.encode(as_str)
    swapped = {k: v for k, v in STATE_VALUES.items() if k != "/position/altitude-ft"} | {"/x": 1.0}
    with pytest.raises(LocalProtocolError, match="unknown property '/x'"):  # right size, one key wrong
        STATE.encode(swapped)
    with pytest.raises(LocalProtocolError, match="unknown property"):
        STATE.encode({**STATE_VALUES, "/x": 1.0})
    with pytest.raises(LocalProtocolError, match="missing value"):
        STATE.encode({k: v for k, v in STATE_VALUES.items() if k != "/position/altitude-ft"})
    with pytest.raises(LocalProtocolError):
        STATE.encode({**STATE_VALUES, "/position/altitude-ft": 2**1100})  # no double holds it
    for other in (bytearray(data), memoryview(data)):
        assert STATE.decode(other) == PURE_STATE.decode(data)
    with pytest.raises(RemoteProtocolError, match="bad magic"):
        STATE.decode(data[:-1] + b"\x00")


def test_decode_takes_current_like_the_method_and_words_bad_calls_the_same() -> None:
    data = STATE.encode(STATE_VALUES)
    plain = STATE.decode(data)
    assert type(plain) is dict and list(plain) == list(STATE_VALUES)
    assert STATE.decode(data, {"/a": 1.0}) == STATE.decode(data, current={"/a": 1.0}) == plain
    assert STATE.decode(data, None) == plain
    c_decode, py_decode = STATE.decoder(), PURE_STATE.decoder()  # the functions the method calls
    assert c_decode(d=data) == py_decode(d=data) == plain  # the generated function's name
    assert c_decode(data, {"/a": 1.0}) == py_decode(data, current={"/a": 1.0}) == plain
    for args, kwargs in (((), {}), ((data,), {"bogus": 1}), ((data, None, None), {})):
        with pytest.raises(TypeError) as c_error:
            c_decode(*args, **kwargs)
        with pytest.raises(TypeError) as py_error:
            py_decode(*args, **kwargs)
        assert str(c_error.value) == str(py_error.value)


def test_values_and_results_hold_no_stray_references() -> None:
    value = 1234.5678
    values = {**STATE_VALUES, "/position/altitude-ft": value}
    before = sys.getrefcount(value), [sys.getrefcount(k) for k in values]
    for _ in range(2000):
        data = STATE.encode(values)
    assert (sys.getrefcount(value), [sys.getrefcount(k) for k in values]) == before
    decoded = STATE.decode(data)
    keys_before = [sys.getrefcount(k) for k in decoded]
    for _ in range(2000):
        STATE.decode(data)
    assert [sys.getrefcount(k) for k in decoded] == keys_before
    # Each value is held by its dict alone, as on the generated path.
    c_counts = [sys.getrefcount(v) for v in STATE.decode(data).values()]
    py_counts = [sys.getrefcount(v) for v in PURE_STATE.decode(data).values()]
    assert c_counts == py_counts


def test_float_chunks_round_like_the_fpu() -> None:
    # float32 rounding, overflow to inf, a tiny negative to +0.0, the largest float32 kept.
    d, pure = _section("one-float")
    for x, wire in ((0.1, struct.pack(">f", 0.1)), (3.5e38, struct.pack(">f", math.inf)),
                    (-3.5e38, struct.pack(">f", -math.inf)), (-1e-60, b"\0\0\0\0"),
                    (3.4028235e38, struct.pack(">f", 3.4028235e38)), (-0.0, b"\0\0\0\0")):
        assert d.encode({"/one": x}) == pure.encode({"/one": x}) == wire


def test_the_constructor_refuses_bad_specs() -> None:
    def ok(v: Any) -> Any:
        return v

    with pytest.raises(ValueError, match="same, non-zero length"):
        RawCodec(("/a", "/b"), b"d", True, b"", ok, ok)
    with pytest.raises(ValueError, match="unknown chunk kind i"):
        RawCodec(("/a",), b"i", True, b"", ok, ok)
    with pytest.raises(TypeError, match="str"):
        RawCodec((1,), b"d", True, b"", ok, ok)
    with pytest.raises(TypeError, match="callable"):
        RawCodec(("/a",), b"d", True, b"", None, ok)
    codec = RawCodec(("/a",), b"d", True, b"", ok, ok)
    with pytest.raises(TypeError, match="once"):
        codec.__init__(("/a",), b"d", True, b"", ok, ok)  # type: ignore[misc]
    assert codec.encode({"/a": 2.0}) == struct.pack(">d", 2.0)
    assert codec.encode({"/b": 2.0}) == {"/b": 2.0}  # handed to the fallback as it is


def test_a_dropped_direction_is_collected() -> None:
    # The generated fallbacks reach back to the codec that holds the C object's methods: a cycle
    # through the C object, which the garbage collector must be able to see.
    import gc
    import weakref

    d = make("output", BINARY, [chunk("/gc", "double")])
    assert _uses_c(d)
    codec = weakref.ref(d._codec)
    del d
    gc.collect()
    assert codec() is None


def test_numbers_in_bool_chunks_stay_on_the_c_path() -> None:
    # The server reads /engines/engine/running as a double (1.0): that must not cost a fallback.
    def boom(*_: Any) -> Any:
        raise AssertionError("fell back")

    codec = RawCodec(("/b",), b"?", True, b"", boom, boom)
    for value, byte in ((True, 1), (False, 0), (1.0, 1), (0.0, 0), (-0.0, 0), (float("nan"), 1),
                        (-2.5, 1), (5, 1), (0, 0), (2**100, 1)):
        assert codec.encode({"/b": value}) == bytes([byte])
    d, pure = _section("one-bool")
    for value in (1.0, 0.0, float("nan"), 7, 0):
        values = {"/one": value}
        assert d.encode(values) == pure.encode(values) == d._codec.reference_encode(values)


# ------------------------------------------------------- encode_sources / Direction.bind_sources
FLOAT = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from(SPECIAL[:13]))
EXTRA = st.one_of(FLOAT, st.integers(-(2**70), 2**70), st.booleans())


@pytest.mark.parametrize("name", sorted(SECTIONS))
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_bound_sources_give_the_bytes_of_encode(name: str, data: st.DataObject) -> None:
    """Each node read from a getter (times a scale, plus 0.0, as the fdm_server reads JSBSim) or
    from the call's extras: the bytes are those of ``encode`` of the same values as a dict."""
    d, _ = _section(name)
    nodes = sorted({c.node for c in d.chunks})
    sources: dict[str, generic.Source] = {}
    extras: list[Any] = []
    values: dict[str, Any] = {}
    for node in nodes:
        if data.draw(st.booleans()):
            raw, scale = data.draw(FLOAT), data.draw(st.sampled_from([1.0, -1.0, 0.3048, 57.29577951308232]))
            sources[node] = ((lambda raw=raw: raw), scale)
            values[node] = raw * scale + 0.0
        else:
            sources[node] = len(extras)
            extras.append(data.draw(EXTRA))
            values[node] = extras[-1]
    encoder = d.bind_sources(sources)
    assert encoder is not None
    assert _outcome(encoder, tuple(extras)) == _outcome(d.encode, values)


def test_bind_sources_needs_the_c_codec_and_every_node() -> None:
    assert PURE_STATE.bind_sources(dict.fromkeys(STATE_VALUES, 0)) is None  # no C: encode a dict
    assert make("output", BINARY, [chunk("/a", "double", factor=2)]).bind_sources({"/a": 0}) is None
    with pytest.raises(KeyError, match="/sim/time/elapsed-sec"):
        STATE.bind_sources({k: 0 for k in STATE_VALUES if k != "/sim/time/elapsed-sec"})


def test_bound_sources_refuse_what_they_cannot_write() -> None:
    d, _ = _section("host-length")  # /h/f float, /h/d double, /h/b bool

    def bad_getter() -> float:
        raise RuntimeError("node gone")

    def encoder(**changes: Any) -> Callable[[tuple[Any, ...]], bytes]:
        got = d.bind_sources({"/h/f": 0, "/h/d": ((lambda: 2.0), 1.0), "/h/b": 1, **changes})
        assert got is not None
        return got

    assert encoder()((1.5, True)) == d.encode({"/h/f": 1.5, "/h/d": 2.0, "/h/b": True})
    with pytest.raises(IndexError, match=r"extras\[1\] of 1"):
        encoder()((1.5,))
    with pytest.raises(TypeError, match=r"extras\[0\] for chunk 0 is not a float"):
        encoder()(("1.5", True))
    with pytest.raises(TypeError, match="returned int, not a float"):
        encoder(**{"/h/d": ((lambda: 2), 1.0)})((1.5, True))
    with pytest.raises(RuntimeError, match="node gone"):
        encoder(**{"/h/d": (bad_getter, 1.0)})((1.5, True))
    with pytest.raises(TypeError, match="neither an int nor"):
        encoder(**{"/h/d": ((lambda: 2.0), 1)})((1.5, True))  # an int scale
    raw = d.encoder().__self__  # type: ignore[attr-defined]
    with pytest.raises(ValueError, match="2 sources for 3 chunks"):
        raw.encode_sources((0, 1), (1.0, 2.0))
    with pytest.raises(TypeError, match="two tuples"):
        raw.encode_sources([0, 1, 2], (1.0, 2.0, 3.0))


def test_bound_sources_hold_no_stray_references() -> None:
    value, scale = 1234.5678, 0.5
    getter = (lambda: value)  # noqa: E731
    sources = {node: (getter, scale) for node in STATE_VALUES}
    sources["/testbed/lockstep/seq"] = 0
    encoder = STATE.bind_sources(sources)
    assert encoder is not None
    extras = (7.0,)
    held = (value, getter, scale, extras[0])
    before = [sys.getrefcount(x) for x in held]
    for _ in range(2000):
        data = encoder(extras)
    assert [sys.getrefcount(x) for x in held] == before
    assert STATE.decode(data)["/testbed/lockstep/seq"] == 7.0


@pytest.mark.parametrize("name", sorted(SECTIONS))
@settings(max_examples=100, deadline=None)
@given(data=st.data())
def test_decode_tuple_gives_decodes_values_in_chunk_order(name: str, data: st.DataObject) -> None:
    d, _ = _section(name)
    decoder = d.tuple_decoder()
    assert decoder is not None
    size = d.encoder().__self__.size  # type: ignore[attr-defined]
    good = d.encode({c.node: (True if c.type.value == "bool" else 1.0) for c in d.chunks})
    body = data.draw(st.binary(min_size=size, max_size=size))
    payload = body[: d.record_size] + good[d.record_size:]  # type: ignore[misc]
    in_order, as_dict = decoder(payload), d.decode(payload)
    assert in_order is not None and len(in_order) == len(d.chunks)
    last = {c.node: i for i, c in enumerate(d.chunks)}
    assert [repr(in_order[last[k]]) for k in as_dict] == [repr(v) for v in as_dict.values()]
    for bad in (payload[:-1], payload + b"\0", bytearray(payload), b""):
        assert decoder(bad) is None  # what decode hands to the generated path
    if d.record_size != size:  # a footer: a wrong one is refused too
        assert decoder(payload[: d.record_size] + bytes(size - d.record_size)) is None  # type: ignore[misc]


def test_tuple_decoder_needs_the_c_codec() -> None:
    assert PURE_STATE.tuple_decoder() is None
    assert make("output", BINARY, [chunk("/a", "double", factor=2)]).tuple_decoder() is None

