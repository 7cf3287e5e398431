"""A FlightGear viewer fed by us: FGNetFDM moves its aircraft, our MP messages become AI aircraft.

One FlightGear start with the multiplayer options of ``testbed.fg.command.viewer_command`` and a
``--native-fdm`` input. A sender thread streams FGNetFDM (20 Hz) placing the viewer, and MP
position messages (10 Hz) for a target and two trackers just ahead of it, for as long as the tests
run (FlightGear drops an MP aircraft after 10 s of silence). The tests read FlightGear's properties
back through its telnet server; a screenshot of the swarm is saved as an artefact.
"""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from protocol import multiplayer, net_fdm
from testbed.fg.command import viewer_command
from testbed.fg.headless import FlightGear, FlightGearConfig
from testbed.fg.ports import free_port
from tests.conformance.capture import record_start

pytestmark = pytest.mark.flightgear
FT = 0.3048
VIEW_LAT, VIEW_LON, VIEW_ALT_M = 37.6, -122.4, 600.0
VIEW_PHI, VIEW_THETA, VIEW_PSI = 0.05, -0.03, math.radians(10.0)
C172 = "Aircraft/c172p/Models/c172p.xml"


@dataclass(frozen=True)
class Sent:
    """One MP aircraft we send: callsign, geodetic position, Euler attitude (deg)."""

    callsign: str
    lat_deg: float
    lon_deg: float
    alt_m: float
    roll_deg: float
    pitch_deg: float
    heading_deg: float


def _ahead(north_m: float, east_m: float, up_m: float) -> tuple[float, float, float]:
    lat = VIEW_LAT + north_m / 111_000.0
    lon = VIEW_LON + east_m / (111_000.0 * math.cos(math.radians(VIEW_LAT)))
    return lat, lon, VIEW_ALT_M + up_m


def _swarm() -> list[Sent]:
    rows = (
        ("CONFTGT", 90.0, 16.0, 2.0, 0.0, 0.0, 15.0),
        ("CONF1", 70.0, -4.0, -6.0, -10.0, 3.0, 20.0),
        ("CONF2", 75.0, 35.0, -8.0, 12.0, -2.0, 350.0),
    )
    out = []
    for callsign, north, east, up, roll, pitch, hdg in rows:
        lat, lon, alt = _ahead(north, east, up)
        out.append(Sent(callsign, lat, lon, alt, roll, pitch, hdg))
    return out


class _Sender(threading.Thread):
    """Streams FGNetFDM to the viewer's native input and MP messages to its MP input until stopped."""

    def __init__(self, fdm_port: int, mp_port: int, swarm: list[Sent]) -> None:
        super().__init__(daemon=True)
        self.stop_event = threading.Event()
        self.fdm_addr, self.mp_addr = ("127.0.0.1", fdm_port), ("127.0.0.1", mp_port)
        self.fdm = net_fdm.encode(
            net_fdm.NetFDM(
                lon_rad=math.radians(VIEW_LON),
                lat_rad=math.radians(VIEW_LAT),
                alt_m=VIEW_ALT_M,
                agl_m=VIEW_ALT_M,
                phi_rad=VIEW_PHI,
                theta_rad=VIEW_THETA,
                psi_rad=VIEW_PSI,
                vcas_kt=80.0,
            )
        )
        self.swarm = swarm
        self.errors: list[BaseException] = []

    def _mp(self, s: Sent, t: float) -> bytes:
        return multiplayer.position_message(
            s.callsign, C172, t, s.lat_deg, s.lon_deg, s.alt_m, s.roll_deg, s.pitch_deg, s.heading_deg
        )

    def run(self) -> None:
        t = 1000.0
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            try:
                while not self.stop_event.wait(0.05):
                    t += 0.05
                    sock.sendto(self.fdm, self.fdm_addr)
                    if round(t * 20) % 2 == 0:
                        for s in self.swarm:
                            sock.sendto(self._mp(s, t), self.mp_addr)
            except BaseException as exc:  # noqa: BLE001 - surfaced by the tests
                self.errors.append(exc)


@dataclass
class Viewer:
    fg: FlightGear
    swarm: list[Sent]
    sender: _Sender
    mp_in_port: int

    def ai_index(self, callsign: str) -> int:
        text = self.fg.get(f"/ai/models/callsigns/{callsign}")
        assert text != "", f"{callsign} is not in /ai/models/callsigns"
        return int(float(text))


@pytest.fixture(scope="module")
def viewer(tmp_path_factory: pytest.TempPathFactory, fg_home: Path) -> Iterator[Viewer]:
    work = tmp_path_factory.mktemp("fg-viewer")
    taken: set[int] = set()
    mp_in, mp_out, fdm_in = (free_port(taken=taken) for _ in range(3))
    argv = viewer_command(mp_in, mp_out, callsign="viewer")
    mp_options = tuple(a for a in argv if a.startswith(("--multiplay", "--callsign")))
    options = (
        *mp_options,
        f"--native-fdm=socket,in,30,127.0.0.1,{fdm_in},udp",
        f"--lat={VIEW_LAT}",
        f"--lon={VIEW_LON}",
        f"--altitude={VIEW_ALT_M / FT}",
    )
    config = FlightGearConfig(
        fg_home=fg_home, airport=None, options=options, geometry=(640, 480), log_path=work / "fgfs-viewer.log"
    )
    swarm = _swarm()
    with FlightGear(config) as fg:
        record_start("viewer: native-fdm in + MP in (ufo)", fg.startup_s)
        sender = _Sender(fdm_in, mp_in, swarm)
        sender.start()
        try:
            fg.wait_for(f"/ai/models/multiplayer[{len(swarm) - 1}]/valid", "true", 20.0)  # tests assert
            yield Viewer(fg, swarm, sender, mp_in)
        finally:
            sender.stop_event.set()
            sender.join(5.0)
    assert not sender.errors, sender.errors


