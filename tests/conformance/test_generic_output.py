"""Generic-protocol output: a live FlightGear's datagrams equal our ``encode`` byte for byte.

One frozen FlightGear start sends every protocol of ``generic_run.generic_protocols()`` (seeded
random files + quirk files) and the well-defined shipped Protocol/*.xml files at once. For each,
our ``Direction.encode`` of the same property values must give exactly FlightGear's datagram,
``decode`` must invert it, and the live datagram must equal the stored golden vector.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from protocol import generic
from protocol.errors import RemoteProtocolError
from tests.conformance.capture import SHIPPED_OUTPUT
from tests.conformance.generic_run import Vector, capture_generic, generic_protocols

pytestmark = pytest.mark.flightgear
VECTORS = Path(__file__).resolve().parents[1] / "vectors" / "fg-generic"
NAMES = [p.name for p in generic_protocols()] + list(SHIPPED_OUTPUT)
BINARY = [p.name for p in generic_protocols() if p.binary] + ["bintest", "aura-gps", "aura-pilot"]


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory, fg_home: Path) -> dict[str, Vector]:
    vectors = capture_generic(tmp_path_factory.mktemp("fg-generic"), fg_home)
    return {v.name: v for v in vectors}


def _output(v: Vector) -> generic.Direction:
    proto = generic.loads(v.xml, name=v.name)
    assert proto.output is not None
    return proto.output


@pytest.mark.parametrize("name", NAMES)
def test_live_output_equals_our_encode(live: dict[str, Vector], name: str) -> None:
    v = live[name]
    assert v.records, f"FlightGear sent no datagram for {name}"
    out = _output(v)
    ours = out.encode(v.values)
    for record in set(v.records):
        assert record == ours, f"{name}: FlightGear {record!r} != ours {ours!r}"
    if v.preamble is not None:
        assert v.preamble == out.preamble


@pytest.mark.parametrize("name", NAMES)
def test_live_output_equals_stored_vector(live: dict[str, Vector], name: str) -> None:
    """FlightGear is deterministic here, so a drifting vector means the capture setup changed."""
    stored = json.loads((VECTORS / f"{name}.json").read_text())
    assert live[name].records[-1].hex() == stored["record_hex"]
    assert (VECTORS / f"{name}.xml").read_text() == live[name].xml


@pytest.mark.parametrize("name", BINARY)
def test_live_binary_output_decodes_back(live: dict[str, Vector], name: str) -> None:
    v = live[name]
    out = _output(v)
    record = v.records[-1]
    decoded = out.decode(record)
    assert set(decoded) <= set(out.keys)
    # Chunks without factor/offset decode to a value that encodes to the same bytes; scaled integer
    # chunks can be off by one unit when inverted, so those keep the original value here.
    identity = {c.node for c in out.chunks if c.factor == 1 and c.offset == 0 and c.const is None}
    mixed = {**v.values, **{k: decoded[k] for k in identity}}
    assert out.encode(mixed) == record
    if out.record_size is not None and out.section.wrapper is None:
        with pytest.raises(RemoteProtocolError):
            out.decode(record[:-1])
