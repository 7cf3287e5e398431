#!/usr/bin/env python3
"""Realtime mode: control-to-state latency, and how many servers hold 1x real time on the machine.

Rows:

* ``VM floor``: a loop that only reads the clock (no sleep, no syscall) for 5 s; per 120 Hz frame
  its longest gap between two readings, p99 over the frames, and the guest's "steal" time from
  /proc/stat over the same seconds. On an otherwise idle guest a gap there is time the vCPU itself
  was stopped by the hypervisor (the steal column says how much): a floor under every lateness and
  latency figure below (the goal: frame lateness under 5 ms at p99).
* ``VM floor: socket wake-up``: a child process busy-waits to a 120 Hz grid and sends this process,
  blocked in ``recv``, a datagram with the send time; p99 of send-to-wake-up. No timer is involved
  on either side: what waking any blocked process costs here, a realtime server's included.
* ``scheduler floor``: p99 lateness of a bare Python loop sleeping to a 120 Hz grid in this process,
  measured before the server rows: on a shared machine this, not the server, often sets the lateness.
* ``control-to-state latency p50`` / ``p99``: one realtime server (c172p, 120 Hz physics, state at
  120 Hz so a state can follow every frame) and this process as its client. Each sample sends a
  control datagram with a new sequence number at a random phase of the frame clock and times the
  first state datagram that echoes it (the server applies a control at its next frame and echoes
  its seq from then on). Baseline: the goal, one physics frame plus 1 ms.
* ``realtime capacity``: the largest number N of servers, running at once (realtime, 120 Hz, state
  at 30 Hz to this process), that *all* hold 1x real time (frames run >= 99 % of wall time x 120,
  nothing skipped) with p99 frame lateness under 5 ms, measured by each server's own counters over
  ``--window-s`` after a warm-up. N steps up by ``--step`` until a round fails or ``--max-servers``;
  the run stays within a few minutes. Baseline: the goal of 50 servers. A round that keeps 1x real
  time but misses the lateness limit is measured once more, with the same servers, and counts
  as missed only if that second window misses too: on this shared VM a stall of the whole guest
  (every server late at once, the median p99 as high as the worst) can fill any single window,
  and overload does not go away in the next five seconds. Both windows are printed ("again"). A
  second row counts the servers that hold 1x real time (>= 99 %, nothing skipped) whatever
  their lateness; the rounds go on while that holds.

    python bench/realtime.py [--json] [--samples 300] [--max-servers 80] [--step 10] [--window-s 5]

``run()`` returns ``[{name, value, unit, baseline, baseline_value, ratio}]`` (``testbed bench``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import socket
import statistics
import struct
import sys
import time
from pathlib import Path
from typing import Any

if __package__ in (None, ""):  # run as a script: make the checkout importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench._proc import cpu_s  # noqa: E402 -- after the checkout is importable

PHYSICS_HZ = 120.0
LATENCY_GOAL_MS = 1000.0 / PHYSICS_HZ + 1.0
CAPACITY_GOAL = 50
LATENESS_P99_LIMIT_MS = 5.0
_GOAL = "goal: 1 frame + 1 ms"


def _percentile(values: list[float], q: float) -> float:
    """Nearest-rank percentile: the smallest value at least ``q`` of the samples are at or below."""
    ordered = sorted(values)
    return ordered[max(0, min(len(ordered) - 1, math.ceil(q * len(ordered)) - 1))]


def measure_latency(samples: int = 300) -> tuple[float, float]:
    """(p50, p99) control-to-state latency in ms."""
    from agents.link.aircraft_state import Controls
    from agents.link.fdm_client import RealtimeClient
    from agents.link.servers import start_server

    rng = random.Random(1)
    latencies: list[float] = []
    with start_server(["--state-hz", str(PHYSICS_HZ), "--physics-hz", str(PHYSICS_HZ)],
                      mode="realtime") as server:
        with RealtimeClient(server.ctrl_addr, server.mgmt_addr) as client:
            client.subscribe()
            client.wait_state(2.0)
            for i in range(samples):
                time.sleep(rng.uniform(0.01, 0.02))  # random phase against the frame clock
                client.latest()  # drain what is queued, so only fresh states are timed
                client.send(Controls(aileron=0.01 * (i % 10)))
                sent = time.perf_counter()
                state = client.wait_state(1.0)
                while state.seq != client.seq:
                    state = client.wait_state(1.0)
                latencies.append((time.perf_counter() - sent) * 1e3)
    return _percentile(latencies, 0.5), _percentile(latencies, 0.99)


def measure_sleep_floor(seconds: float = 5.0) -> float:
    """p99 lateness (ms) of a bare Python loop sleeping to a 120 Hz grid: what the machine's
    scheduler allows any process right now, the floor under the servers' frame lateness."""
    late: list[float] = []
    start, dt = time.monotonic(), 1.0 / PHYSICS_HZ
    for k in range(1, int(seconds * PHYSICS_HZ) + 1):
        due = start + k * dt
        left = due - time.monotonic()
        if left > 0:
            time.sleep(left)
        late.append((time.monotonic() - due) * 1e3)
    return _percentile(late, 0.99)


