"""Shared fixtures: real JSBSim (c172p), the shipped protocol files, a fake clock for the core."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import pytest

import protocol
import protocol.generic as generic
from agents.link.aircraft_state import Controls
from fdm_server.config import ServerConfig
from fdm_server.core import ServerCore
from fdm_server.protocol_files import GenericControls, GenericState, load_wires
from fdm_server.sim import Sim

CLIENT = ("127.0.0.1", 40000)


@pytest.fixture(scope="session")
def wires() -> tuple[GenericControls, GenericState]:
    return load_wires(protocol.xml_path("testbed-ctrls"), protocol.xml_path("testbed-state"), lockstep=True)


@pytest.fixture(scope="session")
def ctrls_codec() -> generic.Direction:
    direction = generic.load(protocol.xml_path("testbed-ctrls")).input
    assert direction is not None
    return direction


@pytest.fixture(scope="session")
def state_codec() -> generic.Direction:
    direction = generic.load(protocol.xml_path("testbed-state")).output
    assert direction is not None
    return direction


@pytest.fixture(scope="session")
def shared_sim() -> Sim:
    """One loaded model for the whole session: every core resets it at construction."""
    return Sim("c172p", 1.0 / 120.0)


@pytest.fixture
def make_core(shared_sim: Sim, wires: tuple[GenericControls, GenericState]) -> Callable[..., ServerCore]:
    def make(now: float = 100.0, ctrls: GenericControls | None = None, **changes: Any) -> ServerCore:
        config = replace(ServerConfig(), **changes)
        return ServerCore(config, shared_sim, ctrls or wires[0], wires[1], now)

    return make


@pytest.fixture
def encode_ctrl(ctrls_codec: generic.Direction) -> Callable[..., bytes]:
    def encode(seq: int, episode: int = 1, controls: Controls | None = None) -> bytes:
        return ctrls_codec.encode((controls or Controls()).to_wire(seq, episode))

    return encode
