"""What one aircraft reports and what it is told, in SI units, converted once from the wire.

The wire carries FlightGear's property units (deg, ft, kt, ft/s) keyed by property path, as the
testbed's protocol files in ``protocol/xml/`` declare them. Inside agents everything is SI with
the unit in the name. ``AircraftState.from_wire`` and ``Controls.to_wire`` are the only places
that know both.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from protocol.codegen import define_function, layout_twin

FT_TO_M = 0.3048
KT_TO_MPS = 1852.0 / 3600.0
DEG_TO_RAD = math.pi / 180.0

SEQ = "/testbed/lockstep/seq"
EPISODE = "/testbed/lockstep/episode"


@dataclass(frozen=True, slots=True)
class AircraftState:
    """One state datagram, decoded and converted to SI."""

    time_s: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    agl_m: float
    roll_rad: float
    pitch_rad: float
    heading_rad: float
    alpha_rad: float
    beta_rad: float
    p_radps: float
    q_radps: float
    r_radps: float
    v_north_mps: float
    v_east_mps: float
    v_down_mps: float
    u_mps: float
    v_mps: float
    w_mps: float
    airspeed_mps: float
    groundspeed_mps: float
    climb_mps: float
    aileron_pos_norm: float
    elevator_pos_norm: float
    rudder_pos_norm: float
    flap_pos_norm: float
    engine_rpm: float
    engine_running: bool
    seq: int
    episode: int

    @classmethod
    def from_wire(cls, values: Mapping[str, object]) -> AircraftState:
        """Build from a decoded state datagram keyed by FlightGear property path."""
        if cls is AircraftState:
            return _state_from_wire(values)  # the same conversions, compiled (see below)
        return cls._from_wire_reference(values)

    @classmethod
    def _from_wire_reference(cls, values: Mapping[str, object]) -> AircraftState:
        """The readable conversion; ``_state_from_wire`` is its compiled twin (tests compare them)."""
        v: Mapping[str, float] = values  # type: ignore[assignment]  # numbers, as the codec decodes
        # FlightGear's normalised aileron positions share one sign (c172p: both +1 at full right
        # stick, the right one's deflection range is reversed in the FCS), so the mean is the command.
        aileron = 0.5 * (float(v["/surface-positions/left-aileron-pos-norm"])
                         + float(v["/surface-positions/right-aileron-pos-norm"]))
        # Positional, in field order: this runs once per step in every environment.
        args: list[Any] = [float(v[path]) * scale for path, scale in _WIRE_HEAD]
        args.append(aileron)
        args += [float(v[path]) * scale for path, scale in _WIRE_TAIL]
        args += [bool(v["/engines/engine/running"]), int(float(v[SEQ])), int(float(v[EPISODE]))]
        return cls(*args)


# FlightGear publishes /orientation/p-body, q-body, r-body in rad/s: FGInterface::bind
# (src/FDM/flight.cxx) ties them to get_P_body() & co., which JSBSim.cxx fills from
# Propagate->GetPQR() (rad/s) unconverted; the deg/s rates are /orientation/*-rate-degps.
# fdm_server/properties.py is the authority; keep the two in step.
BODY_RATE_TO_RADPS = 1.0

# (FlightGear path, factor to SI) for the fields before and after aileron_pos_norm, in field order.
_WIRE_HEAD: tuple[tuple[str, float], ...] = (
    ("/sim/time/elapsed-sec", 1.0),
    ("/position/latitude-deg", 1.0),
    ("/position/longitude-deg", 1.0),
    ("/position/altitude-ft", FT_TO_M),
    ("/position/altitude-agl-ft", FT_TO_M),
    ("/orientation/roll-deg", DEG_TO_RAD),
    ("/orientation/pitch-deg", DEG_TO_RAD),
    ("/orientation/heading-deg", DEG_TO_RAD),
    ("/orientation/alpha-deg", DEG_TO_RAD),
    ("/orientation/side-slip-deg", DEG_TO_RAD),
    ("/orientation/p-body", BODY_RATE_TO_RADPS),
    ("/orientation/q-body", BODY_RATE_TO_RADPS),
    ("/orientation/r-body", BODY_RATE_TO_RADPS),
    ("/velocities/speed-north-fps", FT_TO_M),
    ("/velocities/speed-east-fps", FT_TO_M),
    ("/velocities/speed-down-fps", FT_TO_M),
    ("/velocities/uBody-fps", FT_TO_M),
    ("/velocities/vBody-fps", FT_TO_M),
    ("/velocities/wBody-fps", FT_TO_M),
    ("/velocities/airspeed-kt", KT_TO_MPS),
    ("/velocities/groundspeed-kt", KT_TO_MPS),
    ("/velocities/vertical-speed-fps", FT_TO_M),
)
_WIRE_TAIL: tuple[tuple[str, float], ...] = (
    ("/surface-positions/elevator-pos-norm", 1.0),
    ("/surface-positions/rudder-pos-norm", 1.0),
    ("/surface-positions/flap-pos-norm", 1.0),
    ("/engines/engine/rpm", 1.0),
)


def _define_state_builder(name: str, param: str, read: Callable[[str, float], str],
                          raw: Callable[[str], str]) -> Callable[[Any], AircraftState]:
    """A generated ``name(param) -> AircraftState``: ``read(path, scale)`` is the expression of a
    converted float field, ``raw(path)`` the value as it came (the running flag and the lockstep
    numbers are converted here). Each field is stored into an instance of the slotted class's
    layout twin (one pointer write per field), whose class is then switched to
    ``AircraftState``: the frozen ``__init__`` makes one ``object.__setattr__`` call per field
    (5.4 us -> ~2 us for ``from_wire``). KeyError where ``read`` or ``raw`` has no such path."""
    names = [f.name for f in dataclasses.fields(AircraftState)]
    left, right = "/surface-positions/left-aileron-pos-norm", "/surface-positions/right-aileron-pos-norm"
    exprs = [read(path, scale) for path, scale in _WIRE_HEAD]
    exprs.append(f"0.5 * ({read(left, 1.0)} + {read(right, 1.0)})")
    exprs += [read(path, scale) for path, scale in _WIRE_TAIL]
    exprs += [f"bool({raw('/engines/engine/running')})", f"int(float({raw(SEQ)}))",
              f"int(float({raw(EPISODE)}))"]
    if len(exprs) != len(names):
        raise TypeError("AircraftState's fields and the wire table disagree")
    body = ["obj = _new(_twin)", *(f"obj.{n} = {e}" for n, e in zip(names, exprs, strict=True)),
            "obj.__class__ = _cls", "return obj"]
    namespace: dict[str, Any] = {"float": float, "bool": bool, "int": int, "_new": object.__new__,
                                 "_twin": _STATE_TWIN, "_cls": AircraftState}
    built: Callable[[Any], AircraftState] = define_function(name, param, body, namespace)
    return built


def _compile_state_from_wire() -> Callable[[Mapping[str, object]], AircraftState]:
    """``from_wire`` as one generated function (this runs for every aircraft every step)."""

    def read(path: str, scale: float) -> str:
        # x * 1.0 is x exactly (-0.0 and NaN included), so a unit scale is left out.
        return f"float(v[{path!r}])" + ("" if scale == 1.0 else f" * {scale!r}")

    return _define_state_builder("from_wire", "v", read, lambda path: f"v[{path!r}]")


def compile_state_from_values(nodes: Sequence[str], bools: Collection[int]) -> (
        Callable[[tuple[object, ...]], AircraftState] | None):
    """``AircraftState.from_wire`` for the values of one datagram in chunk order (``nodes[i]``'s
    value at ``i``; of a repeated node the last chunk counts, as in a decoded dict), for a
    receiver with a tuple decoder (``protocol.generic.Direction.tuple_decoder``). The values are
    exact floats, but bools where ``bools`` lists the chunk: those get the ``float()`` that
    ``from_wire`` applies. The result equals ``from_wire`` of the decoded dict (tests compare).
    None when the datagram lacks a path ``from_wire`` reads."""
    where = {node: i for i, node in enumerate(nodes)}  # the last chunk of a node wins

    def read(path: str, scale: float) -> str:
        i = where[path]
        # A float times a scale is what float(x) * scale gives, and so is a bool times a scale;
        # an unscaled bool needs the float() (x * 1.0 is x exactly, so a unit scale is left out).
        if scale != 1.0:
            return f"w[{i}] * {scale!r}"
        return f"float(w[{i}])" if i in bools else f"w[{i}]"

    try:
        return _define_state_builder("state_from_values", "w", read, lambda path: f"w[{where[path]}]")
    except KeyError:
        return None


@dataclass(frozen=True, slots=True)
class Controls:
    """Commands for one aircraft, FlightGear conventions (normalised surfaces, 0..1 levers)."""

    aileron: float = 0.0
    elevator: float = 0.0
    rudder: float = 0.0
    throttle: float = 0.8
    mixture: float = 1.0
    flaps: float = 0.0
    aileron_trim: float = 0.0
    elevator_trim: float = 0.0
    rudder_trim: float = 0.0
    brake_left: float = 0.0
    brake_right: float = 0.0
    brake_parking: float = 0.0

    @classmethod
    def from_wire(cls, values: Mapping[str, object]) -> Controls:
        """Build from values keyed by FlightGear path (e.g. the trim result of a reset); missing
        paths keep their defaults."""
        kwargs = {name: float(values[path]) for name, path in _CONTROL_PATHS.items()  # type: ignore[arg-type]
                  if path in values}
        return cls(**kwargs)

    def with_trims(self, trim: Controls) -> Controls:
        """These controls with ``trim``'s aileron, elevator and rudder trims (built directly: this
        runs for every aircraft every step, where ``dataclasses.replace`` costs about twice as much)."""
        return Controls(aileron=self.aileron, elevator=self.elevator, rudder=self.rudder,
                        throttle=self.throttle, mixture=self.mixture, flaps=self.flaps,
                        aileron_trim=trim.aileron_trim, elevator_trim=trim.elevator_trim,
                        rudder_trim=trim.rudder_trim, brake_left=self.brake_left,
                        brake_right=self.brake_right, brake_parking=self.brake_parking)

    def to_wire(self, seq: int = 0, episode: int = 0) -> dict[str, float]:
        """Values keyed by property path, ready for ``Direction.encode`` of the controls file."""
        return _controls_to_wire(self, seq, episode)

    def _to_wire_reference(self, seq: int = 0, episode: int = 0) -> dict[str, float]:
        """The readable form of ``to_wire`` (compiled as ``_controls_to_wire``; tests compare them)."""
        wire = {path: float(getattr(self, name)) for name, path in _CONTROL_ITEMS}
        wire[SEQ] = float(seq)
        wire[EPISODE] = float(episode)
        return wire


_CONTROL_PATHS = {
    "aileron": "/controls/flight/aileron",
    "elevator": "/controls/flight/elevator",
    "rudder": "/controls/flight/rudder",
    "throttle": "/controls/engines/engine/throttle",
    "mixture": "/controls/engines/engine/mixture",
    "flaps": "/controls/flight/flaps",
    "aileron_trim": "/controls/flight/aileron-trim",
    "elevator_trim": "/controls/flight/elevator-trim",
    "rudder_trim": "/controls/flight/rudder-trim",
    "brake_left": "/controls/gear/brake-left",
    "brake_right": "/controls/gear/brake-right",
    "brake_parking": "/controls/gear/brake-parking",
}
_CONTROL_ITEMS = tuple(_CONTROL_PATHS.items())  # (field name, path), precomputed: to_wire runs every step


def _compile_controls_to_wire() -> Callable[[Controls, int, int], dict[str, float]]:
    """``to_wire`` as one dict display of attribute loads (it runs for every aircraft every step)."""
    if len(_CONTROL_ITEMS) + 2 > 15:
        raise TypeError("over 15 items a dict display stops being one BUILD_MAP: rethink this")
    items = [f"{path!r}: float(c.{name})" for name, path in _CONTROL_ITEMS]
    items += [f"{SEQ!r}: float(seq)", f"{EPISODE!r}: float(episode)"]
    body = ["return {" + ", ".join(items) + "}"]
    built: Callable[[Controls, int, int], dict[str, float]] = define_function(
        "to_wire", "c, seq, episode", body, {"float": float}
    )
    return built


_controls_to_wire = _compile_controls_to_wire()


_STATE_TWIN = layout_twin(AircraftState, [f.name for f in dataclasses.fields(AircraftState)])
_state_from_wire = _compile_state_from_wire()