def _steal_s() -> float:
    """Seconds of CPU time the hypervisor took from this guest, all vCPUs (/proc/stat "steal")."""
    with open("/proc/stat") as f:
        fields = f.readline().split()
    return int(fields[8]) / os.sysconf("SC_CLK_TCK") if len(fields) > 8 else 0.0


def measure_stall_floor(seconds: float = 5.0) -> tuple[float, float]:
    """(p99 of each 120 Hz frame's longest gap in ms, steal in % of one vCPU) for a loop that only
    reads the clock: it never sleeps nor makes a syscall that could block, so a gap in its clock
    readings is time it did not run: another guest process's (on a busy guest) or, on an idle one,
    the hypervisor's, which no guest process can undo. Where this p99 is above the lateness limit
    on an idle guest, no server can meet that limit on that machine."""
    clock, dt = time.perf_counter, 1.0 / PHYSICS_HZ
    frames = int(seconds * PHYSICS_HZ)
    worst = [0.0] * frames
    steal0 = _steal_s()
    start = last = clock()
    while True:
        now = clock()
        k = int((now - start) / dt)
        if k >= frames:
            break
        gap = now - last
        if gap > worst[k]:
            worst[k] = gap
        last = now
    steal_pct = (_steal_s() - steal0) / (clock() - start) * 100.0
    return _percentile([w * 1e3 for w in worst], 0.99), steal_pct


_SPINNING_SENDER = """
import socket, struct, sys, time
addr = ("127.0.0.1", int(sys.argv[1]))
count, period = int(sys.argv[2]), float(sys.argv[3])
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
clock = time.perf_counter
due = clock() + 0.05
for _ in range(count):
    while clock() < due:
        pass
    sock.sendto(struct.pack("d", clock()), addr)
    due += period
sock.sendto(b"end", addr)
"""


def measure_socket_wakeup(seconds: float = 5.0) -> float:
    """p99 (ms) from a datagram's send to the wake-up of a process blocked in ``recv`` for it, the
    sender a child process that busy-waits to a 120 Hz grid (so no timer of its own is involved):
    the cost of waking any blocked process, a server's state tick included."""
    import subprocess

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(5.0)
    count = int(seconds * PHYSICS_HZ)
    port = str(sock.getsockname()[1])
    args = [sys.executable, "-c", _SPINNING_SENDER, port, str(count), str(1 / PHYSICS_HZ)]
    late: list[float] = []
    with subprocess.Popen(args) as sender:
        try:
            while len(late) < count:
                data = sock.recv(64)
                now = time.perf_counter()  # CLOCK_MONOTONIC: the same clock in both processes
                if len(data) != 8:
                    break
                late.append((now - struct.unpack("d", data)[0]) * 1e3)
        except TimeoutError:
            pass
        finally:
            sender.kill()
            sock.close()
    return _percentile(late, 0.99) if late else float("nan")


