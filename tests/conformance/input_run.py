"""One FlightGear start with a generic input channel per case; our datagrams in, properties out.

FlightGear's state after each step is read back exactly through a second channel: a generic output
of binary doubles of the same nodes (the telnet server rounds doubles to 10 significant digits); strings
go through the telnet property server.
"""

from __future__ import annotations

import socket
import time
from dataclasses import dataclass
from pathlib import Path

from testbed.fg.headless import FlightGear, FlightGearConfig
from testbed.fg.ports import free_port
from tests.conformance.capture import UdpSink, decode_probe, probe_xml, record_start
from tests.conformance.input_cases import InputCase

RATE_HZ = 20
SETTLE_S = 0.5

Observed = dict[str, float | str]


@dataclass(frozen=True)
class InputRun:
    """``states[case][k]``: FlightGear's values before step 0 (k=0) and after each step (k>=1)."""

    states: dict[str, list[Observed]]


def _probe_nodes(case: InputCase) -> list[str]:
    return [c.node for c in case.chunks if c.type != "string"]


def run_inputs(
    work: Path, fg_home: Path, cases: list[InputCase], datagrams: dict[str, list[bytes | None]]
) -> InputRun:
    """Send ``datagrams[case.name][k]`` at step k to every case at once, recording the state between.

    A None datagram is not sent (our encoder failed; the case's test reports that).
    """
    proto_dir = work / "data" / "Protocol"
    proto_dir.mkdir(parents=True, exist_ok=True)
    taken: set[int] = set()
    in_ports: dict[str, int] = {}
    probes: dict[str, UdpSink] = {}
    options: list[str] = []
    for case in cases:
        (proto_dir / f"in-{case.name}.xml").write_text(case.xml())
        (proto_dir / f"probe-in-{case.name}.xml").write_text(probe_xml(_probe_nodes(case)))
        in_ports[case.name] = free_port(taken=taken)
        probes[case.name] = UdpSink.bind(free_port(taken=taken))
        options += [
            f"--generic=socket,in,{RATE_HZ},127.0.0.1,{in_ports[case.name]},udp,in-{case.name}",
            f"--generic=socket,out,{RATE_HZ},127.0.0.1,{probes[case.name].port},udp,probe-in-{case.name}",
        ]
        options += [f"--prop:{t}:{node}={value}" for t, node, value in case.initial]
    config = FlightGearConfig(
        fg_home=fg_home, data_dirs=(work / "data",), options=tuple(options), log_path=work / "fgfs-input.log"
    )
    states: dict[str, list[Observed]] = {c.name: [] for c in cases}
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        with FlightGear(config) as fg:
            record_start("generic input (ufo)", fg.startup_s)
            steps = max(len(d) for d in datagrams.values())
            _observe(fg, cases, probes, states)
            for k in range(steps):
                for case in cases:
                    data = datagrams[case.name][k] if k < len(datagrams[case.name]) else None
                    if data is not None:
                        sender.sendto(data, ("127.0.0.1", in_ports[case.name]))
                _observe(fg, cases, probes, states)
    finally:
        sender.close()
        for sink in probes.values():
            sink.close()
    return InputRun(states)


def _observe(
    fg: FlightGear, cases: list[InputCase], probes: dict[str, UdpSink], states: dict[str, list[Observed]]
) -> None:
    """Let a few frames pass, then record each case's latest probe record and its strings."""
    time.sleep(SETTLE_S)
    for case in cases:
        sink = probes[case.name]
        sink.datagrams.clear()
        sink.drain()
        deadline = time.monotonic() + 2.0
        while not sink.datagrams and time.monotonic() < deadline:
            time.sleep(0.02)
            sink.drain()
        if not sink.datagrams:
            raise RuntimeError(f"probe of input case {case.name} sent nothing")
        state: Observed = dict(decode_probe(sink.datagrams[-1], _probe_nodes(case)))
        for c in case.chunks:
            if c.type == "string":
                state[c.node] = fg.get(c.node)
        states[case.name].append(state)
