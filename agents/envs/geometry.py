"""Frames and formation slots (pure, numpy).

Conventions, everywhere in ``agents``:

* NED: north, east, down in metres, relative to a reference point (``pymap3d.geodetic2ned``, WGS-84).
* Body: forward (x), right wing (y), down (z), rotated from NED by heading, pitch and roll (3-2-1).
* Heading frame: forward along the heading, right, down -- the body frame without pitch and roll.
  Formation slots live in the *target's* heading frame, so a slot stays behind and beside the
  target whatever it does with its wings.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pymap3d

from agents.link.aircraft_state import AircraftState

GRAVITY_MPS2 = 9.80665


@dataclass(frozen=True, slots=True)
class Slot:
    """A formation slot relative to the target, in the target's heading frame (metres).

    ``aft_m`` positive is behind the target, ``right_m`` positive to its right, ``up_m`` above it.
    """

    aft_m: float
    right_m: float
    up_m: float = 0.0

    def heading_frame_m(self) -> np.ndarray:
        """The slot as a forward-right-down vector in the target's heading frame."""
        return np.array([-self.aft_m, self.right_m, -self.up_m])


@dataclass(frozen=True, slots=True)
class GeodeticPoint:
    """A point on the WGS-84 ellipsoid: geodetic latitude/longitude and altitude above it."""

    lat_deg: float
    lon_deg: float
    alt_m: float


def default_slots(n: int, spacing_m: float = 60.0, aft_m: float = 60.0) -> tuple[Slot, ...]:
    """``n`` slots in two columns behind the target: right and left in turn, each pair ``aft_m`` further aft.

    The columns stay ``spacing_m`` either side of the target's track however many trackers there
    are: in a turn a slot ``y`` metres to the side must fly ``1 + y / R`` times the target's speed
    (R the turn radius, ~430 m in a 6 deg/s evasive turn at 45 m/s), and a c172p's 42-68 m/s
    leaves room for ~70 m on the inside of such a turn, not for a wide "V".
    """
    if n < 0:
        raise ValueError(f"number of slots must be >= 0, got {n}")
    slots = []
    for i in range(n):
        row = i // 2 + 1
        side = 1.0 if i % 2 == 0 else -1.0
        slots.append(Slot(aft_m=aft_m * row, right_m=side * spacing_m, up_m=0.0))
    return tuple(slots)


def wrap_pi(angle_rad: float) -> float:
    """Angle wrapped into [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def ned_offset_m(reference: GeodeticPoint, lat_deg: float, lon_deg: float, alt_m: float) -> np.ndarray:
    """NED vector (m) from ``reference`` to the point (lat_deg, lon_deg, alt_m)."""
    ref = reference
    return np.array(_geodetic_to_ned(lat_deg, lon_deg, alt_m, ref.lat_deg, ref.lon_deg, ref.alt_m))


WGS84_A_M = 6378137.0
"""WGS-84 semi-major axis."""
WGS84_B_M = WGS84_A_M * (1.0 - 1.0 / 298.257223563)
"""WGS-84 semi-minor axis (from the flattening 1 / 298.257223563)."""


def _ecef(lat_rad: float, lon_rad: float, alt_m: float) -> tuple[float, float, float]:
    """Earth-centred, Earth-fixed position (m) of a geodetic point on WGS-84."""
    a, b = WGS84_A_M, WGS84_B_M
    sin_lat, cos_lat = math.sin(lat_rad), math.cos(lat_rad)
    prime_vertical = a * a / math.hypot(a * cos_lat, b * sin_lat)  # radius of curvature, east-west
    horizontal = (prime_vertical + alt_m) * cos_lat
    return (horizontal * math.cos(lon_rad), horizontal * math.sin(lon_rad),
            (prime_vertical * (b / a) ** 2 + alt_m) * sin_lat)


@functools.lru_cache(maxsize=512)
def _geodetic_to_ned(lat_deg: float, lon_deg: float, alt_m: float, lat0_deg: float, lon0_deg: float,
                     alt0_m: float) -> tuple[float, float, float]:
    """NED (m) of a point from a reference point, both geodetic on WGS-84: the ECEF difference
    rotated into the reference's local north-east-down axes (``pymap3d.geodetic2ned``'s result,
    computed on floats: the same pair is asked for several times a swarm step, hence the cache)."""
    lat0, lon0 = math.radians(lat0_deg), math.radians(lon0_deg)
    x, y, z = _ecef(math.radians(lat_deg), math.radians(lon_deg), alt_m)
    x0, y0, z0 = _ecef(lat0, lon0, alt0_m)
    dx, dy, dz = x - x0, y - y0, z - z0
    sin_lat, cos_lat, sin_lon, cos_lon = math.sin(lat0), math.cos(lat0), math.sin(lon0), math.cos(lon0)
    t = cos_lon * dx + sin_lon * dy
    east = -sin_lon * dx + cos_lon * dy
    up = cos_lat * t + sin_lat * dz
    north = -sin_lat * t + cos_lat * dz
    return north, east, -up


def position_of(state: AircraftState) -> GeodeticPoint:
    """Where the aircraft is."""
    return GeodeticPoint(state.lat_deg, state.lon_deg, state.alt_m)


def relative_ned_m(reference: AircraftState, other: AircraftState) -> np.ndarray:
    """NED vector (m) from ``reference`` to ``other``."""
    return ned_offset_m(position_of(reference), other.lat_deg, other.lon_deg, other.alt_m)


def velocity_ned_mps(state: AircraftState) -> np.ndarray:
    """Inertial velocity in NED (m/s)."""
    return np.array([state.v_north_mps, state.v_east_mps, state.v_down_mps])


def heading_matrix(heading_rad: float) -> np.ndarray:
    """Rotation taking NED vectors into the heading frame (forward, right, down)."""
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


def body_matrix(roll_rad: float, pitch_rad: float, heading_rad: float) -> np.ndarray:
    """Rotation taking NED vectors into the body frame (3-2-1 Euler: heading, pitch, roll)."""
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    pitch = np.array([[cp, 0.0, -sp], [0.0, 1.0, 0.0], [sp, 0.0, cp]])
    roll = np.array([[1.0, 0.0, 0.0], [0.0, cr, sr], [0.0, -sr, cr]])
    return np.asarray(roll @ pitch @ heading_matrix(heading_rad), dtype=float)


def ned_to_heading_frame(vec_ned: np.ndarray, heading_rad: float) -> np.ndarray:
    """A NED vector expressed in the heading frame (forward, right, down): ``heading_matrix @ v``."""
    n, e, d = float(vec_ned[0]), float(vec_ned[1]), float(vec_ned[2])
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    return np.array([c * n + s * e, -s * n + c * e, d])


def heading_frame_to_ned(vec_frd: np.ndarray, heading_rad: float) -> np.ndarray:
    """A heading-frame vector (forward, right, down) expressed in NED: ``heading_matrix.T @ v``."""
    f, r, d = float(vec_frd[0]), float(vec_frd[1]), float(vec_frd[2])
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    return np.array([c * f - s * r, s * f + c * r, d])


def ned_to_body(vec_ned: np.ndarray, state: AircraftState) -> np.ndarray:
    """A NED vector expressed in ``state``'s body frame (forward, right wing, down)."""
    rotation = body_matrix(state.roll_rad, state.pitch_rad, state.heading_rad)
    return np.asarray(rotation @ np.asarray(vec_ned, dtype=float), dtype=float)


