"""FlightGear's cockpit flies a testbed aircraft: real FlightGear 2020.3, real fdm_servers.

One FlightGear start with the options of ``testbed.fg.command.cockpit_command`` (``--fdm=external``,
``--native-fdm=socket,in`` from the cockpit aircraft's server, ``--native-ctrls=socket,out`` to its
``--native-ctrls-listen``, multiplayer in from a second server), its pilot's controls set with
``--prop:`` (stick right, a touch of right rudder). The cockpit aircraft's server must fly those
controls, and its FGNetFDM must place FlightGear's aircraft where the server's state says; the other
server's aircraft must appear in FlightGear as multiplayer traffic. The ufo stands in for the c172p
in FlightGear (the lightest model to load; which model FlightGear draws changes none of the channels).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from agents.link.aircraft_state import AircraftState
from agents.link.fdm_client import RealtimeClient
from agents.link.servers import ServerProcess, start_server
from testbed.fg.command import cockpit_command
from testbed.fg.headless import FlightGear, FlightGearConfig
from testbed.fg.ports import free_port
from tests.conformance.capture import record_start

pytestmark = [pytest.mark.flightgear, pytest.mark.process]
FT = 0.3048
LAT, LON, ALT_FT, HEADING = 37.6189, -122.3750, 3000.0, 280.0
AILERON, RUDDER = 0.5, 0.2


@dataclass
class Cockpit:
    fg: FlightGear
    server: ServerProcess
    client: RealtimeClient


def _ic(lat: float, lon: float, callsign: str) -> list[str]:
    return ["--lat-deg", str(lat), "--lon-deg", str(lon), "--alt-ft", str(ALT_FT),
            "--heading-deg", str(HEADING), "--speed-kt", "95", "--callsign", callsign]


@pytest.fixture(scope="module")
def cockpit(tmp_path_factory: pytest.TempPathFactory, fg_home: Path) -> Iterator[Cockpit]:
    work = tmp_path_factory.mktemp("fg-cockpit")
    taken: set[int] = set()
    fdm, ctrls, mp_in, mp_out = (free_port(taken=taken) for _ in range(4))
    argv = cockpit_command(fdm, ctrls, mp_in, mp_out, callsign="TRK1", lat_deg=LAT, lon_deg=LON,
                           altitude_ft=ALT_FT, heading_deg=HEADING, speed_kt=95.0)
    assert "--fdm=external" in argv
    options = tuple(a for a in argv[1:] if not a.startswith(("--fdm=", "--aircraft=")))
    options += (
        f"--prop:double:/controls/flight/aileron={AILERON}",
        f"--prop:double:/controls/flight/rudder={RUDDER}",
        "--prop:double:/controls/engines/engine[0]/throttle=0.8",
        "--prop:double:/controls/engines/engine[0]/mixture=1.0",
    )
    ours = start_server(["--native-ctrls-listen", f"127.0.0.1:{ctrls}", "--native-fdm-to", f"127.0.0.1:{fdm}",
                         *_ic(LAT, LON, "TRK1")], mode="realtime")
    other = start_server(["--mp-to", f"127.0.0.1:{mp_in}", *_ic(LAT + 0.002, LON, "TGT")], mode="realtime")
    config = FlightGearConfig(fg_home=fg_home, fdm="external", airport=None, options=options,
                              log_path=work / "fgfs-cockpit.log")
    try:
        with FlightGear(config) as fg, RealtimeClient(ours.ctrl_addr, ours.mgmt_addr) as client:
            record_start("cockpit: native-fdm in + native-ctrls out + MP in (ufo)", fg.startup_s)
            client.subscribe()
            yield Cockpit(fg, ours, client)
    finally:
        ours.stop()
        other.stop()


def _wait(client: RealtimeClient, done: Callable[[AircraftState], bool], timeout_s: float) -> AircraftState:
    deadline = time.monotonic() + timeout_s
    state = client.wait_state(5.0)
    while not done(state) and time.monotonic() < deadline:
        state = client.wait_state(5.0)
    return state


def test_flightgears_controls_fly_the_servers_aircraft(cockpit: Cockpit) -> None:
    client = cockpit.client
    assert cockpit.fg.get_float("/controls/flight/aileron") == AILERON
    state = _wait(client, lambda s: s.aileron_pos_norm > 0.4, 60.0)
    assert state.aileron_pos_norm == pytest.approx(AILERON, abs=0.05)  # FlightGear's stick, in JSBSim
    assert state.rudder_pos_norm == pytest.approx(RUDDER, abs=0.05)  # and its rudder, sign kept
    rolled = _wait(client, lambda s: s.roll_rad > state.roll_rad + 0.2, 60.0)
    assert rolled.roll_rad > state.roll_rad + 0.2  # right stick: the aircraft rolls right
    counters = client.mgmt("counters")
    assert counters["native_ctrls_in"] > 0 and counters["owner"] is not None
    assert counters["rejected"]["nan"] == counters["rejected"]["malformed"] == 0
    assert counters["rejected"]["short"] == counters["rejected"]["long"] == 0


def test_the_servers_fgnetfdm_places_flightgears_aircraft(cockpit: Cockpit) -> None:
    client, fg = cockpit.client, cockpit.fg
    _wait(client, lambda s: s.aileron_pos_norm > 0.4, 60.0)
    client.mgmt("pause")  # the state (and FGNetFDM) keep streaming: FlightGear holds still too
    try:
        first, state = client.wait_state(5.0), client.wait_state(5.0)
        for _ in range(30):  # a state already on its way when the pause landed moves on once more
            if state.time_s == first.time_s:
                break
            first, state = state, client.wait_state(5.0)
        assert state.time_s == first.time_s, "the paused server's state kept moving"
        deadline = time.monotonic() + 30.0  # until FlightGear has placed its aircraft at the state
        def lat_gap() -> float:
            return abs(fg.get_float("/position/latitude-deg") - state.lat_deg)

        while time.monotonic() < deadline and lat_gap() > 1e-5:
            time.sleep(0.1)
        deg = math.degrees
        assert fg.get_float("/position/latitude-deg") == pytest.approx(state.lat_deg, abs=1e-5)
        assert fg.get_float("/position/longitude-deg") == pytest.approx(state.lon_deg, abs=1e-5)
        assert fg.get_float("/position/altitude-ft") * FT == pytest.approx(state.alt_m, abs=0.05)
        assert fg.get_float("/orientation/roll-deg") == pytest.approx(deg(state.roll_rad), abs=0.01)
        assert fg.get_float("/orientation/pitch-deg") == pytest.approx(deg(state.pitch_rad), abs=0.01)
        heading = fg.get_float("/orientation/heading-deg")
        assert abs((heading - math.degrees(state.heading_rad) + 180.0) % 360.0 - 180.0) < 0.01
    finally:
        client.mgmt("resume")


def test_the_rest_of_the_swarm_is_multiplayer_traffic_in_the_cockpit(cockpit: Cockpit) -> None:
    fg = cockpit.fg
    assert fg.wait_for("/ai/models/multiplayer[0]/valid", "true", 30.0), "TGT never appeared"
    index = int(float(fg.get("/ai/models/callsigns/TGT")))
    base = f"/ai/models/multiplayer[{index}]"
    assert fg.get(f"{base}/callsign") == "TGT"
    assert abs(fg.get_float(f"{base}/position/latitude-deg") - (LAT + 0.002)) < 0.05
