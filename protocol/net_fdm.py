"""FGNetFDM version 24 (FlightGear ``--native-fdm``, JSBSim ``<output type="FLIGHTGEAR">``): 408 bytes.

Layout (FlightGear 2020.3 ``src/Network/net_fdm.hxx``, JSBSim ``src/input_output/net_fdm.hxx``,
checked with ``offsetof`` and on the wire): every field big-endian, f64 fully byte-reversed, four pad
bytes after ``version`` (FlightGear sends zeros there). :data:`FIELDS` is the only description of the
layout; the struct, the offsets and the packing are derived from it.

Rules this codec enforces (FlightGear's own reader in brackets):

* ``version`` must be 24 [FG logs and drops the packet] -> :class:`RemoteProtocolError` naming the
  expected and received version. The version is checked before the length, so a 552-byte v25 packet
  is reported as "version 25", not as "too long".
* Length must be exactly 408 bytes. Shorter -> ``RemoteProtocolError`` [FG drops it silently].
  **Longer -> ``RemoteProtocolError`` as well** [FG truncates and accepts]: we are stricter on
  purpose, because a longer datagram is always a different struct or a framing bug on the peer, and
  accepting it would hide both.
* ``num_engines`` <= 4, ``num_tanks`` <= 4, ``num_wheels`` <= 3. FG loops to the packet's counts with
  no bound check; from a peer a larger count is a ``RemoteProtocolError``, on encode a
  :class:`LocalProtocolError`.
* NaN/inf: a frame whose position or attitude (``lon_rad lat_rad alt_m phi_rad theta_rad psi_rad``) is
  not finite cannot be placed, so decode rejects it (``RemoteProtocolError``) and encode refuses to
  send it (``LocalProtocolError``). Every other field passes NaN through unchanged (FG copies it to
  its properties; a NaN ``alpha`` at zero airspeed is not a broken packet).

Peer quirks (JSBSim's FGOutputFG; see ``tests/vectors/PROVENANCE.md``): ``fuel_quantity_gal`` holds
**lbs**, ``gear_compression_norm`` holds compression length in **ft**, ``rudder_norm`` is not negated,
``slip_deg`` is sideslip beta in degrees, ``cur_time_s`` is 1234567890 unless a ``<time>`` element is
given, and ``egt_degf`` is not the EGT (a constant in JSBSim 1.3.3). FlightGear's own output sends
``beta_rad`` = 0 always.

Decoding arbitrary bytes raises only :class:`RemoteProtocolError`.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable
from dataclasses import dataclass
from typing import ClassVar

from protocol._struct_table import Field, StructTable, check_dataclass_matches, pad, raise_bad_frame
from protocol.errors import LocalProtocolError, RemoteProtocolError

__all__ = [
    "FIELDS",
    "MAX_ENGINES",
    "MAX_TANKS",
    "MAX_WHEELS",
    "SIZE",
    "TABLE",
    "VERSION",
    "NetFDM",
    "decode",
    "encode",
]

VERSION = 24
MAX_ENGINES = 4
MAX_TANKS = 4
MAX_WHEELS = 3

_E, _T, _W = MAX_ENGINES, MAX_TANKS, MAX_WHEELS

#: The wire layout, in order. Names carry their units (FlightGear's meaning of the field).
FIELDS: tuple[Field, ...] = (
    Field("version", "I"),
    pad(4),
    Field("lon_rad", "d"),
    Field("lat_rad", "d"),  # geodetic
    Field("alt_m", "d"),  # above sea level
    Field("agl_m", "f"),
    Field("phi_rad", "f"),
    Field("theta_rad", "f"),
    Field("psi_rad", "f"),
    Field("alpha_rad", "f"),
    Field("beta_rad", "f"),
    Field("phidot_radps", "f"),
    Field("thetadot_radps", "f"),
    Field("psidot_radps", "f"),
    Field("vcas_kt", "f"),
    Field("climb_rate_fps", "f"),
    Field("v_north_fps", "f"),
    Field("v_east_fps", "f"),
    Field("v_down_fps", "f"),
    Field("v_body_u_fps", "f"),
    Field("v_body_v_fps", "f"),
    Field("v_body_w_fps", "f"),
    Field("a_x_pilot_fps2", "f"),
    Field("a_y_pilot_fps2", "f"),
    Field("a_z_pilot_fps2", "f"),
    Field("stall_warning_norm", "f"),
    Field("slip_deg", "f"),
    Field("num_engines", "I"),
    Field("eng_state", "I", _E),  # 0 off, 1 cranking, 2 running
    Field("rpm", "f", _E),
    Field("fuel_flow_gph", "f", _E),
    Field("fuel_px_psi", "f", _E),
    Field("egt_degf", "f", _E),
    Field("cht_degf", "f", _E),
    Field("mp_osi_inhg", "f", _E),
    Field("tit_degf", "f", _E),
    Field("oil_temp_degf", "f", _E),
    Field("oil_px_psi", "f", _E),
    Field("num_tanks", "I"),
    Field("fuel_quantity_gal", "f", _T),  # US gal from FG, lbs from JSBSim
    Field("num_wheels", "I"),
    Field("wow", "I", _W),
    Field("gear_pos_norm", "f", _W),
    Field("gear_steer_norm", "f", _W),
    Field("gear_compression_norm", "f", _W),  # ft from JSBSim
    Field("cur_time_s", "I"),  # unix time
    Field("warp_s", "i"),
    Field("visibility_m", "f"),
    Field("elevator_norm", "f"),
    Field("elevator_trim_tab_norm", "f"),
    Field("left_flap_norm", "f"),
    Field("right_flap_norm", "f"),
    Field("left_aileron_norm", "f"),
    Field("right_aileron_norm", "f"),
    Field("rudder_norm", "f"),
    Field("nose_wheel_norm", "f"),
    Field("speedbrake_norm", "f"),
    Field("spoilers_norm", "f"),
)

TABLE = StructTable(FIELDS)
SIZE = TABLE.size  # 408

_F4 = (0.0,) * _E
_I4 = (0,) * _E


@dataclass(frozen=True, slots=True)
class NetFDM:
    """One FGNetFDM v24 frame in FlightGear's units (see :data:`FIELDS` for the order on the wire).

    Arrays are tuples of fixed length (4 per engine, 4 per tank, 3 per wheel); only the first
    ``num_*`` entries are meaningful. Counts default to FlightGear's own (4, 4, 3). ``version`` is
    the class's, not a field: it is always 24 on the wire.
    """

    version: ClassVar[int] = VERSION

    lon_rad: float = 0.0
    lat_rad: float = 0.0
    alt_m: float = 0.0
    agl_m: float = 0.0
    phi_rad: float = 0.0
    theta_rad: float = 0.0
    psi_rad: float = 0.0
    alpha_rad: float = 0.0
    beta_rad: float = 0.0
    phidot_radps: float = 0.0
    thetadot_radps: float = 0.0
    psidot_radps: float = 0.0
    vcas_kt: float = 0.0
    climb_rate_fps: float = 0.0
    v_north_fps: float = 0.0
    v_east_fps: float = 0.0
    v_down_fps: float = 0.0
    v_body_u_fps: float = 0.0
    v_body_v_fps: float = 0.0
    v_body_w_fps: float = 0.0
    a_x_pilot_fps2: float = 0.0
    a_y_pilot_fps2: float = 0.0
    a_z_pilot_fps2: float = 0.0
    stall_warning_norm: float = 0.0
    slip_deg: float = 0.0
    num_engines: int = MAX_ENGINES
    eng_state: tuple[int, ...] = _I4
    rpm: tuple[float, ...] = _F4
    fuel_flow_gph: tuple[float, ...] = _F4
    fuel_px_psi: tuple[float, ...] = _F4
    egt_degf: tuple[float, ...] = _F4
    cht_degf: tuple[float, ...] = _F4
    mp_osi_inhg: tuple[float, ...] = _F4
    tit_degf: tuple[float, ...] = _F4
    oil_temp_degf: tuple[float, ...] = _F4
    oil_px_psi: tuple[float, ...] = _F4
    num_tanks: int = MAX_TANKS
    fuel_quantity_gal: tuple[float, ...] = (0.0,) * _T
    num_wheels: int = MAX_WHEELS
    wow: tuple[int, ...] = (0,) * _W
    gear_pos_norm: tuple[float, ...] = (0.0,) * _W
    gear_steer_norm: tuple[float, ...] = (0.0,) * _W
    gear_compression_norm: tuple[float, ...] = (0.0,) * _W
    cur_time_s: int = 0
    warp_s: int = 0
    visibility_m: float = 0.0
    elevator_norm: float = 0.0
    elevator_trim_tab_norm: float = 0.0
    left_flap_norm: float = 0.0
    right_flap_norm: float = 0.0
    left_aileron_norm: float = 0.0
    right_aileron_norm: float = 0.0
    rudder_norm: float = 0.0
    nose_wheel_norm: float = 0.0
    speedbrake_norm: float = 0.0
    spoilers_norm: float = 0.0

    def __post_init__(self) -> None:
        TABLE.check_array_lengths(self)
        _check_counts(self.num_engines, self.num_tanks, self.num_wheels, LocalProtocolError)


check_dataclass_matches(NetFDM, TABLE, constants=("version",))

_PLACEMENT = ("lon_rad", "lat_rad", "alt_m", "phi_rad", "theta_rad", "psi_rad")


def encode(msg: NetFDM) -> bytes:
    """The 408-byte datagram for ``msg`` (LocalProtocolError on counts above the bounds, a
    non-finite position/attitude or a value out of range for its wire type)."""
    _check_counts(msg.num_engines, msg.num_tanks, msg.num_wheels, LocalProtocolError)
    placement = {name: getattr(msg, name) for name in _PLACEMENT}
    if not _all_finite(placement.values()):
        raise LocalProtocolError(f"FGNetFDM position/attitude must be finite: {placement}")
    try:
        return TABLE.pack(msg)
    except (struct.error, OverflowError) as exc:  # OverflowError: a finite double beyond float32
        raise LocalProtocolError(f"FGNetFDM field out of range for its wire type: {exc}") from exc


def decode(data: bytes) -> NetFDM:
    """Decode one datagram; anything but a valid v24 frame raises RemoteProtocolError."""
    if len(data) != SIZE:
        raise_bad_frame(data, "FGNetFDM", VERSION, SIZE)
    values = TABLE.unpack(data)
    version = values.pop("version")
    if version != VERSION:
        raise RemoteProtocolError(f"FGNetFDM version: expected {VERSION}, got {version}")
    _check_counts(values["num_engines"], values["num_tanks"], values["num_wheels"], RemoteProtocolError)
    placement = {name: values[name] for name in _PLACEMENT}
    if not _all_finite(placement.values()):
        raise RemoteProtocolError(f"FGNetFDM position/attitude not finite: {placement}")
    return NetFDM(**values)


def _all_finite(values: Iterable[float]) -> bool:
    return all(map(math.isfinite, values))


def _check_counts(engines: int, tanks: int, wheels: int, error: type[Exception]) -> None:
    if engines > MAX_ENGINES or tanks > MAX_TANKS or wheels > MAX_WHEELS:
        raise error(
            f"FGNetFDM counts out of bounds: num_engines={engines} (max {MAX_ENGINES}), "
            f"num_tanks={tanks} (max {MAX_TANKS}), num_wheels={wheels} (max {MAX_WHEELS})"
        )
