#!/usr/bin/env python3
"""Encode/decode time per datagram of the testbed's wire codecs, against ``struct`` as the floor.

Rows: the testbed's binary state protocol through ``protocol.generic`` (testbed-state.xml, 31 chunks
+ footer, 149 bytes), its controls protocol as the server decodes it (testbed-ctrls.xml <input>: 12
floats clipped to their bounds and 2 doubles, 64 bytes) -- the lockstep hot path, each bound once as
a caller binds it (``Direction.encoder()`` / ``decoder()``) -- and, for scale with no goal, the same
state protocol on the generated Python path alone (``speed="generated"``) and FGNetFDM v24 through
``protocol.net_fdm`` (58 fields, 108 values, 408 bytes; a readable codec for a 30 Hz viewer stream).
The floor is a bare ``struct.Struct.pack(*flat)`` / ``unpack(data)`` of the same byte layout (footer
included), fed a tuple that is already flat and returning one: it does none of the work the API has
to do (read a dict / build a dict or a dataclass, check footer, counts, version, finiteness, -0.0).
Ours and the floor are timed alternately, ``--repeats`` times ``--number`` calls each, so a noisy
neighbour hits both alike.

Time is this thread's CPU time (``--clock thread``, the default): on a machine shared with other
jobs a preemption lands in whichever timed block is running, far more often in the longer one (ours),
so wall-clock numbers (``--clock wall``) are inflated and their ratios biased against ours.

Columns: ``ours us`` and ``floor us`` are medians over the repeats; ``ratio`` is their quotient (the
goal of the lockstep rows: ratio <= 3 and ours < 5 us). ``best`` is the ratio of the fastest
repeats: on a machine shared by other jobs the medians swing with the load, the minima much less, so
both are shown. Run it niced on a busy machine (``nice -n -5 python bench/codec.py``).

    python bench/codec.py [--json] [--repeats 15] [--number 2000] [--clock thread|wall]

Where the time goes (CPython 3.11): the floor creates the values in C. The generic decoder also
stores each value into a dict (a pre-sized template copy, one store per key). The generic encoder
reads its input with one itemgetter call (one that uses the caller's own key strings), then checks
types with one C-level ``sum`` and -0.0 with one regex search before ``pack``.

``run()`` returns the rows as ``{name, value, unit, baseline, baseline_value, ratio}`` dicts (the
``testbed bench --json`` shape).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import struct
import sys
import time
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
    """One codec direction and its struct floor: two statements timed in the same namespace.

    Statements, not lambdas: a wrapper call would add the same ~50 ns to both sides and flatter
    the ratio. Each side is one call of a pre-bound function, exactly as a caller makes it.
    """

    name: str
    ours: str
    floor: str
    env: dict[str, Any]
    baseline: str


def _generic_cases() -> list[Case]:
    from protocol import generic  # another module of this package; imported lazily on purpose

    path = protocol.xml_path("testbed-state")
    out = generic.load(path).output
    pure = generic.load(path, speed="generated").output  # the generated Python path alone
    if out is None or pure is None:
        raise RuntimeError(f"{path} has no <output> section")
    chunks = ET.parse(path).getroot().findall("generic/output/chunk")
    nodes = [str(c.findtext("node")) for c in chunks]
    types = [str(c.findtext("type", "int")) for c in chunks]
    # Irregular values of mixed sign and size, so the bytes are as varied as a real state's.
    values: dict[str, float | bool] = {
        n: (True if t == "bool" else math.sin(i + 1.0) * 10.0 ** (i % 4))
        for i, (n, t) in enumerate(zip(nodes, types, strict=True))
    }
    data = out.encode(values)
    floor = struct.Struct(">" + "".join(_GENERIC_CODES[t] for t in types) + "I")  # + footer magic
    if floor.size != len(data):
        raise RuntimeError(f"floor layout is {floor.size} bytes but the datagram is {len(data)}")
    env = {"encode": out.encoder(), "decode": out.decoder(), "pack": floor.pack, "unpack": floor.unpack,
           "values": values, "data": data, "flat": floor.unpack(data),
           "py_encode": pure.encoder(), "py_decode": pure.decoder()}
    if not generic.HAS_C_CODEC:
        UNAVAILABLE["generic C codec"] = "protocol.generic._rawcodec not built: every generic row is Python"
    # The controls the fdm_server decodes every step: 12 floats clipped to their <min>/<max>.
    ctrls_path = protocol.xml_path("testbed-ctrls")
    ctrls = generic.load(ctrls_path).input
    if ctrls is None:
        raise RuntimeError(f"{ctrls_path} has no <input> section")
    ctrl_chunks = ET.parse(ctrls_path).getroot().findall("generic/input/chunk")
    ctrl_types = [str(c.findtext("type", "int")) for c in ctrl_chunks]
    ctrl_floor = struct.Struct(">" + "".join(_GENERIC_CODES[t] for t in ctrl_types))
    ctrl_data = ctrls.encode({c.node: 0.1 * i for i, c in enumerate(ctrls.chunks)})
    if ctrl_floor.size != len(ctrl_data):
        raise RuntimeError(f"floor layout is {ctrl_floor.size} bytes but the datagram is {len(ctrl_data)}")
    env.update(ctrl_decode=ctrls.decoder(), ctrl_unpack=ctrl_floor.unpack, ctrl_data=ctrl_data)
    return [
        Case("generic.testbed-state.encode", "encode(values)", "pack(*flat)", env, "struct.pack"),
        Case("generic.testbed-state.decode", "decode(data)", "unpack(data)", env, "struct.unpack"),
        Case("generic.testbed-ctrls.decode", "ctrl_decode(ctrl_data)", "ctrl_unpack(ctrl_data)", env,
             "struct.unpack"),
        Case(f"{PURE} generic encode", "py_encode(values)", "pack(*flat)", env, "struct.pack"),
        Case(f"{PURE} generic decode", "py_decode(data)", "unpack(data)", env, "struct.unpack"),
    ]


#: Rows of the generated Python path, which the C codec falls back to (shown for scale; no goal).
PURE = "  pure-Python"
#: FGNetFDM rows: its readable codec, shown for scale (no goal: it serves a 30 Hz viewer stream).
NO_GOAL = frozenset({"net_fdm.encode", "net_fdm.decode"})


def _net_fdm_cases() -> list[Case]:
    msg = net_fdm.NetFDM(lon_rad=-2.1, lat_rad=0.65, alt_m=500.0, phi_rad=0.05, vcas_kt=95.0,
                         rpm=(2400.0, 0.0, 0.0, 0.0), num_engines=1, wow=(1, 1, 0))
    data = net_fdm.encode(msg)
    floor = net_fdm.TABLE.struct  # the same 408-byte layout, fed an already flat tuple
    env = {"encode": net_fdm.encode, "decode": net_fdm.decode, "pack": floor.pack, "unpack": floor.unpack,
           "msg": msg, "data": data, "flat": floor.unpack(data)}
    return [
        Case("net_fdm.encode", "encode(msg)", "pack(*flat)", env, "struct.pack"),
        Case("net_fdm.decode", "decode(data)", "unpack(data)", env, "struct.unpack"),
    ]


#: ``thread``: CPU time of this thread (time.thread_time), which a preemption by another process
#: does not inflate; ``wall``: time.perf_counter, which it does -- and more for the side whose
#: timed block is longer, so on a loaded machine wall-clock ratios are biased against ours.
CLOCKS: dict[str, Callable[[], float]] = {"thread": time.thread_time, "wall": time.perf_counter}


def _per_call_us(stmt: str, env: dict[str, Any], number: int, clock: str) -> float:
    return timeit.Timer(stmt, timer=CLOCKS[clock], globals=env).timeit(number) / number * 1e6


def _measure(case: Case, repeats: int, number: int, clock: str = "thread") -> tuple[dict[str, Any], float]:
    """The row (medians) and the ratio of the fastest repeats."""
    ours: list[float] = []
    floor: list[float] = []
    for _ in range(repeats):  # interleaved, so a noisy neighbour slows both sides alike
        ours.append(_per_call_us(case.ours, case.env, number, clock))
        floor.append(_per_call_us(case.floor, case.env, number, clock))
    value, base = statistics.median(ours), statistics.median(floor)
    row = {
        "name": case.name,
        "value": round(value, 3),
        "unit": "us",
        "baseline": case.baseline,
        "baseline_value": round(base, 3),
        "ratio": round(value / base, 2),
    }
    return row, min(ours) / min(floor)


def _cases() -> list[Case]:
    UNAVAILABLE.clear()
    cases: list[Case] = []
    try:
        cases += _generic_cases()
    except ImportError as exc:
        UNAVAILABLE["generic.testbed-state"] = f"protocol.generic not importable: {exc}"
    return cases + _net_fdm_cases()


def run(repeats: int = 15, number: int = 2000, clock: str = "thread") -> list[dict[str, Any]]:
    """Measure every case. If ``protocol.generic`` cannot be imported its rows are left out and the
    reason is kept in :data:`UNAVAILABLE`."""
    return [_measure(case, repeats, number, clock)[0] for case in _cases()]


#: Rows that could not be measured in the last :func:`run`, with the reason.
UNAVAILABLE: dict[str, str] = {}


def _table(measured: list[tuple[dict[str, Any], float]]) -> str:
    goal = f"goal (<= {GOAL_RATIO:g}x, < {GOAL_US:g} us)"
    head = f"{'datagram codec':30} {'ours us':>8} {'floor us':>8} {'ratio':>6} {'best':>6}  {goal}"
    lines = [head, "-" * len(head)]
    for r, best in measured:
        ok = r["ratio"] <= GOAL_RATIO and r["value"] < GOAL_US
        no_goal = r["name"].startswith(PURE) or r["name"] in NO_GOAL
        verdict = "no goal" if no_goal else "met" if ok else "MISSED"
        lines.append(f"{r['name']:30} {r['value']:8.3f} {r['baseline_value']:8.3f} {r['ratio']:6.2f} "
                     f"{best:6.2f}  {verdict} (floor: {r['baseline']})")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print the rows as one JSON list")
    parser.add_argument("--repeats", type=int, default=15, help="runs per case (the median is reported)")
    parser.add_argument("--number", type=int, default=2000, help="calls per run")
    parser.add_argument("--clock", choices=sorted(CLOCKS), default="thread",
                        help="thread: CPU time of this thread (default); wall: elapsed time")
    args = parser.parse_args(argv)
    measured = [_measure(case, args.repeats, args.number, args.clock) for case in _cases()]
    print(json.dumps([r for r, _ in measured], indent=2) if args.json else _table(measured))
    for name, reason in UNAVAILABLE.items():
        print(f"not measured: {name}: {reason}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
