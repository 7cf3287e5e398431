"""The recorder: receives every server's state stream, writes flight logs, measures slot distances.

One UDP socket per aircraft (each server is started with ``--state-to`` that socket's address, so
the route survives a server restart); one thread reads them all. Each datagram becomes an
``AircraftState``, a row of that aircraft's flight log and, for a tracker, a slot distance to the
target's latest state. ``snapshot()`` gives the status view and the health checks what they need.
"""

from __future__ import annotations

import math
import selectors
import socket
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

from agents.envs.geometry import Slot, slot_distance_m
from agents.link.aircraft_state import AircraftState
from testbed.run.runfolder import FlightLog, RunFolder
from testbed.run.scenario import AircraftSpec

RATE_WINDOW_S = 2.0
TARGET_STALE_S = 1.0  # no slot distance against a target state older than this


@dataclass(frozen=True)
class Seen:
    """The latest of one aircraft, as the recorder saw it."""

    state: AircraftState | None
    age_s: float
    """Seconds since its last state datagram (inf before the first)."""
    rate_hz: float
    packets: int
    bad_packets: int
    slot_distance_m: float | None


class _Track:
    """Per-aircraft bookkeeping (touched only under the recorder's lock)."""

    def __init__(self, spec: AircraftSpec, sock: socket.socket, log: FlightLog) -> None:
        self.spec = spec
        self.sock = sock
        self.log = log
        self.slot = Slot(spec.slot.aft_m, spec.slot.right_m, spec.slot.up_m) if spec.slot else None
        self.state: AircraftState | None = None
        self.received_at = -math.inf
        self.arrivals: deque[float] = deque()
        self.packets = 0
        self.bad = 0
        self.distance_m: float | None = None
        self.distances: list[float] = []
        self.first_position: tuple[float, float] | None = None
        self.preflight = 0
        """FlightGear servers: datagrams dropped before the sim clock ran."""


class Recorder:
    """Receives and logs the state of every aircraft; thread-safe snapshots."""

    def __init__(self, aircraft: tuple[AircraftSpec, ...], addresses: dict[str, tuple[str, int]],
                 folder: RunFolder, decode: Any, t0: float) -> None:
        """Bind one socket per aircraft (``OSError`` if a port is taken); ``decode(bytes) -> dict``."""
        self._decode = decode
        self._t0 = t0
        self._released_at = -math.inf
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._tracks: dict[str, _Track] = {}
        self._sel = selectors.DefaultSelector()
        self._target = next(a.callsign for a in aircraft if a.role == "target")
        self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
        try:
            for spec in aircraft:
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                self._tracks[spec.callsign] = _Track(spec, sock, FlightLog(folder.flight_log(spec.callsign)))
                sock.bind(addresses[spec.callsign])
                sock.setblocking(False)
                self._sel.register(sock, selectors.EVENT_READ, spec.callsign)
        except OSError:
            self.close()
            raise

    def ports(self) -> dict[str, int]:
        """The port each aircraft's state arrives on (the kernel's pick where the address had port 0)."""
        return {cs: int(t.sock.getsockname()[1]) for cs, t in self._tracks.items()}

    def release(self, now: float) -> None:
        """From ``now`` on the flight counts: slot distances before it are not kept (start-up, paused)."""
        with self._lock:
            self._released_at = now
            for track in self._tracks.values():
                track.distances.clear()

    def start(self) -> None:
        """Start receiving."""
        self._thread.start()

    def close(self) -> None:
        """Stop receiving, close sockets and flight logs."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(2.0)
        for track in self._tracks.values():
            track.sock.close()
            track.log.close()
        self._sel.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            for key, _ in self._sel.select(timeout=0.2):
                self._drain(str(key.data))

    def _drain(self, callsign: str) -> None:
        track = self._tracks[callsign]
        while True:
            try:
                data = track.sock.recv(4096)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            self.feed(callsign, data, time.monotonic())

    def feed(self, callsign: str, data: bytes, now: float) -> None:
        """Take one datagram for ``callsign`` (the receive thread calls this; tests may too)."""
        try:
            state = AircraftState.from_wire(self._decode(data))
        except Exception:  # noqa: BLE001 - junk from the network is counted, never fatal
            with self._lock:
                self._tracks[callsign].bad += 1
            return
        with self._lock:
            track = self._tracks[callsign]
            if track.spec.server == "flightgear" and state.time_s <= 0.0:
                track.preflight += 1  # FlightGear streams its frozen IC (sim clock 0) until its FDM runs
                return
            track.state, track.received_at = state, now
            track.packets += 1
            track.arrivals.append(now)
            while track.arrivals and track.arrivals[0] < now - RATE_WINDOW_S:
                track.arrivals.popleft()
            track.distance_m = self._slot_distance(track, now)
            if track.distance_m is not None and now >= self._released_at:
                track.distances.append(track.distance_m)
            if track.first_position is None:
                track.first_position = (state.lat_deg, state.lon_deg)
            track.log.write(_row(now - self._t0, state, track.distance_m))

    def _slot_distance(self, track: _Track, now: float) -> float | None:
        target = self._tracks[self._target]
        if track.slot is None or target.state is None or now - target.received_at > TARGET_STALE_S:
            return None
        assert track.state is not None
        return slot_distance_m(target.state, track.state, track.slot)

    def snapshot(self) -> dict[str, Seen]:
        """The latest of every aircraft."""
        now = time.monotonic()
        with self._lock:
            return {cs: Seen(t.state, now - t.received_at, _rate_hz(t.arrivals, now), t.packets, t.bad,
                             t.distance_m) for cs, t in self._tracks.items()}

    def latest(self, callsign: str, max_age_s: float = 1.0) -> AircraftState | None:
        """The latest state of ``callsign`` if it is fresher than ``max_age_s``."""
        with self._lock:
            track = self._tracks[callsign]
            return track.state if time.monotonic() - track.received_at <= max_age_s else None

    def distances(self, callsign: str) -> list[float]:
        """Every slot distance measured for a tracker, in order."""
        with self._lock:
            return list(self._tracks[callsign].distances)

    def rows(self, callsign: str) -> int:
        """Flight-log rows written for ``callsign``."""
        with self._lock:
            return self._tracks[callsign].log.rows

    def flush(self) -> None:
        """Push buffered flight-log rows to disk."""
        with self._lock:
            for track in self._tracks.values():
                track.log.flush()


def _rate_hz(arrivals: deque[float], now: float) -> float:
    """Packets per second over the recent window (0 once the stream has stopped)."""
    if len(arrivals) < 2 or now - arrivals[-1] > RATE_WINDOW_S:
        return 0.0
    span = arrivals[-1] - arrivals[0]
    return (len(arrivals) - 1) / span if span > 0 else 0.0


def _row(t_s: float, s: AircraftState, distance_m: float | None) -> list[float | None]:
    return [round(t_s, 3), s.time_s, s.lat_deg, s.lon_deg, s.alt_m, math.degrees(s.roll_rad),
            math.degrees(s.pitch_rad), math.degrees(s.heading_rad) % 360.0, s.airspeed_mps, s.groundspeed_mps,
            distance_m]
