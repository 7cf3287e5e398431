"""Our codecs against the golden vectors captured from FlightGear 2020.3 (no FlightGear needed).

The vectors (tests/vectors/fg-generic/, tests/vectors/fg-native/, see their PROVENANCE.md) are
fed whole, truncated and byte-shifted, as h11's tests do with recorded traffic.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from protocol import generic, multiplayer, net_ctrls, net_fdm
from protocol.errors import RemoteProtocolError

VECTORS = Path(__file__).resolve().parents[1] / "vectors"
GENERIC = sorted((VECTORS / "fg-generic").glob("*.json"))
NATIVE = VECTORS / "fg-native"


def _load(path: Path) -> tuple[dict[str, object], generic.Direction]:
    doc = json.loads(path.read_text())
    proto = generic.load(path.with_suffix(".xml"))
    assert proto.output is not None
    return doc, proto.output


def test_vector_set_is_complete() -> None:
    names = {p.stem for p in GENERIC}
    assert len(names) >= 40
    assert {"bintest", "fgcom", "f1serial", "quirk-reference-28", "quirk-cr-varsep"} <= names
    assert (VECTORS / "fg-generic" / "PROVENANCE.md").is_file() and (NATIVE / "PROVENANCE.md").is_file()


@pytest.mark.parametrize("path", GENERIC, ids=[p.stem for p in GENERIC])
def test_generic_vector_encodes_byte_for_byte(path: Path) -> None:
    doc, out = _load(path)
    assert doc["records_distinct"] == 1
    values = doc["values"]
    assert isinstance(values, dict)
    assert out.encode(values).hex() == doc["record_hex"]


@pytest.mark.parametrize(
    "path", [p for p in GENERIC if generic.load(p.with_suffix(".xml")).output.binary], ids=lambda p: p.stem
)
def test_generic_binary_vector_damaged(path: Path) -> None:
    doc, out = _load(path)
    record = bytes.fromhex(str(doc["record_hex"]))
    out.decode(record)
    if out.record_size is not None and out.section.wrapper is None:
        with pytest.raises(RemoteProtocolError):
            out.decode(record[:-1])
        with pytest.raises(RemoteProtocolError):
            out.decode(record[: len(record) // 2])


def test_reference_28_byte_example_is_what_flightgear_sent() -> None:
    """The reference's [RUN] example (network order, footer length, seven chunk types)."""
    doc = json.loads((VECTORS / "fg-generic" / "quirk-reference-28.json").read_text())
    assert doc["record_hex"] == "fb34120100000000018000c03000003fb999999999999a0100000018"


def test_carriagereturn_var_separator_is_empty_in_flightgear() -> None:
    doc = json.loads((VECTORS / "fg-generic" / "quirk-cr-varsep.json").read_text())
    assert bytes.fromhex(str(doc["record_hex"])) == b"I16777216X-2.750Shi\n"


def _native() -> dict[str, object]:
    return dict(json.loads((NATIVE / "fg-native.json").read_text()))


def test_native_fdm_vector_decodes_to_flightgears_properties() -> None:
    props = _native()["fg_properties"]
    assert isinstance(props, dict)
    msg = net_fdm.decode((NATIVE / "native-fdm.bin").read_bytes())
    assert math.degrees(msg.lat_rad) == pytest.approx(float(props["/position/latitude-deg"]), abs=1e-6)
    assert math.degrees(msg.lon_rad) == pytest.approx(float(props["/position/longitude-deg"]), abs=1e-6)
    assert msg.alt_m == pytest.approx(float(props["/position/altitude-ft"]) * 0.3048, abs=1e-3)
    assert math.degrees(msg.psi_rad) == pytest.approx(float(props["/orientation/heading-deg"]), abs=1e-4)


def test_native_fdm_vector_damaged_is_refused() -> None:
    good = (NATIVE / "native-fdm.bin").read_bytes()
    for bad in (good[:-1], good[1:], b"\0" + good[:-1], good + b"\0"):
        with pytest.raises(RemoteProtocolError):
            net_fdm.decode(bad)


def test_native_ctrls_vector_decodes() -> None:
    props = _native()["fg_properties"]
    assert isinstance(props, dict)
    msg = net_ctrls.masked(net_ctrls.decode((NATIVE / "native-ctrls.bin").read_bytes()))
    assert msg.aileron_norm == float(props["/controls/flight/aileron"])
    assert msg.throttle_norm[0] == float(props["/controls/engines/engine[0]/throttle"])
    for bad_len in (743, 745, 408):
        with pytest.raises(RemoteProtocolError):
            net_ctrls.decode((NATIVE / "native-ctrls.bin").read_bytes()[:bad_len].ljust(bad_len, b"\0"))


def test_multiplayer_vector_roundtrips_and_decodes() -> None:
    data = (NATIVE / "multiplay-position.bin").read_bytes()
    msg = multiplayer.decode(data)
    assert msg.callsign == _native()["callsign"]
    assert multiplayer.encode(msg) == data
    for bad in (data[:-1], data[:32], b"\0" + data[:-1]):
        with pytest.raises(RemoteProtocolError):
            multiplayer.decode(bad)
