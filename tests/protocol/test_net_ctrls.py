"""FGNetCtrls v27: layout with hidden padding, unfilled fields, FlightGear's own datagram, bad input."""

from __future__ import annotations

import dataclasses
import json
import math
import struct
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import LocalProtocolError, RemoteProtocolError, net_ctrls
from protocol.net_ctrls import NetCtrls

VECTORS = Path(__file__).resolve().parents[1] / "vectors" / "fg-native"
PADDING = (4, 156, 492)  # hidden 4-byte holes before 8-byte-aligned doubles
OFFSETS = {
    "version": 0, "aileron_norm": 8, "speedbrake_norm": 72, "flaps_power": 80, "num_engines": 88,
    "master_bat": 92, "master_alt": 108, "magnetos": 124, "starter_power": 140, "throttle_norm": 160,
    "mixture_norm": 192, "condition_norm": 224, "fuel_pump_power": 256, "prop_advance_norm": 272,
    "feed_tank_to": 304, "reverse": 320, "engine_ok": 336, "fuel_pump_ok": 416, "num_tanks": 432,
    "fuel_selector": 436, "xfer_pump": 468, "cross_feed": 488, "brake_left_norm": 496,
    "brake_parking_norm": 528, "gear_handle": 536, "master_avionics": 540, "comm_1_mhz": 544,
    "nav_2_mhz": 568, "wind_speed_kt": 576, "press_inhg": 608, "hground_m": 616, "magvar_deg": 624,
    "icing": 632, "speedup": 636, "freeze": 640, "reserved": 644,
}


def sample() -> NetCtrls:
    return NetCtrls(
        aileron_norm=0.25, elevator_norm=-0.125, rudder_norm=0.0625, flaps_norm=0.5, num_engines=1,
        magnetos=(3, 0, 0, 0), throttle_norm=(0.75, 0.0, 0.0, 0.0), mixture_norm=(0.875, 1.0, 1.0, 1.0),
        brake_left_norm=0.25, comm_1_mhz=118.5, nav_1_mhz=110.3, wind_speed_kt=12.0, freeze=0x3,
    )


def test_layout_is_744_bytes_with_reference_offsets_and_hidden_padding() -> None:
    assert net_ctrls.SIZE == 744 and net_ctrls.VERSION == 27
    for name, offset in OFFSETS.items():
        assert net_ctrls.TABLE.offsets[name] == offset, name
    reference = ">I4x9d2I I4I4I4I4I 4x 12d4I4d4I4I24I I8I5II 4x 5dII4d3d2d2dIII25I".replace(" ", "")
    assert struct.calcsize(reference) == net_ctrls.SIZE
    data = net_ctrls.encode(sample())
    assert all(data[p : p + 4] == b"\0\0\0\0" for p in PADDING)


def test_padding_garbage_from_a_peer_is_ignored() -> None:
    data = bytearray(net_ctrls.encode(sample()))
    for p in PADDING:
        data[p : p + 4] = b"Nasl"
    assert net_ctrls.decode(bytes(data)) == sample()


def test_round_trip_and_radios_stored_little_endian_as_flightgear_reads_them() -> None:
    data = net_ctrls.encode(sample())
    assert net_ctrls.decode(data) == sample()
    assert data[544:552] == struct.pack("<d", 118.5)  # FG reads comm/nav unswapped (host order)
    assert data[8:16] == struct.pack(">d", 0.25) and data[160:168] == struct.pack(">d", 0.75)


def test_flightgear_datagram_matches_its_properties_after_masking() -> None:
    raw = (VECTORS / "native-ctrls.bin").read_bytes()
    props = json.loads((VECTORS / "fg-native.json").read_text())["fg_properties"]
    msg = net_ctrls.masked(net_ctrls.decode(raw))
    assert msg.aileron_norm == float(props["/controls/flight/aileron"])
    assert msg.elevator_norm == float(props["/controls/flight/elevator"])
    assert msg.rudder_norm == float(props["/controls/flight/rudder"])
    assert msg.flaps_norm == float(props["/controls/flight/flaps"])
    assert msg.elevator_trim_norm == pytest.approx(float(props["/controls/flight/elevator-trim"]))
    assert msg.throttle_norm[0] == float(props["/controls/engines/engine[0]/throttle"])
    assert msg.mixture_norm[0] == float(props["/controls/engines/engine[0]/mixture"])
    assert msg.magnetos[0] == int(float(props["/controls/engines/engine[0]/magnetos"]))
    assert (msg.brake_left_norm, msg.brake_right_norm) == (0.25, 0.5)
    assert (msg.num_engines, msg.num_tanks, msg.speedup, msg.freeze & 1) == (4, 8, 1, 1)  # --enable-freeze
    # Everything but the hidden padding re-encodes to FlightGear's bytes (the unfilled fields too).
    again = net_ctrls.encode(net_ctrls.decode(raw))
    assert [i for i in range(744) if again[i] != raw[i] and not any(p <= i < p + 4 for p in PADDING)] == []


