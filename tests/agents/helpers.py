"""Hand-built aircraft states shared by the geometry, pilot and reward tests.

Imported as ``helpers`` (pytest puts this folder on ``sys.path``: it has no ``__init__.py``).
"""

from __future__ import annotations

from dataclasses import replace

import pymap3d

from agents.link.aircraft_state import AircraftState

LAT0, LON0, ALT0_M = 37.6189, -122.375, 900.0

# Wings level, flying north at 50 m/s, over the origin (LAT0, LON0, ALT0_M), ground 900 m below.
LEVEL = AircraftState(
    time_s=0.0,
    lat_deg=LAT0,
    lon_deg=LON0,
    alt_m=ALT0_M,
    agl_m=ALT0_M,
    roll_rad=0.0,
    pitch_rad=0.0,
    heading_rad=0.0,
    alpha_rad=0.0,
    beta_rad=0.0,
    p_radps=0.0,
    q_radps=0.0,
    r_radps=0.0,
    v_north_mps=50.0,
    v_east_mps=0.0,
    v_down_mps=0.0,
    u_mps=50.0,
    v_mps=0.0,
    w_mps=0.0,
    airspeed_mps=50.0,
    groundspeed_mps=50.0,
    climb_mps=0.0,
    aileron_pos_norm=0.0,
    elevator_pos_norm=0.0,
    rudder_pos_norm=0.0,
    flap_pos_norm=0.0,
    engine_rpm=2300.0,
    engine_running=True,
    seq=0,
    episode=0,
)


def level_state(**kw: float) -> AircraftState:
    """``LEVEL`` with the given fields replaced."""
    return replace(LEVEL, **kw)


def at_ned(n: float, e: float, d: float, **kw: float) -> AircraftState:
    """``level_state(**kw)`` moved to NED offset (n, e, d) metres from the origin (agl_m unchanged)."""
    lat, lon, alt = pymap3d.ned2geodetic(n, e, d, LAT0, LON0, ALT0_M)
    return level_state(lat_deg=float(lat), lon_deg=float(lon), alt_m=float(alt), **kw)


def at_ne(n: float, e: float, **kw: float) -> AircraftState:
    """``level_state(**kw)`` moved (n, e) metres north and east of the origin, altitude kept at ALT0_M."""
    lat, lon, _ = pymap3d.ned2geodetic(n, e, 0.0, LAT0, LON0, ALT0_M)
    return level_state(lat_deg=float(lat), lon_deg=float(lon), **kw)