def _drain(sock: socket.socket) -> None:
    try:
        while True:
            sock.recv(4096)
    except BlockingIOError:
        pass


def _capacity_round(servers: list[Any], mgmts: list[Any], sink: socket.socket, warmup_s: float,
                    window_s: float) -> dict[str, Any]:
    end = time.monotonic() + warmup_s
    while time.monotonic() < end:
        _drain(sink)
        time.sleep(0.05)
    for m in mgmts:
        m.request("counters", {"reset": True})
    cpu0 = sum(cpu_s(srv.pid) for srv in servers)
    start = time.monotonic()
    while time.monotonic() < start + window_s:
        _drain(sink)
        time.sleep(0.05)
    counters = [m.request("counters", {}) for m in mgmts]
    elapsed = time.monotonic() - start  # the reads are spread over this tail; small against window
    cpu_pct = (sum(cpu_s(srv.pid) for srv in servers) - cpu0) / (elapsed * len(servers)) * 100.0
    p99 = [c["lateness"]["p99_ms"] for c in counters]
    speed = [c["frames"] / (PHYSICS_HZ * elapsed) for c in counters]
    skipped = sum(c["frames_skipped"] for c in counters)
    real_time = all(s >= 0.99 for s in speed) and skipped == 0
    held = real_time and max(p99) < LATENESS_P99_LIMIT_MS
    return {"n": len(servers), "worst_p99_ms": max(p99), "median_p99_ms": statistics.median(p99),
            "slowest_speed": min(speed), "frames_skipped": skipped, "real_time": real_time, "held": held,
            "cpu_per_server_pct": cpu_pct}


def measure_capacity(max_servers: int = 80, step: int = 10, window_s: float = 5.0,
                     warmup_s: float = 2.0, verbose: bool = False) -> tuple[int, int, list[dict[str, Any]]]:
    """(largest N that held the lateness goal, largest N that held 1x real time, per-round details).

    Rounds go on while 1x real time holds, so a busy machine that spoils the lateness goal early
    still shows how far the servers keep up."""
    from agents.link.fdm_client import _Management
    from agents.link.servers import start_servers

    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.setblocking(False)
    sink_addr = f"127.0.0.1:{sink.getsockname()[1]}"
    servers: list[Any] = []
    mgmts: list[Any] = []
    rounds: list[dict[str, Any]] = []
    best = best_real_time = 0
    try:
        n = step
        while n <= max_servers:
            args = ["--state-to", sink_addr, "--physics-hz", str(PHYSICS_HZ), "--state-hz", "30"]
            new = start_servers([args] * (n - len(servers)), mode="realtime")
            servers += new
            mgmts += [_Management(s.mgmt_addr, 2.0, 2) for s in new]
            result = _capacity_round(servers, mgmts, sink, warmup_s, window_s)
            rounds.append(result)
            if verbose:
                print(f"  {result}", file=sys.stderr)
            if result["real_time"] and not result["held"]:  # once more: a VM stall fills one window
                result = _capacity_round(servers, mgmts, sink, warmup_s, window_s) | {"repeat": True}
                rounds.append(result)
                if verbose:
                    print(f"  {result}", file=sys.stderr)
            if not result["real_time"]:
                break
            best_real_time = n
            if result["held"] and best == n - step:
                best = n
            n += step
    finally:
        for m in mgmts:
            m.close()
        for s in servers:
            s.close()
        sink.close()
    return best, best_real_time, rounds


