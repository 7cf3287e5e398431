"""``Protocol`` and ``Direction``: the public face of one generic-protocol file."""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, get_args

from protocol.errors import LocalProtocolError
from protocol.generic._ascii import AsciiInput, AsciiOutput, LineReader
from protocol.generic._binary import BinaryInput, BinaryOutput
from protocol.generic._binary_fast import accelerate
from protocol.generic._config import Chunk, Section, parse_root, read_section
from protocol.generic._layout import LayoutEntry, describe, layout
from protocol.generic._values import Value

Source = tuple[Callable[[], float], float] | int
"""Where :meth:`Direction.bind_sources` reads one chunk's value: ``(getter, scale)`` or an index."""

Speed = Literal["reference", "generated", "fastest"]
"""Which path a :class:`Direction` encodes and decodes with (all give the same values and errors):

* ``"reference"`` -- the readable per-chunk functions (``_binary``, ``_ascii``) alone;
* ``"generated"`` -- for a binary section, functions generated from its chunk list
  (``_binary_fast``), which hand anything unusual to the reference path;
* ``"fastest"`` -- the generated functions with, where the section is raw and the optional C module
  is loaded, the C codec (``_rawcodec.c``) in front of them (the default).

An ASCII section has the reference path only, whatever is asked."""


class Direction:
    """One section of a protocol file (``<output>`` or ``<input>``) as FlightGear 2020.3 runs it.

    ``output``: :meth:`encode` gives exactly the datagram FlightGear sends for the given property
    values; :meth:`decode` recovers the property values from such a datagram (a receiver's view).
    ``input``: :meth:`decode` gives the property values FlightGear sets from a datagram it reads;
    :meth:`encode` builds a datagram that FlightGear reads back as the given values.
    Values are keyed by the chunk's ``<node>`` text exactly as the file writes it.

    ``speed`` (:data:`Speed`) chooses once, at construction, which path :meth:`encode` and
    :meth:`decode` run; :meth:`encoder` and :meth:`decoder` hand out that path's functions, and
    :meth:`bind_sources` / :meth:`tuple_decoder` the C codec's extra entry points where it is in front.
    """

    def __init__(self, section: Section, speed: Speed = "fastest") -> None:
        if speed not in get_args(Speed):
            raise LocalProtocolError(f"speed must be one of {get_args(Speed)}, got {speed!r}")
        self.section = section
        self.name = section.direction
        self.binary = section.binary_mode
        self.speed: Speed = speed
        """The path chosen at construction (see :data:`Speed`)."""
        codec: BinaryOutput | BinaryInput | AsciiOutput | AsciiInput
        if self.binary:
            codec = BinaryOutput(section) if self.name == "output" else BinaryInput(section)
            if speed != "reference":
                accelerate(codec, native=speed == "fastest")
        else:
            codec = AsciiOutput(section) if self.name == "output" else AsciiInput(section)
        self._codec = codec
        self._encode: Callable[[Mapping[str, Value]], bytes] = (
            self._refuse if section.rejected else codec.encode
        )
        self.record_size: int | None = codec.record_size
        """Binary: bytes of one record without footer/wrapper (output: None when it has strings;
        input: the bytes FlightGear reads, ``record_length`` included). ASCII: None."""

    @property
    def chunks(self) -> tuple[Chunk, ...]:
        """The chunks in wire order, with FlightGear's defaults filled in."""
        return self.section.chunks

    @property
    def keys(self) -> frozenset[str]:
        """Property paths :meth:`encode` accepts."""
        return self._codec.keys

    @property
    def rejected(self) -> str | None:
        """Why FlightGear 2020.3 refuses to open a channel with this section, or None."""
        return self.section.rejected

    def _refuse(self, values: Mapping[str, Value]) -> bytes:
        raise LocalProtocolError(
            f"{self.section.source} {self.name}: FlightGear rejects this section: {self.section.rejected}"
        )

    def encode(self, values: Mapping[str, Value]) -> bytes:
        """One datagram for ``values`` (property path -> number, bool or str, as FlightGear's
        getters read them: a str goes through strtod/atoi, "true" is true).

        ``output`` reproduces gen_message_*: ``offset + value * factor``; int, fixed, byte and word
        read the property as float32 (16777217 is sent as 16777216), then truncate; bool is one byte
        with no factor; a word is written little-endian even in network order; strings are an i32
        length and the bytes; then the footer and the wrapper. ASCII fields are snprintf'd with the
        chunk's format (``%d`` by default for every type), cut at 254 bytes, joined by var_separator
        (empty for ``carriagereturn``, FlightGear's bug) and ended by line_separator. Where C is
        undefined — ``%d`` with a float (we print the truncated value), an integer conversion out
        of range, a string in network order, a second conversion — lint says so and we either
        print the obvious value (``%d``/``%f`` mismatches) or raise LocalProtocolError.

        ``input`` builds what FlightGear reads back as ``values``: ``(value - offset) / factor``
        on the wire (a ``relative`` value is the increment), record padded to ``record_length``;
        ASCII fields in their shortest exact text.

        Const chunks and the root node (``<node/>``) need no value; every other chunk's node must
        be present and no other key may be. Raises LocalProtocolError naming file and chunk for an
        unknown or missing property, a value outside its wire type, or a configuration
        FlightGear rejects.
        """
        return self._encode(values)

    def encoder(self) -> Callable[[Mapping[str, Value]], bytes]:
        """The function :meth:`encode` calls, on the path chosen at construction: to bind once
        where a loop encodes every step (the same bytes and errors without this method's layer)."""
        return self._encode

    def bind_sources(self, sources: Mapping[str, Source]) -> Callable[[tuple[Value, ...]], bytes] | None:
        """An output encoder that reads each chunk's value where ``sources`` says instead of from a
        mapping: ``(getter, scale)`` is ``getter() * scale + 0.0`` (``getter`` returns a float),
        an int ``k`` is ``extras[k]`` of the call ``encoder(extras)``. The bytes equal
        :meth:`encode` of those values. None where the section has no C codec in front of it (not
        raw, or built without the C module): the caller encodes a mapping instead. A call raises
        TypeError or IndexError for a value of another type or a missing extra.

        For a caller that reads its values from property nodes on every step (the fdm_server).
        ``sources`` must name every chunk's node (KeyError otherwise)."""
        encode_sources = getattr(self._codec, "encode_sources", None)
        if encode_sources is None or self.section.rejected:
            return None
        missing = sorted({c.node for c in self.section.chunks} - set(sources))
        if missing:
            raise KeyError(f"{self.section.source} {self.name}: no source for {missing}")
        aligned = tuple(sources[c.node] for c in self.section.chunks)
        encoder: Callable[[tuple[Value, ...]], bytes] = functools.partial(encode_sources, aligned)
        return encoder

    def decoder(self) -> Callable[..., dict[str, Value]]:
        """The function :meth:`decode` ends in (``decoder()(data)``, and for an input section
        ``decoder()(data, current)``), to bind once where a loop decodes every step: the same
        values and errors without this method's own layer."""
        decode: Callable[..., dict[str, Value]] = self._codec.decode
        return decode

    def tuple_decoder(self) -> Callable[[bytes], tuple[Value, ...] | None] | None:
        """For a receiver that builds its own object from every datagram, without a dict in
        between: a function giving the values :meth:`decode` gives, as a tuple in chunk order
        (``chunks[i]``'s value at ``i``), or None for a datagram the C codec leaves to the
        generated path (decode that one with :meth:`decode`, which says what is wrong). None
        where the section has no C codec in front of it."""
        decode_tuple = getattr(self._codec, "decode_tuple", None)
        if decode_tuple is None or self.section.rejected:
            return None
        decoder: Callable[[bytes], tuple[Value, ...] | None] = decode_tuple
        return decoder

    def decode(self, data: bytes, current: Mapping[str, Value] | None = None) -> dict[str, Value]:
        """Property values from one datagram; bad data raises RemoteProtocolError and nothing else.

        ``input`` (FlightGear's parser): ``offset + factor * received`` (forward, not inverted), then
        wrap (normalizePeriodic) or clip when max > min, then the typed setter (ints truncate);
        ``relative`` adds to ``current`` (a bool toggles on true); a property missing from
        ``current`` reads as 0/false, as a new FlightGear property does. Binary: a short datagram
        is rejected ("expected: N but received: M"), a long one cut to the record and accepted;
        footer, wrapper and string chunks are ignored. ASCII: every complete line is parsed in
        order; chunks past the last field are absent (FlightGear leaves them unchanged), extra
        fields are ignored, junk parses as 0, ``atoi("7.9")`` is 7.

        ``output`` (a receiver of FlightGear's datagrams): wrapper removed, exact size and footer
        checked, factor/offset inverted; const chunks, literal-only ASCII fields and chunks with
        factor 0 carry no property value and are left out.
        """
        codec = self._codec
        if self.name == "input":
            return codec.decode(data, current)  # type: ignore[call-arg]
        return codec.decode(data)  # type: ignore[call-arg]

    @property
    def preamble(self) -> bytes:
        """ASCII output: what FlightGear sends once, as its own datagram, when the channel opens."""
        return self.section.preamble if self.name == "output" else b""

    @property
    def postamble(self) -> bytes:
        """ASCII output: what FlightGear sends once, as its own datagram, when the channel closes."""
        return self.section.postamble if self.name == "output" else b""

    def reader(self, current: Mapping[str, Value] | None = None) -> LineReader:
        """A line buffer for ASCII input across datagrams, as FlightGear keeps one per channel.

        ``reader.feed(datagram)`` returns one dict per complete line; ``reader.state`` holds every
        value set so far. Only ASCII input has one (FlightGear's binary input is per datagram).
        """
        if not isinstance(self._codec, AsciiInput):
            raise LocalProtocolError(f"{self.section.source} {self.name}: only ASCII input has a line reader")
        return LineReader(self._codec, current)

    def layout(self) -> list[LayoutEntry]:
        """The packet description: one row per chunk (offset, size, wire type, factor, offset, node),
        then the footer of a binary output or the record_length padding of a binary input."""
        return layout(self.section)

    def describe(self) -> str:
        """:meth:`layout` as a printable table."""
        return describe(self.section)

    def __repr__(self) -> str:
        mode = "binary" if self.binary else "ascii"
        return (f"<Direction {self.name} {mode} {len(self.chunks)} chunks from {self.section.source}"
                f" ({self.speed})>")


