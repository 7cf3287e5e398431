"""ASCII mode (placeholder while the binary path lands)."""

from __future__ import annotations

from collections.abc import Mapping

from protocol.errors import LocalProtocolError
from protocol.generic._config import Section
from protocol.generic._values import Value


class AsciiOutput:
    def __init__(self, section: Section) -> None:
        self.section = section
        self.keys = frozenset(c.node for c in section.chunks if c.const is None)
        self.record_size: int | None = None

    def encode(self, values: Mapping[str, Value]) -> bytes:
        raise LocalProtocolError("ASCII mode not implemented yet")

    def decode(self, data: bytes) -> dict[str, Value]:
        raise LocalProtocolError("ASCII mode not implemented yet")


class AsciiInput(AsciiOutput):
    def decode(self, data: bytes, current: Mapping[str, Value] | None = None) -> dict[str, Value]:
        raise LocalProtocolError("ASCII mode not implemented yet")
