"""FlightGear multiplayer: header vector, FlightGear's own packet, geodesy, attitude, properties, junk."""

from __future__ import annotations

import dataclasses
import json
import math
import struct
from pathlib import Path

import numpy as np
import pymap3d
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from protocol import LocalProtocolError, RemoteProtocolError
from protocol import multiplayer as mp
from protocol._mp_properties import PROPERTIES

VECTORS = Path(__file__).resolve().parents[1] / "vectors" / "fg-native"
FG_MP = VECTORS / "multiplay-position.bin"
# [RUN] --callsign=TESTCS01 (FlightGear keeps 7 characters and the NUL), MsgLen 401.
RUN_HEADER = bytes.fromhex("46474653 00010001 00000007 00000191 00000064 00000000 54455354 43533000")


def simple(**kw: object) -> bytes:
    args: dict[str, object] = dict(callsign="SWARM1", model_path="Aircraft/c172p/Models/c172p.xml",
                                   time_s=51452.3, lat_deg=37.5, lon_deg=-122.3, alt_m=304.8,
                                   roll_deg=-10.0, pitch_deg=5.0, heading_deg=90.0)
    args.update(kw)
    return mp.position_message(**args)  # type: ignore[arg-type]


def with_props(words: bytes, pad: int = mp.V2_PAD_MAGIC) -> bytes:
    """A position datagram whose property stream is ``words`` (MsgLen fixed up)."""
    base = bytearray(simple(properties={}, protocol_version=1)[: mp.MIN_POSITION_LEN])
    struct.pack_into(">I", base, 228, pad)
    data = bytes(base) + words
    return data[:12] + struct.pack(">I", len(data)) + data[16:]


# -- header -----------------------------------------------------------------------------------------


def test_header_matches_the_flightgear_capture() -> None:
    assert mp.encode_header(mp.POS_DATA_ID, 401, "TESTCS0") == RUN_HEADER
    with pytest.raises(RemoteProtocolError, match="longer than the 32-byte header"):
        mp.decode_header(RUN_HEADER)  # FlightGear drops datagrams of 32 bytes or less
    with pytest.raises(RemoteProtocolError, match="MsgLen 401 does not match the datagram length 40"):
        mp.decode_header(RUN_HEADER + bytes(8))
    header = mp.decode_header(RUN_HEADER + bytes(401 - 32))
    assert (header.msg_id, header.msg_len, header.callsign, header.requested_range_nm) == (
        7,
        401,
        "TESTCS0",
        100,
    )


def test_callsign_longer_than_seven_bytes_is_a_local_error() -> None:
    with pytest.raises(LocalProtocolError, match="TESTCS01"):
        simple(callsign="TESTCS01")
    assert mp.decode(simple(callsign="ABCDEFG")).callsign == "ABCDEFG"


@pytest.mark.parametrize(
    ("offset", "value", "match"),
    [(0, 0x46474654, "magic"), (4, 0x00010002, "version"), (12, 999, "MsgLen 999"), (8, 1, "MsgId 1")],
)
def test_header_faults_are_remote_errors(offset: int, value: int, match: str) -> None:
    data = bytearray(simple())
    struct.pack_into(">I", data, offset, value)
    with pytest.raises(RemoteProtocolError, match=match):
        mp.decode(bytes(data))


def test_whole_truncated_and_extended_datagrams() -> None:
    data = simple(properties={10002: "Hello", 103: 0.25})
    assert mp.decode(data).callsign == "SWARM1"
    for cut in (0, 1, 31, 32, 33, 100, 231, 232, len(data) - 1):
        with pytest.raises(RemoteProtocolError):
            mp.decode(data[:cut])
    for junk in (b"\0", b"\0" * 3, data):
        with pytest.raises(RemoteProtocolError, match="does not match the datagram length"):
            mp.decode(data + junk)


def test_short_position_message_is_rejected_even_with_a_matching_msglen() -> None:
    data = bytearray(simple()[:100])
    struct.pack_into(">I", data, 12, 100)
    with pytest.raises(RemoteProtocolError, match="needs 232"):
        mp.decode(bytes(data))


# -- FlightGear's own packet -------------------------------------------------------------------------


