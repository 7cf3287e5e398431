"""``python -m testbed.run.agent_proc``: the realtime agent of one aircraft (target or tracker).

The target flies the scenario's seeded course (``agents.envs.course``) with the PID autopilot; a
tracker holds its formation slot behind the target with ``FormationGuidance``. Each agent binds
the ports its server streams state to (``--state-listen``, and for a tracker ``--target-listen``
where the target's server streams), decides at ``--agent-hz`` and sends controls to ``--ctrl``.
Course time is wall-clock seconds since ``--t0-epoch``, the same for every process of a run, so a
restarted target agent (or the stand-in pilot of ``testbed up``) picks the course up where it was.

With ``--learn HOST:PORT`` a tracker learns online (``agents.rl.a3c.online.tracker``): it flies a local
copy of the global policy and sends gradients to ``agents.rl.a3c.online.learner`` at that address.

Prints ``READY {json}`` once its sockets are bound; exits 2 with ``agent_proc: error: ...``
on bad arguments or a taken port; SIGTERM or SIGINT end it cleanly.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import socket
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NoReturn

from agents.envs.geometry import Slot
from agents.link.aircraft_state import AircraftState
from agents.link.process_lifetime import die_with_parent_unless_set, stop_flag
from agents.pilots.live import Pilot, PolicyTarget, PolicyTracker, ScriptedTarget, ScriptedTracker
from testbed.run.codecs import controls_encoder, parse_addr, state_decoder

STALE_S = 1.0  # a state older than this is not flown on


@dataclass
class _Inbox:
    """The latest state received on one bound socket."""

    sock: socket.socket
    state: AircraftState | None = None
    at: float = -math.inf

    def drain(self) -> None:
        decode = state_decoder()
        while True:
            try:
                data = self.sock.recv(4096)
            except (BlockingIOError, InterruptedError):
                return
            try:
                self.state, self.at = AircraftState.from_wire(decode(data)), time.monotonic()
            except Exception:  # noqa: BLE001, S112 - junk datagrams are skipped, never fatal
                continue

    def fresh(self) -> AircraftState | None:
        return self.state if time.monotonic() - self.at <= STALE_S else None


class _PeerInbox:
    """The latest state of every other tracker, told apart by source port (their server's ctrl port)."""

    def __init__(self, sock: socket.socket, ports: Sequence[int]) -> None:
        self.sock, self.ports = sock, tuple(ports)
        self.latest: dict[int, tuple[AircraftState, float]] = {}

    def drain(self) -> None:
        decode = state_decoder()
        while True:
            try:
                data, addr = self.sock.recvfrom(4096)
            except (BlockingIOError, InterruptedError):
                return
            if addr[1] not in self.ports:
                continue
            try:
                self.latest[addr[1]] = (AircraftState.from_wire(decode(data)), time.monotonic())
            except Exception:  # noqa: BLE001, S112 - junk datagrams are skipped, never fatal
                continue

    def fresh(self) -> list[AircraftState | None]:
        """In ``ports`` order; None for a neighbour not heard from for ``STALE_S``."""
        now = time.monotonic()
        out: list[AircraftState | None] = []
        for port in self.ports:
            seen = self.latest.get(port)
            out.append(seen[0] if seen is not None and now - seen[1] <= STALE_S else None)
        return out


def _fail(message: str) -> NoReturn:
    print(f"agent_proc: error: {message}", file=sys.stderr, flush=True)
    raise SystemExit(2)


def _bind(text: str) -> socket.socket:
    """Bind ``HOST:PORT``, or take over ``fd:N``, a socket the parent bound and passed down."""
    if text.startswith("fd:"):
        try:
            sock = socket.socket(fileno=int(text[3:]))
        except (ValueError, OSError) as exc:
            _fail(f"{text}: not an inherited socket: {exc}")
        if sock.type != socket.SOCK_DGRAM:
            _fail(f"{text}: not a UDP socket")
        sock.setblocking(False)
        return sock
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind(parse_addr(text))
    except OSError as exc:
        sock.close()
        _fail(f"cannot bind {text}: {exc.strerror}")
    sock.setblocking(False)
    return sock


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="agent_proc", description=__doc__.split("\n")[0])
    p.add_argument("--role", choices=("target", "tracker"), required=True)
    p.add_argument("--callsign", required=True)
    p.add_argument("--ctrl", required=True, help="HOST:PORT of the server's control input")
    p.add_argument("--mgmt", required=True, help="HOST:PORT of the server's management channel")
    p.add_argument("--state-listen", required=True,
                   help="HOST:PORT where this aircraft's state arrives, or fd:N, an inherited bound socket")
    p.add_argument("--target-listen", help="HOST:PORT (or fd:N) where the target's state arrives (trackers)")
    p.add_argument("--slot", help="AFT_M,RIGHT_M,UP_M (trackers)")
    p.add_argument("--peers-listen", help="HOST:PORT (or fd:N) where other trackers' state arrives")
    p.add_argument("--peer-ports", default="", help="other trackers' server ctrl ports, in order")
    p.add_argument("--policy", default="scripted", help="scripted, or a policy file")
    p.add_argument("--learn", default=None, metavar="HOST:PORT",
                   help="trackers: learn online, sending gradients to this online learner (TCP)")
    p.add_argument("--agent-hz", type=float, default=10.0)
    p.add_argument("--t0-epoch", type=float, default=None, help="run start (UNIX time); default now")
    p.add_argument("--course-seed", type=int, default=1)
    p.add_argument("--course-duration-s", type=float, default=600.0)
    p.add_argument("--start", default="0,3000,95", help="HEADING_DEG,ALT_FT,SPEED_KT the course starts from")
    return p


