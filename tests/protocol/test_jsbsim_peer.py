"""JSBSim's own FlightGear output (FGOutputFG) as the peer for FGNetFDM: committed vectors and a live run.

Each datagram is compared field by field with the JSBSim properties of the same frame, bit for bit
(``(float)`` of the property) except where JSBSim itself differs (see tests/vectors/PROVENANCE.md).
"""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Any

import pytest

from protocol import RemoteProtocolError, net_fdm
from protocol.net_fdm import NetFDM
from tests.vectors import make_jsbsim_netfdm as peer

VECTORS = Path(__file__).resolve().parents[1] / "vectors"
BINS = sorted(VECTORS.glob("jsbsim-netfdm-*.bin"))
DOUBLES = {"lon_rad", "lat_rad", "alt_m"}


def f32(x: float) -> float:
    return float(struct.unpack(">f", struct.pack(">f", x))[0])


def field_value(msg: NetFDM, key: str) -> Any:
    name, _, index = key.partition("[")
    value = getattr(msg, name)
    return value[int(index[:-1])] if index else value


def mismatches(msg: NetFDM, props: dict[str, float]) -> list[tuple[str, Any, Any]]:
    """Every field whose decoded value differs from what FGOutputFG computes from ``props``."""
    bad: list[tuple[str, Any, Any]] = []
    for key, (prop, factor) in peer.SCALARS.items():
        got, want = field_value(msg, key), props[prop] * factor
        if key.startswith("wow"):
            want = int(want)
        elif key.split("[")[0] not in DOUBLES:
            want = f32(want)
        tol = peer.LOOSE.get(key, 0.0) * abs(want)
        if abs(got - want) > tol or (tol == 0.0 and got != want):
            bad.append((key, got, want))
    expected: dict[str, Any] = {
        **peer.CONSTANTS,
        "cur_time_s": int(props["simulation/sim-time-sec"] * 1e6),
        "eng_state": (2 if props["propulsion/engine[0]/set-running"] else 0, 0, 0, 0),
        "gear_pos_norm": (props["gear/gear-pos-norm"],) * 3,
        "rpm": (field_value(msg, "rpm[0]"), 0.0, 0.0, 0.0),
        "fuel_quantity_gal": (msg.fuel_quantity_gal[0], msg.fuel_quantity_gal[1], 0.0, 0.0),
    }
    bad += [(k, getattr(msg, k), v) for k, v in expected.items() if getattr(msg, k) != v]
    return bad


@pytest.fixture(scope="module", params=BINS, ids=lambda p: p.stem)
def vector(request: pytest.FixtureRequest) -> tuple[bytes, dict[str, Any]]:
    path: Path = request.param
    return path.read_bytes(), json.loads(path.with_suffix(".json").read_text())


def test_vectors_are_committed() -> None:
    assert {p.stem for p in BINS} >= {"jsbsim-netfdm-air-1", "jsbsim-netfdm-air-2", "jsbsim-netfdm-ground-1"}


def test_vector_decodes_to_the_jsbsim_properties(vector: tuple[bytes, dict[str, Any]]) -> None:
    data, doc = vector
    msg = net_fdm.decode(data)
    assert mismatches(msg, doc["properties"]) == []
    assert net_fdm.encode(msg) == data  # and our encoder writes JSBSim's bytes back


def test_jsbsim_quirks_are_visible_in_the_vectors() -> None:
    air = json.loads((VECTORS / "jsbsim-netfdm-air-2.json").read_text())["properties"]
    msg = net_fdm.decode((VECTORS / "jsbsim-netfdm-air-2.bin").read_bytes())
    assert air["fcs/rudder-pos-norm"] > 0 and msg.rudder_norm == f32(
        air["fcs/rudder-pos-norm"]
    )  # not negated
    assert msg.nose_wheel_norm == msg.rudder_norm and msg.slip_deg == f32(air["aero/beta-deg"])
    # A c172p tank holds about 20 US gal: only lbs explain ~100.
    assert msg.fuel_quantity_gal[0] == f32(air["propulsion/tank[0]/contents-lbs"]) > 50
    ground = net_fdm.decode((VECTORS / "jsbsim-netfdm-ground-1.bin").read_bytes())
    assert ground.wow == (1, 1, 1) and 0 < ground.gear_compression_norm[0] < 1  # ft of compression
    assert ground.eng_state == (0, 0, 0, 0) and ground.lat_rad < 0 < ground.lon_rad


def test_vector_fed_whole_truncated_shifted_and_extended(vector: tuple[bytes, dict[str, Any]]) -> None:
    data, _ = vector
    assert net_fdm.decode(data) == net_fdm.decode(bytearray(data))  # any bytes-like buffer
    for cut in range(0, 408, 17):
        with pytest.raises(RemoteProtocolError):
            net_fdm.decode(data[:cut])
    for extra in (b"\0", data):
        with pytest.raises(RemoteProtocolError, match="too long"):
            net_fdm.decode(data + extra)
    with pytest.raises(RemoteProtocolError, match="version"):
        net_fdm.decode(data[1:] + b"\0")


def test_live_jsbsim_output_matches_its_own_properties() -> None:
    case = peer.Case(
        name="live",
        ic={"ic/lat-geod-deg": 52.0, "ic/long-gc-deg": 4.5, "ic/h-sl-ft": 2000.0, "ic/vc-kts": 90.0,
            "ic/psi-true-deg": 300.0},
        controls={"fcs/throttle-cmd-norm": 0.6, "fcs/aileron-cmd-norm": -0.3, "fcs/rudder-cmd-norm": -0.2},
        seconds=1.0,
    )
    frames = peer.capture(case)
    assert len(frames) == pytest.approx(peer.RATE_HZ * case.seconds, abs=2)  # one datagram per output tick
    for data, props in frames:
        assert len(data) == net_fdm.SIZE
        msg = net_fdm.decode(data)
        assert mismatches(msg, props) == []
    times = [net_fdm.decode(d).cur_time_s for d, _ in frames]
    assert times == sorted(times) and times[-1] == pytest.approx(1e6 * case.seconds, abs=1)
