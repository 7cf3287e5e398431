"""FGNetCtrls version 27 (FlightGear ``--native-ctrls``): 744 bytes on x86-64.

Layout (FlightGear 2020.3 ``src/Network/net_ctrls.hxx``, ``native_ctrls.cxx``): big-endian except
where noted, with **hidden padding** the C compiler inserts to align doubles -- 4 bytes at offsets
4, 156 and 492. :data:`FIELDS` is the only description of the layout.

Fields FlightGear never fills on output (:data:`UNFILLED`): ``feed_tank_to``, ``reverse``,
``xfer_pump``, ``cross_feed``, the radios ``comm_1_mhz comm_2_mhz nav_1_mhz nav_2_mhz`` and ``reserved``.
They carry whatever was in FlightGear's memory (heap garbage, seen as Nasal source text), so compare
decoded FlightGear output through :func:`masked`. The hidden padding bytes are garbage too; decode
ignores them and encode writes zeros.

The radios are **read unswapped** by FlightGear's input (host order, little-endian on x86), so this
codec stores those four doubles little-endian: FlightGear then reads the frequencies we meant.

Version rule: FlightGear only logs a mismatch and applies the values anyway; ``decode`` is stricter
and raises :class:`RemoteProtocolError` naming expected and received version. Length must be exactly
744 bytes (shorter or longer: ``RemoteProtocolError``). ``num_engines`` <= 4 and ``num_tanks`` <= 8
(FlightGear's input loops to the packet's ``num_engines`` with no bound check): a larger count from a
peer is a ``RemoteProtocolError``, on encode a :class:`LocalProtocolError`.

NaN: the primary controls (:data:`CONTROLS`: surfaces, trims, throttle, mixture, condition,
propeller, brakes) must be finite -- a NaN there would go straight into the flight model -- so a
non-finite value is a ``RemoteProtocolError`` on decode and a ``LocalProtocolError`` on encode. Other
doubles pass through unchanged (FlightGear's own output holds garbage in the unfilled ones).

Input side effects worth knowing (FlightGear applies them): wind, temperature, sea-level pressure,
magvar, ``/sim/speed-up`` (0 stalls time) and ``/sim/freeze/*`` are overwritten, so the defaults here
are realistic: ``speedup=1``, ``press_inhg=29.92``, ``temp_c=15``.
"""

from __future__ import annotations

import dataclasses
import math
import struct
from dataclasses import dataclass
from operator import attrgetter
from typing import Any, ClassVar

from protocol._struct_table import Field, StructTable, check_dataclass_matches, pad, raise_bad_frame
from protocol.errors import LocalProtocolError, RemoteProtocolError

__all__ = [
    "CONTROLS",
    "FIELDS",
    "MAX_ENGINES",
    "MAX_TANKS",
    "SIZE",
    "TABLE",
    "UNFILLED",
    "VERSION",
    "NetCtrls",
    "decode",
    "encode",
    "masked",
]

VERSION = 27
MAX_ENGINES = 4
MAX_TANKS = 8
RESERVED_SPACE = 25

_E, _T = MAX_ENGINES, MAX_TANKS

