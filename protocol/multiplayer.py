"""FlightGear multiplayer (MP) position messages, v1 and v2, as FlightGear 2020.3 writes and reads them.

A datagram is a 32-byte header (``T_MsgHdr``), a 200-byte position body (``T_PositionMsg``) and a
property stream (:mod:`protocol._mp_properties`). Everything is big-endian XDR-style words.

* Position: **ECEF WGS-84 metres** of the geodetic position (via ``pymap3d``).
* Orientation: an angle-axis vector (axis x angle, rad) of the body attitude relative to ECEF,
  ``q = qz(lon) qy(-pi/2 - lat) qz(heading) qy(pitch) qx(roll)``; computed in float32 like FlightGear.
* Velocities: **body axes**, m/s and rad/s (FlightGear's header comments say ECEF; its code does not).

Rules enforced (FlightGear's receiver in brackets):

* Callsign at most 7 bytes (8 with the NUL) -> :class:`LocalProtocolError` on encode.
* Decode: magic ``0x46474653`` and version ``0x00010001`` exact, ``MsgLen`` equal to the datagram
  length, a datagram longer than 32 bytes and at most 1200 [all: FG stops reading for that frame; it
  truncates longer ones to its 1200-byte buffer, so their MsgLen cannot match]; a position message
  needs MsgId 7 and at least 232 bytes [FG ignores shorter ones]; any NaN or inf in the motion data
  [FG drops the position on NaN; we also refuse inf] -> :class:`RemoteProtocolError`.
* Properties: an unknown id (or one running past the end) ends parsing; the position is still used,
  the unparsed tail is kept in :attr:`PositionMessage.unparsed`. A pad word that is neither 0 nor the
  v2 magic is an old 32-bit client: properties then start at the pad word if that parses fully.
* Encode refuses packets above FlightGear's 1200-byte receive buffer (they would be truncated there).

Decoding arbitrary bytes raises only :class:`RemoteProtocolError`.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping
from dataclasses import dataclass

from protocol._mp_attitude import (
    Vec3,
    ecef_to_geodetic,
    euler_from_orientation,
    geodetic_to_ecef,
    orientation_from_euler,
)
from protocol._mp_properties import PROPERTIES, PropValue, decode_properties, encode_properties, property_ids
from protocol._struct_table import Field, StructTable
from protocol.errors import LocalProtocolError, RemoteProtocolError

__all__ = [
    "CHAT_MSG_ID",
    "HEADER",
    "MAGIC",
    "POSITION",
    "POS_DATA_ID",
    "PROTO_VER",
    "Header",
    "PositionMessage",
    "decode",
    "decode_header",
    "encode",
    "encode_header",
    "geodetic_to_ecef",
    "ecef_to_geodetic",
    "euler_from_orientation",
    "orientation_from_euler",
    "position_message",
]

MAGIC = 0x46474653  # "FGFS"
PROTO_VER = 0x00010001
CHAT_MSG_ID = 1
POS_DATA_ID = 7
V2_PAD_MAGIC = 0x1FACE002
MAX_PACKET_SIZE = 1200
MAX_CALLSIGN_LEN = 8  # bytes including the NUL
MAX_MODEL_NAME_LEN = 96
DEFAULT_RANGE_NM = 100

#: ``T_MsgHdr``, 32 bytes.
HEADER = StructTable(
    (
        Field("magic", "I"),
        Field("version", "I"),
        Field("msg_id", "I"),
        Field("msg_len", "I"),
        Field("requested_range_word", "I"),  # shortints32(0, visibility-range-nm)
        Field("reply_port", "I"),
        Field("callsign_raw", "s", MAX_CALLSIGN_LEN),
    )
)

#: ``T_PositionMsg``, 200 bytes after the header.
POSITION = StructTable(
    (
        Field("model_raw", "s", MAX_MODEL_NAME_LEN),
        Field("time_s", "d"),
        Field("lag_s", "d"),
        Field("position_ecef_m", "d", 3),
        Field("orientation_rad", "f", 3),
        Field("linear_vel_body_mps", "f", 3),
        Field("angular_vel_body_radps", "f", 3),
        Field("linear_accel_body_mps2", "f", 3),
        Field("angular_accel_body_radps2", "f", 3),
        Field("pad", "I"),
    )
)
MIN_POSITION_LEN = HEADER.size + POSITION.size  # 232
_MOTION = (
    "time_s",
    "lag_s",
    "position_ecef_m",
    "orientation_rad",
    "linear_vel_body_mps",
    "angular_vel_body_radps",
    "linear_accel_body_mps2",
    "angular_accel_body_radps2",
)

_ZERO: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Header:
    """The MP header: message id and length, requested range, reply port, callsign."""

    msg_id: int
    msg_len: int
    callsign: str
    requested_range_nm: int = DEFAULT_RANGE_NM
    reply_port: int = 0


@dataclass(frozen=True)
class PositionMessage:
    """One MP position message (MsgId 7).

    Attributes:
        callsign: at most 7 bytes.
        model_path: ``/sim/model/path`` of the sender, e.g. ``Aircraft/c172p/Models/c172p.xml``.
        time_s: the sender's MP clock; lag_s: FlightGear sends 1/tx-rate.
        position_ecef_m: WGS-84 ECEF position. orientation_rad: angle-axis vector relative to ECEF.
        linear_vel_body_mps, angular_vel_body_radps, linear_accel_body_mps2, angular_accel_body_radps2:
            body-axis motion (FlightGear sends zero accelerations).
        properties: ``(id, value)`` pairs in wire order (see :data:`protocol._mp_properties.PROPERTIES`).
        protocol_version: 2 writes the v2 pad magic and v2 encodings; 1 writes pad 0 and v1 words.
        unparsed: property bytes after the point where parsing stopped (decode only).
    """

    callsign: str
    model_path: str
    time_s: float
    lag_s: float
    position_ecef_m: Vec3
    orientation_rad: Vec3
    linear_vel_body_mps: Vec3 = _ZERO
    angular_vel_body_radps: Vec3 = _ZERO
    linear_accel_body_mps2: Vec3 = _ZERO
    angular_accel_body_radps2: Vec3 = _ZERO
    properties: tuple[tuple[int, PropValue], ...] = ()
    protocol_version: int = 2
    requested_range_nm: int = DEFAULT_RANGE_NM
    reply_port: int = 0
    unparsed: bytes = b""

    def geodetic(self) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_m) of :attr:`position_ecef_m` on WGS-84."""
        return ecef_to_geodetic(self.position_ecef_m)

    def euler_deg(self) -> tuple[float, float, float]:
        """(roll_deg, pitch_deg, heading_deg) relative to the local horizon; heading in [0, 360)."""
        lat_deg, lon_deg, _ = self.geodetic()
        return euler_from_orientation(lat_deg, lon_deg, self.orientation_rad)

    def property_values(self) -> dict[str, PropValue]:
        """The properties keyed by FlightGear path (the last value wins if an id repeats)."""
        return {PROPERTIES[i].path: v for i, v in self.properties}


