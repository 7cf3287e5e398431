"""Every port and route of a run, and the command line of every process ``testbed up`` starts.

Routes (all UDP): aircraft i's server listens for controls on ``ctrl`` and management on ``mgmt``,
and streams its state (``--state-to``) to its agent (``agent``), to the recorder (``recorder``) and,
for the target, to every tracker agent's ``target`` port. Fixed ``--state-to`` routes, not
subscriptions, so a restarted server streams to the same places without anyone re-subscribing.

Automatic ports (``ports.base = 0``) are never picked by binding, closing and handing the number to
a child (another program may take it in between): the recorder and the agents' receiving sockets are
bound by ``testbed up`` itself (``bind_listeners``) and kept for the whole run, agents inherit them
(``fd:N``); an fdm_server binds port 0 and reports the ports it got on its ``READY`` line
(``with_server_ports``), and its restarts ask for those same ports again. Until then a port is 0.

With ``--learn`` one more process, ``agents.rl.a3c.online.learner``, listens on a TCP port (``Plan.learner``:
``base + n_aircraft * stride`` with fixed ports, a free one otherwise) and every tracker agent
connects to it (``--learn HOST:PORT``).

With a cockpit aircraft (``scenario.cockpit``, ``testbed up --cockpit``) a person flies that aircraft
from FlightGear: no agent is started for it, its server listens for FlightGear's FGNetCtrls
(``--native-ctrls-listen``) and sends it FGNetFDM (``--native-fdm-to``), and every other server sends
its aircraft to that FlightGear as multiplayer traffic (``Plan.cockpit``, ``cockpit_argv``).
"""

from __future__ import annotations

import socket
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace

from testbed.fg.ports import PORT_MAX, free_port
from testbed.run.scenario import AircraftSpec, InitialConditions, Scenario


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
    peers: int | None = None
    """Trackers: where the agent receives the other trackers' state (learned policies only)."""


@dataclass(frozen=True)
class CockpitPorts:
    """The ports between the cockpit aircraft's server and the FlightGear a person flies it from.

    All four are FlightGear's to know before it starts, so they are fixed here (never 0), and all
    are below 32768 (FlightGear keeps multiplayer ports in a signed short)."""

    callsign: str
    fdm: int
    """FlightGear's ``--native-fdm=socket,in`` port: the server's FGNetFDM goes there."""
    ctrls: int
    """The server's ``--native-ctrls-listen`` port: FlightGear's ``--native-ctrls=socket,out``."""
    mp_in: int
    """FlightGear's ``--multiplay=in`` port: every other aircraft's server sends there."""
    mp_out: int
    """FlightGear's ``--multiplay=out`` port (its own position; nobody needs to listen)."""


@dataclass(frozen=True)
class Plan:
    """The resolved wiring of a run."""

    scenario: Scenario
    host: str
    ports: tuple[tuple[str, AircraftPorts], ...]
    viewer: str | None = None
    """``HOST:PORT`` of a FlightGear multiplayer viewer, or None."""
    peer_routes: bool = False
    """Every tracker's server also streams to every other tracker agent (a learned tracker policy
    observes its neighbours; the scripted pilot does not need them)."""
    learner: int | None = None
    """TCP port of the online learner (``testbed up --learn``), or None."""
    cockpit: CockpitPorts | None = None
    """The cockpit FlightGear's ports (``scenario.cockpit``), or None."""

    def of(self, callsign: str) -> AircraftPorts:
        """Ports of one aircraft."""
        return self._by_callsign()[callsign]

    def _by_callsign(self) -> dict[str, AircraftPorts]:
        # Built once: argv building asks for every aircraft's ports from every aircraft's command line.
        cached: dict[str, AircraftPorts] | None = self.__dict__.get("_index")
        if cached is None:
            cached = dict(self.ports)
            object.__setattr__(self, "_index", cached)
        return cached

    def addr(self, port: int) -> str:
        """``HOST:PORT`` on the run's host."""
        return f"{self.host}:{port}"