def slot_offset_ned_m(target: AircraftState, slot: Slot) -> np.ndarray:
    """NED vector (m) from the target to its slot."""
    return heading_frame_to_ned(slot.heading_frame_m(), target.heading_rad)


def slot_position(target: AircraftState, slot: Slot) -> GeodeticPoint:
    """Geodetic position of ``slot`` (lat_deg, lon_deg, alt_m)."""
    n, e, d = slot_offset_ned_m(target, slot)
    lat, lon, alt = pymap3d.ned2geodetic(n, e, d, target.lat_deg, target.lon_deg, target.alt_m)
    return GeodeticPoint(float(lat), float(lon), float(alt))


def slot_relative_ned_m(target: AircraftState, tracker: AircraftState, slot: Slot) -> np.ndarray:
    """NED vector (m) from the tracker to the target's slot (axes of the target's local NED frame)."""
    return np.asarray(slot_offset_ned_m(target, slot) - relative_ned_m(target, tracker), dtype=float)


def slot_distance_m(target: AircraftState, tracker: AircraftState, slot: Slot) -> float:
    """Straight-line distance (m) from the tracker to the target's slot."""
    return float(np.linalg.norm(slot_relative_ned_m(target, tracker, slot)))


def turn_rate_radps(state: AircraftState) -> float:
    """Rate of change of the heading (rad/s, positive turning right) of a coordinated turn at this bank."""
    speed = max(state.groundspeed_mps, 1.0)
    return GRAVITY_MPS2 * math.tan(max(-1.2, min(1.2, state.roll_rad))) / speed


def turn_bank_rad(turn_rate_radps: float, groundspeed_mps: float) -> float:
    """Bank (rad, positive right) of a coordinated turn at ``turn_rate_radps``: the inverse of
    ``turn_rate_radps`` (ground speed floored at 1 m/s)."""
    return math.atan(turn_rate_radps * max(groundspeed_mps, 1.0) / GRAVITY_MPS2)


def slot_velocity_ned_mps(target: AircraftState, slot: Slot) -> np.ndarray:
    """Velocity of the slot: the target's plus the rotation of the slot offset as the target turns."""
    offset = slot_offset_ned_m(target, slot)
    omega = turn_rate_radps(target)
    # Heading increasing clockwise rotates a horizontal (n, e) vector at rate omega * (-e, n).
    spin: np.ndarray = omega * np.array([-offset[1], offset[0], 0.0])
    moving: np.ndarray = velocity_ned_mps(target) + spin
    return moving


@dataclass(frozen=True, slots=True)
class SlotGeometry:
    """What a tracker's observation and its reward both need of one step, computed once (NED axes
    of the target's local frame)."""

    to_slot_ned_m: np.ndarray
    """From the tracker to its slot (``slot_relative_ned_m``)."""
    slot_relative_velocity_ned_mps: np.ndarray
    """The slot's velocity minus the tracker's."""
    to_others_ned_m: tuple[np.ndarray | None, ...]
    """From the tracker to each other tracker (``relative_ned_m``); None for one that is not flying."""


def slot_geometry(target: AircraftState, own: AircraftState, slot: Slot,
                  others: Sequence[AircraftState | None] = ()) -> SlotGeometry:
    """Tracker ``own``'s ``SlotGeometry`` holding ``slot`` behind ``target``, ``others`` beside it."""
    return SlotGeometry(
        slot_relative_ned_m(target, own, slot),
        slot_velocity_ned_mps(target, slot) - velocity_ned_mps(own),
        tuple(None if other is None else relative_ned_m(own, other) for other in others),
    )
