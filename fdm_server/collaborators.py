"""What the sans-IO core needs of its collaborators: the two protocol files (``wire``), the
simulator (``sim``) and the optional viewer outputs (``visual``), as structural types, and the
exception a controls decoder raises for a datagram the core drops."""

from __future__ import annotations

from collections.abc import Callable, Collection, Mapping
from typing import Protocol

from fdm_server.config import Addr, InitialConditions
from fdm_server.sim import ResetReport
from protocol.generic import Source

Datagram = tuple[bytes, Addr]


class Rejected(Exception):
    """A control datagram that is dropped; ``reason`` is one of ``counters.REJECT_REASONS``."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


class ControlsWire(Protocol):
    """Decodes one control datagram into values keyed by FlightGear path; raises ``Rejected``."""

    relative: bool
    """True when a chunk is ``relative``: only then does ``decode`` read ``current``."""
    keys: frozenset[str]
    """The paths every decoded datagram holds."""
    bounds: Mapping[str, tuple[float, float]]
    """Clip bounds the protocol file sets per path; ``decode`` leaves them to the core, which
    rejects non-finite values first and counts every clamp."""

    def decode(self, data: bytes, current: Mapping[str, float] | None) -> dict[str, float]: ...


class StateWire(Protocol):
    """Encodes state values keyed by FlightGear path into one datagram."""

    keys: tuple[str, ...]
    """The FlightGear paths the datagram carries."""

    def encode(self, values: Mapping[str, float]) -> bytes: ...
    def bind_sources(self, sources: Mapping[str, Source]) -> Callable[[tuple[float, ...]], bytes] | None: ...


class VisualWire(Protocol):
    """Optional realtime viewer outputs (FGNetFDM, multiplayer) built from the state values."""

    def datagrams(self, state: Mapping[str, float], time_s: float) -> list[Datagram]: ...


class SimLike(Protocol):
    """What the core needs of ``sim.Sim``."""

    frames: int
    generation: int

    def reset(self, ic: InitialConditions, seed: int) -> ResetReport: ...
    def apply_controls(self, controls: Mapping[str, float]) -> None: ...
    def step(self, frames: int) -> None: ...
    def read_state(self) -> dict[str, float]: ...
    def select_state(self, paths: Collection[str]) -> None: ...
    def state_sources(self) -> dict[str, Source]: ...
    def read_derived(self) -> tuple[float, ...]: ...
