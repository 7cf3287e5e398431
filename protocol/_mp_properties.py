"""The property stream of a FlightGear multiplayer position message (after byte 232).

FlightGear and its peers share one static table of property ids (``sIdPropertyList`` in
``src/MultiPlayer/multiplaymgr.cxx``, 2020.3). :data:`PROPERTIES` restates it as data: id, path,
declared type (decides the v1 word layout) and the v2 transmit encoding. Decoding follows
FlightGear's reader exactly: a word whose high half is non-zero is a v2 short form (id in the high
half); otherwise the id's declared type gives the layout; **an unknown id ends parsing** (the
position is still good). A property that runs past the end of the datagram ends parsing as well.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from protocol.errors import LocalProtocolError

__all__ = ["PROPERTIES", "BY_PATH", "PropValue", "MpProperty", "decode_properties", "encode_properties"]

PropValue = bool | int | float | str

MAX_TEXT_SIZE = 768  # FlightGear truncates strings at 767 bytes on send, caps 768 on receive
PROTOCOL_VERSION_ID = 10
LAUNCHBAR_STATE_ID, LAUNCHBAR_VALUE_ID = 108, 120
LAUNCHBAR_STATES = ("Engaged", "Launching", "Completed", "Disengaged")
BOOLARRAY_BASES = (11000, 11040, 11080)
BOOLARRAY_LAST_BASE = 11080
_SCALE = {"short": 1.0, "norm": 32767.0, "f1": 10.0, "f2": 100.0, "f3": 1000.0, "f4": 10000.0}


@dataclass(frozen=True)
class MpProperty:
    """One row of FlightGear's MP property table.

    Attributes:
        id: the wire id.
        path: the property path relative to the aircraft root (``surface-positions/rudder-pos-norm``).
        type: declared type ``int bool float string``; decides the v1 layout.
        transmit: v2 encoding: ``asis`` (as declared), ``short`` (int16), ``norm`` (x32767),
            ``f1``..``f4`` (x10..x10000), ``boolarray`` (31 bools per word), ``nosend``.
        partition: 1 for the v1 part of a v2 packet (sent first), 2 for the v2-only part.
    """

    id: int
    path: str
    type: str
    transmit: str = "asis"
    partition: int = 1


def _table() -> dict[int, MpProperty]:
    rows: list[MpProperty] = [MpProperty(10, "sim/multiplay/protocol-version", "int", "short")]
    surfaces = ["left-aileron", "right-aileron", "elevator", "rudder", "flap", "speedbrake"]
    rows += [
        MpProperty(100 + i, f"surface-positions/{s}-pos-norm", "float", "norm")
        for i, s in enumerate(surfaces)
    ]
    rows += [
        MpProperty(106, "gear/tailhook/position-norm", "float", "norm"),
        MpProperty(107, "gear/launchbar/position-norm", "float", "norm"),
        MpProperty(108, "gear/launchbar/state", "string", "asis", 2),
        MpProperty(109, "gear/launchbar/holdback-position-norm", "float", "norm"),
        MpProperty(110, "canopy/position-norm", "float", "norm"),
        MpProperty(111, "surface-positions/wing-pos-norm", "float", "norm"),
        MpProperty(112, "surface-positions/wing-fold-pos-norm", "float", "norm"),
        MpProperty(120, "gear/launchbar/state-value", "int", "nosend", 2),
    ]
    for i in range(5):
        rows.append(MpProperty(200 + 10 * i, f"gear/gear[{i}]/compression-norm", "float", "norm"))
        rows.append(MpProperty(201 + 10 * i, f"gear/gear[{i}]/position-norm", "float", "norm"))
    for i in range(10):
        for j, name in enumerate(("n1", "n2", "rpm")):
            rows.append(MpProperty(300 + 10 * i + j, f"engines/engine[{i}]/{name}", "float", "f1"))
    rows += [
        MpProperty(800, "rotors/main/rpm", "float", "f1"),
        MpProperty(801, "rotors/tail/rpm", "float", "f1"),
    ]
    rows += [MpProperty(810 + i, f"rotors/main/blade[{i}]/position-deg", "float", "f3") for i in range(4)]
    rows += [MpProperty(820 + i, f"rotors/main/blade[{i}]/flap-deg", "float", "f3") for i in range(4)]
    rows += [MpProperty(830 + i, f"rotors/tail/blade[{i}]/position-deg", "float", "f3") for i in range(2)]
    rows += _aerotow_rows()
    rows += [
        MpProperty(1001, "controls/flight/slats", "float", "f4"),
        MpProperty(1002, "controls/flight/speedbrake", "float", "f4"),
        MpProperty(1003, "controls/flight/spoilers", "float", "f4"),
        MpProperty(1004, "controls/gear/gear-down", "float", "f4"),
        MpProperty(1005, "controls/lighting/nav-lights", "float", "f3"),
        MpProperty(1006, "controls/armament/station[0]/jettison-all", "bool", "short"),
        MpProperty(1100, "sim/model/variant", "int"),
        MpProperty(1101, "sim/model/livery/file", "string", "asis", 2),
        MpProperty(1200, "environment/wildfire/data", "string", "asis", 2),
        MpProperty(1201, "environment/contrail", "int", "short"),
        MpProperty(1300, "tanker", "int", "short"),
        MpProperty(1400, "scenery/events", "string", "asis", 2),
        MpProperty(1500, "instrumentation/transponder/transmitted-id", "int", "short"),
        MpProperty(1501, "instrumentation/transponder/altitude", "int"),
        MpProperty(1502, "instrumentation/transponder/ident", "bool", "short"),
        MpProperty(1503, "instrumentation/transponder/inputs/mode", "int", "short"),
        MpProperty(1504, "instrumentation/transponder/ground-bit", "bool", "short", 2),
        MpProperty(1505, "instrumentation/transponder/airspeed-kt", "int", "short", 2),
        MpProperty(10001, "sim/multiplay/transmission-freq-hz", "string", "nosend", 2),
        MpProperty(10002, "sim/multiplay/chat", "string", "asis", 2),
    ]
    rows += [
        MpProperty(10100 + i, f"sim/multiplay/generic/string[{i}]", "string", "asis", 2) for i in range(20)
    ]
    rows += [MpProperty(10200 + i, f"sim/multiplay/generic/float[{i}]", "float") for i in range(40)]
    rows += [MpProperty(10300 + i, f"sim/multiplay/generic/int[{i}]", "int") for i in range(20)]
    rows += [MpProperty(10500 + i, f"sim/multiplay/generic/short[{i}]", "int", "short", 2) for i in range(80)]
    rows += _bool_rows()
    rows.append(MpProperty(11990, "sim/multiplay/mp-clock-mode", "int", "short", 2))
    rows += [
        MpProperty(12000 + i, f"sim/multiplay/emesary/bridge[{i}]", "string", "asis", 2) for i in range(30)
    ]
    rows += [
        MpProperty(12200 + i, f"sim/multiplay/emesary/bridge-type[{i}]", "int", "short", 2) for i in range(30)
    ]
    rows += [
        MpProperty(13000, "sim/model/fallback-model-index", "int", "short", 2),
        MpProperty(13001, "sim/multiplay/comm-transmit-frequency-hz", "int", "asis", 2),
        MpProperty(13002, "sim/multiplay/comm-transmit-power-norm", "int", "norm", 2),
    ]
    return {row.id: row for row in rows}


def _aerotow_rows() -> list[MpProperty]:
    base = "sim/hitches/aerotow/"
    floats = {
        900: "tow/length",
        901: "tow/elastic-constant",
        902: "tow/weight-per-m-kg-m",
        903: "tow/dist",
        906: "tow/brake-force",
        907: "tow/end-force-x",
        908: "tow/end-force-y",
        909: "tow/end-force-z",
        931: "speed-in-tow-direction",
        933: "local-pos-x",
        934: "local-pos-y",
        935: "local-pos-z",
    }
    rows = [MpProperty(i, base + p, "float") for i, p in floats.items()]
    rows += [
        MpProperty(904, base + "tow/connected-to-property-node", "bool"),
        MpProperty(905, base + "tow/connected-to-ai-or-mp-callsign", "string", "asis", 2),
        MpProperty(930, base + "is-slave", "bool"),
        MpProperty(932, base + "open", "bool"),
    ]
    return rows


def _bool_rows() -> list[MpProperty]:
    """generic/bool[0..92] in three 31-bit blocks; FG's quirk: 11051 is bool[91], 11091 is bool[92]."""
    index = {**{11000 + b: b for b in range(31)}}
    index.update({11040 + b: 31 + b for b in range(11)})
    index.update({11051: 91, **{11052 + b: 42 + b for b in range(19)}})
    index.update({11080 + b: 61 + b for b in range(11)})
    index.update({11091: 92, **{11092 + b: 72 + b for b in range(19)}})
    return [
        MpProperty(i, f"sim/multiplay/generic/bool[{n}]", "bool", "boolarray", 2) for i, n in index.items()
    ]


