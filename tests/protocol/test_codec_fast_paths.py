"""The generic codec's speeds (``load(path, speed=...)``) agree: the generated functions and the C
codec in front of them give what the readable reference path gives.

The fast paths pass values to ``struct`` as they are and leave every unusual case (a -0.0 on the
wire, a value that is not a number, a wrong size or footer) to the reference path; these tests
feed exactly those cases.
"""

from __future__ import annotations

import functools
from decimal import Decimal
from fractions import Fraction
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import LocalProtocolError, RemoteProtocolError, generic, xml_path
from tests.protocol.test_generic_config import BINARY, chunk, make

STATE = generic.load(xml_path("testbed-state")).output
assert STATE is not None
STATE_VALUES: dict[str, Any] = {
    c.node: (True if c.type.value == "bool" else float(i) + 0.25) for i, c in enumerate(STATE.chunks)
}
FLOAT_NODE = "/orientation/roll-deg"  # a float chunk of testbed-state
DOUBLE_NODE = "/position/altitude-ft"  # a double chunk


@functools.cache
def reference(d: generic.Direction) -> generic.Direction:
    """The same section on the reference path."""
    return generic.Direction(d.section, speed="reference")


@pytest.mark.parametrize("node", [FLOAT_NODE, DOUBLE_NODE])
@pytest.mark.parametrize("value", [-0.0, -1e-50, -1e-300, 0.0, 5, True, Fraction(-3, 4), "-0", "2.5"])
def test_state_encode_equals_reference_for_zeros_tiny_negatives_other_types(node: str, value: Any) -> None:
    values = {**STATE_VALUES, node: value}
    data = STATE.encode(values)
    assert data == reference(STATE).encode(values)
    if value in (-0.0, "-0") or (isinstance(value, float) and value > -1e-40 and node == FLOAT_NODE):
        assert STATE.decode(data)[node] == 0.0
        assert str(STATE.decode(data)[node]) == "0.0"  # +0.0, as FlightGear's "0 + x" sends it


@pytest.mark.parametrize("bad", [Decimal("1.5"), None, [1.0], b"1"])
def test_state_encode_rejects_what_the_reference_rejects(bad: Any) -> None:
    with pytest.raises(LocalProtocolError):
        reference(STATE).encode({**STATE_VALUES, FLOAT_NODE: bad})
    with pytest.raises(LocalProtocolError):
        STATE.encode({**STATE_VALUES, FLOAT_NODE: bad})


@pytest.mark.parametrize("value", ["true", "false", "0", 0.0, 2.5, float("nan")])
def test_state_bool_chunk_reads_non_bools_like_the_reference(value: Any) -> None:
    values = {**STATE_VALUES, "/engines/engine/running": value}
    assert STATE.encode(values) == reference(STATE).encode(values)


def test_state_decode_is_a_plain_dict_and_ignores_current_like_the_method() -> None:
    data = STATE.encode(STATE_VALUES)
    got = STATE.decode(data, {"/position/altitude-ft": 9.0})
    assert type(got) is dict and got == STATE_VALUES and list(got) == list(STATE_VALUES)
    assert STATE.decoder()(data) == got and reference(STATE).decode(data) == got  # every path, same answer
    with pytest.raises(RemoteProtocolError, match="bad magic"):
        STATE.decode(data[:-1] + b"\x00")
    with pytest.raises(RemoteProtocolError, match="expected 145 bytes"):
        STATE.decode(data[:-5] + data[-4:])


def test_the_speed_is_chosen_at_construction_and_the_methods_stay_the_class_methods() -> None:
    path = xml_path("testbed-state")
    ref, gen, fast = (generic.load(path, speed=s).output for s in ("reference", "generated", "fastest"))
    assert ref is not None and gen is not None and fast is not None
    assert (ref.speed, gen.speed, fast.speed) == ("reference", "generated", "fastest")
    for d in (ref, gen, fast):
        assert "encode" not in vars(d) and "decode" not in vars(d)  # no method replaced on the instance
        assert d.encode(STATE_VALUES) == d.encoder()(STATE_VALUES) == ref.encode(STATE_VALUES)
    assert ref.encoder().__name__ == "reference_encode" and ref.decoder().__name__ == "reference_decode"
    assert gen.encoder().__code__.co_filename == "<generated encode>"
    assert ref.tuple_decoder() is None and gen.tuple_decoder() is None and gen.bind_sources({}) is None
    assert (fast.tuple_decoder() is not None) is generic.HAS_C_CODEC
    with pytest.raises(LocalProtocolError, match="speed must be one of"):
        generic.load(path, speed="quick")  # type: ignore[arg-type]


RAW = [chunk("/r/d", "double"), chunk("/r/b", "bool"), chunk("/r/f", "float"), chunk("/r/d", "double")]


@pytest.mark.parametrize("footer", ["none", "length", "magic,0x1234"])
@pytest.mark.parametrize("order", ["network", "host"])
@pytest.mark.parametrize("wrapper", [None, "kiss", "stxetx"])
def test_raw_chunk_sections_equal_reference(footer: str, order: str, wrapper: str | None) -> None:
    # Only identity float/double and bool chunks: the path that packs the values unchanged. The
    # node repeated makes decode's later chunk win, as the reference's does.
    wrap = f"<wrapper>{wrapper}</wrapper>" if wrapper else ""
    settings = BINARY + f"<binary_footer>{footer}</binary_footer><byte_order>{order}</byte_order>{wrap}"
    d = make("output", settings, RAW)
    for values in ({"/r/d": 0.1, "/r/b": True, "/r/f": -2.75}, {"/r/d": -0.0, "/r/b": 0, "/r/f": -1e-60}):
        data = d.encode(values)
        assert data == reference(d).encode(values)
        assert d.decode(data) == reference(d).decode(data)