def test_flightgear_packet_decodes_and_reencodes_byte_for_byte() -> None:
    raw = FG_MP.read_bytes()
    props = json.loads((VECTORS / "fg-native.json").read_text())["fg_properties"]
    msg = mp.decode(raw)
    assert msg.callsign == props["/sim/multiplay/callsign"] and msg.model_path == props["/sim/model/path"]
    lat, lon, alt = msg.geodetic()
    assert (lat, lon) == (pytest.approx(37.5, abs=1e-6), pytest.approx(-122.25, abs=1e-6))
    assert alt == pytest.approx(float(props["/position/altitude-ft"]) * 0.3048, abs=1e-3)
    roll, pitch, heading = msg.euler_deg()
    assert (roll, pitch, heading) == (pytest.approx(0.0, abs=1e-4), pytest.approx(0.424, abs=1e-3),
                                      pytest.approx(123.5, abs=1e-4))
    assert msg.protocol_version == 2 and msg.unparsed == b"" and dict(msg.properties)[10] == 2
    assert len(raw) % 4 != 0  # FG's own packet: an unpadded v2 string leaves it unaligned
    assert mp.encode(msg) == raw


def test_our_orientation_agrees_with_flightgear_to_float32_rounding() -> None:
    from protocol import net_fdm

    fdm = net_fdm.decode((VECTORS / "native-fdm.bin").read_bytes())  # the same frame's attitude
    ours = mp.orientation_from_euler(math.degrees(fdm.lat_rad), math.degrees(fdm.lon_rad),
                                     math.degrees(fdm.phi_rad), math.degrees(fdm.theta_rad),
                                     math.degrees(fdm.psi_rad))
    theirs = mp.decode(FG_MP.read_bytes()).orientation_rad
    assert ours == pytest.approx(theirs, abs=3e-7)
    ecef = mp.geodetic_to_ecef(math.degrees(fdm.lat_rad), math.degrees(fdm.lon_rad), fdm.alt_m)
    assert ecef == pytest.approx(mp.decode(FG_MP.read_bytes()).position_ecef_m, abs=1e-6)


# -- geodesy and attitude ----------------------------------------------------------------------------


def test_ecef_at_hand_checked_points() -> None:
    assert mp.geodetic_to_ecef(0.0, 0.0, 0.0) == pytest.approx((6378137.0, 0.0, 0.0), abs=1e-6)
    assert mp.geodetic_to_ecef(0.0, 90.0, 100.0) == pytest.approx((0.0, 6378237.0, 0.0), abs=1e-6)
    assert mp.geodetic_to_ecef(90.0, 0.0, 0.0) == pytest.approx((0.0, 0.0, 6356752.314245), abs=1e-5)
    # 45N: N = a / sqrt(1 - e2 sin^2), x = z-ish by hand with WGS-84 a, f.
    a, f = 6378137.0, 1 / 298.257223563
    e2 = f * (2 - f)
    n = a / math.sqrt(1 - e2 * 0.5)
    x, _, z = mp.geodetic_to_ecef(45.0, 0.0, 0.0)
    assert (x, z) == (
        pytest.approx(n * math.sqrt(0.5), abs=1e-6),
        pytest.approx(n * (1 - e2) * math.sqrt(0.5)),
    )


@settings(max_examples=100, deadline=None)
@given(st.floats(-89.9, 89.9), st.floats(-180, 180), st.floats(-400, 20000))
def test_ecef_round_trip_against_pymap3d(lat: float, lon: float, alt: float) -> None:
    xyz = mp.geodetic_to_ecef(lat, lon, alt)
    assert xyz == pytest.approx(pymap3d.geodetic2ecef(lat, lon, alt), abs=1e-6)
    back = mp.ecef_to_geodetic(xyz)
    assert back == pytest.approx((lat, lon, alt), abs=1e-6)


