#!/usr/bin/env python3
"""Encode/decode time per datagram of the testbed's wire codecs, against ``struct`` as the floor.

Rows: the testbed's binary state protocol through ``protocol.generic`` (testbed-state.xml) and
FGNetFDM v24 through ``protocol.net_fdm``. Each is timed next to a plain ``struct.Struct.pack`` /
``unpack`` of the same fields (the same byte layout, values already flat), measured in the same
run, interleaved, so machine noise hits both alike. Value: median over ``--repeats`` runs of the mean
over ``--number`` calls, in microseconds. Goal (issue 2): ratio <= 3 and value < 5 us.

    python bench/codec.py [--json] [--repeats 7] [--number 5000]

Where the time goes (FGNetFDM, CPython 3.11): ``struct`` unpacks the 108 values in C; turning them
into a 58-field frozen dataclass (17 tuple slices plus one instance dict, filled from a pre-sized
template in one C-level ``update``) costs about three times that again, so decode lands near 4x
the floor while encode (one compiled ``pack(m.a, *m.b, ...)`` call) stays under 3x.

``run()`` returns the rows as ``{name, value, unit, baseline, baseline_value, ratio}`` dicts (the
``testbed bench --json`` shape).
"""

from __future__ import annotations

import argparse
import json
import statistics
import struct
import sys
import timeit
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

if __package__ in (None, ""):  # run as a script: make the checkout importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import protocol
from protocol import net_fdm

GOAL_RATIO = 3.0
GOAL_US = 5.0
# FlightGear generic binary sizes: bool and byte 1, word 2, int/float/fixed 4, double 8 bytes.
_GENERIC_CODES = {
    "bool": "B",
    "byte": "b",
    "word": "H",
    "int": "i",
    "float": "f",
    "fixed": "i",
    "double": "d",
}


@dataclass(frozen=True)
class Case:
    """One codec direction and its struct floor, both callables of no arguments."""

    name: str
    ours: Callable[[], object]
    floor: Callable[[], object]
    baseline: str


def _generic_cases() -> list[Case]:
    from protocol import generic  # another module of this package; imported lazily on purpose

    path = protocol.xml_path("testbed-state")
    out = generic.load(path).output
    if out is None:
        raise RuntimeError(f"{path} has no <output> section")
    chunks = ET.parse(path).getroot().findall("generic/output/chunk")
    nodes = [str(c.findtext("node")) for c in chunks]
    types = [str(c.findtext("type", "int")) for c in chunks]
    values: dict[str, float | bool] = {
        n: (True if t == "bool" else float(i) + 0.25)
        for i, (n, t) in enumerate(zip(nodes, types, strict=True))
    }
    data = out.encode(values)
    floor = struct.Struct(">" + "".join(_GENERIC_CODES[t] for t in types) + "I")  # + footer magic
    if floor.size != len(data):
        raise RuntimeError(f"floor layout is {floor.size} bytes but the datagram is {len(data)}")
    flat = floor.unpack(data)
    return [
        Case(
            "generic.testbed-state.encode",
            lambda: out.encode(values),
            lambda: floor.pack(*flat),
            "struct.pack",
        ),
        Case(
            "generic.testbed-state.decode",
            lambda: out.decode(data),
            lambda: floor.unpack(data),
            "struct.unpack",
        ),
    ]


def _net_fdm_cases() -> list[Case]:
    msg = net_fdm.NetFDM(lon_rad=-2.1, lat_rad=0.65, alt_m=500.0, phi_rad=0.05, vcas_kt=95.0,
                         rpm=(2400.0, 0.0, 0.0, 0.0), num_engines=1, wow=(1, 1, 0))  # fmt: skip
    data = net_fdm.encode(msg)
    floor = net_fdm.TABLE.struct  # the same 408-byte layout, fed an already flat tuple
    flat = floor.unpack(data)
    return [
        Case("net_fdm.encode", lambda: net_fdm.encode(msg), lambda: floor.pack(*flat), "struct.pack"),
        Case("net_fdm.decode", lambda: net_fdm.decode(data), lambda: floor.unpack(data), "struct.unpack"),
    ]


def _per_call_us(fn: Callable[[], object], number: int) -> float:
    return timeit.timeit(fn, number=number) / number * 1e6


def _measure(case: Case, repeats: int, number: int) -> dict[str, Any]:
    ours: list[float] = []
    floor: list[float] = []
    for _ in range(repeats):  # interleaved, so a noisy neighbour slows both sides alike
        ours.append(_per_call_us(case.ours, number))
        floor.append(_per_call_us(case.floor, number))
    value, base = statistics.median(ours), statistics.median(floor)
    return {
        "name": case.name,
        "value": round(value, 3),
        "unit": "us",
        "baseline": case.baseline,
        "baseline_value": round(base, 3),
        "ratio": round(value / base, 2),
    }


def run(repeats: int = 7, number: int = 5000) -> list[dict[str, Any]]:
    """Measure every case. If ``protocol.generic`` cannot be imported its rows are left out and the
    reason is kept in :data:`UNAVAILABLE`."""
    UNAVAILABLE.clear()
    cases: list[Case] = []
    try:
        cases += _generic_cases()
    except ImportError as exc:
        UNAVAILABLE["generic.testbed-state"] = f"protocol.generic not importable: {exc}"
    cases += _net_fdm_cases()
    return [_measure(case, repeats, number) for case in cases]


#: Rows that could not be measured in the last :func:`run`, with the reason.
UNAVAILABLE: dict[str, str] = {}


def _table(rows: list[dict[str, Any]]) -> str:
    goal = f"goal (<= {GOAL_RATIO:g}x, < {GOAL_US:g} us)"
    head = f"{'datagram codec':32} {'ours us':>9} {'floor us':>9} {'ratio':>6}  {goal}"
    lines = [head, "-" * len(head)]
    for r in rows:
        ok = r["ratio"] <= GOAL_RATIO and r["value"] < GOAL_US
        lines.append(f"{r['name']:32} {r['value']:9.3f} {r['baseline_value']:9.3f} {r['ratio']:6.2f}  "
                     f"{'met' if ok else 'MISSED'} (floor: {r['baseline']})")  # fmt: skip
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print the rows as one JSON list")
    parser.add_argument("--repeats", type=int, default=7, help="runs per case (the median is reported)")
    parser.add_argument("--number", type=int, default=5000, help="calls per run")
    args = parser.parse_args(argv)
    rows = run(args.repeats, args.number)
    print(json.dumps(rows, indent=2) if args.json else _table(rows))
    for name, reason in UNAVAILABLE.items():
        print(f"not measured: {name}: {reason}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
