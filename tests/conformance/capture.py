"""Shared helpers of the golden-vector capture scripts: UDP sinks, hex, FlightGear identity."""

from __future__ import annotations

import socket
import struct
import subprocess
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

FG_PACKAGE = "flightgear"

START_TIMES: list[tuple[str, float]] = []
"""(what, seconds to ready) of every FlightGear start in this process, for the run summary."""


def record_start(what: str, seconds: float | None) -> None:
    if seconds is not None:
        START_TIMES.append((what, seconds))


@dataclass
class UdpSink:
    """A bound loopback UDP socket collecting every datagram a FlightGear channel sends to it."""

    port: int
    sock: socket.socket
    datagrams: list[bytes] = field(default_factory=list)

    @classmethod
    def bind(cls, port: int) -> UdpSink:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", port))
        sock.setblocking(False)
        return cls(port, sock)

    def drain(self) -> None:
        while True:
            try:
                self.datagrams.append(self.sock.recv(65536))
            except BlockingIOError:
                return

    def close(self) -> None:
        self.sock.close()


def collect(sinks: list[UdpSink], seconds: float, at_least: int = 3, deadline_s: float = 60.0) -> None:
    """Drain all sinks for ``seconds`` of wall time and on until each holds ``at_least`` datagrams
    (a FlightGear stalled by a busy machine sends late, not never), ``deadline_s`` at most."""
    start = time.monotonic()
    while True:
        for sink in sinks:
            sink.drain()
        waited = time.monotonic() - start
        if waited >= deadline_s or (waited >= seconds and all(len(s.datagrams) >= at_least for s in sinks)):
            return
        time.sleep(0.01)


def fg_package_version() -> str:
    """The installed Debian flightgear package version (for PROVENANCE.md)."""
    try:
        out = subprocess.run(
            ["dpkg-query", "-W", "-f=${Version}", FG_PACKAGE],
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        )
        return out.stdout.strip() or "unknown"
    except OSError:
        return "unknown"


# -- generic output capture ---------------------------------------------------------------------

SHIPPED_OUTPUT = (
    "bintest",
    "f1serial",
    "foreflight-xatt",
    "foreflight-xgps",
    "avare",
    "fgcom",
    "aura-gps",
    "aura-pilot",
    "insgns-gps",
)
"""Shipped Protocol/*.xml whose output is well defined (every format matches its type's argument)."""

SHIPPED_STATE_OPTIONS = (
    "--lat=37.5",
    "--lon=-122.25",
    "--altitude=1500",
    "--heading=123.5",
    "--pitch=2.5",
    "--roll=-7.25",
    "--prop:double:/velocities/airspeed-kt=87.5",
    "--prop:double:/environment/temperature-degf=59",
    "--prop:double:/controls/flight/aileron=0.25",
    "--prop:double:/controls/flight/elevator=-0.125",
    "--prop:double:/controls/flight/rudder=0.0625",
    "--prop:double:/controls/engines/engine[0]/throttle=0.75",
    "--prop:double:/engines/engine[0]/rpm=2350",
    "--prop:bool:/controls/flight/auto-coordination=true",
    "--prop:int:/instrumentation/transponder/id-code=7421",
)
"""Start state for the shipped files: still values FlightGear keeps while frozen with --fdm=null."""


@dataclass
class ChannelCapture:
    """What one output channel sent: its preamble datagram (if any) and its repeated record."""

    name: str
    datagrams: list[bytes]

    def records(self, preamble: bytes | None) -> list[bytes]:
        data = list(self.datagrams)
        if preamble is not None and data and data[0] == preamble:
            data = data[1:]
        return data


def shipped_nodes(path: Path) -> list[tuple[str, str]]:
    """(node, type) of each output chunk of a shipped protocol file."""
    root = ET.parse(path).getroot()
    out = []
    for chunk in root.findall("generic/output/chunk"):
        # a missing <node> means /null; an empty <node/> is the root node (FlightGear reads it as 0)
        node = chunk.findtext("node")
        node = "/null" if node is None else node
        out.append((node, (chunk.findtext("type") or "int").strip()))
    return out


def probe_xml(nodes: list[str]) -> str:
    """A binary network-order output protocol of doubles: reads FlightGear's exact values of nodes."""
    chunks = "".join(f"<chunk><node>{n}</node><type>double</type></chunk>" for n in nodes)
    return (
        f'<?xml version="1.0"?><PropertyList><generic><output><binary_mode>true</binary_mode>'
        f"{chunks}</output></generic></PropertyList>\n"
    )


def decode_probe(datagram: bytes, nodes: list[str]) -> dict[str, float]:
    return dict(zip(nodes, struct.unpack(f">{len(nodes)}d", datagram), strict=True))