def plan(scenario: Scenario, viewer: str | None = None, peer_routes: bool = False,
         learner: bool = False) -> Plan:
    """Resolve the ports of every aircraft (and the learner's).

    ``ports.base = 0``: every port is 0, to be bound (``bind_listeners``) or reported by the server
    (``with_server_ports``; a FlightGear server reads back the control port fgfs bound).
    """
    p = scenario.ports
    fixed = p.base != 0
    out = []
    for i, a in enumerate(scenario.aircraft):
        def pick(offset: int, i: int = i) -> int:
            return p.port(i, offset) if fixed else 0
        ctrl, mgmt = pick(p.ctrl), pick(p.mgmt)
        agent, rec, tgt, peers = (pick(o) for o in (p.agent, p.recorder, p.target, p.peers))
        tracker = a.role == "tracker"
        out.append((a.callsign, AircraftPorts(ctrl, mgmt, agent, rec, tgt if tracker else None,
                                              peers if tracker and peer_routes else None)))
    learner_port = None
    if learner:
        learner_port = p.port(len(scenario.aircraft), 0) if fixed else 0  # 0: bound by bind_listeners
    resolved = Plan(scenario, p.host, tuple(out), viewer, peer_routes, learner_port,
                    _cockpit_ports(scenario))
    top = max(max(pt.ctrl, pt.mgmt, pt.agent, pt.recorder, pt.target or 0, pt.peers or 0) for _, pt in out)
    top = max(top, learner_port or 0)
    if top > 65535:
        raise PortError(f"{scenario.source}: ports: base + stride * aircraft reaches {top}, above 65535")
    return resolved


def _cockpit_ports(scenario: Scenario) -> CockpitPorts | None:
    """Fixed ports: the slot after the learner's (``base + (n + 1) * stride + 0..3``); else free ones
    below 32768 (``testbed.fg.ports``)."""
    if scenario.cockpit is None:
        return None
    p = scenario.ports
    if p.base != 0:
        ports = [p.port(len(scenario.aircraft) + 1, k) for k in range(4)]
        if max(ports) > PORT_MAX:
            raise PortError(f"{scenario.source}: cockpit ports reach {max(ports)}: FlightGear multiplayer "
                            f"ports must be at most {PORT_MAX}; lower ports.base")
    else:
        taken: set[int] = set()
        ports = [free_port(taken=taken) for _ in range(4)]
    return CockpitPorts(scenario.cockpit, *ports)


LISTENER_ROLES = ("agent", "target", "peers")
"""The ports an agent receives on; ``bind_listeners`` binds them for it."""


@dataclass
class Listeners:
    """The agents' receiving sockets, bound by ``testbed up`` and inherited by every (re)start."""

    sockets: dict[tuple[str, str], socket.socket]
    """By (callsign, role), role one of ``LISTENER_ROLES``."""

    def fds(self, callsign: str) -> dict[str, int]:
        """Role -> file descriptor of one aircraft's agent sockets."""
        return {role: s.fileno() for (cs, role), s in self.sockets.items() if cs == callsign}

    def close(self) -> None:
        """Close every socket."""
        for s in self.sockets.values():
            s.close()


def bind_listeners(plan: Plan) -> tuple[Plan, Listeners]:
    """Bind every agent's receiving sockets (port 0: the kernel picks); the plan with their ports.

    ``PortError`` names the first fixed port that is taken (nothing stays bound then).
    """
    sockets: dict[tuple[str, str], socket.socket] = {}
    out = []
    try:
        for callsign, ports in plan.ports:
            bound: dict[str, int] = {}
            for role in LISTENER_ROLES:
                port = getattr(ports, role)
                if port is None:
                    continue
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                sockets[(callsign, role)] = s
                try:
                    s.bind((plan.host, port))
                except OSError as exc:
                    raise PortError(f"UDP port {port} ({callsign} {role}) on {plan.host} is not free: "
                                    f"{exc.strerror}") from None
                bound[role] = int(s.getsockname()[1])
            out.append((callsign, replace(ports, **bound)))
        learner = plan.learner
        if learner is not None:  # the learner's TCP port, listening for the whole run
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sockets[(LEARNER_NAME, "listen")] = s
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind((plan.host, learner))
            except OSError as exc:
                raise PortError(f"TCP port {learner} (learner) on {plan.host} is not free: "
                                f"{exc.strerror}") from None
            s.listen(16)
            learner = int(s.getsockname()[1])
    except PortError:
        Listeners(sockets).close()
        raise
    return replace(plan, ports=tuple(out), learner=learner), Listeners(sockets)


def with_ports(plan: Plan, callsign: str, **ports: int) -> Plan:
    """The plan with some ports of one aircraft replaced (as bound or reported)."""
    out = tuple((cs, replace(p, **ports) if cs == callsign else p) for cs, p in plan.ports)
    return replace(plan, ports=out)


def with_server_ports(plan: Plan, callsign: str, ready_line: str) -> Plan:
    """The plan with the ctrl and mgmt ports a server reported on its ``READY {json}`` line (a
    FlightGear server has no management port: ``"mgmt": null`` leaves it as planned)."""
    import json

    from testbed.run.codecs import parse_addr

    try:
        info = json.loads(ready_line.split(" ", 1)[1])
        ctrl = parse_addr(str(info["ctrl"]))[1]
        mgmt = plan.of(callsign).mgmt if info["mgmt"] is None else parse_addr(str(info["mgmt"]))[1]
    except (IndexError, ValueError, KeyError, TypeError) as exc:
        raise PortError(f"{callsign}: cannot read the server's ports from {ready_line!r}: {exc}") from None
    if ctrl == 0:
        raise PortError(f"{callsign}: the server reported control port 0 in {ready_line!r}")
    return with_ports(plan, callsign, ctrl=ctrl, mgmt=mgmt)


