"""Geodesy and attitude for FlightGear multiplayer: WGS-84 ECEF positions and angle-axis orientation.

FlightGear sends the body attitude relative to ECEF as an angle-axis vector (axis x angle, rad):
``q = qz(lon) qy(-pi/2 - lat) . qz(heading) qy(pitch) qx(roll)`` (Hamilton quaternions, w first),
computed in float32 (``SGQuatf``); this module does the same arithmetic in numpy float32, so the
vector agrees with FlightGear's to float32 rounding. Decoding works in float64. Positions use
``pymap3d`` (WGS-84) rather than hand formulas.
"""

from __future__ import annotations

import math

import numpy as np
import pymap3d

__all__ = ["ecef_to_geodetic", "euler_from_orientation", "geodetic_to_ecef", "orientation_from_euler"]

Vec3 = tuple[float, float, float]
_ZERO: Vec3 = (0.0, 0.0, 0.0)


def geodetic_to_ecef(lat_deg: float, lon_deg: float, alt_m: float) -> Vec3:
    """WGS-84 geodetic -> ECEF metres (pymap3d)."""
    x, y, z = pymap3d.geodetic2ecef(lat_deg, lon_deg, alt_m, deg=True)
    return (float(x), float(y), float(z))


def ecef_to_geodetic(xyz: Vec3) -> tuple[float, float, float]:
    """ECEF metres -> (lat_deg, lon_deg, alt_m) on WGS-84 (pymap3d)."""
    lat, lon, alt = pymap3d.ecef2geodetic(*xyz, deg=True)
    return (float(lat), float(lon), float(alt))


def _q_lonlat(lon: np.floating, lat: np.floating) -> np.ndarray:
    """qz(lon) qy(-pi/2 - lat): ECEF -> local horizontal (north-east-down) frame."""
    f = np.float32
    zd2, yd2 = lon * f(0.5), f(-0.25) * f(math.pi) - lat * f(0.5)
    cz, sz, cy, sy = np.cos(zd2), np.sin(zd2), np.cos(yd2), np.sin(yd2)
    return np.array([cz * cy, -sz * sy, cz * sy, sz * cy], dtype=np.float32)


def _q_ypr(yaw: np.floating, pitch: np.floating, roll: np.floating) -> np.ndarray:
    """qz(yaw) qy(pitch) qx(roll) in closed form."""
    half = np.float32(0.5)
    cz, sz = np.cos(yaw * half), np.sin(yaw * half)
    cy, sy = np.cos(pitch * half), np.sin(pitch * half)
    cx, sx = np.cos(roll * half), np.sin(roll * half)
    return np.array(
        [
            cz * cy * cx + sz * sy * sx,
            cz * cy * sx - sz * sy * cx,
            cz * sy * cx + sz * cy * sx,
            sz * cy * cx - cz * sy * sx,
        ],
        dtype=np.float32,
    )


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product (w, x, y, z), in the dtype of the inputs."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        dtype=a.dtype,
    )


def orientation_from_euler(
    lat_deg: float, lon_deg: float, roll_deg: float, pitch_deg: float, heading_deg: float
) -> Vec3:
    """The angle-axis vector FlightGear sends for this attitude at this place (float32 arithmetic)."""
    f = np.float32
    q = _qmul(
        _q_lonlat(f(math.radians(lon_deg)), f(math.radians(lat_deg))),
        _q_ypr(f(math.radians(heading_deg)), f(math.radians(pitch_deg)), f(math.radians(roll_deg))),
    )
    tiny = np.finfo(np.float32).tiny  # FLT_MIN, FlightGear's threshold
    norm = np.sqrt(np.dot(q, q))
    if norm <= tiny:
        return _ZERO
    half_angle = np.arccos(np.clip(q[0] / norm, f(-1), f(1)))
    sin_half = np.sin(half_angle)
    if abs(sin_half) <= tiny:  # no usable axis: FlightGear falls back to x
        return (float(f(2) * half_angle), 0.0, 0.0)
    vec = q[1:] * (f(2) * half_angle / (norm * sin_half))
    return (float(vec[0]), float(vec[1]), float(vec[2]))


def _quat_from_angle_axis(v: Vec3) -> tuple[float, float, float, float]:
    angle = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if angle <= np.finfo(np.float32).tiny:  # FLT_MIN: identity, as FlightGear decodes it
        return (1.0, 0.0, 0.0, 0.0)
    s = math.sin(0.5 * angle) / angle
    return (math.cos(0.5 * angle), s * v[0], s * v[1], s * v[2])


def euler_from_orientation(
    lat_deg: float, lon_deg: float, orientation_rad: Vec3
) -> tuple[float, float, float]:
    """(roll_deg, pitch_deg, heading_deg) from an angle-axis orientation at this place (float64)."""
    lon, lat = math.radians(lon_deg), math.radians(lat_deg)
    zd2, yd2 = 0.5 * lon, -0.25 * math.pi - 0.5 * lat
    cz, sz, cy, sy = math.cos(zd2), math.sin(zd2), math.cos(yd2), math.sin(yd2)
    local_conj = np.array([cz * cy, sz * sy, -cz * sy, -sz * cy])  # conjugate of qz(lon) qy(-pi/2-lat)
    w, x, y, z = _qmul(local_conj, np.array(_quat_from_angle_axis(orientation_rad)))
    roll = math.atan2(2 * (y * z + w * x), w * w - x * x - y * y + z * z)
    pitch = -math.asin(max(-1.0, min(1.0, 2 * (x * z - w * y))))
    heading = math.degrees(math.atan2(2 * (x * y + w * z), w * w + x * x - y * y - z * z)) % 360.0
    return (math.degrees(roll), math.degrees(pitch), heading)