# ---------------------------------------------------------------------------------------------
# Header


def encode_header(
    msg_id: int, msg_len: int, callsign: str, requested_range_nm: int = DEFAULT_RANGE_NM, reply_port: int = 0
) -> bytes:
    """The 32-byte header (LocalProtocolError for a callsign over 7 bytes)."""
    raw = callsign.encode("utf-8")
    if len(raw) >= MAX_CALLSIGN_LEN or b"\0" in raw:
        raise LocalProtocolError(f"callsign {callsign!r}: at most {MAX_CALLSIGN_LEN - 1} bytes, no NUL")
    if not -32767 <= requested_range_nm <= 32767:
        raise LocalProtocolError(f"requested_range_nm {requested_range_nm} outside +-32767")
    return HEADER.struct.pack(MAGIC, PROTO_VER, msg_id, msg_len, requested_range_nm & 0xFFFF, reply_port, raw)


def decode_header(data: bytes) -> Header:
    """Check and decode the header of a datagram (RemoteProtocolError if FlightGear would drop it)."""
    if len(data) <= HEADER.size:
        raise RemoteProtocolError(f"MP datagram of {len(data)} bytes: must be longer than the 32-byte header")
    magic, version, msg_id, msg_len, range_word, reply_port, raw = HEADER.struct.unpack_from(data)
    if magic != MAGIC:
        raise RemoteProtocolError(f"MP magic: expected {MAGIC:#010x}, got {magic:#010x}")
    if version != PROTO_VER:
        raise RemoteProtocolError(f"MP version: expected {PROTO_VER:#010x}, got {version:#010x}")
    if msg_len != len(data):
        raise RemoteProtocolError(f"MP MsgLen {msg_len} does not match the datagram length {len(data)}")
    low = range_word & 0xFFFF
    return Header(
        msg_id,
        msg_len,
        _cstr(raw[: MAX_CALLSIGN_LEN - 1]),
        low - 0x10000 if low & 0x8000 else low,
        reply_port,
    )


def _cstr(raw: bytes) -> str:
    return raw.split(b"\0", 1)[0].decode("utf-8", "surrogateescape")


# ---------------------------------------------------------------------------------------------
# Position message


