"""The typed property catalogue: every FlightGear property the server reads or writes, declared once.

Each entry names the FlightGear property on the wire, its unit and bounds, and the JSBSim property
(or properties) it maps to, with the rule FlightGear 2020.3's own JSBSim interface applies
(``src/FDM/JSBSim/JSBSim.cxx`` ``copy_to_JSBsim`` / ``copy_from_JSBsim``):

* ``/controls/flight/rudder`` drives ``fcs/rudder-cmd-norm`` **negated** and ``fcs/steer-cmd-norm``
  un-negated; ``/controls/flight/rudder-trim`` drives ``fcs/yaw-trim-cmd-norm`` negated.
* The wheel brakes are ``max(brake-left|right, brake-parking)``; the centre brake is 0.
* ``/position/latitude-deg``, ``longitude-deg`` and ``altitude-ft`` are the **geodetic** (WGS84)
  position of the visual reference point (VRP), not JSBSim's geocentric CG latitude.
* ``/surface-positions/rudder-pos-norm`` is ``fcs/rudder-pos-norm`` negated.
* ``/orientation/p-body``, ``q-body``, ``r-body`` are the body rates in **rad/s**: FlightGear's
  ``FGInterface::bind`` (``src/FDM/flight.cxx``) ties them to ``get_P_body()`` and friends, which
  ``JSBSim.cxx`` fills from ``Propagate->GetPQR()`` (rad/s), with no conversion.

All JSBSim names were checked against jsbsim 1.3.3 with the c172p model (``tests/fdm_server``
asserts every one exists). The functions here are pure: they take and return plain mappings, so
``sim`` is the only module that touches JSBSim.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass
from typing import Any, Literal

from protocol.codegen import define_function

SEQ = "/testbed/lockstep/seq"
EPISODE = "/testbed/lockstep/episode"
LOCKSTEP_PATHS = (SEQ, EPISODE)
MAX_LOCKSTEP_NUMBER = 2.0**53 - 1.0
"""Largest sequence or episode number: every whole number up to here, and the next one, is exact in
a double (2^53 + 1 is not, so 2^53 would be a number a client cannot count past)."""

FPS_TO_KT = 3600.0 / 6076.115485564304  # 1 kt = 6076.1155 ft/h

# WGS84, in feet (JSBSim's planet is the WGS84 ellipsoid: a = 20925646.3255 ft).
_WGS84_A_FT = 6378137.0 / 0.3048
_WGS84_F = 1.0 / 298.257223563
_WGS84_E2 = _WGS84_F * (2.0 - _WGS84_F)
_WGS84_B_FT = _WGS84_A_FT * (1.0 - _WGS84_F)
_WGS84_EP2 = _WGS84_E2 / (1.0 - _WGS84_E2)  # second eccentricity squared

Rule = Literal["copy", "negate", "max_with_parking", "zero"]


@dataclass(frozen=True, slots=True)
class Control:
    """One control on the wire (FlightGear side) and how it reaches JSBSim."""

    fg: str
    """FlightGear property path."""
    unit: str
    lo: float
    """Lower bound; values below are clamped."""
    hi: float
    """Upper bound; values above are clamped."""
    neutral: float
    """Value of a centred control (used before the first control datagram and on silence)."""
    doc: str


@dataclass(frozen=True, slots=True)
class JsbTarget:
    """One JSBSim input and the FlightGear controls it is computed from."""

    jsb: str
    rule: Rule
    sources: tuple[str, ...]


@dataclass(frozen=True, slots=True)
class StateProp:
    """One FlightGear state property and the JSBSim property it is read from."""

    fg: str
    unit: str
    source: str
    """JSBSim property, or ``derived:<name>`` for values computed here (geodetic VRP position)."""
    scale: float
    """Multiplier applied to the JSBSim value (-1 for FlightGear's negated rudder)."""
    doc: str


_C = Control
CONTROLS: tuple[Control, ...] = (
    _C("/controls/flight/aileron", "norm", -1.0, 1.0, 0.0, "right stick positive"),
    _C("/controls/flight/elevator", "norm", -1.0, 1.0, 0.0, "stick back negative (FlightGear sign)"),
    _C("/controls/flight/rudder", "norm", -1.0, 1.0, 0.0, "right pedal positive"),
    _C("/controls/flight/aileron-trim", "norm", -1.0, 1.0, 0.0, "roll trim"),
    _C("/controls/flight/elevator-trim", "norm", -1.0, 1.0, 0.0, "pitch trim"),
    _C("/controls/flight/rudder-trim", "norm", -1.0, 1.0, 0.0, "yaw trim, right positive"),
    _C("/controls/flight/flaps", "norm", 0.0, 1.0, 0.0, "0 retracted, 1 full"),
    _C("/controls/engines/engine/throttle", "norm", 0.0, 1.0, 0.8, "engine 0 throttle lever"),
    _C("/controls/engines/engine/mixture", "norm", 0.0, 1.0, 1.0, "engine 0 mixture, 1 full rich"),
    _C("/controls/gear/brake-left", "norm", 0.0, 1.0, 0.0, "left wheel brake"),
    _C("/controls/gear/brake-right", "norm", 0.0, 1.0, 0.0, "right wheel brake"),
    _C("/controls/gear/brake-parking", "norm", 0.0, 1.0, 0.0, "parking brake (acts on both wheels)"),
)
CONTROLS_BY_PATH: dict[str, Control] = {c.fg: c for c in CONTROLS}
_BOUNDS: dict[str, tuple[float, float]] = {c.fg: (c.lo, c.hi) for c in CONTROLS}

_T = JsbTarget
_PARKING = "/controls/gear/brake-parking"
JSB_TARGETS: tuple[JsbTarget, ...] = (
    _T("fcs/aileron-cmd-norm", "copy", ("/controls/flight/aileron",)),
    _T("fcs/elevator-cmd-norm", "copy", ("/controls/flight/elevator",)),
    _T("fcs/rudder-cmd-norm", "negate", ("/controls/flight/rudder",)),
    _T("fcs/steer-cmd-norm", "copy", ("/controls/flight/rudder",)),
    _T("fcs/roll-trim-cmd-norm", "copy", ("/controls/flight/aileron-trim",)),
    _T("fcs/pitch-trim-cmd-norm", "copy", ("/controls/flight/elevator-trim",)),
    _T("fcs/yaw-trim-cmd-norm", "negate", ("/controls/flight/rudder-trim",)),
    _T("fcs/flap-cmd-norm", "copy", ("/controls/flight/flaps",)),
    _T("fcs/throttle-cmd-norm", "copy", ("/controls/engines/engine/throttle",)),
    _T("fcs/mixture-cmd-norm", "copy", ("/controls/engines/engine/mixture",)),
    _T("fcs/left-brake-cmd-norm", "max_with_parking", ("/controls/gear/brake-left", _PARKING)),
    _T("fcs/right-brake-cmd-norm", "max_with_parking", ("/controls/gear/brake-right", _PARKING)),
    _T("fcs/center-brake-cmd-norm", "zero", ()),
)

_S = StateProp
_DEG = math.degrees(1.0)
STATE: tuple[StateProp, ...] = (
    _S("/sim/time/elapsed-sec", "s", "simulation/sim-time-sec", 1.0, "simulated time since reset"),
    _S("/position/latitude-deg", "deg", "derived:vrp-geod-lat-deg", 1.0, "geodetic latitude of the VRP"),
    _S("/position/longitude-deg", "deg", "position/vrp-longitude_deg", 1.0, "longitude of the VRP"),
    _S("/position/altitude-ft", "ft", "derived:vrp-geod-alt-ft", 1.0, "VRP height above the WGS84 ellipsoid"),
    _S("/position/altitude-agl-ft", "ft", "position/h-agl-ft", 1.0, "height above ground (CG)"),
    _S("/orientation/roll-deg", "deg", "attitude/phi-deg", 1.0, "bank, right wing down positive"),
    _S("/orientation/pitch-deg", "deg", "attitude/theta-deg", 1.0, "pitch, nose up positive"),
    _S("/orientation/heading-deg", "deg", "attitude/psi-deg", 1.0, "true heading"),
    _S("/orientation/alpha-deg", "deg", "aero/alpha-deg", 1.0, "angle of attack"),
    _S("/orientation/side-slip-deg", "deg", "aero/beta-deg", 1.0, "sideslip angle"),
    _S("/orientation/p-body", "rad/s", "velocities/p-rad_sec", 1.0, "roll rate, body axes"),
    _S("/orientation/q-body", "rad/s", "velocities/q-rad_sec", 1.0, "pitch rate, body axes"),
    _S("/orientation/r-body", "rad/s", "velocities/r-rad_sec", 1.0, "yaw rate, body axes"),
    _S("/orientation/roll-rate-degps", "deg/s", "velocities/phidot-rad_sec", _DEG, "Euler rate"),
    _S("/orientation/pitch-rate-degps", "deg/s", "velocities/thetadot-rad_sec", _DEG, "Euler rate"),
    _S("/orientation/yaw-rate-degps", "deg/s", "velocities/psidot-rad_sec", _DEG, "Euler rate"),
    _S("/velocities/speed-north-fps", "ft/s", "velocities/v-north-fps", 1.0, "NED velocity"),
    _S("/velocities/speed-east-fps", "ft/s", "velocities/v-east-fps", 1.0, "NED velocity"),
    _S("/velocities/speed-down-fps", "ft/s", "velocities/v-down-fps", 1.0, "NED velocity"),
    _S("/velocities/uBody-fps", "ft/s", "velocities/u-fps", 1.0, "body velocity, forward"),
    _S("/velocities/vBody-fps", "ft/s", "velocities/v-fps", 1.0, "body velocity, right"),
    _S("/velocities/wBody-fps", "ft/s", "velocities/w-fps", 1.0, "body velocity, down"),
    _S("/velocities/airspeed-kt", "kt", "velocities/vc-kts", 1.0, "calibrated airspeed"),
    _S("/velocities/equivalent-kt", "kt", "velocities/ve-kts", 1.0, "equivalent airspeed"),
    _S("/velocities/groundspeed-kt", "kt", "velocities/vg-fps", FPS_TO_KT, "ground speed"),
    _S("/velocities/mach", "1", "velocities/mach", 1.0, "Mach number"),
    _S("/velocities/vertical-speed-fps", "ft/s", "velocities/h-dot-fps", 1.0, "climb rate"),
    _S("/accelerations/pilot/x-accel-fps_sec", "ft/s^2", "accelerations/a-pilot-x-ft_sec2", 1.0, "pilot"),
    _S("/accelerations/pilot/y-accel-fps_sec", "ft/s^2", "accelerations/a-pilot-y-ft_sec2", 1.0, "pilot"),
    _S("/accelerations/pilot/z-accel-fps_sec", "ft/s^2", "accelerations/a-pilot-z-ft_sec2", 1.0, "pilot"),
    _S("/accelerations/nlf", "g", "accelerations/Nz", 1.0, "load factor"),
    _S("/surface-positions/left-aileron-pos-norm", "norm", "fcs/left-aileron-pos-norm", 1.0, "surface"),
    _S("/surface-positions/right-aileron-pos-norm", "norm", "fcs/right-aileron-pos-norm", 1.0, "surface"),
    _S("/surface-positions/elevator-pos-norm", "norm", "fcs/elevator-pos-norm", 1.0, "surface"),
    _S("/surface-positions/rudder-pos-norm", "norm", "fcs/rudder-pos-norm", -1.0, "negated as FG does"),
    _S("/surface-positions/flap-pos-norm", "norm", "fcs/flap-pos-norm", 1.0, "surface"),
    _S("/engines/engine/rpm", "rpm", "propulsion/engine/engine-rpm", 1.0, "engine 0 shaft speed"),
    _S("/engines/engine/running", "bool", "propulsion/engine/set-running", 1.0, "engine 0 running (0/1)"),
)
STATE_BY_PATH: dict[str, StateProp] = {s.fg: s for s in STATE}

VRP_SOURCES = ("position/vrp-gc-latitude_deg", "position/vrp-longitude_deg", "position/vrp-radius-ft")
"""JSBSim properties the derived geodetic VRP position is computed from."""


def jsbsim_state_sources() -> tuple[str, ...]:
    """Every JSBSim property the state catalogue reads, in a stable order."""
    direct = tuple(s.source for s in STATE if not s.source.startswith("derived:"))
    return direct + VRP_SOURCES


def control_bounds(extra: Mapping[str, tuple[float, float]] | None = None) -> dict[str, tuple[float, float]]:
    """Each catalogued control's bounds, narrowed by ``extra`` (a protocol file's min/max, which
    FlightGear clips to); paths only ``extra`` bounds are added."""
    bounds = dict(_BOUNDS)
    for path, (lo, hi) in (extra or {}).items():
        own = bounds.get(path)
        bounds[path] = (lo, hi) if own is None else (max(lo, own[0]), min(hi, own[1]))
    return bounds


def clamp_controls(
    values: Mapping[str, float], bounds: Mapping[str, tuple[float, float]] | None = None
) -> tuple[dict[str, float], int]:
    """Clamp every bounded control to its bounds (default: the catalogue's; see
    :func:`control_bounds`); return (clamped values, count clamped).

    Unknown paths pass through unchanged (the lockstep numbers, say); NaN is the caller's job to
    reject before this point.
    """
    out = dict(values)
    clamped = 0
    bounds = _BOUNDS if bounds is None else bounds
    for path, value in values.items():
        bound = bounds.get(path)
        if bound is None:
            continue
        if value < bound[0]:
            out[path] = bound[0]
            clamped += 1
        elif value > bound[1]:
            out[path] = bound[1]
            clamped += 1
    return out, clamped


def lockstep_numbers_valid(values: Mapping[str, float]) -> bool:
    """True when the sequence and episode numbers ``values`` holds (if any) are whole numbers in
    0..``MAX_LOCKSTEP_NUMBER``."""
    for path in LOCKSTEP_PATHS:
        x = values.get(path)
        if x is not None and not (0.0 <= x <= MAX_LOCKSTEP_NUMBER and x % 1.0 == 0.0):
            return False
    return True


def compile_controls_check(
    paths: Collection[str], bounds: Mapping[str, tuple[float, float]] | None = None
) -> Callable[[Mapping[str, float]], bool]:
    """``values -> bool``: True when every one of ``paths`` is finite, for a bounded control
    (``bounds``, default the catalogue's) inside its bounds, and for a lockstep number valid
    (:func:`lockstep_numbers_valid`) -- a datagram that needs none of the rejections nor
    :func:`clamp_controls` (this runs for every control datagram). False (or a missing path)
    means: take the full checks.

    One generated expression: ``lo <= x <= hi`` is false for NaN and for an infinity outside the
    bounds, and ``x - x == 0.0`` is false for NaN and for either infinity.
    """
    terms = [f"len(v) == {len(set(paths))}"]  # exactly these paths: no unchecked extra one
    namespace: dict[str, Any] = {}
    for i, path in enumerate(sorted(set(paths))):
        namespace[f"_k{i}"] = path
        bound = (_BOUNDS if bounds is None else bounds).get(path)
        if path in LOCKSTEP_PATHS:  # a whole number in 0..2^53-1 (lockstep_numbers_valid)
            namespace["_max"] = MAX_LOCKSTEP_NUMBER
            terms.append(f"0.0 <= v[_k{i}] <= _max and v[_k{i}] % 1.0 == 0.0")
        elif bound is None:
            terms.append(f"(v[_k{i}] - v[_k{i}]) == 0.0")
        else:
            namespace[f"_lo{i}"], namespace[f"_hi{i}"] = bound
            terms.append(f"_lo{i} <= v[_k{i}] <= _hi{i}")
    body = ["try:", "    return " + " and ".join(terms), "except (KeyError, TypeError):", "    return False"]
    namespace.update(KeyError=KeyError, TypeError=TypeError, len=len)
    check: Callable[[Mapping[str, float]], bool] = define_function("check", "v", body, namespace)
    return check


def neutral_controls() -> dict[str, float]:
    """Every control at its neutral value, keyed by FlightGear path."""
    return {c.fg: c.neutral for c in CONTROLS}


def controls_to_jsbsim(controls: Mapping[str, float]) -> dict[str, float]:
    """JSBSim inputs for a full set of FlightGear controls, by FlightGear's mapping rules."""
    out: dict[str, float] = {}
    for target in JSB_TARGETS:
        if target.rule == "zero":
            out[target.jsb] = 0.0
            continue
        first = controls[target.sources[0]]
        if target.rule == "copy":
            out[target.jsb] = first
        elif target.rule == "negate":
            out[target.jsb] = -first
        else:  # max_with_parking
            out[target.jsb] = max(first, controls[target.sources[1]])
    return out


def controls_from_jsbsim(get: Callable[[str], float], parking: float = 0.0) -> dict[str, float]:
    """FlightGear controls that reproduce JSBSim's current inputs (read back after a trim).

    The inverse of ``controls_to_jsbsim`` where it has one; the parking brake cannot be told apart
    from the wheel brakes, so the caller says what it was.
    """
    out: dict[str, float] = {}
    for target in JSB_TARGETS:
        if target.rule == "zero" or target.jsb == "fcs/steer-cmd-norm":
            continue
        value = get(target.jsb)
        if target.rule == "negate":
            value = -value
        out[target.sources[0]] = value
    out["/controls/gear/brake-parking"] = parking
    return clamp_controls(out)[0]


def state_plan(paths: Collection[str]) -> tuple[tuple[tuple[str, str, float], ...], bool]:
    """What reading ``paths`` takes: ``((fg path, JSBSim source, scale), ...)`` for the direct ones,
    and whether the derived geodetic VRP position is needed. Unknown paths raise KeyError."""
    direct = []
    geodetic = False
    for path in paths:
        prop = STATE_BY_PATH[path]
        if prop.source.startswith("derived:"):
            geodetic = True
        else:
            direct.append((prop.fg, prop.source, prop.scale))
    return tuple(direct), geodetic


def state_from_jsbsim(get: Callable[[str], float]) -> dict[str, float]:
    """FlightGear state values from JSBSim properties read through ``get``."""
    lat, alt = geocentric_to_geodetic(
        get("position/vrp-gc-latitude_deg"), get("position/vrp-radius-ft")
    )
    derived = {"derived:vrp-geod-lat-deg": lat, "derived:vrp-geod-alt-ft": alt}
    out: dict[str, float] = {}
    for prop in STATE:
        if prop.source.startswith("derived:"):
            out[prop.fg] = derived[prop.source]
        else:
            out[prop.fg] = get(prop.source) * prop.scale
    return out


def geocentric_to_geodetic(lat_gc_deg: float, radius_ft: float) -> tuple[float, float]:
    """(geodetic latitude in deg, height above the WGS84 ellipsoid in ft) of a geocentric point.

    Bowring's closed form in the meridian plane (longitude does not matter): better than 1e-10 deg
    and 1e-4 ft from sea level to 100 000 ft, pole to pole, in one pass.
    """
    lat_gc = math.radians(lat_gc_deg)
    p = radius_ft * math.cos(lat_gc)
    z = radius_ft * math.sin(lat_gc)
    theta = math.atan2(z * _WGS84_A_FT, p * _WGS84_B_FT)
    sin_t, cos_t = math.sin(theta), math.cos(theta)
    lat = math.atan2(z + _WGS84_EP2 * _WGS84_B_FT * sin_t**3, p - _WGS84_E2 * _WGS84_A_FT * cos_t**3)
    sin_lat = math.sin(lat)
    n = _WGS84_A_FT / math.sqrt(1.0 - _WGS84_E2 * sin_lat * sin_lat)
    if abs(lat) < 1.3:  # below about 74.5 deg the horizontal form is the better conditioned one
        height = p / math.cos(lat) - n
    else:
        height = z / sin_lat - n * (1.0 - _WGS84_E2)
    return math.degrees(lat), height
