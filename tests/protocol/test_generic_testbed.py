"""The testbed's own four protocol files round-trip through both sides of the wire."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import generic, xml_path
from protocol.generic import ChunkType, Direction

SEQ, EPISODE = "/testbed/lockstep/seq", "/testbed/lockstep/episode"


def load(name: str) -> Direction:
    proto = generic.load(xml_path(name))
    d = proto.input if "ctrls" in name else proto.output
    assert d is not None
    return d


def sample(d: Direction, seed: int) -> dict[str, generic.Value]:
    values: dict[str, generic.Value] = {}
    for i, c in enumerate(d.chunks):
        if c.type is ChunkType.BOOL:
            values[c.node] = (seed + i) % 2 == 0
        elif c.max > c.min:
            values[c.node] = c.min + (c.max - c.min) * ((seed * 7 + i) % 10) / 10
        else:
            values[c.node] = float((seed * 31 + i * 17) % 3600) / 10 - 90
    values[SEQ], values[EPISODE] = float(2**40 + seed), float(seed)
    return values


@pytest.mark.parametrize("name", ["testbed-state", "testbed-ctrls"])
@pytest.mark.parametrize("seed", range(5))
def test_binary_files_round_trip_exactly(name: str, seed: int) -> None:
    d = load(name)
    values = sample(d, seed)
    got = d.decode(d.encode(values))
    for key, value in values.items():
        c = next(c for c in d.chunks if c.node == key)
        expected = value if c.type is not ChunkType.FLOAT else struct_f32(float(value))
        assert got[key] == expected, key
    assert got[SEQ] == 2**40 + seed  # whole-number doubles stay exact beyond float32's 2^24


@pytest.mark.parametrize("name", ["testbed-state-ascii", "testbed-ctrls-ascii"])
@pytest.mark.parametrize("seed", range(5))
def test_ascii_files_round_trip_within_their_formats(name: str, seed: int) -> None:
    d = load(name)
    values = sample(d, seed)
    got = d.decode(d.encode(values))
    assert set(got) == set(values)
    for key, value in values.items():
        assert got[key] == pytest.approx(value, abs=1e-3), key
    assert got[SEQ] == 2**40 + seed and got[EPISODE] == seed


def test_binary_state_has_the_expected_size_and_magic() -> None:
    d = load("testbed-state")
    data = d.encode(sample(d, 0))
    assert d.record_size == len(data) - 4 and data[-4:] == b"SWM1"


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(allow_nan=False, allow_infinity=False, width=32), min_size=12, max_size=12))
def test_controls_are_clipped_as_flightgear_clips_them(xs: list[float]) -> None:
    d = load("testbed-ctrls")
    controls = [c for c in d.chunks if c.max > c.min]
    values: dict[str, generic.Value] = {c.node: x for c, x in zip(controls, xs, strict=True)}
    values |= {SEQ: 1.0, EPISODE: 0.0}
    got = d.decode(d.encode(values))
    for c, x in zip(controls, xs, strict=True):
        assert got[c.node] == min(max(x, c.min), c.max)


def struct_f32(x: float) -> float:
    import struct

    return float(struct.unpack("<f", struct.pack("<f", x))[0]) if math.isfinite(x) else x