def test_masked_resets_exactly_the_unfilled_fields() -> None:
    garbage = dataclasses.replace(sample(), reverse=(1, 1, 1, 1), xfer_pump=(7,) * 5, cross_feed=9,
                                  comm_1_mhz=1e300, reserved=(0x4E61,) * 25)
    assert net_ctrls.masked(garbage) == net_ctrls.masked(sample())
    assert net_ctrls.masked(garbage).aileron_norm == 0.25
    assert net_ctrls.masked(dataclasses.replace(sample(), aileron_norm=0.3)) != net_ctrls.masked(sample())


def test_version_mismatch_is_stricter_than_flightgear() -> None:
    data = bytearray(net_ctrls.encode(sample()))
    data[0:4] = struct.pack(">I", 26)
    with pytest.raises(RemoteProtocolError, match="expected 27, got 26"):
        net_ctrls.decode(bytes(data))


@pytest.mark.parametrize("length", [0, 3, 4, 100, 743, 745, 800, 1488])
def test_wrong_lengths_are_remote_errors(length: int) -> None:
    data = (net_ctrls.encode(sample()) * 3)[:length]
    with pytest.raises(RemoteProtocolError, match=r"too (short|long)"):
        net_ctrls.decode(data)


@pytest.mark.parametrize(("field", "value"), [("num_engines", 5), ("num_tanks", 9)])
def test_counts_are_bounded_both_ways(field: str, value: int) -> None:
    data = bytearray(net_ctrls.encode(sample()))
    struct.pack_into(">I", data, OFFSETS[field], value)
    with pytest.raises(RemoteProtocolError, match=f"{field}={value}"):
        net_ctrls.decode(bytes(data))
    with pytest.raises(LocalProtocolError, match=f"{field}={value}"):
        NetCtrls(**{field: value})


def test_non_finite_controls_are_rejected_but_other_doubles_pass() -> None:
    data = bytearray(net_ctrls.encode(sample()))
    struct.pack_into(">d", data, OFFSETS["throttle_norm"] + 8, math.nan)
    with pytest.raises(RemoteProtocolError, match="throttle_norm"):
        net_ctrls.decode(bytes(data))
    with pytest.raises(LocalProtocolError, match="aileron_norm"):
        net_ctrls.encode(dataclasses.replace(sample(), aileron_norm=math.inf))
    data = bytearray(net_ctrls.encode(sample()))
    struct.pack_into(">d", data, OFFSETS["wind_speed_kt"], math.nan)
    assert math.isnan(net_ctrls.decode(bytes(data)).wind_speed_kt)


def test_bad_local_values_are_local_errors() -> None:
    with pytest.raises(LocalProtocolError, match="out of range"):
        net_ctrls.encode(NetCtrls(speedup=-1))
    with pytest.raises(LocalProtocolError, match="fuel_selector must be a tuple of 8"):
        NetCtrls(fuel_selector=(0, 0, 0, 0))


@settings(max_examples=500, deadline=None)
@given(st.binary(max_size=900))
def test_fuzz_arbitrary_bytes_raise_only_remote_errors(data: bytes) -> None:
    try:
        net_ctrls.decode(data)
    except RemoteProtocolError:
        pass


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 743), st.integers(0, 255)), max_size=16))
def test_fuzz_mutated_valid_datagrams_decode_or_raise_remote(edits: list[tuple[int, int]]) -> None:
    data = bytearray(net_ctrls.encode(sample()))
    for offset, byte in edits:
        data[offset] = byte
    try:
        msg = net_ctrls.decode(bytes(data))
    except RemoteProtocolError:
        return
    assert msg.num_engines <= 4 and msg.num_tanks <= 8 and math.isfinite(msg.aileron_norm)
