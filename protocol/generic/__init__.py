"""FlightGear 2020.3's generic protocol, byte-exact and pure (no sockets, no clocks)."""

from protocol.generic._config import Chunk, ChunkType, FooterKind, Section
from protocol.generic._protocol import Direction, Protocol, load, loads
from protocol.generic._values import Value

__all__ = ["Chunk", "ChunkType", "Direction", "FooterKind", "Protocol", "Section", "Value", "load", "loads"]
