"""The generated fast codecs (generic binary output, FGNetFDM) agree with their reference paths.

The fast paths pass values to ``struct`` as they are and leave every unusual case (a -0.0 on the
wire, a value that is not a number, a bad count, a non-finite placement, a wrong size) to the
readable reference path; these tests feed exactly those cases.
"""

from __future__ import annotations

import copy
import dataclasses
import pickle
import struct
from decimal import Decimal
from fractions import Fraction
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import LocalProtocolError, RemoteProtocolError, generic, net_fdm, xml_path
from protocol.generic import _binary_fast
from tests.protocol.test_generic_config import BINARY, chunk, make

STATE = generic.load(xml_path("testbed-state")).output
assert STATE is not None
STATE_VALUES: dict[str, Any] = {
    c.node: (True if c.type.value == "bool" else float(i) + 0.25) for i, c in enumerate(STATE.chunks)
}
FLOAT_NODE = "/orientation/roll-deg"  # a float chunk of testbed-state
DOUBLE_NODE = "/position/altitude-ft"  # a double chunk


def slow(d: generic.Direction) -> Any:
    return d._codec  # the reference path lives on the codec (encode_slow / decode_slow)


@pytest.mark.parametrize("node", [FLOAT_NODE, DOUBLE_NODE])
@pytest.mark.parametrize("value", [-0.0, -1e-50, -1e-300, 0.0, 5, True, Fraction(-3, 4), "-0", "2.5"])
def test_state_encode_equals_reference_for_zeros_tiny_negatives_other_types(node: str, value: Any) -> None:
    values = {**STATE_VALUES, node: value}
    data = STATE.encode(values)
    assert data == slow(STATE).encode_slow(values)
    if value in (-0.0, "-0") or (isinstance(value, float) and value > -1e-40 and node == FLOAT_NODE):
        assert STATE.decode(data)[node] == 0.0
        assert str(STATE.decode(data)[node]) == "0.0"  # +0.0, as FlightGear's "0 + x" sends it


@pytest.mark.parametrize("bad", [Decimal("1.5"), None, [1.0], b"1"])
def test_state_encode_rejects_what_the_reference_rejects(bad: Any) -> None:
    with pytest.raises(LocalProtocolError):
        slow(STATE).encode_slow({**STATE_VALUES, FLOAT_NODE: bad})
    with pytest.raises(LocalProtocolError):
        STATE.encode({**STATE_VALUES, FLOAT_NODE: bad})


@pytest.mark.parametrize("value", ["true", "false", "0", 0.0, 2.5, float("nan")])
def test_state_bool_chunk_reads_non_bools_like_the_reference(value: Any) -> None:
    values = {**STATE_VALUES, "/engines/engine/running": value}
    assert STATE.encode(values) == slow(STATE).encode_slow(values)


def test_state_decode_is_a_plain_dict_and_ignores_current_like_the_method() -> None:
    data = STATE.encode(STATE_VALUES)
    got = STATE.decode(data, {"/position/altitude-ft": 9.0})
    assert type(got) is dict and got == STATE_VALUES and list(got) == list(STATE_VALUES)
    assert generic.Direction.decode(STATE, data) == got  # the documented method, same answer
    with pytest.raises(RemoteProtocolError, match="bad magic"):
        STATE.decode(data[:-1] + b"\x00")
    with pytest.raises(RemoteProtocolError, match="expected 145 bytes"):
        STATE.decode(data[:-5] + data[-4:])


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
        assert data == slow(d).encode_slow(values)
        assert d.decode(data) == slow(d).decode_slow(data)


@pytest.mark.parametrize("type_", ["double", "float", "bool"])
def test_single_chunk_sections_take_the_fast_path_correctly(type_: str) -> None:
    d = make("output", BINARY, [chunk("/one", type_)])
    value = True if type_ == "bool" else 1.5
    assert d.encode({"/one": value}) == slow(d).encode_slow({"/one": value})
    assert d.decode(d.encode({"/one": value})) == {"/one": value}
    with pytest.raises(LocalProtocolError):
        d.encode({"/one": None})


MSG = net_fdm.NetFDM(lon_rad=-2.1, lat_rad=0.65, alt_m=500.0, phi_rad=0.5, vcas_kt=95.0,
                     rpm=(2400.0, 0.0, 0.0, 0.0), num_engines=1, wow=(1, 1, 0))  # fmt: skip