@pytest.mark.parametrize("type_", ["double", "float", "bool"])
def test_single_chunk_sections_take_the_fast_path_correctly(type_: str) -> None:
    d = make("output", BINARY, [chunk("/one", type_)])
    value = True if type_ == "bool" else 1.5
    assert d.encode({"/one": value}) == reference(d).encode({"/one": value})
    assert d.decode(d.encode({"/one": value})) == {"/one": value}
    with pytest.raises(LocalProtocolError):
        d.encode({"/one": None})


# -- random values through the fast and reference paths ----------------------------------------

SPECIAL = [-0.0, 0.0, -1e-50, 1e-50, -1e-300, -5e-324, float("nan"), -float("nan"), float("inf"),
           -float("inf"), 3.5e38, -3.5e38, 1.7e308, 2**53 + 1, -(2**63), 2**1100, 7, 0, True,
           False]
NUMBER = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from(SPECIAL), st.integers())


def _outcome(fn: Any, *args: Any) -> Any:
    try:
        return fn(*args)
    except LocalProtocolError:
        return LocalProtocolError


def _fresh_state() -> generic.Direction:
    """The state direction on the generated Python path (without the C codec in front of it)."""
    d = generic.load(xml_path("testbed-state"), speed="generated").output
    assert d is not None and d.speed == "generated"
    return d


PURE_STATE = _fresh_state()


@settings(max_examples=300, deadline=None)
@given(st.lists(NUMBER, min_size=len(STATE.chunks), max_size=len(STATE.chunks)))
def test_state_fast_path_equals_reference_on_random_values(numbers: list[Any]) -> None:
    values = {c.node: x for c, x in zip(STATE.chunks, numbers, strict=True)}
    got = _outcome(STATE.encode, values)  # the C codec where it is built
    assert got == _outcome(reference(STATE).encode, values)  # same bytes, or both refuse
    assert got == _outcome(PURE_STATE.encode, values)  # the generated Python path
    if got is not LocalProtocolError:
        decoded = STATE.decode(got)
        assert repr(decoded) == repr(reference(STATE).decode(got))  # repr: NaN and -0.0 compare too
        assert repr(decoded) == repr(PURE_STATE.decode(got))
        assert not any(str(v) == "-0.0" for v in decoded.values())  # FlightGear never sends -0.0


def test_first_caller_key_objects_are_adopted_without_changing_any_result() -> None:
    d = _fresh_state()
    theirs = {"".join(list(k)): v for k, v in STATE_VALUES.items()}  # equal strings, other objects
    assert all(a == b and a is not b for a, b in zip(theirs, STATE_VALUES, strict=True))
    expected = reference(d).encode(STATE_VALUES)
    assert d.encode(theirs) == expected
    getter = d.encoder().__globals__["_get"]
    adopted = getter.__reduce__()[1]  # itemgetter's keys, in chunk order
    assert [k for k in adopted] == [c.node for c in d.chunks]
    assert all(any(k is t for t in theirs) for k in adopted)  # the caller's own objects
    # Any other caller, with its own strings, a missing key or an extra one, sees no difference.
    assert d.encode(dict(STATE_VALUES)) == expected
    with pytest.raises(LocalProtocolError, match="unknown property '/x'"):  # same size, one swapped
        d.encode({k: v for k, v in STATE_VALUES.items() if k != DOUBLE_NODE} | {"/x": 1.0})
    with pytest.raises(LocalProtocolError, match="missing value"):
        d.encode({k: v for k, v in STATE_VALUES.items() if k != DOUBLE_NODE})
    with pytest.raises(LocalProtocolError, match="unknown property"):
        d.encode({**STATE_VALUES, "/x": 1.0})


def test_only_exact_str_keys_are_adopted() -> None:
    class Key(str):
        __slots__ = ()

    d = _fresh_state()
    odd = {Key(k): v for k, v in STATE_VALUES.items()}
    assert d.encode(odd) == reference(d).encode(STATE_VALUES)
    adopted = d.encoder().__globals__["_get"].__reduce__()[1]
    assert all(type(k) is str for k in adopted)
    d2 = _fresh_state()
    with pytest.raises(LocalProtocolError):  # a first call that fails still leaves a working getter
        d2.encode({**STATE_VALUES, DOUBLE_NODE: None})
    assert d2.encode(STATE_VALUES) == reference(d2).encode(STATE_VALUES)


def test_state_decode_template_keys_are_the_function_constants() -> None:
    # The stores match by identity: the template's keys are the very literals of the function.
    d = _fresh_state()
    consts = [k for k in d.decoder().__code__.co_consts if isinstance(k, str)]
    got = d.decode(d.encode(STATE_VALUES))
    assert list(got) == [c.node for c in d.chunks]
    assert all(any(k is c for c in consts) for k in got)