def run(samples: int = 300, max_servers: int = 80, step: int = 10, window_s: float = 5.0,
        verbose: bool = False) -> list[dict[str, Any]]:
    """Measure; returns the rows (see the module docstring)."""
    stall_ms, steal_pct = measure_stall_floor()
    wake_ms = measure_socket_wakeup()
    floor_ms = measure_sleep_floor()
    p50, p99 = measure_latency(samples)
    best, best_real_time, rounds = measure_capacity(max_servers, step, window_s, verbose=verbose)
    return [
        {"name": "VM floor: busy loop p99 per-frame clock gap", "value": stall_ms, "unit": "ms",
         "baseline": "lateness limit", "baseline_value": LATENESS_P99_LIMIT_MS,
         "ratio": stall_ms / LATENESS_P99_LIMIT_MS},
        {"name": "VM floor: hypervisor steal during that loop", "value": steal_pct, "unit": "% vCPU",
         "baseline": "none", "baseline_value": 0.0, "ratio": 0.0},
        {"name": "VM floor: socket wake-up from a spinning sender p99", "value": wake_ms, "unit": "ms",
         "baseline": "lateness limit", "baseline_value": LATENESS_P99_LIMIT_MS,
         "ratio": wake_ms / LATENESS_P99_LIMIT_MS},
        {"name": "scheduler floor: bare sleep loop p99 lateness", "value": floor_ms, "unit": "ms",
         "baseline": "lateness limit", "baseline_value": LATENESS_P99_LIMIT_MS,
         "ratio": floor_ms / LATENESS_P99_LIMIT_MS},
        {"name": "control-to-state latency p50", "value": p50, "unit": "ms", "baseline": _GOAL,
         "baseline_value": LATENCY_GOAL_MS, "ratio": p50 / LATENCY_GOAL_MS},
        {"name": "control-to-state latency p99", "value": p99, "unit": "ms", "baseline": _GOAL,
         "baseline_value": LATENCY_GOAL_MS, "ratio": p99 / LATENCY_GOAL_MS},
        {"name": "realtime capacity (1x at 120 Hz, p99 lateness < 5 ms)", "value": float(best),
         "unit": "servers", "baseline": "goal", "baseline_value": float(CAPACITY_GOAL),
         "ratio": best / CAPACITY_GOAL},
        {"name": "realtime capacity (1x at 120 Hz, nothing skipped)", "value": float(best_real_time),
         "unit": "servers", "baseline": "goal", "baseline_value": float(CAPACITY_GOAL),
         "ratio": best_real_time / CAPACITY_GOAL, "rounds": rounds},
    ]


def _table(rows: list[dict[str, Any]]) -> str:
    lines = [f"{'name':56} {'value':>8} {'unit':8} {'baseline':>9} {'ratio':>6}"]
    for r in rows:
        lines.append(f"{r['name']:56} {r['value']:8.2f} {r['unit']:8} {r['baseline_value']:9.2f} "
                     f"{r['ratio']:6.2f}")
    for r in rows[-1].get("rounds", []):
        lines.append(f"  N={r['n']:3d}{' again' if r.get('repeat') else ''}: CPU "
                     f"{r['cpu_per_server_pct']:.1f} %/server, worst p99 lateness "
                     f"{r['worst_p99_ms']:.2f} ms, median "
                     f"{r['median_p99_ms']:.2f} ms, slowest {r['slowest_speed']:.3f}x, skipped "
                     f"{r['frames_skipped']}, lateness goal {'held' if r['held'] else 'missed'}, "
                     f"1x real time {'held' if r['real_time'] else 'missed'}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--json", action="store_true", help="print the rows as one JSON list")
    parser.add_argument("--samples", type=int, default=300)
    parser.add_argument("--max-servers", type=int, default=80)
    parser.add_argument("--step", type=int, default=10)
    parser.add_argument("--window-s", type=float, default=5.0)
    parser.add_argument("--verbose", action="store_true", help="print each capacity round on stderr")
    args = parser.parse_args(argv)
    rows = run(args.samples, args.max_servers, args.step, args.window_s, args.verbose)
    print(json.dumps(rows) if args.json else _table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
