"""FlightGear's wire formats as pure codecs: bytes in, typed values out, no I/O.

Module boundaries (sans-IO, as h11 and aioquic do it; nothing here opens a socket, reads a
clock or starts a process):

* ``errors``      -- the package's error tree: ``ProtocolError`` -> ``LocalProtocolError`` (our
                     misuse: unknown property, value out of range, bad XML) and
                     ``RemoteProtocolError`` (the peer sent junk). Decoding bytes raises nothing else.
* ``generic``     -- FlightGear 2020.3's generic protocol: ``load(path)`` / ``loads(text)`` ->
                     ``Protocol`` with ``.input`` / ``.output`` ``Direction`` objects that
                     ``encode(values)`` / ``decode(data)`` exactly as FlightGear does, ``layout()``,
                     and ``lint(protocol)`` for the configurations where FlightGear misbehaves.
* ``net_fdm``     -- FGNetFDM v24 (408 bytes), one declarative field table, ``encode`` / ``decode``.
* ``net_ctrls``   -- FGNetCtrls v27 (744 bytes), likewise.
* ``multiplayer`` -- FlightGear multiplayer v1/v2 position messages: header, ECEF position,
                     angle-axis orientation, property stream.
* ``codegen``     -- the generated-function helpers the other packages' hot paths use
                     (``define_function``, ``layout_twin``); the implementation is ``_speedups``.
* ``xml/``        -- the testbed's own protocol files (``testbed-ctrls*.xml``, ``testbed-state*.xml``),
                     valid FlightGear files that a user copies into ``$FG_ROOT/Protocol/`` unchanged.

Speed: every codec has one readable reference path, and only the lockstep hot path (the generic
codec of the testbed's state and controls protocols) has more, chosen explicitly with
``generic.load(path, speed=...)``: functions generated from the chunk list and the optional C
module ``generic._rawcodec``, each handing anything unusual to the path below it (the tests check
them against each other). The generated-code and C-loading machinery lives in ``_speedups``;
other packages use it through ``protocol.codegen``. ``TESTBED_PURE_PYTHON=1`` runs without the C
module.

Facts behind every byte: ``shared/reference/flightgear-protocols.md`` (FlightGear 2020.3.16).
"""

from importlib import resources as _resources
from pathlib import Path as _Path

from protocol.errors import LocalProtocolError, ProtocolError, RemoteProtocolError

__all__ = [
    "LocalProtocolError",
    "ProtocolError",
    "RemoteProtocolError",
    "xml_path",
]


def xml_path(name: str) -> _Path:
    """Path of one of the testbed's shipped protocol files, e.g. ``xml_path("testbed-state")``."""
    stem = name[:-4] if name.endswith(".xml") else name
    return _Path(str(_resources.files("protocol") / "xml" / f"{stem}.xml"))
