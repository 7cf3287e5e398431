#!/usr/bin/env python3
"""Lockstep throughput over UDP against stepping the same JSBSim model in-process, in the same run.

Rows (c172p, 120 Hz, 12 frames per step, the same trimmed initial conditions):

* ``in-process JSBSim``: the baseline. One ``FGFDMExec`` stepped in this process: set the controls,
  ``run()`` 12 times, read the state file's properties (``fdm_server.sim.Sim``, no sockets).
* ``lockstep over UDP``: an ``fdm_server`` process started with ``agents.link.servers.start_server``,
  driven from this process (the client is another process than the server) with
  ``agents.link.fdm_client.LockstepClient.step``: encode, send, server decodes, applies, steps 12 frames,
  encodes, replies, client decodes into ``AircraftState``.

* ``lockstep over UDP, N servers together`` (extra row): ``--fleet`` servers stepped by one client
  the way the environments do it (``send`` to every server, then ``receive`` from each), aggregate
  steps per second: the servers step in parallel on the machine's cores.

* ``floor: bare UDP round trip, peer busy one in-process step`` (extra row): no JSBSim, no codec;
  a child process answers each datagram after spinning for the in-process step time of the same
  round (measured just before). What
  lockstep would reach with zero Python overhead on the machine running the bench: the price of
  waking a process that blocked for the length of a step (on a KVM guest with halt-polling off it
  is far larger than a syscall), which no server or client code can remove.

* ``JSBSim step right after a socket wait`` (extra row): p50 time of one in-process step taken just
  after this process blocked in ``recv`` for the echo peer's immediate answer, against the same
  step in a tight loop (alternating): what a blocking lockstep server pays inside the physics for
  the caches it lost while asleep.

* ``CPU/step in-process / (server+client)``: CPU time per step in-process divided by server +
  client CPU time per step over UDP (from /proc and ``process_time``): the cost of the process
  boundary, which unlike wall time hardly depends on what else the machine runs. (Wall-clock
  throughput can beat it: after ``sendto`` wakes the client, each side finishes its own tail of the
  step on the other core.)

* ``jsbgym env in-process`` (extra row, where jsbgym is installed: the ``bench`` extra): jsbgym's
  c172p heading task (the env ``bench/a2c_throughput.py`` uses; 12 JSBSim frames a step at its
  60 Hz), zero actions, time inside ``env.step`` only (its episode resets reload the model and are
  left out, as the in-process loop has none). The table's last lines put each lockstep row next
  to it. Without jsbgym the in-process row is compared with a recorded jsbgym figure instead
  (``JSBGYM_STEPS_PER_S``, measured on the project's 2-core KVM guest).

Value: median over ``--runs`` runs of steps per second over ``--steps`` steps; baseline and UDP
runs alternate so machine noise hits both alike. Goal: ratio >= 0.8; the last line says which
lockstep rows meet it (docs/results.md has the current figures and why the blocking row cannot:
its floor row, with no Python work at all, is the limit).

    python bench/lockstep.py [--json] [--runs 5] [--steps 2000]

``run()`` returns ``[{name, value, unit, baseline, baseline_value, ratio}]`` (``testbed bench``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

if __package__ in (None, ""):  # run as a script: make the checkout importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench._proc import cpu_s  # noqa: E402 -- after the checkout is importable

GOAL_RATIO = 0.8
JSBGYM_STEPS_PER_S = 7800.0  # jsbgym's c172p env on the project's 2-core KVM guest (recorded, not re-run)


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    try:
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def _state_keys() -> frozenset[str]:
    import protocol
    import protocol.generic

    direction = protocol.generic.load(protocol.xml_path("testbed-state")).output
    assert direction is not None
    return direction.keys


def _state_record_size() -> int:
    import protocol
    import protocol.generic

    direction = protocol.generic.load(protocol.xml_path("testbed-state")).output
    assert direction is not None and direction.record_size is not None
    return direction.record_size


def _in_process(steps: int, cpu_s_out: list[float] | None = None) -> float:
    """Steps/s of the in-process loop; its CPU seconds (the loop's only) appended to ``cpu_s_out``."""
    from fdm_server.config import InitialConditions
    from fdm_server.sim import Sim

    with _quiet_stdout():  # JSBSim's banner and trim report would spoil --json
        sim = Sim("c172p", 1.0 / 120.0)
        sim.select_state(_state_keys())  # read what the server reads: the state file's properties
        controls = dict(sim.reset(InitialConditions(), 0).controls)
    start, cpu0 = time.perf_counter(), time.process_time()
    for i in range(steps):
        controls["/controls/flight/aileron"] = 0.01 * (i % 7)
        sim.apply_controls(controls)
        sim.step(12)
        sim.read_state()
    rate = steps / (time.perf_counter() - start)
    if cpu_s_out is not None:
        cpu_s_out.append(time.process_time() - cpu0)
    return rate


def _jsbgym_env() -> Any | None:
    """jsbgym's c172p env (the ``bench`` extra), or None where jsbgym is not installed."""
    try:
        from bench.a2c_throughput import _jsbgym_factory
    except ImportError:
        return None
    try:
        with _quiet_stdout():
            env = _jsbgym_factory()()
            env.reset(seed=0)
    except Exception:  # jsbgym missing or broken: the row says it was not measured
        return None
    return env


def _jsbgym(env: Any, steps: int) -> float:
    """jsbgym env steps per second (12 JSBSim frames a step at its 60 Hz), time in ``step`` only:
    its episode resets reload the model and are left out, as the in-process loop has none."""
    action = env.action_space.sample() * 0
    step, clock, spent = env.step, time.perf_counter, 0.0
    for _ in range(steps):
        start = clock()
        _, _, terminated, truncated, _ = step(action)
        spent += clock() - start
        if terminated or truncated:
            with _quiet_stdout():
                env.reset()
    return steps / spent


def _over_udp(client: Any, steps: int, server_pid: int | None = None,
              cpu_s_out: list[tuple[float, float]] | None = None) -> float:
    """Steps/s over UDP; with ``server_pid``, the loop's (server, client) CPU seconds appended to
    ``cpu_s_out`` (the reset before it left out)."""
    from dataclasses import replace

    base = client.trim_controls
    variants = [replace(base, aileron=0.01 * k) for k in range(7)]
    client.reset()
    server0 = cpu_s(server_pid) if server_pid is not None else 0.0
    start, cpu0 = time.perf_counter(), time.process_time()
    for i in range(steps):
        client.step(variants[i % 7])
    rate = steps / (time.perf_counter() - start)
    if server_pid is not None and cpu_s_out is not None:
        cpu_s_out.append((cpu_s(server_pid) - server0, time.process_time() - cpu0))
    return rate


_ECHO_PEER = """
import socket, struct, time
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
sock.bind(("127.0.0.1", 0))
print(sock.getsockname()[1], flush=True)
clock = time.perf_counter
while True:
    data, addr = sock.recvfrom(2048)
    if len(data) < 8:
        break
    until = clock() + struct.unpack_from("d", data)[0]  # the datagram says how long to be busy
    while clock() < until:
        pass
    sock.sendto(data, addr)
"""


@contextlib.contextmanager
def _echo_peer() -> Iterator[Any]:
    """A connected socket to a child process running ``_ECHO_PEER``."""
    import socket
    import subprocess

    peer = subprocess.Popen([sys.executable, "-c", _ECHO_PEER], stdout=subprocess.PIPE)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        assert peer.stdout is not None
        sock.connect(("127.0.0.1", int(peer.stdout.readline())))
        sock.settimeout(5.0)
        yield sock
        sock.send(b"quit")
        peer.wait(5.0)
    finally:
        sock.close()
        if peer.poll() is None:
            peer.kill()
            peer.wait()


def _round_trip_floor(sock: Any, busy_s: float, steps: int) -> float:
    """Round trips per second to the echo peer, busy ``busy_s`` before each answer."""
    import struct

    datagram = struct.pack("d", busy_s).ljust(_state_record_size(), b"\0")  # a state datagram's size
    start = time.perf_counter()
    for _ in range(steps):
        sock.send(datagram)
        sock.recv(2048)
    return steps / (time.perf_counter() - start)


def _step_after_wait(sock: Any, steps: int) -> tuple[float, float]:
    """(hot, after a wait): p50 microseconds of one in-process step (apply, 12 frames, read) in a
    tight loop, and the same step taken right after this process blocked in ``recv`` for an echo
    peer's immediate answer -- what a lockstep server does. The difference is the cost of cold
    caches after a wake-up, paid inside the physics."""
    import struct

    from fdm_server.config import InitialConditions
    from fdm_server.sim import Sim

    with _quiet_stdout():
        sim = Sim("c172p", 1.0 / 120.0)
        sim.select_state(_state_keys())
        controls = dict(sim.reset(InitialConditions(), 0).controls)
    clock = time.perf_counter
    hot: list[float] = []
    woken: list[float] = []
    datagram = struct.pack("d", 0.0).ljust(_state_record_size(), b"\0")
    for i in range(2 * steps):
        if i % 2:
            sock.send(datagram)
            sock.recv(2048)
        start = clock()
        sim.apply_controls(controls)
        sim.step(12)
        sim.read_state()
        (woken if i % 2 else hot).append(clock() - start)
    return statistics.median(hot) * 1e6, statistics.median(woken) * 1e6


def _cpu_per_step(client: Any, server_pid: int, steps: int) -> tuple[float, float, float]:
    """CPU microseconds per step of the stepping loops alone (no model load, reset or trim):
    (in-process, server over UDP, client over UDP)."""
    loop: list[float] = []
    udp: list[tuple[float, float]] = []
    _in_process(steps, loop)
    _over_udp(client, steps, server_pid, udp)
    (server, client_cpu), = udp
    return loop[0] / steps * 1e6, server / steps * 1e6, client_cpu / steps * 1e6


def _fleet_over_udp(clients: list[Any], steps: int) -> float:
    """Aggregate steps/s of several servers stepped together: send to all, then gather."""
    for c in clients:
        c.reset()
    start = time.perf_counter()
    for _ in range(steps):
        for c in clients:
            c.send(c.trim_controls)
        for c in clients:
            c.receive()
    return steps * len(clients) / (time.perf_counter() - start)


SPIN_US = 300.0  # the spin row: both ends busy-poll this long for the next datagram before blocking


def run(runs: int = 5, steps: int = 2000, fleet: int = 4) -> list[dict[str, Any]]:
    """Measure; returns the rows (see the module docstring)."""
    from agents.link.fdm_client import LockstepClient
    from agents.link.servers import start_servers

    baseline: list[float] = []
    jsbgym: list[float] = []
    udp: list[float] = []
    parallel: list[float] = []
    floor: list[float] = []
    spun: list[float] = []
    servers = start_servers([["--frames-per-step", "12"]] * max(1, fleet)
                            + [["--frames-per-step", "12", "--spin-us", str(SPIN_US)]])
    spinner = servers.pop()
    spin_client = LockstepClient(spinner.ctrl_addr, spinner.mgmt_addr, timeout_s=1.0, spin_s=SPIN_US * 1e-6)
    clients = [LockstepClient(s.ctrl_addr, s.mgmt_addr, timeout_s=1.0) for s in servers]
    gym_env = _jsbgym_env()
    try:
        client = clients[0]
        _over_udp(client, 200)  # warm up both ends
        _in_process(200)
        with _echo_peer() as peer:
            for _ in range(runs):
                baseline.append(_in_process(steps))
                if gym_env is not None:
                    jsbgym.append(_jsbgym(gym_env, steps))
                udp.append(_over_udp(client, steps))
                floor.append(_round_trip_floor(peer, 1.0 / baseline[-1], steps))
                spun.append(_over_udp(spin_client, steps))
                if fleet > 1:
                    parallel.append(_fleet_over_udp(clients, steps // fleet))
            hot_us, woken_us = _step_after_wait(peer, steps)
        cpu = _cpu_per_step(client, servers[0].pid, max(steps, 2000))
        resends = sum(c.resends for c in clients)
    finally:
        if gym_env is not None:
            gym_env.close()
        for c in [*clients, spin_client]:
            c.close()
        for s in [*servers, spinner]:
            s.close()
    base = statistics.median(baseline)
    ours = statistics.median(udp)
    gym_rate = statistics.median(jsbgym) if jsbgym else JSBGYM_STEPS_PER_S
    gym_name = "jsbgym in-process env" if jsbgym else "jsbgym in-process (recorded figure, not re-run)"
    rows = [
        {"name": "in-process JSBSim (12 frames/step)", "value": base, "unit": "steps/s",
         "baseline": gym_name, "baseline_value": gym_rate, "ratio": base / gym_rate},
        {"name": "lockstep over UDP (12 frames/step)", "value": ours, "unit": "steps/s",
         "baseline": "in-process JSBSim (12 frames/step)", "baseline_value": base, "ratio": ours / base,
         "resends": resends, "runs": runs, "steps": steps},
    ]
    cpu_in, cpu_server, cpu_client = cpu
    rows.append({"name": "CPU/step in-process / (server+client)", "value": cpu_in / (cpu_server + cpu_client),
                 "unit": "ratio", "baseline": "goal", "baseline_value": GOAL_RATIO,
                 "ratio": cpu_in / (cpu_server + cpu_client) / GOAL_RATIO,
                 "cpu_us_per_step": {"in_process": cpu_in, "server": cpu_server, "client": cpu_client}})
    rows.append({"name": "floor: bare UDP round trip, peer busy", "value": statistics.median(floor),
                 "unit": "steps/s",
                 "baseline": "in-process JSBSim (12 frames/step)", "baseline_value": base,
                 "ratio": statistics.median(floor) / base})
    rows.append({"name": f"lockstep over UDP, --spin-us {SPIN_US:.0f} both ends",
                 "value": statistics.median(spun),
                 "unit": "steps/s", "baseline": "in-process JSBSim (12 frames/step)", "baseline_value": base,
                 "ratio": statistics.median(spun) / base})
    rows.append({"name": "JSBSim step right after a socket wait (p50)", "value": woken_us, "unit": "us",
                 "baseline": "the same step in a tight loop (p50)", "baseline_value": hot_us,
                 "ratio": woken_us / hot_us})
    if jsbgym:
        rows.append({"name": "jsbgym env in-process (12 frames, 60 Hz)", "value": gym_rate,
                     "unit": "steps/s", "baseline": "in-process JSBSim (12 frames/step)",
                     "baseline_value": base, "ratio": gym_rate / base})
    if parallel:
        together = statistics.median(parallel)
        rows.append({"name": f"lockstep over UDP, {fleet} servers together", "value": together,
                     "unit": "steps/s", "baseline": "in-process JSBSim (12 frames/step)",
                     "baseline_value": base, "ratio": together / base})
    return rows


def _table(rows: list[dict[str, Any]]) -> str:
    lines = [f"{'name':44} {'value':>10} {'unit':8} {'baseline':>10} {'ratio':>7}"]
    for r in rows:
        digits = 2 if r["unit"] == "ratio" else 0
        lines.append(f"{r['name']:44} {r['value']:10.{digits}f} {r['unit']:8} "
                     f"{r['baseline_value']:10.{digits}f} {r['ratio']:7.2f}")
        if "cpu_us_per_step" in r:
            cpu = r["cpu_us_per_step"]
            lines.append(f"  CPU us/step: in-process {cpu['in_process']:.0f}, server {cpu['server']:.0f}, "
                         f"client {cpu['client']:.0f}")
    gym = next((r for r in rows if r["name"].startswith("jsbgym")), None)
    # one aircraft over UDP against one in-process: the fleet row is 4 aircraft's aggregate on 2 cores
    # against one loop on one core, so it is shown but neither judged nor set against jsbgym
    lockstep = [r for r in rows
                if r["name"].startswith("lockstep over UDP") and "servers together" not in r["name"]]
    if gym is not None:
        label = {"lockstep over UDP (12 frames/step)": "blocking"}
        lines.append("lockstep against jsbgym's env in the same run: " + ", ".join(
            f"{label.get(r['name'], r['name'].removeprefix('lockstep over UDP, '))} "
            f"{r['value'] / gym['value']:.2f}x" for r in lockstep))
    met = [r["name"] for r in lockstep if r["ratio"] >= GOAL_RATIO]
    lines.append(f"goal: lockstep over UDP / in-process >= {GOAL_RATIO}: "
                 + (f"met by {', '.join(met)}" if met else "missed by every lockstep row"))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--json", action="store_true", help="print the rows as one JSON list")
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--fleet", type=int, default=4, help="servers stepped together in the extra row")
    args = parser.parse_args(argv)
    rows = run(args.runs, args.steps, args.fleet)
    print(json.dumps(rows) if args.json else _table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
