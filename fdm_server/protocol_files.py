"""The server's view of its two protocol files: ``protocol.generic`` plus the server's own strictness.

FlightGear is lenient with input (a longer binary datagram is truncated and accepted; an ASCII field
of junk reads as 0; missing ASCII fields leave properties unchanged). A server that must "never move
the aircraft on bad input" cannot be, so before FlightGear's decoding rules run:

* binary: a datagram longer than the record is ``long``, shorter is ``short``;
* ASCII: the datagram must be one line (the file's line separator at the end is optional) of exactly
  as many fields as the file has chunks, each a decimal number; fewer fields are ``short``, more are
  ``long``, anything else ``malformed``.

Then FlightGear's own input rules apply (factor/offset, relative), except its min/max clip: FlightGear
clips an infinity to the bound (``aileron = inf`` is full deflection) and lets NaN through. The server
decodes with the clip left out (``GenericControls.bounds`` keeps the file's min/max), so the core
sees what was received: it rejects NaN or infinite values and clamps every control to the file's
bounds and the catalogue's, counting each clamp (``controls_clamped``). A finite value ends where
FlightGear's clip would put it, on every codec path (the C input codec and the generated Python).

At start-up ``load_wires`` checks that every property in the files is one the server knows
(``properties``), so a typo in a protocol file is a start-up error, not a silently dead control.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from dataclasses import replace
from pathlib import Path
from typing import cast

import protocol.generic as generic
from fdm_server import properties
from fdm_server.collaborators import Rejected
from protocol.errors import ProtocolError, RemoteProtocolError
from protocol.generic._cnum import cvtt_int32, f32

_NUMBER = re.compile(rb"^[ \t]*[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?[ \t]*$")


class WireError(Exception):
    """A protocol file the server cannot serve; the text names the file and the problem."""


class GenericControls:
    """``ControlsWire`` over the ``<input>`` section of a generic-protocol file."""

    def __init__(self, direction: generic.Direction) -> None:
        bounds, direction = _without_clip(direction)
        self.bounds: Mapping[str, tuple[float, float]] = bounds
        """The file's min/max per property (the winning chunk's, in FlightGear's number type),
        which the decoder leaves to the core (see the module docstring)."""
        self._binary = direction.binary
        self._size = direction.record_size
        section = direction.section
        self._var_sep = _as_bytes(section.var_separator)
        self._line_sep = _as_bytes(section.line_separator)
        self._fields = len(direction.chunks)
        self.keys = frozenset(c.node for c in direction.chunks if c.const is None)
        self.relative = any(c.relative for c in direction.chunks)
        """True when a chunk is ``relative``: only then does ``decode`` read ``current``."""
        floats = (generic.ChunkType.FLOAT, generic.ChunkType.DOUBLE)
        self._all_float = all(c.type in floats for c in direction.chunks)
        # The usual datagram (binary, float chunks, the record's size) takes one length test; all
        # take the codec's own function, bound once.
        self._usual_size = self._size if self._binary and self._all_float else -1
        self._decoder = direction.decoder()

    def decode(self, data: bytes, current: Mapping[str, float] | None) -> dict[str, float]:
        """Values keyed by FlightGear path; raises ``Rejected`` (short, long, malformed)."""
        if len(data) != self._usual_size:  # the usual datagram passes every check below
            if self._binary:
                size = self._size or 0
                if len(data) > size:
                    raise Rejected("long", f"{len(data)} bytes, the record is {size}")
                if len(data) < size:
                    raise Rejected("short", f"{len(data)} bytes, the record is {size}")
            else:
                self._check_ascii(data)
        try:
            values = self._decoder(data, current)
        except RemoteProtocolError as exc:
            raise Rejected("malformed", str(exc)) from None
        if self._all_float:
            return cast(dict[str, float], values)  # float and double chunks decode to float already
        return {k: float(v) for k, v in values.items()}

    def _check_ascii(self, data: bytes) -> None:
        line_sep, var_sep = self._line_sep, self._var_sep
        if line_sep and data.endswith(line_sep):
            data = data[: -len(line_sep)]
        if b"\n" in data or (line_sep and line_sep in data):
            raise Rejected("malformed", "more than one line in one datagram")
        parts = data.split(var_sep) if var_sep else [data]
        if len(parts) < self._fields:
            raise Rejected("short", f"{len(parts)} fields, the protocol has {self._fields}")
        if len(parts) > self._fields:
            raise Rejected("long", f"{len(parts)} fields, the protocol has {self._fields}")
        for index, part in enumerate(parts):
            if not _NUMBER.match(part):
                raise Rejected("malformed", f"field {index} {part[:20]!r} is not a decimal number")


def _without_clip(direction: generic.Direction) -> tuple[dict[str, tuple[float, float]], generic.Direction]:
    """(the clip bounds of each property, the same direction with no chunk clipping)."""
    section = direction.section
    bounds: dict[str, tuple[float, float]] = {}
    chunks = []
    for chunk in section.chunks:
        clips = chunk.max > chunk.min and not chunk.wrap and chunk.type not in _UNCLIPPED
        if chunk.key is not None:  # the last chunk of a node wins, as FlightGear's update does
            bounds.pop(chunk.node, None)
            if clips:
                bounds[chunk.node] = _bounds_as_stored(chunk)
        chunks.append(replace(chunk, min=0.0, max=0.0) if clips else chunk)
    if not bounds:
        return bounds, direction
    return bounds, generic.Direction(replace(section, chunks=tuple(chunks)), direction.speed)


_UNCLIPPED = (generic.ChunkType.BOOL, generic.ChunkType.STRING)


def _bounds_as_stored(chunk: generic.Chunk) -> tuple[float, float]:
    # FlightGear's updateValue<T> compares with the bounds converted to T.
    if chunk.type is generic.ChunkType.DOUBLE:
        return chunk.min, chunk.max
    if chunk.type in (generic.ChunkType.FLOAT, generic.ChunkType.FIXED):
        return f32(chunk.min), f32(chunk.max)
    return float(cvtt_int32(chunk.min)), float(cvtt_int32(chunk.max))


class GenericState:
    """``StateWire`` over the ``<output>`` section of a generic-protocol file."""

    def __init__(self, direction: generic.Direction) -> None:
        self._direction = direction
        self.keys = tuple(sorted(direction.keys))

    def encode(self, values: Mapping[str, float]) -> bytes:
        """One state datagram from a superset of the file's properties."""
        if len(values) == len(self.keys):  # the core reads exactly these: skip the filtering copy
            try:
                return self._direction.encode(values)
            except ProtocolError:
                pass  # not the same keys after all: filter below
        return self._direction.encode({k: values[k] for k in self.keys})

    def bind_sources(
        self, sources: Mapping[str, generic.Source]
    ) -> Callable[[tuple[float, ...]], bytes] | None:
        """An encoder reading each value where ``sources`` says (``Direction.bind_sources``);
        None without the C codec."""
        return self._direction.bind_sources(sources)