def test_net_fdm_decoded_instance_behaves_like_a_constructed_one() -> None:
    got = net_fdm.decode(net_fdm.encode(MSG))
    built = net_fdm.NetFDM(**{f.name: getattr(got, f.name) for f in dataclasses.fields(got)})
    assert type(got) is net_fdm.NetFDM
    assert got == built == MSG and hash(got) == hash(built) and repr(got) == repr(built)
    assert got.version == 24 and not hasattr(got, "__dict__")  # slotted: version is the class's
    assert pickle.loads(pickle.dumps(got)) == got and copy.copy(got) == got
    assert isinstance(got.rpm, tuple) and got.rpm == (2400.0, 0.0, 0.0, 0.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        got.alt_m = 1.0  # type: ignore[misc]
    assert dataclasses.replace(got, alt_m=7.0).alt_m == 7.0
    assert net_fdm.decode(net_fdm.encode(got)) == got


def test_net_fdm_fallbacks_raise_the_checked_paths_errors() -> None:
    data = bytearray(net_fdm.encode(MSG))
    huge = struct.pack(">d", 1e308)
    for n in ("lon_rad", "lat_rad"):  # a finite placement whose sum overflows: still accepted
        off = net_fdm.TABLE.offsets[n]
        data[off : off + 8] = huge
    assert net_fdm.decode(bytes(data)).lat_rad == 1e308
    assert net_fdm.encode(net_fdm.decode(bytes(data))) == bytes(data)
    with pytest.raises(RemoteProtocolError, match="too short"):
        net_fdm.decode(bytes(data[:-1]))
    data[0:4] = struct.pack(">I", 23)
    with pytest.raises(RemoteProtocolError, match="expected 24, got 23"):
        net_fdm.decode(bytes(data))
    with pytest.raises(LocalProtocolError, match="must be finite"):
        net_fdm.encode(dataclasses.replace(MSG, psi_rad=float("inf")))
    with pytest.raises(LocalProtocolError, match="out of range"):
        net_fdm.encode(dataclasses.replace(MSG, cur_time_s=-1))
    assert net_fdm.decode.__doc__ and net_fdm.encode.__doc__
    assert net_fdm.decode.__module__ == "protocol.net_fdm"


# -- random values through the fast and reference paths ----------------------------------------

SPECIAL = [-0.0, 0.0, -1e-50, 1e-50, -1e-300, -5e-324, float("nan"), -float("nan"), float("inf"),
           -float("inf"), 3.5e38, -3.5e38, 1.7e308, 2**53 + 1, -(2**63), 2**1100, 7, 0, True,
           False]  # fmt: skip
NUMBER = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from(SPECIAL), st.integers())


def _outcome(fn: Any, *args: Any) -> Any:
    try:
        return fn(*args)
    except LocalProtocolError:
        return LocalProtocolError


def _fresh_state() -> generic.Direction:
    """The state direction on the generated Python path (without the C codec in front of it)."""
    saved, _binary_fast.RawCodec = _binary_fast.RawCodec, None
    try:
        d = generic.load(xml_path("testbed-state")).output
    finally:
        _binary_fast.RawCodec = saved
    assert d is not None
    return d


PURE_STATE = _fresh_state()


@settings(max_examples=300, deadline=None)
@given(st.lists(NUMBER, min_size=len(STATE.chunks), max_size=len(STATE.chunks)))
def test_state_fast_path_equals_reference_on_random_values(numbers: list[Any]) -> None:
    values = {c.node: x for c, x in zip(STATE.chunks, numbers, strict=True)}
    got = _outcome(STATE.encode, values)  # the C codec where it is built
    assert got == _outcome(slow(STATE).encode_slow, values)  # same bytes, or both refuse
    assert got == _outcome(PURE_STATE.encode, values)  # the generated Python path
    if got is not LocalProtocolError:
        decoded = STATE.decode(got)
        assert repr(decoded) == repr(slow(STATE).decode_slow(got))  # repr: NaN and -0.0 compare too
        assert repr(decoded) == repr(PURE_STATE.decode(got))
        assert not any(str(v) == "-0.0" for v in decoded.values())  # FlightGear never sends -0.0