def _floats(text: str, n: int, name: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != n:
        _fail(f"{name} must be {n} comma-separated numbers, got {text!r}")
    return values


def _pilot(args: argparse.Namespace) -> Pilot:
    if args.role == "tracker":
        if not args.slot or not args.target_listen:
            _fail("a tracker needs --slot and --target-listen")
        aft, right, up = _floats(args.slot, 3, "--slot")
        if args.learn:
            return _learned(lambda: _learning_tracker(Slot(aft, right, up), args))
        if args.policy == "scripted":
            return ScriptedTracker(Slot(aft, right, up))
        return _learned(lambda: PolicyTracker(Slot(aft, right, up), args.policy))
    t0 = time.time() if args.t0_epoch is None else args.t0_epoch
    heading, alt, speed = _floats(args.start, 3, "--start")
    course = ScriptedTarget.make_course(args.course_seed, args.course_duration_s, (heading, alt, speed))
    if args.policy == "scripted":
        return ScriptedTarget(course, t0)
    return _learned(lambda: PolicyTarget(course, t0, args.policy))


def _learning_tracker(slot: Slot, args: argparse.Namespace) -> Pilot:
    """A tracker that learns online (``agents.rl.a3c.online.tracker``); its link thread starts here."""
    from agents.rl.a3c.online.tracker import LearningTracker, LearnLink

    link = LearnLink(parse_addr(args.learn), args.callsign).start()
    return LearningTracker(slot, link, args.agent_hz, args.callsign)


def _learned(build: Callable[[], Pilot]) -> Pilot:
    """Load a learned pilot; a bad policy file is a one-line error (exit 2)."""
    try:
        return build()
    except Exception as exc:  # noqa: BLE001 - PolicyFileError, CheckpointError, torch's own, shape errors
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        _fail(first if len(first) <= 240 else first[:237] + "...")


@dataclass
class _Links:
    """Every socket of one agent."""

    own: _Inbox
    target: _Inbox | None
    peers: _PeerInbox | None
    out: socket.socket
    ctrl: tuple[str, int]

    def drain(self) -> None:
        for inbox in (self.own, self.target, self.peers):
            if inbox is not None:
                inbox.drain()


def _links(args: argparse.Namespace) -> _Links:
    try:
        ctrl = parse_addr(args.ctrl)
        peer_ports = [int(p) for p in args.peer_ports.split(",") if p]
    except ValueError as exc:
        _fail(f"--ctrl / --peer-ports: {exc}")
    return _Links(
        own=_Inbox(_bind(args.state_listen)),
        target=_Inbox(_bind(args.target_listen)) if args.target_listen else None,
        peers=_PeerInbox(_bind(args.peers_listen), peer_ports) if args.peers_listen else None,
        out=socket.socket(socket.AF_INET, socket.SOCK_DGRAM),
        ctrl=ctrl,
    )


def run(argv: Sequence[str] | None = None) -> int:
    """Fly until SIGTERM/SIGINT; returns the exit code."""
    args = _parser().parse_args(argv)
    # The supervisor's SIGKILL stays (it reaches a stopped or slow agent too); started by hand: SIGTERM.
    die_with_parent_unless_set()
    pilot = _pilot(args)
    links = _links(args)
    stop = stop_flag()
    host, port = links.own.sock.getsockname()[:2]
    print("READY " + json.dumps({"callsign": args.callsign, "role": args.role, "policy": args.policy,
                                 "state": f"{host}:{port}", "ctrl": args.ctrl}), flush=True)
    sent = _fly(pilot, links, 1.0 / args.agent_hz, stop)
    print(f"agent_proc: {args.callsign} stopping after {sent} control datagrams", flush=True)
    summary = getattr(pilot, "summary", None)
    if summary is not None:  # a learning tracker: what it sent the learner
        print(f"agent_proc: {args.callsign} {summary()}", flush=True)
        pilot.link.close()  # type: ignore[attr-defined]
        # Skip torch's interpreter teardown (seconds on a loaded machine, past the supervisor's
        # 5 s SIGTERM grace): nothing of a learning tracker needs flushing but stdout.
        sys.stdout.flush()
        os._exit(0)
    return 0


def _fly(pilot: Pilot, links: _Links, period: float, stop: list[int]) -> int:
    """The decision loop; returns the number of control datagrams sent."""
    encode = controls_encoder()
    next_tick, last_cmd, sent = time.monotonic(), -math.inf, 0
    while not stop:
        links.drain()
        now = time.monotonic()
        state = links.own.fresh()
        if state is not None:
            if now - last_cmd > 3 * period:
                pilot.reset()  # a gap (start, server restart): stale integrators would kick
            dt = min(max(now - last_cmd, 0.5 * period), 2.0 * period)
            target = links.target.fresh() if links.target is not None else None
            peers = links.peers.fresh() if links.peers is not None else []
            controls = pilot.command(state, target, dt, peers)
            if controls is not None:
                links.out.sendto(encode(controls.to_wire()), links.ctrl)
                last_cmd, sent = now, sent + 1
        next_tick += period
        time.sleep(max(0.0, next_tick - time.monotonic()))
        if next_tick < time.monotonic() - 1.0:
            next_tick = time.monotonic()  # we were suspended: do not race to catch up
    return sent


if __name__ == "__main__":
    sys.exit(run())