def load_wires(ctrls_path: Path, state_path: Path, *, lockstep: bool) -> tuple[GenericControls, GenericState]:
    """Load and check both protocol files; WireError names the file and what is wrong."""
    ctrls_dir = _section(ctrls_path, "input")
    state_dir = _section(state_path, "output")
    strings = [c.label for c in ctrls_dir.chunks if c.type is generic.ChunkType.STRING]
    if strings:
        raise WireError(f"{ctrls_path}: string chunks cannot carry controls: {strings}")
    controls = GenericControls(ctrls_dir)
    unknown = sorted(controls.keys - set(properties.CONTROLS_BY_PATH) - set(properties.LOCKSTEP_PATHS))
    if unknown:
        raise WireError(f"{ctrls_path}: input properties {unknown} are not controls the server maps "
                        f"to JSBSim (see fdm_server/properties.py)")
    if lockstep and not set(properties.LOCKSTEP_PATHS) <= controls.keys:
        raise WireError(f"{ctrls_path}: lockstep mode needs {list(properties.LOCKSTEP_PATHS)} in <input>")
    state = GenericState(state_dir)
    unknown = sorted(set(state.keys) - set(properties.STATE_BY_PATH) - set(properties.LOCKSTEP_PATHS))
    if unknown:
        raise WireError(f"{state_path}: output properties {unknown} are not state the server serves "
                        f"(see fdm_server/properties.py)")
    try:
        state.encode(dict.fromkeys(state.keys, 0.0))
    except ProtocolError as exc:
        raise WireError(f"{state_path}: cannot encode state: {exc}") from None
    return controls, state


def _section(path: Path, which: str) -> generic.Direction:
    try:
        proto = generic.load(path)
    except ProtocolError as exc:
        raise WireError(f"bad protocol file {path}: {exc}") from None
    direction = proto.input if which == "input" else proto.output
    if direction is None:
        raise WireError(f"bad protocol file {path}: it has no <{which}> section")
    if direction.rejected:
        raise WireError(f"bad protocol file {path}: FlightGear rejects its <{which}>: {direction.rejected}")
    return direction


def _as_bytes(text: str | bytes) -> bytes:
    return text if isinstance(text, bytes) else text.encode("latin-1")