@settings(max_examples=300, deadline=None)
@given(
    st.floats(-85, 85), st.floats(-180, 180), st.floats(-179, 179), st.floats(-85, 85), st.floats(0, 359.9)
)
@example(0.0, 0.0, -62.0, 84.0, 296.0)  # |vec| = 6.17 rad: pitch comes back 0.0097 deg off
def test_attitude_round_trip_within_float32_tolerance(
    lat: float, lon: float, roll: float, pitch: float, heading: float
) -> None:
    vec = mp.orientation_from_euler(lat, lon, roll, pitch, heading)
    assert all(v == float(np.float32(v)) for v in vec)  # float32 on the wire, as FlightGear
    r, p, h = mp.euler_from_orientation(lat, lon, vec)
    # FlightGear's float32 getAngleAxis takes acos of the quaternion's w and divides by the float32
    # sine of that half angle. Where |vec| nears 2 pi (w near -1) the half angle is off by about
    # eps32 / sin and the sine, relatively, by eps32 / sin^2, which scales the whole vector: the
    # attitude any receiver (FlightGear included) reads back is off by that much. The tolerance
    # follows the conditioning, with a margin of about 3 over the worst of 60000 random attitudes.
    s = abs(math.sin(0.5 * math.sqrt(sum(v * v for v in vec))))
    tol = math.degrees(32 * float(np.finfo(np.float32).eps) / max(s, 1e-3) ** 2)
    assert p == pytest.approx(pitch, abs=tol)
    # Near +-90 pitch roll and heading trade places; compare the attitude as a rotation instead.
    tol /= max(math.cos(math.radians(pitch)), 1e-3)
    assert _angle_diff(r, roll) < tol and _angle_diff(h, heading) < tol


def test_attitude_round_trip_is_tight_away_from_a_full_turn() -> None:
    # The failure the conditioning above excuses is local: at ordinary attitudes the round trip
    # holds to a few float32 steps, so a loose decode would not hide behind the tolerance.
    vec = mp.orientation_from_euler(47.0, 8.5, 12.0, -7.0, 123.0)
    assert 0.5 < math.sqrt(sum(v * v for v in vec)) < 3.0
    r, p, h = mp.euler_from_orientation(47.0, 8.5, vec)
    assert (r, p, h) == pytest.approx((12.0, -7.0, 123.0), abs=1e-4)


