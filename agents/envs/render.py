"""What the environments' ``render_mode`` does: a top-view picture, or a FlightGear viewer fed directly.

* ``"rgb_array"``: ``TopView`` draws a small north-up picture with plain numpy: each aircraft a
  disk with a line along its heading, formation slots as rings, a trail as dots. The scale fits
  everything drawn, and never goes below ``min_span_m`` across, so a tight formation stays legible.
* ``"human"``: ``MultiplayerViewer`` sends every aircraft as a FlightGear multiplayer position
  message (``protocol.multiplayer``) to a viewer's ``--multiplay=in`` port, one datagram per
  aircraft per ``render``; FlightGear then shows the formation as traffic. The viewer's command line
  is what ``testbed fg command --mp-in-port PORT`` prints; the first ``render`` says so once.
  The address is resolved once, when the socket opens, not per datagram.
"""

from __future__ import annotations

import math
import socket
import sys
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from agents.envs.geometry import GeodeticPoint, ned_offset_m, position_of
from agents.link.aircraft_state import AircraftState
from protocol import multiplayer

RENDER_MODES = ("human", "rgb_array")
"""The ``render_mode`` values every environment accepts (besides None)."""

RGB = tuple[int, int, int]

TARGET_RGB: RGB = (200, 40, 40)
TRACKER_RGB: RGB = (40, 80, 200)
SLOT_RGB: RGB = (150, 150, 150)
TRAIL_RGB: RGB = (190, 190, 190)
SETPOINT_RGB: RGB = (40, 160, 60)
BACKGROUND_RGB: RGB = (250, 250, 245)

MODEL_PATH = "Aircraft/c172p/Models/c172p.xml"
"""What FlightGear draws for every aircraft (the servers fly the c172p)."""


def check_render_mode(render_mode: str | None) -> str | None:
    """``render_mode`` if it is None or one of ``RENDER_MODES``; ValueError naming it otherwise."""
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise ValueError(f"render_mode {render_mode!r} is not None or one of {RENDER_MODES}")
    return render_mode


@dataclass(frozen=True, slots=True)
class Mark:
    """One thing drawn, in metres north and east of the picture's centre."""

    north_m: float
    east_m: float
    rgb: RGB
    heading_rad: float | None = None
    """A line from the centre this way (aircraft); None: no line."""
    kind: str = "disk"
    """``disk`` (aircraft), ``ring`` (slot) or ``dot`` (trail)."""


class TopView:
    """A north-up picture ``size_px`` square of marks around a centre point."""

    def __init__(self, size_px: int = 160, min_span_m: float = 300.0) -> None:
        if size_px < 32:
            raise ValueError(f"size_px {size_px} is too small for a picture (at least 32)")
        self.size_px = size_px
        self.min_span_m = min_span_m
        grid = np.arange(size_px, dtype=np.float64)
        self._yy, self._xx = np.meshgrid(grid, grid, indexing="ij")

    def draw(self, marks: Sequence[Mark]) -> np.ndarray:
        """The picture, ``(size_px, size_px, 3)`` uint8."""
        n = self.size_px
        img = np.empty((n, n, 3), np.uint8)
        img[:] = BACKGROUND_RGB
        reach = max([abs(m.north_m) for m in marks] + [abs(m.east_m) for m in marks] + [0.0])
        span_m = max(self.min_span_m, 2.4 * reach)  # a margin around the farthest mark
        px_per_m = n / span_m
        radius = max(2.0, n / 40.0)
        order = {"dot": 0, "ring": 1, "disk": 2}  # aircraft drawn over slots over trails
        for m in sorted(marks, key=lambda m: order.get(m.kind, 2)):
            cx, cy = n / 2.0 + m.east_m * px_per_m, n / 2.0 - m.north_m * px_per_m
            dist = np.hypot(self._xx - cx, self._yy - cy)
            if m.kind == "dot":
                img[dist <= max(1.0, radius / 3.0)] = m.rgb
            elif m.kind == "ring":
                img[np.abs(dist - radius * 1.3) <= 0.8] = m.rgb
            else:
                img[dist <= radius] = m.rgb
            if m.heading_rad is not None:
                self._line(img, cx, cy, m.heading_rad, 3.0 * radius, m.rgb)
        return img

    def _line(self, img: np.ndarray, cx: float, cy: float, heading_rad: float, length_px: float,
              rgb: RGB) -> None:
        steps = np.linspace(0.0, length_px, max(2, int(length_px * 2)))
        xs = np.rint(cx + steps * math.sin(heading_rad)).astype(int)
        ys = np.rint(cy - steps * math.cos(heading_rad)).astype(int)
        inside = (xs >= 0) & (xs < self.size_px) & (ys >= 0) & (ys < self.size_px)
        img[ys[inside], xs[inside]] = rgb


