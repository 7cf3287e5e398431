"""The second controls input: FGNetCtrls v27, what FlightGear sends with ``--native-ctrls=socket,out``.

A FlightGear flown with ``--fdm=external`` (or ``null``) and fed this server's state through
``--native-fdm=socket,in`` sends its pilot's controls as FGNetCtrls. :func:`decode` turns one such
datagram into the server's controls, keyed by FlightGear property path exactly like a decoded
generic datagram, so the core takes both the same way (allow list, ownership, non-finite rejected,
out of range clamped, every rejection counted).

The mapping is FlightGear's own (``src/Network/native_ctrls.cxx``, ``FGProps2NetCtrls``): each
FGNetCtrls field is a copy of one ``/controls`` property, with no sign change. The rudder and
rudder trim are therefore FlightGear's ``/controls/flight/rudder`` sign (right pedal positive); the
negation into JSBSim's ``fcs/rudder-cmd-norm`` happens where it happens for the generic input, in
``properties`` (``copy_to_JSBsim``'s rule). Only what the controls catalogue holds is taken
(:data:`MAPPING`); the engine arrays give engine 0. Every other field (magnetos, environment,
radios, ``speedup``, ``freeze``) is ignored: the server's environment is its own.

Rejections (``counters.REJECT_REASONS``): shorter or longer than 744 bytes -> ``short`` / ``long``;
a version other than 27 or counts out of bounds -> ``malformed``; a non-finite primary control ->
``nan`` (the codec refuses those: see ``protocol.net_ctrls``).
"""

from __future__ import annotations

import math
import struct

from fdm_server.collaborators import Rejected
from protocol import net_ctrls
from protocol.errors import RemoteProtocolError

MAPPING: tuple[tuple[str, str, int | None], ...] = (
    # (FGNetCtrls field, FlightGear path, array index or None)
    ("aileron_norm", "/controls/flight/aileron", None),
    ("elevator_norm", "/controls/flight/elevator", None),
    ("rudder_norm", "/controls/flight/rudder", None),
    ("aileron_trim_norm", "/controls/flight/aileron-trim", None),
    ("elevator_trim_norm", "/controls/flight/elevator-trim", None),
    ("rudder_trim_norm", "/controls/flight/rudder-trim", None),
    ("flaps_norm", "/controls/flight/flaps", None),
    ("throttle_norm", "/controls/engines/engine/throttle", 0),
    ("mixture_norm", "/controls/engines/engine/mixture", 0),
    ("brake_left_norm", "/controls/gear/brake-left", None),
    ("brake_right_norm", "/controls/gear/brake-right", None),
    ("brake_parking_norm", "/controls/gear/brake-parking", None),
)
"""Which FGNetCtrls field drives which server control (FlightGear's own copy, no sign change)."""

PATHS: frozenset[str] = frozenset(path for _, path, _ in MAPPING)
_VERSION = struct.Struct(">I")


def decode(data: bytes) -> dict[str, float]:
    """One FGNetCtrls datagram -> the server's controls by FlightGear path; raises ``Rejected``."""
    size = net_ctrls.SIZE
    if len(data) != size:
        kind = "short" if len(data) < size else "long"
        raise Rejected(kind, f"FGNetCtrls datagram of {len(data)} bytes, expected {size}")
    (version,) = _VERSION.unpack_from(data)
    if version != net_ctrls.VERSION:
        raise Rejected("malformed", f"FGNetCtrls version {version}, expected {net_ctrls.VERSION}")
    try:
        msg = net_ctrls.decode(data)
    except RemoteProtocolError as exc:
        grouped = net_ctrls.TABLE.group(net_ctrls.TABLE.unpack_flat(data))
        for name in net_ctrls.CONTROLS:
            value = grouped[name]
            if not all(map(math.isfinite, value if isinstance(value, tuple) else (value,))):
                raise Rejected("nan", str(exc)) from None
        raise Rejected("malformed", str(exc)) from None
    out: dict[str, float] = {}
    for name, path, index in MAPPING:
        value = getattr(msg, name)
        out[path] = float(value if index is None else value[index])
    return out


def encode(controls: dict[str, float]) -> bytes:
    """The FGNetCtrls datagram FlightGear would send for ``controls`` (paths of :data:`MAPPING`;
    missing ones are 0). For tests and tools that stand in for FlightGear."""
    fields: dict[str, object] = {}
    for name, path, index in MAPPING:
        value = float(controls.get(path, 0.0))
        if index is None:
            fields[name] = value
        else:
            array = [0.0] * net_ctrls.MAX_ENGINES
            array[index] = value
            fields[name] = tuple(array)
    return net_ctrls.encode(net_ctrls.NetCtrls(**fields))  # type: ignore[arg-type]