def test_first_caller_key_objects_are_adopted_without_changing_any_result() -> None:
    d = _fresh_state()
    theirs = {"".join(list(k)): v for k, v in STATE_VALUES.items()}  # equal strings, other objects
    assert all(a == b and a is not b for a, b in zip(theirs, STATE_VALUES, strict=True))
    expected = slow(d).encode_slow(STATE_VALUES)
    assert d.encode(theirs) == expected
    getter = d.encode.__globals__["_get"]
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
    assert d.encode(odd) == slow(d).encode_slow(STATE_VALUES)
    adopted = d.encode.__globals__["_get"].__reduce__()[1]
    assert all(type(k) is str for k in adopted)
    d2 = _fresh_state()
    with pytest.raises(LocalProtocolError):  # a first call that fails still leaves a working getter
        d2.encode({**STATE_VALUES, DOUBLE_NODE: None})
    assert d2.encode(STATE_VALUES) == slow(d2).encode_slow(STATE_VALUES)


def test_state_decode_template_keys_are_the_function_constants() -> None:
    # The stores match by identity: the template's keys are the very literals of the function.
    d = _fresh_state()
    consts = [k for k in d.decode.__code__.co_consts if isinstance(k, str)]
    got = d.decode(d.encode(STATE_VALUES))
    assert list(got) == [c.node for c in d.chunks]
    assert all(any(k is c for c in consts) for k in got)


# -- FGNetFDM: the slotted fast decoder against construction through __init__ ----------------------

F32 = st.floats(width=32, allow_nan=True, allow_infinity=True)
F64 = st.floats(allow_nan=True, allow_infinity=True)
FINITE = st.floats(allow_nan=False, allow_infinity=False)
U32 = st.integers(0, 2**32 - 1)


@st.composite
def net_fdm_frames(draw: st.DrawFn) -> net_fdm.NetFDM:
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(net_fdm.NetFDM):
        row = net_fdm.TABLE.field(f.name)
        if f.name in ("lon_rad", "lat_rad", "alt_m"):
            one: Any = FINITE
        elif f.name in ("phi_rad", "theta_rad", "psi_rad"):
            one = st.floats(width=32, allow_nan=False, allow_infinity=False)
        elif f.name == "num_engines":
            one = st.integers(0, net_fdm.MAX_ENGINES)
        elif f.name == "num_tanks":
            one = st.integers(0, net_fdm.MAX_TANKS)
        elif f.name == "num_wheels":
            one = st.integers(0, net_fdm.MAX_WHEELS)
        else:
            one = {"d": F64, "f": F32, "I": U32, "i": st.integers(-(2**31), 2**31 - 1)}[row.code]
        kwargs[f.name] = draw(st.tuples(*[one] * row.count)) if row.is_array else draw(one)
    return net_fdm.NetFDM(**kwargs)


@settings(max_examples=200, deadline=None)
@given(net_fdm_frames())
def test_net_fdm_fast_paths_equal_the_table_and_init(msg: net_fdm.NetFDM) -> None:
    data = net_fdm.encode(msg)
    assert data == net_fdm.TABLE.pack(msg)  # the fast encoder writes what the plain packer does
    got = net_fdm.decode(data)
    values = net_fdm.TABLE.unpack(data)
    assert values.pop("version") == 24
    built = net_fdm.NetFDM(**values)  # the frozen __init__ with its checks
    assert type(got) is net_fdm.NetFDM and repr(got) == repr(built)
    assert all(repr(getattr(got, n)) == repr(getattr(built, n)) for n in values)
    assert net_fdm.encode(got) == data


def test_net_fdm_rejects_after_the_slotted_change_as_before() -> None:
    data = net_fdm.encode(MSG)
    bad = bytearray(data)
    bad[net_fdm.TABLE.offsets["num_wheels"] + 3] = 4
    with pytest.raises(RemoteProtocolError, match="num_wheels=4"):
        net_fdm.decode(bytes(bad))
    with pytest.raises(RemoteProtocolError, match="not finite"):
        off = net_fdm.TABLE.offsets["alt_m"]
        net_fdm.decode(data[:off] + struct.pack(">d", float("nan")) + data[off + 8 :])
    with pytest.raises(RemoteProtocolError, match="too long"):
        net_fdm.decode(data + b"\0")
