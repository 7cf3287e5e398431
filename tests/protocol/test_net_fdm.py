"""FGNetFDM v24: layout, round trips, FlightGear's own datagram, and every way a peer can send junk."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import pickle
import struct
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import LocalProtocolError, RemoteProtocolError, net_fdm
from protocol.net_fdm import NetFDM

VECTORS = Path(__file__).resolve().parents[1] / "vectors"
FG_FDM = VECTORS / "fg-native" / "native-fdm.bin"

# Offsets from the reference table (FG 2020.3 net_fdm.hxx, checked with offsetof on x86-64).
OFFSETS = {
    "version": 0, "lon_rad": 8, "lat_rad": 16, "alt_m": 24, "agl_m": 32, "phi_rad": 36, "psi_rad": 44,
    "alpha_rad": 48, "beta_rad": 52, "phidot_radps": 56, "vcas_kt": 68, "climb_rate_fps": 72,
    "v_north_fps": 76, "v_body_u_fps": 88, "a_x_pilot_fps2": 100, "stall_warning_norm": 112,
    "slip_deg": 116, "num_engines": 120, "eng_state": 124, "rpm": 140, "oil_px_psi": 268, "num_tanks": 284,
    "fuel_quantity_gal": 288, "num_wheels": 304, "wow": 308, "gear_pos_norm": 320, "gear_steer_norm": 332,
    "gear_compression_norm": 344, "cur_time_s": 356, "warp_s": 360, "visibility_m": 364,
    "elevator_norm": 368, "spoilers_norm": 404,
}


def f32(x: float) -> float:
    return float(struct.unpack(">f", struct.pack(">f", x))[0])


def sample() -> NetFDM:
    return NetFDM(
        lon_rad=-2.1, lat_rad=0.65, alt_m=500.0, phi_rad=f32(0.05), vcas_kt=f32(97.5),
        num_engines=2, eng_state=(2, 1, 0, 0), rpm=(2400.0, 1200.0, 0.0, 0.0), num_tanks=3,
        fuel_quantity_gal=(10.5, 20.25, 1.0, 0.0), num_wheels=3, wow=(1, 1, 0),
        cur_time_s=1234567890, warp_s=-3600, visibility_m=25000.0, rudder_norm=-0.5,
    )


def test_layout_is_408_bytes_with_reference_offsets() -> None:
    assert net_fdm.SIZE == 408 and net_fdm.VERSION == 24
    for name, offset in OFFSETS.items():
        assert net_fdm.TABLE.offsets[name] == offset, name
    # The reference's Python layout, with its unused u32 spelled as explicit padding.
    assert net_fdm.TABLE.struct.size == struct.calcsize(">II3d6f11f3f2fI4I36fI4fI3I9fIif10f")


def test_dataclass_fields_follow_the_wire_table() -> None:
    names = [f.name for f in dataclasses.fields(NetFDM)]
    assert names == [n for n in net_fdm.TABLE.names if n != "version"]


def test_known_bytes_of_the_reference_crafted_packet() -> None:
    data = net_fdm.encode(NetFDM(lon_rad=-2.1, lat_rad=0.65, alt_m=500.0, phi_rad=0.05))
    assert data[:8] == b"\x00\x00\x00\x18\x00\x00\x00\x00"  # version 24, then the zero pad
    assert data[8:16] == struct.pack(">d", -2.1) and data[16:24] == struct.pack(">d", 0.65)
    assert data[24:32] == struct.pack(">d", 500.0) and data[36:40] == struct.pack(">f", 0.05)
    decoded = net_fdm.decode(data)
    assert math.degrees(decoded.lat_rad) == pytest.approx(37.242255, abs=1e-5)
    assert math.degrees(decoded.lon_rad) == pytest.approx(-120.321130, abs=1e-5)  # FG printed it via float32
    assert decoded.alt_m / 0.3048 == pytest.approx(1640.42, abs=0.01)
    assert math.degrees(decoded.phi_rad) == pytest.approx(2.865, abs=1e-3)


def test_round_trip_is_exact_for_wire_representable_values() -> None:
    msg = sample()
    assert net_fdm.decode(net_fdm.encode(msg)) == msg
    assert net_fdm.encode(net_fdm.decode(net_fdm.encode(msg))) == net_fdm.encode(msg)


finite32 = st.floats(width=32, allow_nan=False, allow_infinity=False)


@settings(max_examples=200, deadline=None)
@given(
    lon=st.floats(-math.pi, math.pi), alt=st.floats(-1e4, 1e5), psi=finite32, vcas=finite32,
    rpm=st.tuples(finite32, finite32, finite32, finite32), engines=st.integers(0, 4),
    wheels=st.integers(0, 3), cur_time=st.integers(0, 2**32 - 1), warp=st.integers(-(2**31), 2**31 - 1),
)
def test_round_trip_property(
    lon: float, alt: float, psi: float, vcas: float, rpm: tuple[float, float, float, float],
    engines: int, wheels: int, cur_time: int, warp: int,
) -> None:
    msg = NetFDM(lon_rad=lon, alt_m=alt, psi_rad=psi, vcas_kt=vcas, rpm=rpm, num_engines=engines,
                 num_wheels=wheels, cur_time_s=cur_time, warp_s=warp)
    assert net_fdm.decode(net_fdm.encode(msg)) == msg


def test_flightgear_datagram_decodes_to_its_properties_and_reencodes_exactly() -> None:
    data = FG_FDM.read_bytes()
    props = json.loads((VECTORS / "fg-native" / "fg-native.json").read_text())["fg_properties"]
    msg = net_fdm.decode(data)
    assert math.degrees(msg.lat_rad) == pytest.approx(float(props["/position/latitude-deg"]), abs=1e-6)
    assert math.degrees(msg.lon_rad) == pytest.approx(float(props["/position/longitude-deg"]), abs=1e-6)
    assert msg.alt_m == pytest.approx(float(props["/position/altitude-ft"]) * 0.3048, abs=1e-6)
    assert math.degrees(msg.psi_rad) == pytest.approx(float(props["/orientation/heading-deg"]), abs=1e-4)
    assert math.degrees(msg.theta_rad) == pytest.approx(float(props["/orientation/pitch-deg"]), abs=1e-3)
    assert (msg.num_engines, msg.num_tanks, msg.num_wheels, msg.beta_rad) == (4, 4, 3, 0.0)
    assert net_fdm.encode(msg) == data


# -- bad input: whose fault, and what exactly -------------------------------------------------------


def test_wrong_version_names_expected_and_received() -> None:
    data = bytearray(net_fdm.encode(sample()))
    data[0:4] = struct.pack(">I", 23)
    with pytest.raises(RemoteProtocolError, match="expected 24, got 23"):
        net_fdm.decode(bytes(data))


def test_a_v25_datagram_is_reported_as_version_25_not_as_too_long() -> None:
    data = struct.pack(">I", 25) + bytes(548)
    with pytest.raises(RemoteProtocolError, match="expected 24, got 25 .552-byte"):
        net_fdm.decode(data)


@pytest.mark.parametrize("cut", [0, 1, 3, 4, 8, 100, 300, 404, 407])
def test_truncated_datagrams_are_remote_errors(cut: int) -> None:
    data = net_fdm.encode(sample())[:cut]
    with pytest.raises(RemoteProtocolError, match=r"too short|version"):
        net_fdm.decode(data)


@pytest.mark.parametrize("extra", [1, 4, 144, 1000])
def test_extended_datagrams_are_rejected_although_flightgear_truncates(extra: int) -> None:
    data = net_fdm.encode(sample()) + b"\x00" * extra
    with pytest.raises(RemoteProtocolError, match=f"too long: expected 408 bytes, got {408 + extra}"):
        net_fdm.decode(data)


def test_byte_shifted_datagram_is_a_remote_error() -> None:
    data = net_fdm.encode(sample())
    with pytest.raises(RemoteProtocolError):
        net_fdm.decode(b"\x00" + data[:-1])


@pytest.mark.parametrize(("field", "value"), [("num_engines", 5), ("num_tanks", 5), ("num_wheels", 4)])
def test_counts_above_bounds_from_a_peer(field: str, value: int) -> None:
    data = bytearray(net_fdm.encode(sample()))
    struct.pack_into(">I", data, net_fdm.TABLE.offsets[field], value)
    with pytest.raises(RemoteProtocolError, match=f"{field}={value}"):
        net_fdm.decode(bytes(data))


@pytest.mark.parametrize(("field", "value"), [("num_engines", 5), ("num_tanks", 9), ("num_wheels", 4)])
def test_counts_above_bounds_on_encode(field: str, value: int) -> None:
    with pytest.raises(LocalProtocolError, match=f"{field}={value}"):
        net_fdm.encode(dataclasses.replace(sample(), **{field: value}))


def test_count_bypassing_the_constructor_is_still_caught_on_encode() -> None:
    msg = sample()
    object.__setattr__(msg, "num_wheels", 7)
    with pytest.raises(LocalProtocolError, match="num_wheels=7"):
        net_fdm.encode(msg)


def test_values_outside_their_wire_type_are_local_errors() -> None:
    with pytest.raises(LocalProtocolError, match="out of range"):
        net_fdm.encode(NetFDM(cur_time_s=-1))
    with pytest.raises(LocalProtocolError, match="rpm must be a tuple of 4"):
        NetFDM(rpm=(1.0, 2.0))


@pytest.mark.parametrize("field", ["lat_rad", "lon_rad", "alt_m", "phi_rad", "theta_rad", "psi_rad"])
@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_placement_is_rejected_both_ways(field: str, bad: float) -> None:
    data = bytearray(net_fdm.encode(sample()))
    code = net_fdm.TABLE.field(field).code
    struct.pack_into(f">{code}", data, net_fdm.TABLE.offsets[field], bad)
    with pytest.raises(RemoteProtocolError, match="not finite"):
        net_fdm.decode(bytes(data))
    with pytest.raises(LocalProtocolError, match="must be finite"):
        net_fdm.encode(dataclasses.replace(sample(), **{field: bad}))


def test_nan_elsewhere_passes_through_unchanged() -> None:
    data = bytearray(net_fdm.encode(sample()))
    struct.pack_into(">f", data, net_fdm.TABLE.offsets["alpha_rad"], math.nan)
    assert math.isnan(net_fdm.decode(bytes(data)).alpha_rad)


@settings(max_examples=500, deadline=None)
@given(st.binary(max_size=600))
def test_fuzz_arbitrary_bytes_raise_only_remote_errors(data: bytes) -> None:
    try:
        net_fdm.decode(data)
    except RemoteProtocolError:
        pass


@settings(max_examples=500, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 407), st.integers(0, 255)), max_size=12))
def test_fuzz_mutated_valid_datagrams_decode_or_raise_remote(edits: list[tuple[int, int]]) -> None:
    data = bytearray(net_fdm.encode(sample()))
    for offset, byte in edits:
        data[offset] = byte
    try:
        msg = net_fdm.decode(bytes(data))
    except RemoteProtocolError:
        return
    assert msg.num_engines <= 4 and msg.num_tanks <= 4 and msg.num_wheels <= 3
    assert math.isfinite(msg.lat_rad) and math.isfinite(msg.psi_rad)


def test_codec_bench_reports_rows_in_the_testbed_bench_shape() -> None:
    from bench import codec

    rows = codec.run(repeats=1, number=20)  # shape only: speed is judged by the script, never here
    names = {r["name"] for r in rows}
    assert {"net_fdm.encode", "net_fdm.decode"} <= names
    assert "generic.testbed-state.decode" in names or "generic.testbed-state" in codec.UNAVAILABLE
    for row in rows:
        assert set(row) == {"name", "value", "unit", "baseline", "baseline_value", "ratio"}
        assert row["unit"] == "us" and row["value"] > 0 and row["baseline_value"] > 0
        assert row["ratio"] == pytest.approx(row["value"] / row["baseline_value"], rel=0.05, abs=0.01)


# -- decoded frames are ordinary frames; random frames round-trip through the table ------------

MSG = NetFDM(lon_rad=-2.1, lat_rad=0.65, alt_m=500.0, phi_rad=0.5, vcas_kt=95.0,
             rpm=(2400.0, 0.0, 0.0, 0.0), num_engines=1, wow=(1, 1, 0))


def test_a_decoded_frame_behaves_like_a_constructed_one() -> None:
    got = net_fdm.decode(net_fdm.encode(MSG))
    built = NetFDM(**{f.name: getattr(got, f.name) for f in dataclasses.fields(got)})
    assert type(got) is NetFDM
    assert got == built == MSG and hash(got) == hash(built) and repr(got) == repr(built)
    assert got.version == 24 and not hasattr(got, "__dict__")  # slotted: version is the class's
    assert pickle.loads(pickle.dumps(got)) == got and copy.copy(got) == got
    assert isinstance(got.rpm, tuple) and got.rpm == (2400.0, 0.0, 0.0, 0.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        got.alt_m = 1.0  # type: ignore[misc]
    assert dataclasses.replace(got, alt_m=7.0).alt_m == 7.0
    assert net_fdm.decode(net_fdm.encode(got)) == got


def test_a_finite_placement_whose_sum_overflows_is_accepted_and_errors_are_precise() -> None:
    data = bytearray(net_fdm.encode(MSG))
    huge = struct.pack(">d", 1e308)
    for n in ("lon_rad", "lat_rad"):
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


def test_a_double_beyond_float32_is_our_misuse_not_a_bare_overflow() -> None:
    with pytest.raises(LocalProtocolError, match="out of range for its wire type"):
        net_fdm.encode(dataclasses.replace(MSG, vcas_kt=1e300))  # a float32 field on the wire


def test_a_subclass_encodes_like_its_base() -> None:
    @dataclasses.dataclass(frozen=True, slots=True)
    class Sub(NetFDM):
        pass

    sub = Sub(**{f.name: getattr(MSG, f.name) for f in dataclasses.fields(MSG)})
    assert net_fdm.encode(sub) == net_fdm.encode(MSG)


def test_counts_nan_and_length_are_checked_on_decode() -> None:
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


F32 = st.floats(width=32, allow_nan=True, allow_infinity=True)
F64 = st.floats(allow_nan=True, allow_infinity=True)
FINITE = st.floats(allow_nan=False, allow_infinity=False)
U32 = st.integers(0, 2**32 - 1)


@st.composite
def valid_frames(draw: st.DrawFn) -> NetFDM:
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(NetFDM):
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
    return NetFDM(**kwargs)


@settings(max_examples=200, deadline=None)
@given(valid_frames())
def test_random_frames_round_trip_through_the_table_and_init(msg: NetFDM) -> None:
    data = net_fdm.encode(msg)
    assert data == net_fdm.TABLE.pack(msg)
    got = net_fdm.decode(data)
    values = net_fdm.TABLE.unpack(data)
    assert values.pop("version") == 24
    built = NetFDM(**values)  # the frozen __init__ with its checks
    assert type(got) is NetFDM and repr(got) == repr(built)  # repr: NaN and -0.0 compare too
    assert net_fdm.encode(got) == data


ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True, width=32) | st.sampled_from([-0.0, 1e300, -1e300])


@st.composite
def any_frames(draw: st.DrawFn) -> NetFDM | None:
    changes: dict[str, Any] = {}
    for f in dataclasses.fields(NetFDM):
        if f.name.startswith("num_") or draw(st.booleans()):
            continue
        current = getattr(MSG, f.name)
        if isinstance(current, tuple):
            item = st.integers(-(2**31), 2**31 - 1) if isinstance(current[0], int) else ANY_FLOAT
            changes[f.name] = tuple(draw(item) for _ in current)
        elif isinstance(current, int):
            changes[f.name] = draw(st.integers(-(2**31), 2**31 - 1))
        else:
            changes[f.name] = draw(ANY_FLOAT)
    for count, bound in (("num_engines", 4), ("num_tanks", 4), ("num_wheels", 3)):
        changes[count] = draw(st.integers(0, bound + 1))
    try:
        return dataclasses.replace(MSG, **changes)
    except (LocalProtocolError, ValueError):
        return None


@settings(max_examples=300, deadline=None)
@given(any_frames())
def test_random_frames_encode_or_raise_only_local_errors(msg: NetFDM | None) -> None:
    if msg is None:
        return  # construction refused it; nothing to encode
    try:
        data = net_fdm.encode(msg)
    except LocalProtocolError:
        return
    got = net_fdm.decode(data)  # whatever we send, we (and FlightGear) accept
    assert len(data) == net_fdm.SIZE and (got.num_engines, got.wow, got.alt_m) == (msg.num_engines, msg.wow,
                                                                                    msg.alt_m)
