"""FlightGear's own --native-fdm, --native-ctrls and --multiplay output decodes with our codecs.

One frozen FlightGear start (``--fdm=null``, ufo, position and controls from the command line);
what it sends must decode to the properties it reports through its telnet server.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from protocol import multiplayer, net_ctrls, net_fdm
from protocol._mp_properties import PROPERTIES
from protocol.errors import RemoteProtocolError
from tests.conformance.native_run import CALLSIGN, NativeCapture, capture_native

pytestmark = pytest.mark.flightgear
FT = 0.3048


@pytest.fixture(scope="module")
def native(tmp_path_factory: pytest.TempPathFactory, fg_home: Path) -> NativeCapture:
    capture = capture_native(tmp_path_factory.mktemp("fg-native"), fg_home)
    assert capture.fdm and capture.ctrls and capture.mp, "FlightGear sent nothing on a native channel"
    return capture


def _p(native: NativeCapture, path: str) -> float:
    return float(native.props[path])


# FlightGear's FDM state and its /position properties differ by a geodetic round trip: 2.9e-7 deg
# (3 cm) was seen at 37.5 N, so positions are compared to 1e-6 deg (11 cm).
POS_DEG = 1e-6


def test_native_fdm_out_decodes_to_flightgears_state(native: NativeCapture) -> None:
    msg = net_fdm.decode(native.fdm[-1])
    assert len(native.fdm[-1]) == net_fdm.SIZE == 408
    assert math.degrees(msg.lat_rad) == pytest.approx(_p(native, "/position/latitude-deg"), abs=POS_DEG)
    assert math.degrees(msg.lon_rad) == pytest.approx(_p(native, "/position/longitude-deg"), abs=POS_DEG)
    assert msg.alt_m == pytest.approx(_p(native, "/position/altitude-ft") * FT, abs=1e-3)
    assert math.degrees(msg.psi_rad) == pytest.approx(_p(native, "/orientation/heading-deg"), abs=1e-4)
    assert math.degrees(msg.theta_rad) == pytest.approx(_p(native, "/orientation/pitch-deg"), abs=1e-4)
    assert math.degrees(msg.phi_rad) == pytest.approx(_p(native, "/orientation/roll-deg"), abs=1e-4)
    assert msg.vcas_kt == pytest.approx(_p(native, "/velocities/airspeed-kt"), abs=1e-3)
    assert msg.beta_rad == 0.0  # FlightGear reads the never-set /orientation/beta-deg
    assert (msg.num_engines, msg.num_tanks, msg.num_wheels) == (4, 4, 3)


def test_native_fdm_out_every_datagram_decodes_and_damage_is_refused(native: NativeCapture) -> None:
    for datagram in native.fdm:
        net_fdm.decode(datagram)
    good = native.fdm[-1]
    for bad in (good[:-1], good + b"\0", b"\0" + good[:-1], good[:4], b""):
        with pytest.raises(RemoteProtocolError):
            net_fdm.decode(bad)
    assert net_fdm.encode(net_fdm.decode(good))[8:] == good[8:]  # bytes 4..7 are padding


def test_native_ctrls_out_decodes_with_unfilled_fields_masked(native: NativeCapture) -> None:
    msg = net_ctrls.masked(net_ctrls.decode(native.ctrls[-1]))
    assert len(native.ctrls[-1]) == net_ctrls.SIZE == 744
    assert msg.aileron_norm == _p(native, "/controls/flight/aileron")
    assert msg.elevator_norm == _p(native, "/controls/flight/elevator")
    assert msg.rudder_norm == _p(native, "/controls/flight/rudder")
    assert msg.flaps_norm == _p(native, "/controls/flight/flaps")
    assert msg.elevator_trim_norm == _p(native, "/controls/flight/elevator-trim")
    assert msg.throttle_norm[0] == _p(native, "/controls/engines/engine[0]/throttle")
    assert msg.mixture_norm[0] == _p(native, "/controls/engines/engine[0]/mixture")
    assert msg.magnetos[0] == int(_p(native, "/controls/engines/engine[0]/magnetos"))
    assert (msg.brake_left_norm, msg.brake_right_norm) == (0.25, 0.5)
    assert msg.num_engines == 4
    assert msg.speedup == 1
    for name in net_ctrls.UNFILLED:
        assert getattr(msg, name) == getattr(net_ctrls.NetCtrls(), name)


def test_multiplayer_out_decodes_to_flightgears_position_and_attitude(native: NativeCapture) -> None:
    msg = multiplayer.decode(native.mp[-1])
    assert msg.callsign == CALLSIGN == native.props["/sim/multiplay/callsign"]
    assert msg.model_path == native.props["/sim/model/path"]
    assert msg.protocol_version == int(_p(native, "/sim/multiplay/protocol-version")) == 2
    assert msg.lag_s == pytest.approx(1 / _p(native, "/sim/multiplay/tx-rate-hz"))
    lat, lon, alt_m = msg.geodetic()
    assert lat == pytest.approx(_p(native, "/position/latitude-deg"), abs=POS_DEG)
    assert lon == pytest.approx(_p(native, "/position/longitude-deg"), abs=POS_DEG)
    assert alt_m == pytest.approx(_p(native, "/position/altitude-ft") * FT, abs=0.01)
    roll, pitch, heading = msg.euler_deg()
    assert roll == pytest.approx(_p(native, "/orientation/roll-deg"), abs=0.01)
    assert pitch == pytest.approx(_p(native, "/orientation/pitch-deg"), abs=0.01)
    assert heading == pytest.approx(_p(native, "/orientation/heading-deg"), abs=0.01)
    assert msg.unparsed == b"", "our property table stopped before the end of FlightGear's stream"


def test_multiplayer_out_reencodes_byte_for_byte(native: NativeCapture) -> None:
    for i, datagram in enumerate(native.mp):
        ours = multiplayer.encode(multiplayer.decode(datagram))
        assert len(ours) == len(datagram), f"MP datagram {i}: {len(ours)} bytes back, {len(datagram)} sent"
        bad = [k for k in range(0, len(ours), 4) if ours[k : k + 4] != datagram[k : k + 4]]
        for k in bad:
            assert _garbage_bool(datagram[k : k + 4], ours[k : k + 4]), (
                f"MP datagram {i}: word at byte {k} re-encodes as {ours[k : k + 4].hex()}, "
                f"FlightGear sent {datagram[k : k + 4].hex()}"
            )


def _garbage_bool(sent: bytes, ours: bytes) -> bool:
    """A short-form bool FlightGear filled from memory it never wrote, re-encoded as true.

    FlightGear's sender writes ``int_value`` for every short-int property, but sets it from the node
    only when the aircraft's node is int, long or bool; for a node of another type (or none) the
    low half is not the property's value (another member's bits, or what the heap held). A CI run
    once got 0x16 in the low byte of the word that, in this capture's layout, carries
    ``controls/armament/station[0]/jettison-all``. FlightGear's receiver, like our decode, reads any
    non-zero value as true, so the bool we keep is the one its peers see; only the stray bits are
    not kept, and every other word must come back exact.
    """
    word, mine = int.from_bytes(sent, "big"), int.from_bytes(ours, "big")
    row = PROPERTIES.get(word >> 16)
    return (row is not None and row.type == "bool" and row.transmit == "short"
            and word & 0xFFFF not in (0, 1) and mine == (word & 0xFFFF0000) | 1)