#: The wire layout, in order, hidden padding included.
FIELDS: tuple[Field, ...] = (
    Field("version", "I"),
    pad(4),  # hidden: aligns the doubles that follow
    Field("aileron_norm", "d"),
    Field("elevator_norm", "d"),
    Field("rudder_norm", "d"),
    Field("aileron_trim_norm", "d"),
    Field("elevator_trim_norm", "d"),
    Field("rudder_trim_norm", "d"),
    Field("flaps_norm", "d"),
    Field("spoilers_norm", "d"),
    Field("speedbrake_norm", "d"),
    Field("flaps_power", "I"),
    Field("flap_motor_ok", "I"),
    Field("num_engines", "I"),
    Field("master_bat", "I", _E),
    Field("master_alt", "I", _E),
    Field("magnetos", "I", _E),
    Field("starter_power", "I", _E),
    pad(4),  # hidden, at 156
    Field("throttle_norm", "d", _E),
    Field("mixture_norm", "d", _E),
    Field("condition_norm", "d", _E),
    Field("fuel_pump_power", "I", _E),
    Field("prop_advance_norm", "d", _E),
    Field("feed_tank_to", "I", _E),  # never filled by FG
    Field("reverse", "I", _E),  # never filled by FG
    Field("engine_ok", "I", _E),
    Field("mag_left_ok", "I", _E),
    Field("mag_right_ok", "I", _E),
    Field("spark_plugs_ok", "I", _E),
    Field("oil_press_status", "I", _E),
    Field("fuel_pump_ok", "I", _E),
    Field("num_tanks", "I"),
    Field("fuel_selector", "I", _T),
    Field("xfer_pump", "I", 5),  # never filled by FG
    Field("cross_feed", "I"),  # never filled by FG
    pad(4),  # hidden, at 492
    Field("brake_left_norm", "d"),
    Field("brake_right_norm", "d"),
    Field("copilot_brake_left_norm", "d"),
    Field("copilot_brake_right_norm", "d"),
    Field("brake_parking_norm", "d"),
    Field("gear_handle", "I"),
    Field("master_avionics", "I"),
    Field("comm_1_mhz", "d", little_endian=True),  # FG: never filled on output, read unswapped
    Field("comm_2_mhz", "d", little_endian=True),
    Field("nav_1_mhz", "d", little_endian=True),
    Field("nav_2_mhz", "d", little_endian=True),
    Field("wind_speed_kt", "d"),
    Field("wind_dir_deg", "d"),
    Field("turbulence_norm", "d"),
    Field("temp_c", "d"),
    Field("press_inhg", "d"),
    Field("hground_m", "d"),
    Field("magvar_deg", "d"),
    Field("icing", "I"),
    Field("speedup", "I"),
    Field("freeze", "I"),  # 0x1 master, 0x2 position, 0x4 fuel
    Field("reserved", "I", RESERVED_SPACE),
)

TABLE = StructTable(FIELDS)
SIZE = TABLE.size  # 744

#: Fields FlightGear's output never fills: mask them before comparing its packets.
UNFILLED: tuple[str, ...] = (
    "feed_tank_to",
    "reverse",
    "xfer_pump",
    "cross_feed",
    "comm_1_mhz",
    "comm_2_mhz",
    "nav_1_mhz",
    "nav_2_mhz",
    "reserved",
)

#: Doubles that drive the flight model directly and therefore must be finite.
CONTROLS: tuple[str, ...] = (
    "aileron_norm",
    "elevator_norm",
    "rudder_norm",
    "aileron_trim_norm",
    "elevator_trim_norm",
    "rudder_trim_norm",
    "flaps_norm",
    "spoilers_norm",
    "speedbrake_norm",
    "throttle_norm",
    "mixture_norm",
    "condition_norm",
    "prop_advance_norm",
    "brake_left_norm",
    "brake_right_norm",
    "copilot_brake_left_norm",
    "copilot_brake_right_norm",
    "brake_parking_norm",
)

_D4 = (0.0,) * _E
_OK4 = (1,) * _E
_Z4 = (0,) * _E


