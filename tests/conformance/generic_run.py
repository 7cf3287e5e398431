"""One FlightGear start that sends every generic-output test protocol at once, captured on loopback.

Used live by the conformance tests and by ``tests/vectors/make_fg_generic.py`` to store golden
vectors. Generated protocols read nodes under ``/testbed/vec/`` set with ``--prop:TYPE:/path=value``;
shipped ones read FlightGear's real properties, whose exact values a companion "probe" channel
(binary doubles of the same nodes) reports alongside. The sim starts frozen so nothing moves.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

from testbed.fg.headless import FlightGear, FlightGearConfig
from testbed.fg.ports import free_port
from tests.conformance.capture import (
    SHIPPED_OUTPUT,
    SHIPPED_STATE_OPTIONS,
    UdpSink,
    collect,
    decode_probe,
    probe_xml,
    record_start,
    shipped_nodes,
)
from tests.conformance.protogen import GeneratedProtocol, generate, quirk_protocols

FG_ROOT = Path("/usr/share/games/flightgear")
RATE_HZ = 10
CAPTURE_S = 1.5
SEED = 7
COUNT = 30


@dataclass(frozen=True)
class Vector:
    """One protocol's golden vector: the file text, the values, what FlightGear sent."""

    name: str
    source: str  # "generated" | "shipped"
    xml: str
    values: dict[str, bool | int | float | str]
    prop_options: tuple[str, ...]
    preamble: bytes | None
    records: tuple[bytes, ...]


def _preamble_of(proto: GeneratedProtocol) -> bytes | None:
    for key, _ in proto.settings:
        if key == "preamble":
            return b"?"  # marker: the first datagram is the preamble (its bytes come from FG)
    return None


def generic_protocols(seed: int = SEED, count: int = COUNT) -> list[GeneratedProtocol]:
    return generate(seed, count) + quirk_protocols()


def capture_generic(work: Path, fg_home: Path, seed: int = SEED, count: int = COUNT) -> list[Vector]:
    """Start one FlightGear with all generic output channels and return a Vector per protocol."""
    data = work / "data"
    (data / "Protocol").mkdir(parents=True, exist_ok=True)
    protos = generic_protocols(seed, count)
    taken: set[int] = set()
    channels: list[tuple[str, UdpSink]] = []
    options: list[str] = list(SHIPPED_STATE_OPTIONS)
    for proto in protos:
        (data / "Protocol" / f"{proto.name}.xml").write_text(proto.xml())
        options += [v.option(path) for path, v in proto.values.items()]
        channels.append((proto.name, UdpSink.bind(free_port(taken=taken))))
    probes: dict[str, list[str]] = {}
    for name in SHIPPED_OUTPUT:
        nodes = [n for n, t in shipped_nodes(FG_ROOT / "Protocol" / f"{name}.xml") if t != "string"]
        probes[name] = nodes
        (data / "Protocol" / f"probe-{name}.xml").write_text(probe_xml(nodes))
        channels.append((name, UdpSink.bind(free_port(taken=taken))))
        channels.append((f"probe-{name}", UdpSink.bind(free_port(taken=taken))))
    options += [f"--generic=socket,out,{RATE_HZ},127.0.0.1,{sink.port},udp,{name}" for name, sink in channels]
    options += ["--enable-freeze"]
    config = FlightGearConfig(
        fg_home=fg_home,
        airport=None,
        data_dirs=(data,),
        options=tuple(options),
        log_path=work / "fgfs-generic.log",
    )
    sinks = [sink for _, sink in channels]
    try:
        with FlightGear(config) as fg:
            record_start("generic output (frozen ufo)", fg.startup_s)
            collect(sinks, CAPTURE_S)
            strings = {
                n: fg.get(n)
                for name in SHIPPED_OUTPUT
                for n, t in shipped_nodes(FG_ROOT / "Protocol" / f"{name}.xml")
                if t == "string"
            }
    finally:
        for sink in sinks:
            sink.close()
    got = {name: sink.datagrams for name, sink in channels}
    vectors = [_generated_vector(p, got[p.name]) for p in protos]
    vectors += [_shipped_vector(n, got[n], got[f"probe-{n}"], probes[n], strings) for n in SHIPPED_OUTPUT]
    return vectors


def _generated_vector(proto: GeneratedProtocol, datagrams: list[bytes]) -> Vector:
    preamble = datagrams[0] if _preamble_of(proto) is not None and datagrams else None
    records = datagrams[1:] if preamble is not None else datagrams
    return Vector(
        proto.name,
        "generated",
        proto.xml(),
        {p: v.python() for p, v in proto.values.items()},
        tuple(v.option(p) for p, v in proto.values.items()),
        preamble,
        tuple(records),
    )


def _shipped_vector(
    name: str, datagrams: list[bytes], probe: list[bytes], nodes: list[str], strings: dict[str, str]
) -> Vector:
    """Pair each record with the probe record of the same tick: both run in the same frame."""
    path = FG_ROOT / "Protocol" / f"{name}.xml"
    if not probe:
        raise RuntimeError(f"probe channel of {name} sent nothing")
    # FlightGear's values are frozen; keep only ticks whose probe agrees with the first one.
    first = probe[0]
    stable = [rec for rec, prb in zip(datagrams, probe, strict=False) if prb == first]
    kinds = dict(shipped_nodes(path))
    raw = decode_probe(first, nodes)
    values: dict[str, bool | int | float | str] = {}
    for node, value in raw.items():
        values[node] = bool(value) if kinds.get(node) in ("bool", "boolean") else value
    for node, kind in kinds.items():
        if kind == "string":
            values[node] = strings.get(node, "")
    return Vector(name, "shipped", path.read_text(), values, SHIPPED_STATE_OPTIONS, None, tuple(stable))


def copy_fg_root_file(name: str, target: Path) -> None:
    shutil.copyfile(FG_ROOT / "Protocol" / f"{name}.xml", target)
