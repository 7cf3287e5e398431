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
from agents.aircraft_state import EPISODE, SEQ, AircraftState
from protocol import generic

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
    from agents.aircraft_state import Controls

    number = st.floats(allow_nan=True, allow_infinity=True) | st.integers(-5, 5) | st.sampled_from([-0.0])
    fields = {f.name: data.draw(number) for f in dataclasses.fields(Controls)}
    controls = Controls(**fields)
    seq, episode = data.draw(st.integers(0, 2**40)), data.draw(st.integers(0, 1000))
    got, expected = controls.to_wire(seq, episode), controls._to_wire_reference(seq, episode)
    assert repr(got) == repr(expected) and list(got) == list(expected)  # values, -0.0, NaN, key order
