"""``Protocol`` and ``Direction``: the public face of one generic-protocol file."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol as _Interface

from protocol.errors import LocalProtocolError
from protocol.generic._config import Chunk, Section, parse_root, read_section
from protocol.generic._values import Value


class _Codec(_Interface):
    keys: frozenset[str]

    def encode(self, values: Mapping[str, Value]) -> bytes: ...


class Direction:
    """One section of a protocol file (``<output>`` or ``<input>``) as FlightGear 2020.3 runs it.

    ``output``: :meth:`encode` gives exactly the datagram FlightGear sends for the given property
    values; :meth:`decode` recovers the property values from such a datagram (a receiver's view).
    ``input``: :meth:`decode` gives the property values FlightGear sets from a datagram it reads;
    :meth:`encode` builds a datagram that FlightGear reads back as the given values.
    Values are keyed by the chunk's ``<node>`` text exactly as the file writes it.
    """

    def __init__(self, section: Section) -> None:
        from protocol.generic._ascii import AsciiInput, AsciiOutput
        from protocol.generic._binary import BinaryInput, BinaryOutput

        self.section = section
        self.name = section.direction
        self.binary = section.binary_mode
        codec: BinaryOutput | BinaryInput | AsciiOutput | AsciiInput
        if self.binary:
            codec = BinaryOutput(section) if self.name == "output" else BinaryInput(section)
        else:
            codec = AsciiOutput(section) if self.name == "output" else AsciiInput(section)
        self._codec = codec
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

    def _check_usable(self) -> None:
        if self.section.rejected:
            raise LocalProtocolError(
                f"{self.section.source} {self.name}: FlightGear rejects this section: {self.section.rejected}"
            )

    def encode(self, values: Mapping[str, Value]) -> bytes:
        """One datagram for ``values`` (see the class docstring for the direction's meaning).

        Raises LocalProtocolError for an unknown or missing property, a value outside its wire
        type, or a configuration FlightGear rejects.
        """
        if self.section.rejected:
            self._check_usable()
        return self._codec.encode(values)

    def decode(self, data: bytes, current: Mapping[str, Value] | None = None) -> dict[str, Value]:
        """Property values from one datagram; raises only RemoteProtocolError for bad data.

        ``current`` (input only) holds the properties' values before this datagram, for
        ``relative`` chunks; a property absent from it reads as 0 / false as a new FlightGear
        property does.
        """
        codec = self._codec
        if self.name == "input":
            return codec.decode(data, current)  # type: ignore[call-arg]
        return codec.decode(data)  # type: ignore[call-arg]

    def __repr__(self) -> str:
        mode = "binary" if self.binary else "ascii"
        return f"<Direction {self.name} {mode} {len(self.chunks)} chunks from {self.section.source}>"


@dataclass(frozen=True)
class Protocol:
    """A generic-protocol file: ``output`` and ``input`` are None where the file has no section.

    Both sections are parsed whatever the channel direction; note that FlightGear 2020.3 loads
    neither for a ``bi`` channel (``lint(protocol, direction="bi")`` says so).
    """

    name: str
    output: Direction | None
    input: Direction | None


def loads(text: str | bytes, name: str = "<string>") -> Protocol:
    """Parse protocol XML text; ``name`` names it in error messages."""
    root = parse_root(text, name)
    generic = root.find("generic")
    sections: dict[str, Direction | None] = {"output": None, "input": None}
    if generic is not None:
        for direction in sections:
            elem = generic.find(direction)
            if elem is not None:
                sections[direction] = Direction(read_section(elem, direction, name))
    return Protocol(name=name, output=sections["output"], input=sections["input"])


def load(path: str | Path) -> Protocol:
    """Read and parse a protocol file (for example ``protocol.xml_path("testbed-state")``)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise LocalProtocolError(f"{p}: cannot read protocol file ({exc.strerror})") from exc
    return loads(data, name=str(p))
