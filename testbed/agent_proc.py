"""``python -m testbed.agent_proc``: the realtime agent of one aircraft (target or tracker).

The target flies the scenario's seeded course (``agents.course``) with the PID autopilot; a
tracker holds its formation slot behind the target with ``FormationGuidance``. Each agent binds
the ports its server streams state to (``--state-listen``, and for a tracker ``--target-listen``
where the target's server streams), decides at ``--agent-hz`` and sends controls to ``--ctrl``.
Course time is wall-clock seconds since ``--t0-epoch``, the same for every process of a run, so a
restarted target agent (or the stand-in pilot of ``testbed up``) picks the course up where it was.

Prints ``READY {json}`` once its sockets are bound; exits 2 with ``agent_proc: error: ...``
on bad arguments or a taken port; SIGTERM or SIGINT end it cleanly.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import math
import signal
import socket
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass

from agents.aircraft_state import AircraftState, Controls
from agents.course import Course
from agents.geometry import Slot
from agents.pilot import Autopilot, FormationGuidance
from testbed.wire import controls_encoder, parse_addr, state_decoder

STALE_S = 1.0  # a state older than this is not flown on
FT_TO_M = 0.3048
KT_TO_MPS = 1852.0 / 3600.0


class ScriptedTarget:
    """The target's scripted pilot: the autopilot on the course setpoint at run time t."""

    def __init__(self, course: Course, t0_epoch: float) -> None:
        self.course, self.t0_epoch, self.autopilot = course, t0_epoch, Autopilot()

    @classmethod
    def for_course(cls, seed: int, duration_s: float, start: tuple[float, float, float],
                   t0_epoch: float) -> ScriptedTarget:
        """Course from the scenario's seed and the target's initial (heading deg, alt ft, speed kt)."""
        heading_deg, alt_ft, speed_kt = start
        course = Course.generate(seed, duration_s, heading_deg, alt_ft * FT_TO_M, speed_kt * KT_TO_MPS)
        return cls(course, t0_epoch)

    def command(self, own: AircraftState, target: AircraftState | None, dt_s: float) -> Controls:
        """Controls toward the course setpoint now."""
        setpoint = self.course.setpoint_at(time.time() - self.t0_epoch)
        return self.autopilot.command(own, setpoint, dt_s)

    def reset(self) -> None:
        """Forget integrators (after a gap in the state stream)."""
        self.autopilot.reset()


class ScriptedTracker:
    """A tracker's scripted pilot: formation guidance onto its slot."""

    def __init__(self, slot: Slot) -> None:
        self.guidance = FormationGuidance(slot)

    def command(self, own: AircraftState, target: AircraftState | None, dt_s: float) -> Controls | None:
        """Controls toward the slot; None without a fresh target state."""
        if target is None:
            return None
        return self.guidance.command(own, target, dt_s)

    def reset(self) -> None:
        """Forget integrators (after a gap in the state stream)."""
        self.guidance.reset()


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


def _bind(text: str) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind(parse_addr(text))
    except OSError as exc:
        sock.close()
        raise SystemExit(f"agent_proc: error: cannot bind {text}: {exc.strerror}") from None
    sock.setblocking(False)
    return sock


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="agent_proc", description=__doc__.split("\n")[0])
    p.add_argument("--role", choices=("target", "tracker"), required=True)
    p.add_argument("--callsign", required=True)
    p.add_argument("--ctrl", required=True, help="HOST:PORT of the server's control input")
    p.add_argument("--mgmt", required=True, help="HOST:PORT of the server's management channel")
    p.add_argument("--state-listen", required=True, help="HOST:PORT where this aircraft's state arrives")
    p.add_argument("--target-listen", help="HOST:PORT where the target's state arrives (trackers)")
    p.add_argument("--slot", help="AFT_M,RIGHT_M,UP_M (trackers)")
    p.add_argument("--policy", default="scripted", help="scripted, or a policy file")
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
        raise SystemExit(f"agent_proc: error: {name} must be {n} comma-separated numbers, got {text!r}")
    return values


def _pilot(args: argparse.Namespace) -> ScriptedTarget | ScriptedTracker:
    if args.policy != "scripted":
        raise SystemExit(f"agent_proc: error: --policy {args.policy}: learned policies are not available "
                         "in realtime agents yet (use scripted)")
    if args.role == "tracker":
        if not args.slot or not args.target_listen:
            raise SystemExit("agent_proc: error: a tracker needs --slot and --target-listen")
        aft, right, up = _floats(args.slot, 3, "--slot")
        return ScriptedTracker(Slot(aft, right, up))
    t0 = time.time() if args.t0_epoch is None else args.t0_epoch
    heading, alt, speed = _floats(args.start, 3, "--start")
    return ScriptedTarget.for_course(args.course_seed, args.course_duration_s, (heading, alt, speed), t0)


def run(argv: Sequence[str] | None = None) -> int:
    """Fly until SIGTERM/SIGINT; returns the exit code."""
    args = _parser().parse_args(argv)
    _die_with_parent()
    pilot = _pilot(args)
    try:
        ctrl_addr = parse_addr(args.ctrl)
    except ValueError as exc:
        raise SystemExit(f"agent_proc: error: --ctrl: {exc}") from None
    own = _Inbox(_bind(args.state_listen))
    target = _Inbox(_bind(args.target_listen)) if args.target_listen else None
    out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stop = _stop_flag()
    encode = controls_encoder()
    print("READY " + json.dumps({"callsign": args.callsign, "role": args.role, "policy": args.policy,
                                 "state": args.state_listen, "ctrl": args.ctrl}), flush=True)
    period = 1.0 / args.agent_hz
    next_tick, last_cmd, sent = time.monotonic(), -math.inf, 0
    while not stop:
        own.drain()
        if target is not None:
            target.drain()
        now = time.monotonic()
        state = own.fresh()
        if state is not None:
            if now - last_cmd > 3 * period:
                pilot.reset()  # a gap (start, server restart): stale integrators would kick
            dt = min(max(now - last_cmd, 0.5 * period), 2.0 * period)
            controls = pilot.command(state, target.fresh() if target else state, dt)
            if controls is not None:
                out.sendto(encode(controls.to_wire()), ctrl_addr)
                last_cmd, sent = now, sent + 1
        next_tick += period
        time.sleep(max(0.0, next_tick - time.monotonic()))
        if next_tick < time.monotonic() - 1.0:
            next_tick = time.monotonic()  # we were suspended: do not race to catch up
    print(f"agent_proc: {args.callsign} stopping after {sent} control datagrams", flush=True)
    return 0


def _stop_flag() -> list[int]:
    """A list that becomes truthy on SIGTERM/SIGINT (checked once per decision)."""
    flag: list[int] = []

    def handler(signum: int, frame: object) -> None:
        flag.append(signum)

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
    return flag


def _die_with_parent() -> None:
    # The supervisor sets this too; repeating it covers agents started by hand from a script.
    if sys.platform.startswith("linux"):
        ctypes.CDLL("libc.so.6").prctl(1, signal.SIGTERM)


if __name__ == "__main__":
    sys.exit(run())
