"""Non-finite and out-of-range controls: rejected or clamped and counted, never flown as received.

FlightGear's own input rule clips before anything could check finiteness (``aileron = inf`` reads as
full deflection); the server refuses non-finite values and counts every clamp, in both modes, on the
C input codec and on the generated Python one (a server started with ``TESTBED_PURE_PYTHON=1``).
"""

from __future__ import annotations

import json
import math
import socket
import struct
from collections.abc import Callable
from dataclasses import replace

import pytest

import protocol
import protocol.generic as generic
from agents.link.aircraft_state import Controls
from agents.link.servers import start_server
from fdm_server.config import ServerConfig
from fdm_server.core import ServerCore
from fdm_server.protocol_files import GenericControls, GenericState, load_wires
from fdm_server.sim import Sim

CLIENT = ("127.0.0.1", 40000)
Core = Callable[..., ServerCore]


def _binary(controls: Controls, seq: int, *, aileron_raw: float | None = None) -> bytes:
    direction = generic.load(protocol.xml_path("testbed-ctrls")).input
    assert direction is not None
    data = direction.encode(controls.to_wire(seq, 1))
    if aileron_raw is not None:  # aileron is the first chunk, a network-order float
        data = struct.pack(">f", aileron_raw) + data[4:]
    return data


def _ascii(controls: Controls, seq: int, *, aileron_text: bytes | None = None) -> bytes:
    direction = generic.load(protocol.xml_path("testbed-ctrls-ascii")).input
    assert direction is not None
    data = direction.encode(controls.to_wire(seq, 1))
    if aileron_text is not None:
        data = aileron_text + data[data.index(b","):]
    return data


@pytest.fixture(scope="module")
def ascii_wires() -> tuple[GenericControls, GenericState]:
    return load_wires(protocol.xml_path("testbed-ctrls-ascii"), protocol.xml_path("testbed-state"),
                      lockstep=True)


def _core(sim: Sim, ctrls: GenericControls, state: GenericState, mode: str) -> ServerCore:
    config = replace(ServerConfig(), mode=mode)  # type: ignore[arg-type]
    return ServerCore(config, sim, ctrls, state, 100.0)


NON_FINITE = [
    ("binary", lambda seq: _binary(Controls(), seq, aileron_raw=math.inf)),
    ("binary", lambda seq: _binary(Controls(), seq, aileron_raw=-math.inf)),
    ("binary", lambda seq: _binary(Controls(), seq, aileron_raw=math.nan)),
    ("ascii", lambda seq: _ascii(Controls(), seq, aileron_text=b"1e39")),  # float32 overflow: inf
    ("ascii", lambda seq: _ascii(Controls(), seq, aileron_text=b"-1e39")),
]


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
@pytest.mark.parametrize(("kind", "make"), NON_FINITE, ids=["inf", "-inf", "nan", "ascii-inf", "ascii--inf"])
def test_non_finite_controls_are_rejected(
    shared_sim: Sim, wires: tuple[GenericControls, GenericState],
    ascii_wires: tuple[GenericControls, GenericState], mode: str, kind: str,
    make: Callable[[int], bytes],
) -> None:
    ctrls, state = ascii_wires if kind == "ascii" else wires
    core = _core(shared_sim, ctrls, state, mode)
    core.receive_datagram(make(1), CLIENT, 100.0)
    assert core.counters.rejected["nan"] == 1
    assert core.counters.controls_clamped == 0 and core.counters.steps == 0
    if mode == "realtime":
        core.datagrams_to_send(100.5)
        assert shared_sim.get("fcs/aileron-cmd-norm") == pytest.approx(core.last_reset.controls.get(
            "/controls/flight/aileron", 0.0))


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
@pytest.mark.parametrize("kind", ["binary", "ascii"])
def test_out_of_range_controls_are_clamped_and_counted(
    shared_sim: Sim, wires: tuple[GenericControls, GenericState],
    ascii_wires: tuple[GenericControls, GenericState], mode: str, kind: str,
) -> None:
    ctrls, state = ascii_wires if kind == "ascii" else wires
    core = _core(shared_sim, ctrls, state, mode)
    data = (_ascii(Controls(), 1, aileron_text=b"5") if kind == "ascii"
            else _binary(Controls(), 1, aileron_raw=5.0))
    core.receive_datagram(data, CLIENT, 100.0)
    core.datagrams_to_send(100.1)
    assert core.counters.controls_clamped == 1 and sum(core.counters.rejected.values()) == 0
    assert shared_sim.get("fcs/aileron-cmd-norm") == 1.0  # the file's max, as FlightGear would clip


@pytest.mark.process
@pytest.mark.parametrize("pure_python", [False, True], ids=["c-codec", "pure-python"])
def test_whole_server_rejects_inf_on_every_codec_path(monkeypatch: pytest.MonkeyPatch,
                                                      pure_python: bool) -> None:
    if pure_python:
        monkeypatch.setenv("TESTBED_PURE_PYTHON", "1")
    else:
        monkeypatch.delenv("TESTBED_PURE_PYTHON", raising=False)
    with start_server([]) as srv, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(10.0)
        sock.sendto(_binary(Controls(), 1, aileron_raw=math.inf), srv.ctrl_addr)
        sock.sendto(_binary(Controls(), 1, aileron_raw=5.0), srv.ctrl_addr)
        sock.recvfrom(65535)  # the clamped one steps and replies
        sock.sendto(b'{"op": "counters"}', srv.mgmt_addr)
        counters = json.loads(sock.recvfrom(65535)[0])
    assert counters["rejected"]["nan"] == 1 and counters["controls_clamped"] == 1 and counters["steps"] == 1