def check_free(plan: Plan) -> None:
    """Raise ``PortError`` naming the first fixed port of the plan that is already bound (0: none)."""
    for callsign, ports in plan.ports:
        for role in ("ctrl", "mgmt", "agent", "recorder", "target", "peers"):
            port = getattr(ports, role)
            if not port:
                continue
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                try:
                    s.bind((plan.host, port))
                except OSError as exc:
                    raise PortError(f"UDP port {port} ({callsign} {role}) on {plan.host} is not free: "
                                    f"{exc.strerror}") from None
    if plan.learner:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind((plan.host, plan.learner))
            except OSError as exc:
                raise PortError(f"TCP port {plan.learner} (learner) on {plan.host} is not free: "
                                f"{exc.strerror}") from None


def server_name(callsign: str) -> str:
    """Process name of an aircraft's server."""
    return f"fdm-{callsign}"


def agent_name(callsign: str) -> str:
    """Process name of an aircraft's agent."""
    return f"agent-{callsign}"


HostOf = Callable[[str, str], str | None]
"""``host_of(kind, callsign)``: the host for a route of that kind ending at that aircraft's process.

Kinds: ``bind`` (a server or agent's own sockets), ``server`` (an aircraft's server, seen from its
agent), ``agent`` (an aircraft's agent), ``recorder``, ``cockpit`` (the cockpit FlightGear). None drops
the route (compose has no recorder).
"""


def local_hosts(plan: Plan) -> HostOf:
    """Every route on the run's one host (``testbed up``)."""
    return lambda kind, callsign: plan.host


def server_argv(plan: Plan, spec: AircraftSpec, initial: InitialConditions, seed: int,
                python: str = sys.executable, host_of: HostOf | None = None) -> tuple[str, ...]:
    """``python -m fdm_server ...`` for one aircraft, starting at ``initial``."""
    s, ports, host = plan.scenario, plan.of(spec.callsign), host_of or local_hosts(plan)
    routes: list[tuple[str | None, int]] = [(host("agent", spec.callsign), ports.agent),
                                            (host("recorder", spec.callsign), ports.recorder)]
    if spec.role == "target":
        routes += [(host("agent", t.callsign), plan.of(t.callsign).target or 0) for t in s.trackers]
    elif plan.peer_routes:
        routes += [(host("agent", t.callsign), plan.of(t.callsign).peers or 0)
                   for t in s.trackers if t.callsign != spec.callsign]
    bind = host("bind", spec.callsign)
    argv = [
        python, "-m", "fdm_server", "--aircraft", spec.model,
        "--lat-deg", f"{initial.lat_deg:.7f}", "--lon-deg", f"{initial.lon_deg:.7f}",
        "--alt-ft", f"{initial.alt_ft:.1f}", "--heading-deg", f"{initial.heading_deg:.2f}",
        "--speed-kt", f"{initial.speed_kt:.1f}", "--trim",
        "--listen", f"{bind}:{ports.ctrl}", "--mgmt", f"{bind}:{ports.mgmt}",
        "--mode", "realtime", "--physics-hz", str(s.rates.physics_hz),
        "--frames-per-step", str(s.rates.frames_per_step), "--state-hz", str(s.rates.state_hz),
        "--callsign", spec.callsign, "--on-silence", "hold", "--seed", str(seed),
    ]
    cockpit = plan.cockpit
    if cockpit is not None and cockpit.callsign == spec.callsign:
        routes = routes[1:]  # no agent flies it: a person does, from FlightGear
        fg = host("cockpit", spec.callsign)
        if fg is not None:
            argv += ["--native-ctrls-listen", f"{bind}:{cockpit.ctrls}",
                     "--native-fdm-to", f"{fg}:{cockpit.fdm}"]
    elif cockpit is not None:
        fg = host("cockpit", spec.callsign)
        if fg is not None:  # the swarm around the cockpit, as multiplayer traffic
            argv += ["--mp-to", f"{fg}:{cockpit.mp_in}"]
    for route_host, port in routes:
        if route_host is not None:
            argv += ["--state-to", f"{route_host}:{port}"]
    if plan.viewer:
        argv += ["--mp-to", plan.viewer]
    return tuple(argv)


