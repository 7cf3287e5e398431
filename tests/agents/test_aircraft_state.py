"""AircraftState.from_wire: the compiled builder equals the readable conversion, and what it builds
is an ordinary frozen AircraftState."""

from __future__ import annotations

import copy
import dataclasses
import math
import pickle
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import protocol
from agents.link.aircraft_state import EPISODE, SEQ, AircraftState, compile_state_from_values
from protocol import generic
from tests.protocol.test_generic_config import BINARY, chunk, make

STATE = generic.load(protocol.xml_path("testbed-state")).output
assert STATE is not None
PATHS = sorted(STATE.keys)


def _values(draw_float: Any) -> dict[str, object]:
    values: dict[str, object] = {p: draw_float(p) for p in PATHS}
    values["/engines/engine/running"] = True
    values[SEQ], values[EPISODE] = 12.0, 3.0
    return values


def test_a_state_datagram_converts_to_si() -> None:
    values = _values(lambda p: 10.0)
    state = AircraftState.from_wire(STATE.decode(STATE.encode(values)))
    assert type(state) is AircraftState
    assert state.alt_m == pytest.approx(3.048) and state.heading_rad == pytest.approx(math.radians(10))
    assert state.airspeed_mps == pytest.approx(10 * 1852 / 3600) and state.aileron_pos_norm == 10.0
    assert (state.engine_running, state.seq, state.episode) == (True, 12, 3)


@settings(max_examples=200, deadline=None)
@given(st.data())
def test_the_compiled_builder_equals_the_reference(data: st.DataObject) -> None:
    number = st.floats(allow_nan=True, allow_infinity=True) | st.integers(-(10**6), 10**6) | st.sampled_from(
        [-0.0, "1.5", True]
    )
    values = _values(lambda p: data.draw(number))
    values["/engines/engine/running"] = data.draw(st.sampled_from([True, False, 0.0, 1.0]))
    values[SEQ], values[EPISODE] = data.draw(st.integers(0, 2**40)), data.draw(st.floats(0, 1e9))
    got = AircraftState.from_wire(values)
    expected = AircraftState._from_wire_reference(values)
    assert repr(got) == repr(expected)  # repr: NaN and -0.0 compare too


def test_what_it_builds_is_an_ordinary_frozen_instance() -> None:
    state = AircraftState.from_wire(_values(lambda p: 1.25))
    reference = AircraftState._from_wire_reference(_values(lambda p: 1.25))
    assert state == reference and hash(state) == hash(reference)
    assert pickle.loads(pickle.dumps(state)) == state and copy.deepcopy(state) == state
    assert dataclasses.replace(state, seq=99).seq == 99
    with pytest.raises(dataclasses.FrozenInstanceError):
        state.alt_m = 0.0  # type: ignore[misc]


def test_a_missing_or_unusable_value_raises_like_the_reference() -> None:
    values = _values(lambda p: 1.0)
    del values["/position/altitude-ft"]
    with pytest.raises(KeyError, match="altitude-ft"):
        AircraftState.from_wire(values)
    with pytest.raises(ValueError):
        AircraftState.from_wire({**_values(lambda p: 1.0), "/orientation/roll-deg": "level"})


def test_a_subclass_is_built_through_its_own_constructor() -> None:
    @dataclasses.dataclass(frozen=True, slots=True)
    class Tagged(AircraftState):
        pass

    got = Tagged.from_wire(_values(lambda p: 2.0))
    assert type(got) is Tagged and got.alt_m == pytest.approx(0.6096)


@settings(max_examples=100, deadline=None)
@given(st.data())
def test_controls_to_wire_equals_the_reference(data: st.DataObject) -> None:
    from agents.link.aircraft_state import Controls

    number = st.floats(allow_nan=True, allow_infinity=True) | st.integers(-5, 5) | st.sampled_from([-0.0])
    fields = {f.name: data.draw(number) for f in dataclasses.fields(Controls)}
    controls = Controls(**fields)
    seq, episode = data.draw(st.integers(0, 2**40)), data.draw(st.integers(0, 1000))
    got, expected = controls.to_wire(seq, episode), controls._to_wire_reference(seq, episode)
    assert repr(got) == repr(expected) and list(got) == list(expected)  # values, -0.0, NaN, key order


def _built_both_ways(direction: generic.Direction, data: bytes) -> tuple[str, str]:
    """repr of from_wire(decode(data)) and of the tuple path's state, or of the errors they raise."""
    decoder = direction.tuple_decoder()
    chunks = direction.chunks
    build = compile_state_from_values([c.node for c in chunks],
                                      {i for i, c in enumerate(chunks) if c.type is generic.ChunkType.BOOL})
    assert build is not None
    if not generic.HAS_C_CODEC:  # TESTBED_PURE_PYTHON: no C decoder; the builder still counts
        assert decoder is None
        values_in_order: tuple[object, ...] | None = tuple(direction.decode(data)[c.node] for c in chunks)
    else:
        assert decoder is not None
        values_in_order = decoder(data)
    assert values_in_order is not None

    def outcome(make: Any) -> str:
        try:
            return repr(make())
        except (ValueError, OverflowError) as exc:  # int() of a NaN or infinite seq
            return repr(type(exc))

    return (outcome(lambda: AircraftState.from_wire(direction.decode(data))),
            outcome(lambda: build(values_in_order)))


@settings(max_examples=200, deadline=None)
@given(st.binary(min_size=STATE.record_size or 0, max_size=STATE.record_size or 0))
def test_states_built_from_the_values_in_order_equal_from_wire(body: bytes) -> None:
    """The lockstep client's path (C tuple decoder, then a builder indexed by chunk) gives the state
    ``from_wire`` of the decoded dict gives, for any datagram of the right size (NaN, inf, -0.0)."""
    footer = STATE.encode(_values(lambda p: 1.0))[len(body):]
    got, expected = _built_both_ways(STATE, body + footer)
    assert got == expected


def test_the_values_in_order_handle_bools_repeats_and_missing_paths() -> None:
    # Every chunk a bool but the lockstep numbers, the altitude sent twice (the last one counts).
    chunks = [chunk(p, "double" if p in (SEQ, EPISODE) else "bool") for p in PATHS]
    chunks.append(chunk("/position/altitude-ft", "double"))
    odd = make("output", BINARY, chunks)
    values: dict[str, object] = {p: True for p in PATHS}
    values[SEQ], values[EPISODE] = 5.0, 2.0
    data = odd.encode({**values, "/position/altitude-ft": 1000.0})
    got, expected = _built_both_ways(odd, data)
    assert got == expected and "alt_m=304.8" in got and "time_s=1.0" in got
    assert compile_state_from_values([p for p in PATHS if p != SEQ], set()) is None