@dataclass(frozen=True)
class Protocol:
    """A generic-protocol file: ``output`` and ``input`` are None where the file has no section.

    Both sections are parsed whatever the channel direction; note that FlightGear 2020.3 loads
    neither for a ``bi`` channel (``lint(protocol, direction="bi")`` says so).
    """

    name: str
    output: Direction | None
    input: Direction | None


def loads(text: str | bytes, name: str = "<string>", *, speed: Speed = "fastest") -> Protocol:
    """Parse protocol XML text; ``name`` names it in error messages, ``speed`` picks the path both
    directions encode and decode with (see :data:`Speed`)."""
    root = parse_root(text, name)
    generic = root.find("generic")
    sections: dict[str, Direction | None] = {"output": None, "input": None}
    if generic is not None:
        for direction in sections:
            elem = generic.find(direction)
            if elem is not None:
                sections[direction] = Direction(read_section(elem, direction, name), speed)
    return Protocol(name=name, output=sections["output"], input=sections["input"])


def load(path: str | Path, *, speed: Speed = "fastest") -> Protocol:
    """Read and parse a protocol file (for example ``protocol.xml_path("testbed-state")``); ``speed``
    as for :func:`loads`."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise LocalProtocolError(f"{p}: cannot read protocol file ({exc.strerror})") from exc
    return loads(data, name=str(p), speed=speed)
