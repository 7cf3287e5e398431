"""Every port and route of a run, and the command line of every process ``testbed up`` starts.

Routes (all UDP): aircraft i's server listens for controls on ``ctrl`` and management on ``mgmt``,
and streams its state (``--state-to``) to its agent (``agent``), to the recorder (``recorder``) and,
for the target, to every tracker agent's ``target`` port. Fixed ``--state-to`` routes, not
subscriptions, so a restarted server streams to the same places without anyone re-subscribing.
"""

from __future__ import annotations

import socket
import sys
from dataclasses import dataclass

from testbed.scenario import AircraftSpec, InitialConditions, Scenario


class PortError(RuntimeError):
    """A port the scenario needs is taken; one line naming port, aircraft and role."""


@dataclass(frozen=True)
class AircraftPorts:
    """The ports of one aircraft (``target`` only for trackers)."""

    ctrl: int
    mgmt: int
    agent: int
    recorder: int
    target: int | None


@dataclass(frozen=True)
class Plan:
    """The resolved wiring of a run."""

    scenario: Scenario
    host: str
    ports: tuple[tuple[str, AircraftPorts], ...]
    viewer: str | None = None
    """``HOST:PORT`` of a FlightGear multiplayer viewer, or None."""

    def of(self, callsign: str) -> AircraftPorts:
        """Ports of one aircraft."""
        return dict(self.ports)[callsign]

    def addr(self, port: int) -> str:
        """``HOST:PORT`` on the run's host."""
        return f"{self.host}:{port}"


def _free_udp_ports(host: str, count: int) -> list[int]:
    # Hold every socket until all are chosen so the ports are distinct; the kernel picks them.
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(count)]
    try:
        for s in socks:
            s.bind((host, 0))
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def plan(scenario: Scenario, viewer: str | None = None) -> Plan:
    """Resolve the ports (``ports.base = 0``: free ports picked now) of every aircraft."""
    p = scenario.ports
    fixed = p.base != 0
    free = iter([] if fixed else _free_udp_ports(p.host, 5 * len(scenario.aircraft)))
    out = []
    for i, a in enumerate(scenario.aircraft):
        def pick(offset: int, i: int = i) -> int:
            return p.port(i, offset) if fixed else next(free)
        ctrl, mgmt, agent, rec, tgt = (pick(o) for o in (p.ctrl, p.mgmt, p.agent, p.recorder, p.target))
        out.append((a.callsign, AircraftPorts(ctrl, mgmt, agent, rec, tgt if a.role == "tracker" else None)))
    resolved = Plan(scenario, p.host, tuple(out), viewer)
    top = max(max(pt.ctrl, pt.mgmt, pt.agent, pt.recorder, pt.target or 0) for _, pt in out)
    if top > 65535:
        raise PortError(f"{scenario.source}: ports: base + stride * aircraft reaches {top}, above 65535")
    return resolved


def check_free(plan: Plan) -> None:
    """Raise ``PortError`` naming the first port of the plan that is already bound."""
    for callsign, ports in plan.ports:
        for role in ("ctrl", "mgmt", "agent", "recorder", "target"):
            port = getattr(ports, role)
            if port is None:
                continue
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                try:
                    s.bind((plan.host, port))
                except OSError as exc:
                    raise PortError(f"UDP port {port} ({callsign} {role}) on {plan.host} is not free: "
                                    f"{exc.strerror}") from None


def server_name(callsign: str) -> str:
    """Process name of an aircraft's server."""
    return f"fdm-{callsign}"


def agent_name(callsign: str) -> str:
    """Process name of an aircraft's agent."""
    return f"agent-{callsign}"


def server_argv(plan: Plan, spec: AircraftSpec, initial: InitialConditions, seed: int) -> tuple[str, ...]:
    """``python -m fdm_server ...`` for one aircraft, starting at ``initial``."""
    s, ports = plan.scenario, plan.of(spec.callsign)
    state_to = [ports.agent, ports.recorder]
    if spec.role == "target":
        state_to += [plan.of(t.callsign).target or 0 for t in s.trackers]
    argv = [
        sys.executable, "-m", "fdm_server", "--aircraft", spec.model,
        "--lat-deg", f"{initial.lat_deg:.7f}", "--lon-deg", f"{initial.lon_deg:.7f}",
        "--alt-ft", f"{initial.alt_ft:.1f}", "--heading-deg", f"{initial.heading_deg:.2f}",
        "--speed-kt", f"{initial.speed_kt:.1f}", "--trim",
        "--listen", plan.addr(ports.ctrl), "--mgmt", plan.addr(ports.mgmt),
        "--mode", "realtime", "--physics-hz", str(s.rates.physics_hz),
        "--frames-per-step", str(s.rates.frames_per_step), "--state-hz", str(s.rates.state_hz),
        "--callsign", spec.callsign, "--on-silence", "hold", "--seed", str(seed),
    ]
    for port in state_to:
        argv += ["--state-to", plan.addr(port)]
    if plan.viewer:
        argv += ["--mp-to", plan.viewer]
    return tuple(argv)


def agent_argv(plan: Plan, spec: AircraftSpec, policy: str, t0_epoch: float) -> tuple[str, ...]:
    """``python -m testbed.agent_proc ...`` for one aircraft (``policy``: scripted or a file)."""
    s, ports = plan.scenario, plan.of(spec.callsign)
    argv = [
        sys.executable, "-m", "testbed.agent_proc", "--role", spec.role, "--callsign", spec.callsign,
        "--ctrl", plan.addr(ports.ctrl), "--mgmt", plan.addr(ports.mgmt),
        "--state-listen", plan.addr(ports.agent), "--policy", policy,
        "--agent-hz", str(s.rates.agent_hz), "--t0-epoch", f"{t0_epoch:.3f}",
    ]
    if spec.role == "tracker":
        assert spec.slot is not None and ports.target is not None
        argv += ["--target-listen", plan.addr(ports.target),
                 "--slot", f"{spec.slot.aft_m:g},{spec.slot.right_m:g},{spec.slot.up_m:g}"]
    else:
        ic = spec.initial
        argv += ["--course-seed", str(s.course.seed), "--course-duration-s", f"{s.course.duration_s:g}",
                 "--start", f"{ic.heading_deg:g},{ic.alt_ft:g},{ic.speed_kt:g}"]
    return tuple(argv)