def encode(msg: PositionMessage) -> bytes:
    """The datagram for ``msg`` (LocalProtocolError for anything FlightGear could not read back)."""
    _check_motion(msg, LocalProtocolError)
    model = msg.model_path.encode("utf-8")
    if len(model) >= MAX_MODEL_NAME_LEN or b"\0" in model:
        raise LocalProtocolError(f"model path: at most {MAX_MODEL_NAME_LEN - 1} bytes, got {len(model)}")
    if msg.protocol_version not in (1, 2):
        raise LocalProtocolError(f"protocol_version must be 1 or 2, got {msg.protocol_version}")
    values = dict(msg.properties)
    if msg.protocol_version == 2:
        values.setdefault(10, 2)
    props = encode_properties(values, msg.protocol_version)
    pad = V2_PAD_MAGIC if msg.protocol_version == 2 else 0
    try:
        body = POSITION.struct.pack(
            model,
            msg.time_s,
            msg.lag_s,
            *msg.position_ecef_m,
            *msg.orientation_rad,
            *msg.linear_vel_body_mps,
            *msg.angular_vel_body_radps,
            *msg.linear_accel_body_mps2,
            *msg.angular_accel_body_radps2,
            pad,
        )
    except struct.error as exc:
        raise LocalProtocolError(f"MP position field out of range: {exc}") from exc
    length = MIN_POSITION_LEN + len(props)
    if length > MAX_PACKET_SIZE:
        raise LocalProtocolError(
            f"MP packet of {length} bytes exceeds FlightGear's {MAX_PACKET_SIZE}-byte buffer"
        )
    head = encode_header(POS_DATA_ID, length, msg.callsign, msg.requested_range_nm, msg.reply_port)
    return head + body + props


def decode(data: bytes) -> PositionMessage:
    """Decode a position datagram as FlightGear reads it; only RemoteProtocolError on bad input."""
    data = bytes(data)  # any bytes-like buffer; the unparsed tail is returned as bytes
    if len(data) > MAX_PACKET_SIZE:
        raise RemoteProtocolError(
            f"MP datagram of {len(data)} bytes: FlightGear's {MAX_PACKET_SIZE}-byte buffer would truncate it"
        )
    header = decode_header(data)
    if header.msg_id != POS_DATA_ID:
        raise RemoteProtocolError(f"MP MsgId {header.msg_id} is not a position message ({POS_DATA_ID})")
    if len(data) < MIN_POSITION_LEN:
        raise RemoteProtocolError(f"MP position message of {len(data)} bytes: needs {MIN_POSITION_LEN}")
    body = POSITION.unpack(data[HEADER.size : MIN_POSITION_LEN])
    pad = body.pop("pad")
    start = _properties_start(data, pad)
    pairs, used = decode_properties(data[start:])
    msg = PositionMessage(
        callsign=header.callsign,
        model_path=_cstr(body.pop("model_raw")),
        properties=pairs,
        protocol_version=2 if pad == V2_PAD_MAGIC else 1,
        requested_range_nm=header.requested_range_nm,
        reply_port=header.reply_port,
        unparsed=data[start + used :],
        **body,
    )
    _check_motion(msg, RemoteProtocolError)
    return msg


def _properties_start(data: bytes, pad: int) -> int:
    """Where the property stream starts: after the pad, or at it for an old 32-bit sender."""
    if pad in (0, V2_PAD_MAGIC):
        return MIN_POSITION_LEN
    at_pad = MIN_POSITION_LEN - 4
    _, used = decode_properties(data[at_pad:])
    return at_pad if at_pad + used == len(data) else MIN_POSITION_LEN


def _check_motion(msg: PositionMessage, error: type[Exception]) -> None:
    for name in _MOTION:
        value = getattr(msg, name)
        items = value if isinstance(value, tuple) else (value,)
        if len(items) != (1 if name in ("time_s", "lag_s") else 3):
            raise error(f"MP {name} must have {'1' if name.endswith('_s') else '3'} values, got {value!r}")
        try:
            finite = all(map(math.isfinite, items))
        except TypeError:
            raise error(f"MP {name} must be numbers, got {value!r}") from None
        if not finite:
            raise error(f"MP {name} is not finite: {value!r}")


def position_message(
    callsign: str,
    model_path: str,
    time_s: float,
    lat_deg: float,
    lon_deg: float,
    alt_m: float,
    roll_deg: float,
    pitch_deg: float,
    heading_deg: float,
    u_mps: float = 0.0,
    v_mps: float = 0.0,
    w_mps: float = 0.0,
    p_radps: float = 0.0,
    q_radps: float = 0.0,
    r_radps: float = 0.0,
    lag_s: float = 0.1,
    properties: Mapping[int | str, PropValue] | None = None,
    protocol_version: int = 2,
) -> bytes:
    """The datagram FlightGear would send for an aircraft at this place and attitude.

    ``properties`` are keyed by MP id or FlightGear path (``"surface-positions/rudder-pos-norm"``).
    Velocities are body axes (u forward, v right, w down; p, q, r roll/pitch/yaw rates).
    """
    ids = property_ids(properties or {})
    msg = PositionMessage(
        callsign=callsign,
        model_path=model_path,
        time_s=time_s,
        lag_s=lag_s,
        position_ecef_m=geodetic_to_ecef(lat_deg, lon_deg, alt_m),
        orientation_rad=orientation_from_euler(lat_deg, lon_deg, roll_deg, pitch_deg, heading_deg),
        linear_vel_body_mps=(u_mps, v_mps, w_mps),
        angular_vel_body_radps=(p_radps, q_radps, r_radps),
        properties=tuple((ids[k], v) for k, v in (properties or {}).items()),
        protocol_version=protocol_version,
    )
    return encode(msg)
