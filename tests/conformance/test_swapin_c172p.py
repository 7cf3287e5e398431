"""The testbed's own protocol files work in FlightGear unchanged (``--fdm=jsb``, c172p in the air).

``testbed.fg.install`` copies protocol/xml/*.xml into a data directory given to fgfs as
``--data=DIR``; FlightGear then reads our testbed-ctrls datagrams (30 Hz, from a sender thread)
and sends testbed-state datagrams, which our codec decodes to a sensible flight. Controls must
move FlightGear's control surfaces; the lockstep numbers are echoed as ordinary properties.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

import protocol
from agents.link.aircraft_state import AircraftState, Controls
from protocol import generic
from testbed.fg.headless import FlightGear, FlightGearConfig
from testbed.fg.install import install_protocols
from testbed.fg.ports import free_port
from tests.conformance.capture import UdpSink, record_start

pytestmark = pytest.mark.flightgear
LAT, LON, ALT_FT = 37.7, -122.6, 3000.0
CTRLS = generic.load(protocol.xml_path("testbed-ctrls")).input
STATE = generic.load(protocol.xml_path("testbed-state")).output


class _Pilot(threading.Thread):
    """Sends the current controls to FlightGear's testbed-ctrls input at 30 Hz."""

    def __init__(self, port: int) -> None:
        super().__init__(daemon=True)
        self.port = port
        self.controls = Controls()
        self.seq, self.episode = 1, 1
        self.stop_event = threading.Event()

    def run(self) -> None:
        assert CTRLS is not None
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            while not self.stop_event.wait(1 / 30):
                sock.sendto(
                    CTRLS.encode(self.controls.to_wire(self.seq, self.episode)), ("127.0.0.1", self.port)
                )


@dataclass
class Flight:
    fg: FlightGear
    pilot: _Pilot
    state: UdpSink
    installed: list[str]

    def latest(self, settle_s: float = 0.0) -> dict[str, object]:
        """The newest state datagram (after ``settle_s``), decoded with our codec."""
        assert STATE is not None
        time.sleep(settle_s)
        self.state.datagrams.clear()
        self.state.drain()  # everything queued since the last call: the last one is the newest
        deadline = time.monotonic() + 15.0  # a loaded machine can stall FlightGear for seconds
        while not self.state.datagrams and time.monotonic() < deadline:
            time.sleep(0.01)
            self.state.drain()
        assert self.state.datagrams, "FlightGear sent no testbed-state datagram"
        return STATE.decode(self.state.datagrams[-1])

    def fly_until(
        self, controls: Controls, done: Callable[[dict[str, object]], bool], timeout_s: float = 30.0
    ) -> dict[str, object]:
        """Fly ``controls`` until a state satisfies ``done`` (or ``timeout_s``); that last state.

        Condition-based rather than a fixed wait: on a loaded machine FlightGear's frames stall.
        """
        self.pilot.controls = controls
        deadline = time.monotonic() + timeout_s
        state = self.latest(0.2)
        while not done(state) and time.monotonic() < deadline:
            state = self.latest(0.2)
        return state


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory, fg_home: Path) -> Iterator[Flight]:
    work = tmp_path_factory.mktemp("fg-c172p")
    (work / "data").mkdir()
    copied = install_protocols(work / "data")
    again = install_protocols(work / "data")
    assert {c.status for c in again} == {"unchanged"}
    taken: set[int] = set()
    ctrl_port = free_port(taken=taken)
    state = UdpSink.bind(free_port(taken=taken))
    options = (
        f"--lat={LAT}",
        f"--lon={LON}",
        f"--altitude={ALT_FT}",
        "--vc=95",
        "--heading=280",
        "--prop:bool:/sim/presets/running=true",  # FlightGear's JSBSim starts the engines running
        f"--generic=socket,in,30,127.0.0.1,{ctrl_port},udp,testbed-ctrls",
        f"--generic=socket,out,30,127.0.0.1,{state.port},udp,testbed-state",
    )
    config = FlightGearConfig(
        fg_home=fg_home,
        fdm="jsb",
        aircraft="c172p",
        airport=None,
        options=options,
        data_dirs=(work / "data",),
        log_path=work / "fgfs-c172p.log",
    )
    pilot = _Pilot(ctrl_port)
    try:
        with FlightGear(config) as fg:
            record_start("c172p --fdm=jsb with testbed protocols", fg.startup_s)
            pilot.start()
            yield Flight(fg, pilot, state, [f"{c.status} {c.target.name}" for c in copied])
            pilot.stop_event.set()
            pilot.join(5.0)
    finally:
        pilot.stop_event.set()
        state.close()