#: FlightGear's MP property table, keyed by id.
PROPERTIES: dict[int, MpProperty] = _table()
#: The same rows keyed by path.
BY_PATH: dict[str, MpProperty] = {row.path: row for row in PROPERTIES.values()}


# ---------------------------------------------------------------------------------------------
# Encoding


def encode_properties(values: Mapping[int, PropValue], protocol_version: int) -> bytes:
    """The property words for ``values`` (keyed by id), in FlightGear's send order.

    Order: partition 1 (v1 ids and id 10) by id, then partition 2 by id, then the bool-array words.
    Version 1 leaves out id 10 and encodes every property by its declared type.
    """
    unknown = sorted(set(values) - PROPERTIES.keys())
    if unknown:
        raise LocalProtocolError(f"not FlightGear MP property ids: {unknown}")
    v2 = protocol_version > 1
    out: list[bytes] = []
    masks: dict[int, int] = {}
    rows = sorted((PROPERTIES[i] for i in values), key=lambda r: (r.partition if v2 else 1, r.id))
    for row in rows:
        value = values[row.id]
        if row.transmit == "boolarray":
            base = BOOLARRAY_BASES[(row.id - BOOLARRAY_BASES[0]) // 40]
            masks[base] = masks.get(base, 0) | (int(bool(value)) << (row.id - base))
        elif (row.transmit == "nosend" and v2) or (row.id == PROTOCOL_VERSION_ID and not v2):
            continue
        else:
            out.append(_encode_one(row, value, v2))
    out += [struct.pack(">II", base, mask) for base, mask in sorted(masks.items())]
    return b"".join(out)


def _encode_one(row: MpProperty, value: PropValue, v2: bool) -> bytes:
    if v2 and row.id == LAUNCHBAR_STATE_ID:
        return _shortint(LAUNCHBAR_VALUE_ID, _launchbar_value(value))
    if v2 and row.transmit in _SCALE:
        return _shortint(row.id, _scaled_short(row, value))
    if row.type == "string":
        return _encode_string(row, value, v2)
    if row.type == "float":
        return struct.pack(">If", row.id, _as_float(row, value))
    return struct.pack(">Ii", row.id, _as_int(row, value, -(2**31), 2**31 - 1))


def _shortint(prop_id: int, value: int) -> bytes:
    return struct.pack(">I", (prop_id << 16) | (value & 0xFFFF))


def _scaled_short(row: MpProperty, value: PropValue) -> int:
    if row.transmit == "short" or row.type != "float":
        return _as_int(row, value, -32767, 32767)
    # FlightGear: product rounded to float, saturated at +-32767, truncated toward zero.
    scaled = struct.unpack(">f", struct.pack(">f", _as_float(row, value) * _SCALE[row.transmit]))[0]
    return int(max(-32767.0, min(32767.0, scaled)))


def _encode_string(row: MpProperty, value: PropValue, v2: bool) -> bytes:
    if not isinstance(value, str):
        raise LocalProtocolError(f"MP property {row.id} ({row.path}) needs a string, got {value!r}")
    raw = value.encode("utf-8", "surrogateescape")
    if len(raw) >= MAX_TEXT_SIZE:
        raise LocalProtocolError(
            f"MP property {row.id} ({row.path}): {len(raw)} bytes, max {MAX_TEXT_SIZE - 1}"
        )
    if not raw:
        return struct.pack(">II", row.id, 0)  # FlightGear sends an empty string as the v1 pair
    if v2:
        return struct.pack(">I", (row.id << 16) | len(raw)) + raw  # unpadded: later words unaligned
    # v1: one sign-extended int8 word per character, then zero words to a multiple of 4 characters.
    chars = struct.pack(f">{len(raw)}i", *(b - 256 if b > 127 else b for b in raw))
    return struct.pack(">II", row.id, len(raw)) + chars + b"\0\0\0\0" * (-len(raw) % 4)


def _launchbar_value(value: PropValue) -> int:
    if value not in LAUNCHBAR_STATES:
        raise LocalProtocolError(f"gear/launchbar/state must be one of {LAUNCHBAR_STATES}, got {value!r}")
    return LAUNCHBAR_STATES.index(str(value))


def _as_float(row: MpProperty, value: PropValue) -> float:
    if isinstance(value, str) or not math.isfinite(value):
        raise LocalProtocolError(f"MP property {row.id} ({row.path}) needs a finite number, got {value!r}")
    if abs(value) > 3.4028234663852886e38:
        raise LocalProtocolError(f"MP property {row.id} ({row.path}): {value!r} does not fit a float32")
    return float(value)


def _as_int(row: MpProperty, value: PropValue, lo: int, hi: int) -> int:
    if isinstance(value, str) or not float(value).is_integer() or not lo <= value <= hi:
        raise LocalProtocolError(
            f"MP property {row.id} ({row.path}) needs a whole number in [{lo}, {hi}], got {value!r}"
        )
    return int(value)


# ---------------------------------------------------------------------------------------------
# Decoding


class _Stop(Exception):
    """Parsing ends here (unknown id or a property running past the end): not an error."""


def decode_properties(data: bytes) -> tuple[tuple[tuple[int, PropValue], ...], int]:
    """Parse a property stream the way FlightGear does.

    Returns ``((id, value), ...)`` and the number of bytes consumed; parsing stops (without error)
    at an unknown id or at a property that does not fit, leaving ``data[consumed:]`` unparsed.
    """
    out: list[tuple[int, PropValue]] = []
    pos = 0
    while pos + 4 <= len(data):
        try:
            pos = _decode_one(data, pos, out)
        except _Stop:
            break
    return tuple(out), pos


def _word(data: bytes, pos: int) -> int:
    if pos + 4 > len(data):
        raise _Stop
    value: int = struct.unpack_from(">I", data, pos)[0]
    return value


def _decode_one(data: bytes, pos: int, out: list[tuple[int, PropValue]]) -> int:
    word = _word(data, pos)
    short = bool(word & 0xFFFF0000)
    prop_id, low = (word >> 16, _int16(word & 0xFFFF)) if short else (word, 0)
    row = PROPERTIES.get(prop_id)
    if row is None:
        raise _Stop
    pos += 4
    if row.id == LAUNCHBAR_VALUE_ID:  # FG re-reads the id word's low half, short form or not
        low = _int16(word & 0xFFFF)
        state = LAUNCHBAR_STATES[low] if 0 <= low < 4 else ""
        out.append((LAUNCHBAR_STATE_ID, state))
        return pos
    if row.type == "bool" and BOOLARRAY_BASES[0] <= row.id <= BOOLARRAY_LAST_BASE:
        mask = _word(data, pos)
        out.extend((row.id + b, bool(mask >> b & 1)) for b in range(31) if row.id + b in PROPERTIES)
        return pos + 4
    if row.type == "string":
        return _decode_string(data, pos, row, short, low, out)
    if short:
        out.append((row.id, _short_value(row, low)))
        return pos
    raw = _word(data, pos)
    if row.type == "float":
        out.append((row.id, struct.unpack(">f", raw.to_bytes(4, "big"))[0]))
    elif row.type == "bool":
        out.append((row.id, raw != 0))
    else:
        out.append((row.id, _int32(raw)))
    return pos + 4


def _short_value(row: MpProperty, low: int) -> PropValue:
    if row.type == "float":
        scale = _SCALE.get(row.transmit)
        return low / scale if scale and row.transmit != "short" else 0.0
    return bool(low) if row.type == "bool" else low


def _decode_string(
    data: bytes, pos: int, row: MpProperty, short: bool, low: int, out: list[tuple[int, PropValue]]
) -> int:
    if short:  # v2: raw bytes, no padding
        length = low & 0xFFFF
        if pos + length > len(data):
            raise _Stop
        out.append((row.id, data[pos : pos + length].decode("utf-8", "surrogateescape")))
        return pos + length
    length = min(_word(data, pos), MAX_TEXT_SIZE)  # v1: one word per character, padded to 4 words
    pos += 4
    words = length + (-length % 4)
    if pos + 4 * words > len(data):
        raise _Stop
    chars = bytes(data[pos + 4 * i + 3] for i in range(length))
    out.append((row.id, chars.decode("utf-8", "surrogateescape")))
    return pos + 4 * words


def _int16(value: int) -> int:
    return value - 0x10000 if value & 0x8000 else value


def _int32(value: int) -> int:
    return value - 0x100000000 if value & 0x80000000 else value


def property_ids(keys: Iterable[int | str]) -> dict[int | str, int]:
    """Map ids or paths to ids (LocalProtocolError for anything not in FlightGear's table)."""
    ids: dict[int | str, int] = {}
    for key in keys:
        row = PROPERTIES.get(key) if isinstance(key, int) else BY_PATH.get(key.lstrip("/"))
        if row is None:
            raise LocalProtocolError(f"not a FlightGear MP property id or path: {key!r}")
        ids[key] = row.id
    return ids