def cockpit_argv(plan: Plan, *, fgfs: str | None = None, headless: bool = False) -> list[str]:
    """The fgfs command line of the cockpit FlightGear (``plan.cockpit`` must be set)."""
    from testbed.fg.command import cockpit_command

    cockpit = plan.cockpit
    if cockpit is None:
        raise ValueError("the plan has no cockpit aircraft")
    spec = next(a for a in plan.scenario.aircraft if a.callsign == cockpit.callsign)
    i = spec.initial
    from testbed.fg.headless import DEFAULT_FGFS

    return cockpit_command(fdm_port=cockpit.fdm, ctrls_port=cockpit.ctrls, mp_in_port=cockpit.mp_in,
                           mp_out_port=cockpit.mp_out, host=plan.host, callsign=spec.callsign,
                           aircraft=spec.model,
                           lat_deg=i.lat_deg, lon_deg=i.lon_deg, altitude_ft=i.alt_ft,
                           heading_deg=i.heading_deg, speed_kt=i.speed_kt, headless=headless,
                           state_hz=plan.scenario.rates.state_hz, fgfs=fgfs or DEFAULT_FGFS)


LEARNER_NAME = "learner"
"""Process name of the online learner."""


def learner_argv(plan: Plan, learn_dir: str, init: str | None,
                 python: str = sys.executable, listen_fd: int | None = None) -> tuple[str, ...]:
    """``python -m agents.rl.a3c.online.learner ...`` (``testbed up --learn``).

    ``init``: policy/checkpoint or None."""
    from agents.envs.observations import tracker_observation_size

    s = plan.scenario
    assert plan.learner is not None
    listen = f"fd:{listen_fd}" if listen_fd is not None else plan.addr(plan.learner)
    argv = [python, "-m", "agents.rl.a3c.online.learner", "--listen", listen,
            "--learn-dir", learn_dir,
            "--obs-dim", str(tracker_observation_size(max(1, len(s.trackers)))),
            "--reward-mode", s.learn.reward_mode, "--t-max", str(s.learn.t_max),
            "--checkpoint-every", str(s.learn.checkpoint_every), "--episode-s", f"{s.learn.episode_s:g}",
            "--srcw", s.learn.srcw,
            "--seed", str(s.course.seed)]
    if init is not None:
        argv += ["--init", init]
    return tuple(argv)


def agent_argv(plan: Plan, spec: AircraftSpec, policy: str, t0_epoch: float | None,
               python: str = sys.executable, host_of: HostOf | None = None,
               fds: Mapping[str, int] | None = None) -> tuple[str, ...]:
    """``python -m testbed.run.agent_proc ...`` for one aircraft (``policy``: scripted, a file, or ``learn``).

    ``policy = "learn"``: a tracker that learns online with the run's learner (``plan.learner``).
    ``t0_epoch`` None: the agent takes its own start as the course's time 0. ``fds``: role -> an
    inherited socket (``Listeners.fds``) the agent receives on instead of binding ``HOST:PORT``.
    """
    s, ports, host = plan.scenario, plan.of(spec.callsign), host_of or local_hosts(plan)
    server, bind = host("server", spec.callsign), host("bind", spec.callsign)
    fds = fds or {}

    def listen(role: str, port: int | None) -> str:
        return f"fd:{fds[role]}" if role in fds else f"{bind}:{port}"

    argv = [
        python, "-m", "testbed.run.agent_proc", "--role", spec.role, "--callsign", spec.callsign,
        "--ctrl", f"{server}:{ports.ctrl}", "--mgmt", f"{server}:{ports.mgmt}",
        "--state-listen", listen("agent", ports.agent),
        "--policy", "scripted" if policy == "learn" else policy,
        "--agent-hz", str(s.rates.agent_hz),
    ]
    if policy == "learn" and spec.role == "tracker":
        assert plan.learner is not None, "policy 'learn' needs a plan with a learner port"
        argv += ["--learn", plan.addr(plan.learner)]
    if t0_epoch is not None:
        argv += ["--t0-epoch", f"{t0_epoch:.3f}"]
    if spec.role == "tracker":
        assert spec.slot is not None and ports.target is not None
        argv += ["--target-listen", listen("target", ports.target),
                 "--slot", f"{spec.slot.aft_m:g},{spec.slot.right_m:g},{spec.slot.up_m:g}"]
        if ports.peers is not None:
            # Neighbours are told apart by the source port of their state: their server's ctrl port.
            others = [plan.of(t.callsign).ctrl for t in s.trackers if t.callsign != spec.callsign]
            argv += ["--peers-listen", listen("peers", ports.peers),
                     "--peer-ports", ",".join(str(p) for p in others)]
    else:
        ic = spec.initial
        argv += ["--course-seed", str(s.course.seed), "--course-duration-s", f"{s.course.duration_s:g}",
                 "--start", f"{ic.heading_deg:g},{ic.alt_ft:g},{ic.speed_kt:g}"]
    return tuple(argv)