def test_install_copied_every_testbed_protocol(flight: Flight) -> None:
    assert sorted(flight.installed) == sorted(
        f"copied {p.name}"
        for p in [
            protocol.xml_path(n)
            for n in ("testbed-ctrls", "testbed-ctrls-ascii", "testbed-state", "testbed-state-ascii")
        ]
    )


def test_state_decodes_to_a_sensible_flight(flight: Flight) -> None:
    first = flight.latest(1.0)
    t_first = float(first["/sim/time/elapsed-sec"])  # type: ignore[arg-type]
    second = flight.fly_until(Controls(), lambda d: float(d["/sim/time/elapsed-sec"]) > t_first + 0.5)  # type: ignore[arg-type]
    s = AircraftState.from_wire(second)
    assert abs(float(second["/position/latitude-deg"]) - LAT) < 0.05  # type: ignore[arg-type]
    assert abs(float(second["/position/longitude-deg"]) - LON) < 0.05  # type: ignore[arg-type]
    assert 1500.0 < float(second["/position/altitude-ft"]) < 4500.0  # type: ignore[arg-type]
    assert s.alt_m == pytest.approx(float(second["/position/altitude-ft"]) * 0.3048)  # type: ignore[arg-type]
    assert 50.0 < float(second["/velocities/airspeed-kt"]) < 160.0  # type: ignore[arg-type]
    assert float(second["/sim/time/elapsed-sec"]) > float(first["/sim/time/elapsed-sec"])  # type: ignore[arg-type]
    assert abs(float(second["/orientation/roll-deg"])) < 60.0  # type: ignore[arg-type]


def test_lockstep_numbers_are_echoed(flight: Flight) -> None:
    flight.pilot.seq, flight.pilot.episode = 123456789, 42
    state = flight.fly_until(flight.pilot.controls, lambda d: d["/testbed/lockstep/seq"] == 123456789.0)
    assert state["/testbed/lockstep/seq"] == 123456789.0
    assert state["/testbed/lockstep/episode"] == 42.0


def _surface(d: dict[str, object], key: str) -> float:
    return float(d[f"/surface-positions/{key}-pos-norm"])  # type: ignore[arg-type]


# FlightGear's c172p reports both ailerons with the command's sign (not mirrored).
SURFACES = ("left-aileron", "right-aileron", "elevator")


def test_controls_move_the_surfaces(flight: Flight) -> None:
    def deflected(sign: float) -> Callable[[dict[str, object]], bool]:
        return lambda d: all(sign * _surface(d, key) > 0.2 for key in SURFACES)

    right = flight.fly_until(Controls(aileron=0.6, elevator=0.4, throttle=0.9), deflected(1.0))
    left = flight.fly_until(Controls(aileron=-0.6, elevator=-0.4, throttle=0.9), deflected(-1.0))
    assert flight.fg.get_float("/controls/flight/aileron") == pytest.approx(-0.6, abs=1e-6)
    for key in SURFACES:
        assert _surface(right, key) > 0.2 and _surface(left, key) < -0.2, f"{key} did not follow the stick"
    flight.fly_until(Controls(), lambda d: abs(_surface(d, "elevator")) < 0.1)


def test_flightgear_clips_controls_to_the_files_limits(flight: Flight) -> None:
    assert CTRLS is not None
    wire = Controls().to_wire(5, 1)
    wire["/controls/flight/rudder"] = 1.7
    flight.pilot.stop_event.set()
    flight.pilot.join(5.0)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        for _ in range(5):
            sock.sendto(CTRLS.encode(wire), ("127.0.0.1", flight.pilot.port))
            time.sleep(0.1)
    assert flight.fg.wait_for("/controls/flight/rudder", "1", 20.0), flight.fg.get("/controls/flight/rudder")
    assert CTRLS.decode(CTRLS.encode(wire))["/controls/flight/rudder"] == 1.0