def _angle_diff(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def test_level_north_at_origin_is_the_frame_rotation_only() -> None:
    # At lat 0, lon 0, level, heading north, the body frame is qy(-90 deg): angle-axis (0, -pi/2, 0).
    assert mp.orientation_from_euler(0, 0, 0, 0, 0) == pytest.approx((0.0, -math.pi / 2, 0.0), abs=1e-6)


def test_body_velocities_and_rates_are_sent_as_given() -> None:
    msg = mp.decode(simple(u_mps=50.0, v_mps=-1.5, w_mps=2.0, p_radps=0.1, q_radps=-0.2, r_radps=0.3))
    assert msg.linear_vel_body_mps == (50.0, -1.5, 2.0)
    assert msg.angular_vel_body_radps == pytest.approx((0.1, -0.2, 0.3), abs=1e-7)
    assert msg.linear_accel_body_mps2 == (0.0, 0.0, 0.0)


# -- properties ------------------------------------------------------------------------------------


def test_v2_packet_starts_like_flightgears() -> None:
    data = simple(properties={100: 0.0})
    assert data[228:240] == bytes.fromhex("1face002 000a0002 00640000")


def test_reference_v2_property_example_decodes() -> None:
    words = b"".join([
        struct.pack(">I", (103 << 16) | 16383),  # short-norm rudder
        struct.pack(">If", 10200, 1.25),  # generic float[0]
        struct.pack(">I", (10500 << 16) | (-7 & 0xFFFF)),  # generic short[0]
        struct.pack(">I", (10100 << 16) | 3) + b"abc",  # v2 string, unpadded
        struct.pack(">II", 11000, 0b101),  # bool array word, now unaligned
    ])
    msg = mp.decode(with_props(words))
    values = dict(msg.properties)
    assert values[103] == pytest.approx(0.49998, abs=1e-5) and values[10200] == 1.25
    assert values[10500] == -7 and values[10100] == "abc"
    assert (values[11000], values[11001], values[11002]) == (True, False, True)
    assert msg.property_values()["surface-positions/rudder-pos-norm"] == values[103]
    assert msg.unparsed == b""


def test_v1_packet_with_per_character_strings_decodes() -> None:
    chars = b"".join(struct.pack(">i", c) for c in b"abcde") + b"\0" * 12  # padded to 8 characters
    words = (
        struct.pack(">If", 103, 0.5) + struct.pack(">II", 10100, 5) + chars + struct.pack(">Ii", 10300, -9)
    )
    msg = mp.decode(with_props(words, pad=0))
    assert msg.protocol_version == 1
    assert msg.properties == ((103, 0.5), (10100, "abcde"), (10300, -9))


def test_unknown_id_ends_parsing_but_keeps_the_position_and_the_rest() -> None:
    tail = struct.pack(">II", 4242, 7) + struct.pack(">If", 10200, 2.0)
    msg = mp.decode(with_props(struct.pack(">If", 10201, 3.0) + tail))
    assert msg.properties == ((10201, 3.0),) and msg.unparsed == tail
    assert msg.geodetic()[0] == pytest.approx(37.5)


def test_property_running_past_the_end_ends_parsing() -> None:
    words = struct.pack(">If", 10201, 3.0) + struct.pack(">I", (10100 << 16) | 50) + b"short"
    msg = mp.decode(with_props(words))
    assert msg.properties == ((10201, 3.0),) and msg.unparsed == words[8:]


def test_v1_and_v2_encodings_round_trip_through_our_decoder() -> None:
    props = {"surface-positions/rudder-pos-norm": 0.5, "sim/multiplay/generic/float[3]": -2.5,
             "sim/multiplay/generic/int[1]": 123456, "sim/multiplay/generic/short[2]": -300,
             "sim/multiplay/generic/string[0]": "héllo", "sim/multiplay/chat": "",
             "sim/multiplay/generic/bool[91]": True, "gear/launchbar/state": "Launching",
             "engines/engine[0]/rpm": 2400.0}
    for version in (1, 2):
        values = mp.decode(simple(properties=props, protocol_version=version)).property_values()
        assert values["surface-positions/rudder-pos-norm"] == pytest.approx(0.5, abs=1e-4)
        assert values["sim/multiplay/generic/float[3]"] == -2.5
        assert values["sim/multiplay/generic/int[1]"] == 123456
        assert values["sim/multiplay/generic/short[2]"] == -300
        assert values["sim/multiplay/generic/string[0]"] == "héllo" and values["sim/multiplay/chat"] == ""
        assert values["sim/multiplay/generic/bool[91]"] is True
        assert values["gear/launchbar/state"] == "Launching"
        assert values["engines/engine[0]/rpm"] == pytest.approx(2400.0, abs=0.1)
        assert ("sim/multiplay/protocol-version" in values) == (version == 2)


def test_v2_send_order_short_float_saturation_and_empty_string() -> None:
    data = simple(properties={10002: "", 10200: 1.0, 302: 5000.0})
    props = data[232:]
    # partition 1 (ids 10, 302, 10200) by id, then partition 2 (10002); rpm x10 saturates at 32767.
    assert props[:12] == struct.pack(">III", (10 << 16) | 2, (302 << 16) | 32767, 10200)
    assert props[16:] == struct.pack(">II", 10002, 0)  # empty string: the v1 pair


@pytest.mark.parametrize(
    ("props", "match"),
    [({"no/such/property": 1}, "not a FlightGear MP property"), ({99999: 1}, "not a FlightGear MP"),
     ({10500: 40000}, r"whole number in \[-32767, 32767\]"), ({10200: math.nan}, "finite number"),
     ({10100: 5}, "needs a string"), ({10100: "x" * 768}, "max 767"),
     ({108: "Flying"}, "launchbar/state must be one of")],
)
def test_bad_properties_are_local_errors(props: dict[int | str, object], match: str) -> None:
    with pytest.raises(LocalProtocolError, match=match):
        simple(properties=props)


def test_datagram_above_flightgears_buffer_is_a_remote_error() -> None:
    data = with_props(struct.pack(">If", 10200, 1.0) * 150)  # 1432 bytes, MsgLen consistent
    with pytest.raises(RemoteProtocolError, match="1200-byte buffer"):
        mp.decode(data)


def test_unknown_id_in_a_hand_built_message_is_a_local_error() -> None:
    msg = dataclasses.replace(mp.decode(simple()), properties=((4242, 1),))
    with pytest.raises(LocalProtocolError, match=r"ids: \[4242\]"):
        mp.encode(msg)


def test_decode_accepts_any_bytes_like_buffer() -> None:
    data = simple(properties={10200: 1.5})
    assert mp.decode(memoryview(data)) == mp.decode(bytearray(data)) == mp.decode(data)


def test_oversized_packet_and_bad_motion_are_local_errors() -> None:
    with pytest.raises(LocalProtocolError, match="1200-byte"):
        simple(properties={10100 + i: "x" * 100 for i in range(10)})
    with pytest.raises(LocalProtocolError, match="not finite"):
        simple(u_mps=math.nan)


@pytest.mark.parametrize("offset", [128, 136, 144, 160, 168, 176, 180, 192, 204, 216])
def test_nan_in_motion_data_from_a_peer_is_rejected(offset: int) -> None:
    data = bytearray(simple())
    code = ">d" if offset < 168 else ">f"
    struct.pack_into(code, data, offset, math.nan)
    with pytest.raises(RemoteProtocolError, match="not finite"):
        mp.decode(bytes(data))


def test_old_32_bit_sender_properties_start_at_the_pad_word() -> None:
    words = struct.pack(">Ii", 10300, 77)
    data = with_props(words[4:], pad=10300)  # the pad word is the first property id
    assert mp.decode(data).properties == ((10300, 77),)


def test_property_table_has_flightgears_quirky_bool_ids() -> None:
    assert PROPERTIES[11051].path == "sim/multiplay/generic/bool[91]"
    assert PROPERTIES[11091].path == "sim/multiplay/generic/bool[92]"
    assert PROPERTIES[10].transmit == "short" and PROPERTIES[103].transmit == "norm"


# -- fuzz ------------------------------------------------------------------------------------------


@settings(max_examples=500, deadline=None)
@given(st.binary(max_size=400))
def test_fuzz_arbitrary_bytes_raise_only_remote_errors(data: bytes) -> None:
    try:
        mp.decode(data)
    except RemoteProtocolError:
        pass


@settings(max_examples=1000, deadline=None)
@given(st.binary(max_size=300), st.sampled_from([0, mp.V2_PAD_MAGIC, 10300, 0xDEADBEEF]))
def test_fuzz_property_streams_behind_a_valid_header(words: bytes, pad: int) -> None:
    data = with_props(words, pad=pad)
    try:
        msg = mp.decode(data)
    except RemoteProtocolError:
        return
    assert msg.callsign == "SWARM1" and len(msg.unparsed) <= len(words) + 4


def test_non_numeric_motion_is_a_local_error() -> None:
    msg = dataclasses.replace(mp.decode(simple()), linear_vel_body_mps=("fast", 0.0, 0.0))  # type: ignore[arg-type]
    with pytest.raises(LocalProtocolError, match="must be numbers"):
        mp.encode(msg)


def test_launchbar_state_travels_as_short_id_120_in_v2_and_as_a_string_in_v1() -> None:
    v2 = simple(properties={"gear/launchbar/state": "Completed"})
    assert struct.pack(">I", (120 << 16) | 2) in v2[232:]
    assert dict(mp.decode(v2).properties)[108] == "Completed"
    v1 = simple(properties={"gear/launchbar/state": "Completed"}, protocol_version=1)
    assert v1[232:240] == struct.pack(">II", 108, 9)
    assert dict(mp.decode(v1).properties)[108] == "Completed"
    # A v1-style word 120 carries no state: FlightGear reads its low half (120) and sets "".
    assert dict(mp.decode(with_props(struct.pack(">I", 120))).properties)[108] == ""


def test_a_short_bool_with_stray_bits_reads_true_and_re_encodes_canonical() -> None:
    # FlightGear's sender can fill a short-form bool's low half with bits that are not the value
    # (tests/conformance/test_native_out.py); its receiver reads any non-zero value as true.
    data = bytearray(FG_MP.read_bytes())
    words = range(mp.MIN_POSITION_LEN, len(data), 4)
    at = next(k for k in words if data[k : k + 2] == (1006).to_bytes(2, "big"))
    assert data[at + 2 : at + 4] == b"\0\0"  # the capture's jettison-all: false
    data[at + 2 : at + 4] = b"\x00\x16"
    msg = mp.decode(bytes(data))
    assert dict(msg.properties)[1006] is True and msg.unparsed == b""
    again = mp.encode(msg)
    assert again[at : at + 4] == bytes.fromhex("03ee0001")
    assert again[:at] == data[:at] and again[at + 4 :] == data[at + 4 :]