@dataclass(frozen=True)
class NetCtrls:
    """One FGNetCtrls v27 packet in FlightGear's units. Arrays are fixed-length tuples.

    Defaults are a serviceable, engines-off aircraft in a standard atmosphere (see module doc for why
    the environment fields need realistic values).
    """

    aileron_norm: float = 0.0
    elevator_norm: float = 0.0
    rudder_norm: float = 0.0
    aileron_trim_norm: float = 0.0
    elevator_trim_norm: float = 0.0
    rudder_trim_norm: float = 0.0
    flaps_norm: float = 0.0
    spoilers_norm: float = 0.0
    speedbrake_norm: float = 0.0
    flaps_power: int = 1
    flap_motor_ok: int = 1
    num_engines: int = MAX_ENGINES
    master_bat: tuple[int, ...] = _Z4
    master_alt: tuple[int, ...] = _Z4
    magnetos: tuple[int, ...] = _Z4
    starter_power: tuple[int, ...] = _Z4
    throttle_norm: tuple[float, ...] = _D4
    mixture_norm: tuple[float, ...] = _D4
    condition_norm: tuple[float, ...] = _D4
    fuel_pump_power: tuple[int, ...] = _Z4
    prop_advance_norm: tuple[float, ...] = _D4
    feed_tank_to: tuple[int, ...] = _Z4
    reverse: tuple[int, ...] = _Z4
    engine_ok: tuple[int, ...] = _OK4
    mag_left_ok: tuple[int, ...] = _OK4
    mag_right_ok: tuple[int, ...] = _OK4
    spark_plugs_ok: tuple[int, ...] = _OK4
    oil_press_status: tuple[int, ...] = _Z4
    fuel_pump_ok: tuple[int, ...] = _OK4
    num_tanks: int = MAX_TANKS
    fuel_selector: tuple[int, ...] = (0,) * _T
    xfer_pump: tuple[int, ...] = (0,) * 5
    cross_feed: int = 0
    brake_left_norm: float = 0.0
    brake_right_norm: float = 0.0
    copilot_brake_left_norm: float = 0.0
    copilot_brake_right_norm: float = 0.0
    brake_parking_norm: float = 0.0
    gear_handle: int = 1
    master_avionics: int = 0
    comm_1_mhz: float = 0.0
    comm_2_mhz: float = 0.0
    nav_1_mhz: float = 0.0
    nav_2_mhz: float = 0.0
    wind_speed_kt: float = 0.0
    wind_dir_deg: float = 0.0
    turbulence_norm: float = 0.0
    temp_c: float = 15.0
    press_inhg: float = 29.92
    hground_m: float = 0.0
    magvar_deg: float = 0.0
    icing: int = 0
    speedup: int = 1
    freeze: int = 0
    reserved: tuple[int, ...] = (0,) * RESERVED_SPACE

    version: ClassVar[int] = VERSION  # not a dataclass field: always 27 on the wire

    def __post_init__(self) -> None:
        TABLE.check_array_lengths(self)
        _check_counts(self.num_engines, self.num_tanks, LocalProtocolError)


check_dataclass_matches(NetCtrls, TABLE, constants=("version",))

_I_ENGINES = TABLE.flat_index("num_engines")
_I_TANKS = TABLE.flat_index("num_tanks")
_VERSION_BYTES = struct.pack(">I", VERSION)
_controls = attrgetter(*CONTROLS)


def encode(msg: NetCtrls) -> bytes:
    """The 744-byte datagram for ``msg`` (LocalProtocolError on bad counts or non-finite controls)."""
    _check_counts(msg.num_engines, msg.num_tanks, LocalProtocolError)
    bad = _nonfinite(dict(zip(CONTROLS, _controls(msg), strict=True)))
    if bad:
        raise LocalProtocolError(f"FGNetCtrls controls must be finite: {bad}")
    try:
        return TABLE.pack(msg)
    except struct.error as exc:
        raise LocalProtocolError(f"FGNetCtrls field out of range for its wire type: {exc}") from exc


def decode(data: bytes) -> NetCtrls:
    """Decode one datagram; anything but a valid v27 packet raises :class:`RemoteProtocolError`."""
    if len(data) != SIZE or data[:4] != _VERSION_BYTES:
        raise_bad_frame(data, "FGNetCtrls", VERSION, SIZE)
    flat = TABLE.unpack_flat(data)
    _check_counts(flat[_I_ENGINES], flat[_I_TANKS], RemoteProtocolError)
    values = TABLE.group(flat)
    bad = _nonfinite({n: values[n] for n in CONTROLS})
    if bad:
        raise RemoteProtocolError(f"FGNetCtrls controls not finite: {bad}")
    del values["version"]
    return NetCtrls(**values)


def masked(msg: NetCtrls) -> NetCtrls:
    """``msg`` with every :data:`UNFILLED` field reset to its default, for comparing FG's output."""
    defaults: dict[str, Any] = {f.name: f.default for f in dataclasses.fields(NetCtrls) if f.name in UNFILLED}
    return dataclasses.replace(msg, **defaults)


def _nonfinite(values: dict[str, Any]) -> dict[str, Any]:
    bad: dict[str, Any] = {}
    for name, value in values.items():
        items = value if isinstance(value, tuple) else (value,)
        if not all(map(math.isfinite, items)):
            bad[name] = value
    return bad


def _check_counts(engines: int, tanks: int, error: type[Exception]) -> None:
    if engines > MAX_ENGINES or tanks > MAX_TANKS:
        raise error(
            f"FGNetCtrls counts out of bounds: num_engines={engines} (max {MAX_ENGINES}), "
            f"num_tanks={tanks} (max {MAX_TANKS})"
        )
