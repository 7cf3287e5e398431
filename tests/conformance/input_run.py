"""One FlightGear start with a generic input channel per case; our datagrams in, properties out.

FlightGear's state after each step is read back exactly through a second channel: a generic output
of binary doubles of the same nodes (the telnet server rounds doubles to 10 significant digits); strings
go through the telnet property server.

When has FlightGear read a step's datagrams? A sentinel input channel, opened after every case's
channel at the same rate, is sent a new number after the step's datagrams, twice, and each time its
probe is awaited until it shows that number. FlightGear polls its channels in the order they were
opened, so a sentinel value it has read means the case channels before it had their turn; two rounds
span at least one whole polling period of every channel, however slowly a loaded machine runs it.
Only then are the case probes read, from records sent after that.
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
SENTINEL_NODE = "/testbed/in/sentinel/value"
SENTINEL_XML = (
    '<?xml version="1.0"?><PropertyList><generic><input><binary_mode>false</binary_mode>'
    "<var_separator>,</var_separator><line_separator>newline</line_separator>"
    f"<chunk><node>{SENTINEL_NODE}</node><type>int</type></chunk></input></generic></PropertyList>\n"
)
WAIT_S = 60.0
"""Longest wait for FlightGear to show a sentinel value or to send a probe record (an error after it)."""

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
    (proto_dir / "in-sentinel.xml").write_text(SENTINEL_XML)
    (proto_dir / "probe-sentinel.xml").write_text(probe_xml([SENTINEL_NODE]))
    sentinel_port = free_port(taken=taken)
    sentinel_probe = UdpSink.bind(free_port(taken=taken))
    options += [  # after every case's channels: FlightGear polls them first
        f"--generic=socket,in,{RATE_HZ},127.0.0.1,{sentinel_port},udp,in-sentinel",
        f"--generic=socket,out,{RATE_HZ},127.0.0.1,{sentinel_probe.port},udp,probe-sentinel",
        f"--prop:int:{SENTINEL_NODE}=0",
    ]
    config = FlightGearConfig(
        fg_home=fg_home, data_dirs=(work / "data",), options=tuple(options), log_path=work / "fgfs-input.log"
    )
    states: dict[str, list[Observed]] = {c.name: [] for c in cases}
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        with FlightGear(config) as fg:
            record_start("generic input (ufo)", fg.startup_s)
            steps = max(len(d) for d in datagrams.values())
            mark = 0
            for k in range(-1, steps):  # k = -1: the state before the first step
                for case in cases:
                    data = datagrams[case.name][k] if 0 <= k < len(datagrams[case.name]) else None
                    if data is not None:
                        sender.sendto(data, ("127.0.0.1", in_ports[case.name]))
                for _ in range(2):
                    mark += 1
                    _await_sentinel(sender, sentinel_port, sentinel_probe, mark)
                _observe(fg, cases, probes, states)
    finally:
        sender.close()
        sentinel_probe.close()
        for sink in probes.values():
            sink.close()
    return InputRun(states)


def _fresh_record(sink: UdpSink, what: str) -> bytes:
    """The first record ``sink`` receives after everything already queued is thrown away."""
    sink.drain()
    sink.datagrams.clear()
    deadline = time.monotonic() + WAIT_S
    while not sink.datagrams:
        if time.monotonic() > deadline:
            raise RuntimeError(f"{what} sent nothing in {WAIT_S:.0f} s")
        time.sleep(0.01)
        sink.drain()
    return sink.datagrams[0]


def _await_sentinel(sender: socket.socket, port: int, probe: UdpSink, value: int) -> None:
    """Send the sentinel ``value`` until FlightGear's probe of it shows it (a lost datagram is resent)."""
    deadline = time.monotonic() + WAIT_S
    while True:
        sender.sendto(f"{value}\n".encode(), ("127.0.0.1", port))
        for _ in range(5):
            seen = decode_probe(_fresh_record(probe, "the sentinel probe"), [SENTINEL_NODE])[SENTINEL_NODE]
            if seen == value:
                return
        if time.monotonic() > deadline:
            raise RuntimeError(f"FlightGear did not read sentinel {value} in {WAIT_S:.0f} s (shows {seen})")


def _observe(
    fg: FlightGear, cases: list[InputCase], probes: dict[str, UdpSink], states: dict[str, list[Observed]]
) -> None:
    """Record each case's next probe record and its strings (after the sentinel rounds)."""
    for case in cases:
        record = _fresh_record(probes[case.name], f"probe of input case {case.name}")
        state: Observed = dict(decode_probe(record, _probe_nodes(case)))
        for c in case.chunks:
            if c.type == "string":
                state[c.node] = fg.get(c.node)
        states[case.name].append(state)