def offset_ne_m(centre: AircraftState, point: GeodeticPoint) -> tuple[float, float]:
    """(north, east) metres from ``centre`` to ``point``."""
    ned = ned_offset_m(position_of(centre), point.lat_deg, point.lon_deg, point.alt_m)
    return float(ned[0]), float(ned[1])


def aircraft_mark(centre: AircraftState, state: AircraftState, rgb: RGB) -> Mark:
    """``state`` as a disk with its heading, placed relative to ``centre``."""
    north, east = offset_ne_m(centre, position_of(state))
    return Mark(north, east, rgb, heading_rad=state.heading_rad)


class MultiplayerViewer:
    """Sends aircraft states to a FlightGear viewer as multiplayer traffic (``render_mode="human"``)."""

    def __init__(self, address: tuple[str, int], lag_s: float) -> None:
        self.address = address
        self.lag_s = lag_s
        self._sock: socket.socket | None = None
        self._dest: tuple[str, int] | None = None
        self._time_s = 0.0
        self._told = False

    def _open(self) -> tuple[socket.socket, tuple[str, int]]:
        if self._sock is None or self._dest is None:
            host, port = self.address
            try:
                family, _, _, _, sockaddr = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)[0]
            except socket.gaierror as exc:
                raise ValueError(f"cannot resolve the FlightGear viewer address {host}:{port}: "
                                 f"{exc.strerror}") from None
            self._sock = socket.socket(family, socket.SOCK_DGRAM)
            self._dest = (str(sockaddr[0]), int(sockaddr[1]))
        return self._sock, self._dest

    def send(self, states: Sequence[tuple[str, AircraftState]]) -> int:
        """One position message per (callsign, state); returns how many were sent.

        The message time advances by ``lag_s`` per call, across episodes, as the viewer's
        interpolation wants (a reset must not send it back in time).
        """
        if not self._told:
            self._told = True
            print(f"FlightGear viewer: run `testbed fg command --mp-in-port {self.address[1]}` and start "
                  "what it prints; the environment sends its aircraft there as multiplayer traffic.",
                  file=sys.stderr)
        sock, dest = self._open()
        self._time_s += self.lag_s
        for callsign, s in states:
            data = multiplayer.position_message(
                callsign, MODEL_PATH, self._time_s,
                lat_deg=s.lat_deg, lon_deg=s.lon_deg, alt_m=s.alt_m,
                roll_deg=math.degrees(s.roll_rad), pitch_deg=math.degrees(s.pitch_rad),
                heading_deg=math.degrees(s.heading_rad),
                u_mps=s.u_mps, v_mps=s.v_mps, w_mps=s.w_mps,
                p_radps=s.p_radps, q_radps=s.q_radps, r_radps=s.r_radps, lag_s=self.lag_s,
                properties={"engines/engine[0]/rpm": s.engine_rpm},
            )
            try:
                sock.sendto(data, dest)
            except OSError:
                pass  # nobody listening (ICMP refusal) must not stop training
        return len(states)

    def close(self) -> None:
        """Close the socket (idempotent); the next ``send`` opens a new one."""
        if self._sock is not None:
            self._sock.close()
        self._sock = None
        self._dest = None

    def __getstate__(self) -> dict[str, object]:
        return {"address": self.address, "lag_s": self.lag_s, "_sock": None, "_dest": None,
                "_time_s": self._time_s, "_told": self._told}

    def __setstate__(self, state: dict[str, object]) -> None:
        self.__dict__.update(state)