# FlightGear's native-fdm input stores the position through a geodetic/geocentric round trip:
# 37.6 came back as 37.59999794 (23 cm), so positions are compared to 1e-5 deg (1.1 m).
NATIVE_IN_DEG = 1e-5


def test_native_fdm_in_moves_flightgears_aircraft(viewer: Viewer) -> None:
    fg = viewer.fg
    assert fg.get_float("/position/latitude-deg") == pytest.approx(VIEW_LAT, abs=NATIVE_IN_DEG)
    assert fg.get_float("/position/longitude-deg") == pytest.approx(VIEW_LON, abs=NATIVE_IN_DEG)
    assert fg.get_float("/position/altitude-ft") * FT == pytest.approx(VIEW_ALT_M, abs=0.01)
    assert fg.get_float("/orientation/roll-deg") == pytest.approx(math.degrees(VIEW_PHI), abs=1e-4)
    assert fg.get_float("/orientation/pitch-deg") == pytest.approx(math.degrees(VIEW_THETA), abs=1e-4)
    assert fg.get_float("/orientation/heading-deg") == pytest.approx(math.degrees(VIEW_PSI), abs=1e-4)
    assert fg.get_float("/velocities/airspeed-kt") == pytest.approx(80.0, abs=1e-4)


def test_our_mp_aircraft_appear_with_callsign_position_and_orientation(viewer: Viewer) -> None:
    fg = viewer.fg
    assert viewer.fg.wait_for("/ai/models/multiplayer[2]/valid", "true", 20.0), (
        "three MP aircraft never appeared"
    )
    indices = set()
    for s in viewer.swarm:
        i = viewer.ai_index(s.callsign)
        indices.add(i)
        base = f"/ai/models/multiplayer[{i}]"
        assert fg.get(f"{base}/callsign") == s.callsign
        assert fg.get_bool(f"{base}/valid")
        assert fg.get(f"{base}/sim/model/path") == C172
        assert fg.get_float(f"{base}/position/latitude-deg") == pytest.approx(s.lat_deg, abs=1e-6)
        assert fg.get_float(f"{base}/position/longitude-deg") == pytest.approx(s.lon_deg, abs=1e-6)
        assert fg.get_float(f"{base}/position/altitude-ft") * FT == pytest.approx(s.alt_m, abs=0.05)
        assert fg.get_float(f"{base}/orientation/roll-deg") == pytest.approx(s.roll_deg, abs=0.05)
        assert fg.get_float(f"{base}/orientation/pitch-deg") == pytest.approx(s.pitch_deg, abs=0.05)
        heading = fg.get_float(f"{base}/orientation/true-heading-deg")
        assert abs((heading - s.heading_deg + 180.0) % 360.0 - 180.0) < 0.05
    assert len(indices) == len(viewer.swarm)


def test_headless_screenshot_of_the_swarm(viewer: Viewer, fg_artefacts: Path) -> None:
    assert viewer.fg.wait_for("/ai/models/multiplayer[2]/valid", "true", 20.0)
    png = viewer.fg.screenshot(fg_artefacts / "viewer")
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(data) > 10_000, "screenshot is suspiciously small (blank window?)"


DEFAULT_SWARM = {
    "TGT": (37.6189, -122.3750),
    "TRK1": (37.619458, -122.372455),
    "TRK2": (37.617686, -122.372849),
}


def test_testbed_up_viewer_shows_the_whole_default_swarm_at_once(viewer: Viewer, tmp_path: Path) -> None:
    """``testbed up --viewer``: the default scenario's three aircraft are in FlightGear together."""
    cmd = [
        sys.executable,
        "-m",
        "testbed.cli",
        "up",
        "--viewer",
        f"127.0.0.1:{viewer.mp_in_port}",
        "--duration",
        "25",
        "--quiet",
        "--run-dir",
        str(tmp_path / "run"),
    ]
    log = (tmp_path / "up.log").open("wb")
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    seen: dict[str, tuple[float, float]] = {}
    try:
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and proc.poll() is None:
            seen = _visible(viewer.fg, list(DEFAULT_SWARM))
            if len(seen) == len(DEFAULT_SWARM):
                break
            time.sleep(0.5)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(30)
        log.close()
    assert set(seen) == set(DEFAULT_SWARM), (tmp_path / "up.log").read_text()[-2000:]
    for callsign, (lat, lon) in seen.items():
        want_lat, want_lon = DEFAULT_SWARM[callsign]
        assert abs(lat - want_lat) < 0.05 and abs(lon - want_lon) < 0.05, callsign


def _visible(fg: FlightGear, callsigns: list[str]) -> dict[str, tuple[float, float]]:
    """Callsigns FlightGear currently shows as valid MP aircraft, with their lat/lon."""
    out = {}
    for callsign in callsigns:
        index = fg.get(f"/ai/models/callsigns/{callsign}")
        if index == "":
            continue
        base = f"/ai/models/multiplayer[{int(float(index))}]"
        if fg.get(f"{base}/callsign") == callsign and fg.get_bool(f"{base}/valid"):
            out[callsign] = (
                fg.get_float(f"{base}/position/latitude-deg"),
                fg.get_float(f"{base}/position/longitude-deg"),
            )
    return out
