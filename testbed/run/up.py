"""``testbed up``: fly a scenario in realtime -- servers, agents, recorder, stand-in pilot, status view.

Order of events: load and check the scenario, resolve and check every port, bind the agents'
receiving sockets, make the run folder, bind the recorder, start one fdm_server per aircraft (each
waits for its ``READY`` line, reports the ports it bound and is paused at its initial conditions at
once), start the agents, then release every server together and supervise until ``--duration`` of
flight elapses or SIGINT/SIGTERM arrives; stop everything (process groups, SIGTERM then SIGKILL) and
write ``summary.json``, whose figures count from the release. A server that dies is restarted from
its aircraft's last known position; an agent that dies is restarted while the stand-in pilot flies
its aircraft. A process that stalls (a server's state stream silent, an agent held stopped) for
``stalls.STALL_S`` is logged and counted; the stand-in flies the aircraft of a stalled agent.
SIGINT/SIGTERM are honoured from the start: a stop during start-up ends the run cleanly.

``--learn`` adds one process, ``agents.rl.a3c.online.learner`` (started with the servers, before the agents):
the global A3C-ICM-SRCW learner. Every tracker agent then flies a local copy of its policy and
sends it gradients over TCP (``agents.rl.a3c.online.tracker``); it checkpoints into ``<run>/learn/``
and, if it dies, is restarted from its last checkpoint like any other process.
"""

from __future__ import annotations

import functools
import json
import math
import signal
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from testbed.run import runfolder, scenario, wiring
from testbed.run.scenario import AircraftSpec, InitialConditions, Scenario
from testbed.run.stalls import STALL_S, StallWatch, process_stopped
from testbed.run.status import AircraftRow, StatusView
from testbed.run.supervisor import Child, Event, Interrupted, ProcessSpec, StartError, Supervisor

SERVER_SILENT_S = 3.0  # a server whose state stops for this long is unhealthy
FG_SILENT_S = 15.0  # the same for a FlightGear server: a loaded machine stalls its frames for seconds
HANDOVER_S = 0.5  # the stand-in keeps flying this long after an agent (re)starts
FG_STALL_S = 5.0  # FlightGear's own frame stalls of a few seconds are not worth an event each
MGMT_TIMEOUT_S = 1.0  # one management request (pause, resume) waits this long per try
COCKPIT_NAME = "fgfs-cockpit"
"""Process name of the cockpit FlightGear (``--cockpit-start``)."""
# How long a server, agent or the learner may take to print READY. A process that dies is seen at
# once; this only bounds one that hangs, so it is generous: on a loaded 2-core machine, with
# FlightGear starting beside them, several agents importing torch at once took over 60 s.
START_TIMEOUT_S = 180.0


class UpError(RuntimeError):
    """A problem that stops ``testbed up`` before it flies; one line, exit code 2."""


@dataclass(frozen=True)
class UpOptions:
    """The options of ``testbed up``, built once by the CLI."""

    scenario_path: Path | None = None
    trackers: int | None = None
    duration_s: float | None = None
    run_dir: Path | None = None
    viewer: str | None = None
    server: str | None = None
    learn: bool = False
    quiet: bool = False
    base_port: int | None = None
    """Overrides ``ports.base`` of the scenario (0: automatic free ports)."""
    learn_from: Path | None = None
    """``--learn``: start the learner from this checkpoint (resume) or tracker policy (warm start)."""
    cockpit: str | None = None
    """Fly this aircraft from FlightGear's cockpit (overrides the scenario's ``cockpit``)."""
    cockpit_start: bool = False
    """Also start the cockpit FlightGear (headless, under Xvfb) instead of only printing its command."""


def prepare(opts: UpOptions) -> Scenario:
    """The scenario with the command-line overrides applied; ``UpError`` on anything unusable."""
    try:
        s = scenario.load(opts.scenario_path)
        if opts.trackers is not None:
            s = scenario.with_trackers(s, opts.trackers)
    except scenario.ScenarioError as exc:
        raise UpError(str(exc)) from None
    if opts.base_port is not None:
        if 0 < opts.base_port < 1024:
            raise UpError(f"--base-port {opts.base_port}: a privileged port; use >= 1024 or 0 (automatic)")
        s = replace(s, ports=replace(s.ports, base=opts.base_port))
    if opts.server is not None:
        s = replace(s, aircraft=tuple(replace(a, server=opts.server) for a in s.aircraft))
    s = _with_cockpit(opts, s)
    check_protocols(PROTOCOL_FILES)
    if opts.cockpit_start or any(a.server == "flightgear" for a in s.aircraft):
        _check_flightgear()
    if opts.learn_from is not None and not opts.learn:
        raise UpError("--learn-from: only with --learn")
    if opts.learn and not s.trackers:
        raise UpError("--learn: the scenario has no trackers to learn")
    if opts.learn_from is not None and not opts.learn_from.is_file():
        raise UpError(f"--learn-from {opts.learn_from}: no such file")
    if opts.viewer is not None:
        _check_viewer(opts.viewer)
    return s


def _with_cockpit(opts: UpOptions, s: Scenario) -> Scenario:
    """``--cockpit`` applied; the file's ``cockpit`` checked again after ``--trackers`` / ``--server``."""
    try:
        s = scenario.with_cockpit(s, opts.cockpit)
        if s.cockpit is not None:
            s = scenario.with_cockpit(s, s.cockpit)
    except scenario.ScenarioError as exc:
        raise UpError(str(exc)) from None
    if opts.cockpit_start and s.cockpit is None:
        raise UpError("--cockpit-start: no cockpit aircraft (give --cockpit CALLSIGN)")
    return s


PROTOCOL_FILES = (("testbed-ctrls", "in"), ("testbed-state", "out"))
"""The generic-protocol files every server and agent of a run speaks (``protocol/xml``), and their
direction as a server uses them."""


def check_protocols(files: tuple[tuple[str, str], ...], root: Path | None = None) -> None:
    """``UpError`` naming the file and its first lint error if a protocol file cannot work.

    ``files``: (name, direction) pairs, names in ``protocol/xml`` (or ``root``). A server started on
    such a file would run and never fly right (a record no datagram can carry, an unknown chunk type,
    min above max, a NaN limit): refused before anything starts.
    """
    from protocol import generic, xml_path
    from protocol.errors import LocalProtocolError

    for name, direction in files:
        path = xml_path(name) if root is None else root / f"{name}.xml"
        try:
            errors = [f for f in generic.lint(generic.load(path), direction) if f.severity == "error"]
        except (LocalProtocolError, OSError, ValueError) as exc:
            raise UpError(f"{path}: {' '.join(str(exc).split())}") from None
        if errors:
            more = f" (and {len(errors) - 1} more: `testbed protocol lint {path}`)" if errors[1:] else ""
            raise UpError(f"{path}: {errors[0]}{more}")


def _check_flightgear() -> None:
    """FlightGear servers need fgfs and the headless recipe's programs: one clear line if any lacks."""
    from testbed.fg.headless import FlightGearNotFound, find_programs

    try:
        find_programs()
    except FlightGearNotFound as exc:
        raise UpError(f"server = \"flightgear\": {exc}") from None


def _check_viewer(text: str) -> None:
    try:
        _, port = wiring_addr(text)
    except ValueError as exc:
        raise UpError(f"--viewer: {exc}") from None
    if port > 32767:
        raise UpError(f"--viewer {text}: FlightGear multiplayer ports must be below 32768")


def wiring_addr(text: str) -> tuple[str, int]:
    """Parse ``HOST:PORT``."""
    from testbed.run.codecs import parse_addr

    return parse_addr(text)


def shipped_policy(role: str) -> Path:
    """Where the shipped policy of a role lives (``agents/policies``)."""
    import agents.policies as shipped

    if role == "target":
        return shipped.TARGET_POLICY_PATH
    return Path(getattr(shipped, "TRACKER_POLICY_PATH", shipped.POLICY_DIR / "tracker_a3c.pt"))


def resolve_policy(spec: AircraftSpec) -> tuple[str, str]:
    """(policy the agent runs, the sentence that says so).

    ``auto``: the shipped policy of the aircraft's role (``agents/policies/target_a2c.pt``, A2C;
    ``tracker_a3c.pt``, A3C) when it exists, else the scripted pilot. A policy file path is checked
    to exist; its content is checked by the agent, whose one-line error ``testbed up`` reports.
    """
    scripted = "the scripted pilot (" + ("autopilot on the course" if spec.role == "target"
                                         else "FormationGuidance on its slot") + ")"
    if spec.policy == "scripted":
        return "scripted", f"{spec.callsign}: {scripted}, as the scenario asks"
    if spec.policy == "auto":
        path = shipped_policy(spec.role)
        if not path.exists():
            return "scripted", f"{spec.callsign}: no shipped policy ({path.name} missing): {scripted}"
        algo = "A2C" if spec.role == "target" else "A3C"
        return str(path), f"{spec.callsign}: the shipped {algo} policy {path.name}"
    path = Path(spec.policy)
    if not path.is_file():
        raise UpError(f"{spec.callsign}: policy file {path} does not exist")
    return str(path.resolve()), f"{spec.callsign}: the policy file {path}"


class Run:
    """One ``testbed up`` run: owns the supervisor, the recorder and the stand-in pilot."""

    def __init__(self, opts: UpOptions, s: Scenario, view: StatusView, stop: list[int] | None = None) -> None:
        """``stop``: becomes truthy on SIGINT/SIGTERM (``up`` installs the handlers before anything)."""
        self.opts, self.scenario, self.view = opts, s, view
        self.policies = {a.callsign: resolve_policy(a) for a in s.aircraft}
        self.learn_init = learn_init(opts, s, self.policies) if opts.learn else None
        if opts.learn:
            said = "learns online (A3C-ICM-SRCW) with the run's learner; scripted guidance until its first " \
                   "parameters"
            self.policies.update({a.callsign: ("learn", f"{a.callsign}: {said}") for a in s.trackers})
        learned_trackers = any(self.policies[a.callsign][0] != "scripted" for a in s.trackers)
        if s.cockpit is not None:
            said = f"{s.cockpit}: flown by a person from FlightGear's cockpit"
            self.policies[s.cockpit] = ("cockpit", said)
        try:
            self.plan = wiring.plan(s, opts.viewer, peer_routes=learned_trackers, learner=opts.learn)
            wiring.check_free(self.plan)
            self.plan, self.listeners = wiring.bind_listeners(self.plan)
        except wiring.PortError as exc:
            raise UpError(str(exc)) from None
        try:
            self.folder = runfolder.create(opts.run_dir)
        except FileExistsError as exc:
            self.listeners.close()
            raise UpError(str(exc)) from None
        self.t0_epoch, self.t0 = time.time(), time.monotonic()
        self.course_epoch = self.t0_epoch
        """The target's course time 0 (UNIX time): set again as the agents start."""
        self.stopped_at: float | None = None
        self._stop: list[int] = stop if stop is not None else []
        self.supervisor = Supervisor(on_event=self._on_event, on_ready=self._on_ready,
                                     interrupted=lambda: bool(self._stop))
        self.stalls = StallWatch(self.supervisor.note)
        self._events = open(self.folder.events_path, "a", encoding="utf-8")  # noqa: SIM115
        self.stop_reason = ""
        self.released_at: float | None = None
        self.ctrl: dict[str, tuple[str, int]] = {cs: (self.plan.host, p.ctrl) for cs, p in self.plan.ports}
        self._mgmt = _Mgmt()
        self._cockpit_home: Path | None = None

    # -- lifecycle ---------------------------------------------------------------------------

    def fly(self) -> int:
        """Start everything, supervise, stop; returns the exit code."""
        with _signals_to(self._stop):
            return self._fly()

    def _fly(self) -> int:
        from testbed.run.codecs import state_decoder
        from testbed.run.recorder import Recorder
        from testbed.run.standin import StandIn

        addrs = {cs: (self.plan.host, p.recorder) for cs, p in self.plan.ports}
        try:
            self.recorder = Recorder(self.scenario.aircraft, addrs, self.folder, state_decoder(), self.t0)
        except OSError as exc:
            self.listeners.close()
            self._mgmt.close()
            self._events.close()
            raise UpError(f"recorder: cannot bind its state ports: {exc.strerror}") from None
        for cs, port in self.recorder.ports().items():
            self.plan = wiring.with_ports(self.plan, cs, recorder=port)
        self._write_scenario()
        self.recorder.start()
        self.standin = StandIn(self.scenario, self.recorder, self.ctrl, self.t0_epoch, self._agent_down)
        code = 0
        try:
            for message in (m for _, m in self.policies.values()):
                self.view.announce(message)
            self._start_all()
            self._write_scenario()  # now with the ports the servers reported
            self.standin.start()
            self._release()
            code = self._supervise()
        except Interrupted:
            self.stop_reason = f"signal {signal.Signals(self._stop[0]).name}"
        except StartError as exc:
            self.stop_reason = "error"
            raise UpError(str(exc)) from None
        finally:
            self.stopped_at = time.monotonic()
            self.standin.close()
            self.supervisor.stop_all()
            self._drop_cockpit_home()
            self.recorder.close()
            self.listeners.close()
            self._mgmt.close()
            self._write_summary()
            self._events.close()
        return code

    def _on_ready(self, child: Child) -> None:
        """A server's READY line (its reader thread): note the ports it bound; hold it until the release."""
        callsign = child.spec.name.removeprefix("fdm-")
        if child.spec.name != wiring.server_name(callsign):
            return
        try:
            self.plan = wiring.with_server_ports(self.plan, callsign, child.ready_line)
        except wiring.PortError as exc:
            self.supervisor.note(child.spec.name, "unready", str(exc))
            return
        ports = self.plan.of(callsign)
        self.ctrl[callsign] = (self.plan.host, ports.ctrl)
        if self.scenario_aircraft(callsign).server != "fdm":
            return  # FlightGear flies from its start: no management channel to pause it
        if self.released_at is None and not self._mgmt.request((self.plan.host, ports.mgmt), "pause"):
            self.supervisor.note(child.spec.name, "unpaused", "no reply to the pause request")

    def _release(self) -> None:
        """Every agent is up: resume every paused server, as close together as a loop of datagrams."""
        fdm = [a.callsign for a in self.scenario.aircraft if a.server == "fdm"]
        missing = self._mgmt.request_all([(self.plan.host, self.plan.of(cs).mgmt) for cs in fdm], "resume")
        now = time.monotonic()
        self.released_at = now
        self.recorder.release(now)
        detail = f"{len(fdm) - len(missing)} servers at {now - self.t0:.2f} s into the run"
        if missing:
            detail += f"; no reply from {len(missing)}"
        self.supervisor.note("run", "released", detail)
        self.view.announce(f"every agent is up: released the aircraft {now - self.t0:.1f} s after start"
                           + (f" (no reply from {len(missing)} servers)" if missing else ""))

    def _start_all(self) -> None:
        """Every server (in parallel, each until READY), then every agent (and the learner).

        The learner starts with the agents rather than with the servers: its torch import is the
        long pole of start-up, and run alongside the servers' JSBSim start it only slows both down
        (measured); the learning trackers import torch in the background while they fly the
        scripted guidance.
        """
        # FlightGear servers first (20-90 s to fly): the fdm aircraft start beside them only then,
        # so the formation is as the scenario lays it out when the agents take over.
        fg_first = [a for a in self.scenario.aircraft if a.server == "flightgear"]
        for group in (fg_first, [a for a in self.scenario.aircraft if a not in fg_first]):
            if group and not self._stop:
                kind = "FlightGear" if group is fg_first else "fdm_server"
                self.view.announce(f"starting {len(group)} {kind} process{'es' if len(group) > 1 else ''}: "
                                   + ", ".join(a.callsign for a in group))
                self.supervisor.start_many([
                    (self._server_spec(a, a.initial), self._server_health(a.callsign),
                     functools.partial(self._respawn_server, a)) for a in group])
        threads = (("OMP_NUM_THREADS", "1"),)  # torch in every agent: one thread each (many processes)
        agents: list[tuple[ProcessSpec, Any, Any]] = []
        if self.opts.learn:
            agents.append((self._learner_spec(), None, None))
        # The course clock starts as the agents do (the servers are held at their ICs until then).
        self.course_epoch = time.time()
        self.standin.restart_course(self.course_epoch)
        for a in self.scenario.aircraft:
            if a.callsign == self.scenario.cockpit:
                continue  # a person flies it, from FlightGear's cockpit
            name = wiring.agent_name(a.callsign)
            fds = self.listeners.fds(a.callsign)
            argv = wiring.agent_argv(self.plan, a, self.policies[a.callsign][0], self.course_epoch, fds=fds)
            agents.append((ProcessSpec(name, argv, self.folder.process_log(name), ready_prefix="READY ",
                                       ready_timeout_s=START_TIMEOUT_S, env=threads,
                                       pass_fds=tuple(fds.values())),
                           None, None))
        if self._stop:
            raise Interrupted("stopped while starting")
        plural = "es" if len(agents) > 1 else ""
        self.view.announce(f"servers ready; starting {len(agents)} agent process{plural}"
                           + (" (the learner among them)" if self.opts.learn else ""))
        self.supervisor.start_many(agents)
        if self.opts.learn:
            self._announce_learner()
        if self.plan.cockpit is not None:
            self._cockpit()

    def _cockpit(self) -> None:
        """Print the cockpit FlightGear's command line, or start it (``--cockpit-start``)."""
        import shlex

        cockpit = self.plan.cockpit
        assert cockpit is not None
        argv = wiring.cockpit_argv(self.plan, headless=self.opts.cockpit_start)
        how = "Starting it headless:" if self.opts.cockpit_start else "Start FlightGear with:"
        self.view.announce(f"{cockpit.callsign}: flown from FlightGear's cockpit (no agent). {how}")
        self.view.announce("  " + shlex.join(argv))
        (self.folder.root / "cockpit-fgfs.txt").write_text(shlex.join(argv) + "\n", encoding="utf-8")
        if self.opts.cockpit_start:
            import tempfile

            from testbed.fg.headless import LIGHT_OPTIONS
            from testbed.fg.server import default_nav_cache, seed_home

            # A private FG_HOME (two FlightGears must never share one), seeded with the machine's
            # navigation cache as FlightGear servers are; removed when the run ends.
            home = self._cockpit_home = Path(tempfile.mkdtemp(prefix="testbed-fg-cockpit-"))
            seed_home(home, default_nav_cache())
            headless = (*argv, *(o for o in LIGHT_OPTIONS if o not in argv))
            self.supervisor.start_many([(ProcessSpec(
                COCKPIT_NAME, headless, self.folder.process_log(COCKPIT_NAME), restart=False,
                env=(("FG_HOME", str(home)),)), None, None)])

    def _drop_cockpit_home(self) -> None:
        home = self._cockpit_home
        if home is not None:
            import shutil

            from testbed.fg.server import default_nav_cache, keep_cache

            keep_cache(home, default_nav_cache())  # a cache this FlightGear built serves the next start
            shutil.rmtree(home, ignore_errors=True)

    def _learner_spec(self) -> ProcessSpec:
        # The same spec serves every restart: the learner resumes from <run>/learn/checkpoint.pt itself.
        fd = self.listeners.fds(wiring.LEARNER_NAME).get("listen")
        argv = wiring.learner_argv(self.plan, str(self.learn_dir), self.learn_init, listen_fd=fd)
        return ProcessSpec(wiring.LEARNER_NAME, argv, self.folder.process_log(wiring.LEARNER_NAME),
                           ready_prefix="READY ", ready_timeout_s=START_TIMEOUT_S,
                           env=(("OMP_NUM_THREADS", "1"),),
                           pass_fds=() if fd is None else (fd,))

    @property
    def learn_dir(self) -> Path:
        """``<run>/learn``: the learner's checkpoints, status.json and TensorBoard events."""
        return self.folder.root / "learn"

    def _announce_learner(self) -> None:
        child = self.supervisor.children[wiring.LEARNER_NAME]
        try:
            ready = json.loads(child.ready_line.split(" ", 1)[1])
            start = ready["start"]
        except (IndexError, ValueError, KeyError):
            start = "?"
        shipped = shipped_policy("tracker")
        if self.learn_init is None:
            start += f" (no tracker policy file, and no shipped {shipped.name})"
        elif Path(self.learn_init) == shipped:
            start = f"the shipped tracker policy: {start}"
        self.view.announce(f"learner: A3C-ICM-SRCW on {self.plan.addr(self.plan.learner or 0)}, "
                           f"starting from {start}; checkpoints in {self.learn_dir}")

    def _server_spec(self, a: AircraftSpec, ic: InitialConditions) -> ProcessSpec:
        if a.server == "flightgear":
            return self._fg_server_spec(a, ic)
        argv = wiring.server_argv(self.plan, a, ic, self.scenario.course.seed)
        name = wiring.server_name(a.callsign)
        return ProcessSpec(name, argv, self.folder.process_log(name), ready_prefix="READY ",
                           ready_timeout_s=START_TIMEOUT_S)

    def _fg_server_spec(self, a: AircraftSpec, ic: InitialConditions) -> ProcessSpec:
        """A headless FlightGear (``testbed.fg.server``) in place of the aircraft's fdm_server."""
        from testbed.fg import server as fg_server

        name = wiring.server_name(a.callsign)
        argv = fg_server.plan_argv(self.plan, a, ic, self.folder.root / "fg" / a.callsign)
        # READY comes with FlightGear's first flying state datagram: seconds to minutes on a loaded machine.
        return ProcessSpec(name, argv, self.folder.process_log(name), ready_prefix="READY ",
                           ready_timeout_s=fg_server.READY_TIMEOUT_S + 30.0)

    def _respawn_server(self, a: AircraftSpec) -> ProcessSpec:
        return self._server_spec(a, self._resume_from(a))

    def _resume_from(self, a: AircraftSpec) -> InitialConditions:
        """Where a restarted server starts: the aircraft's last known state (else the scenario's)."""
        last = self.recorder.snapshot()[a.callsign].state
        if last is None:
            return a.initial
        return InitialConditions(lat_deg=last.lat_deg, lon_deg=last.lon_deg, alt_ft=last.alt_m / 0.3048,
                                 heading_deg=math.degrees(last.heading_rad) % 360.0,
                                 speed_kt=max(50.0, last.airspeed_mps / 0.514444))

    def _server_health(self, callsign: str) -> Callable[[], bool]:
        fg = self.scenario_aircraft(callsign).server == "flightgear"
        silent_s = FG_SILENT_S if fg else SERVER_SILENT_S
        return lambda: self.recorder.snapshot()[callsign].age_s < silent_s

    def scenario_aircraft(self, callsign: str) -> AircraftSpec:
        """The scenario's spec of one aircraft."""
        return next(a for a in self.scenario.aircraft if a.callsign == callsign)

    def _agent_down(self, callsign: str) -> bool:
        name = wiring.agent_name(callsign)
        child = self.supervisor.children.get(name)
        if child is None:
            return False
        return child.state != "running" or time.monotonic() - child.started_at < HANDOVER_S or \
            self.stalls.stalled(name)

    def _watch_stalls(self, now: float) -> None:
        """Feed the stall watch: servers by their state stream, agents by whether they are held stopped."""
        seen = self.recorder.snapshot()
        for a in self.scenario.aircraft:
            for name, silent in ((wiring.server_name(a.callsign), seen[a.callsign].age_s),
                                 (wiring.agent_name(a.callsign), None)):
                child = self.supervisor.children.get(name)
                if child is None or child.state != "running" or child.pid is None:
                    self.stalls.forget(name)
                    self._stopped_since.pop(name, None)
                    continue
                if silent is None:  # an agent: silent while the kernel holds it stopped
                    if process_stopped(child.pid):
                        silent = now - self._stopped_since.setdefault(name, now - 0.1)
                    else:
                        silent = 0.0
                        self._stopped_since.pop(name, None)
                silent = min(silent, now - child.started_at)  # a (re)started server: from its start
                stall_s = FG_STALL_S if a.server == "flightgear" else STALL_S
                self.stalls.observe(name, silent, now, stall_s)

    def _supervise(self) -> int:
        self._stopped_since: dict[str, float] = {}
        start = self.released_at if self.released_at is not None else self.t0
        while not self._stop:
            now = time.monotonic()
            elapsed = now - start
            if self.opts.duration_s is not None and elapsed >= self.opts.duration_s:
                self.stop_reason = "duration"
                return 0
            self.supervisor.tick()
            self._watch_stalls(time.monotonic())
            if self.supervisor.failed():
                self.stop_reason = "failed: " + ", ".join(self.supervisor.failed())
                self.view.announce(f"giving up: {self.stop_reason}")
                return 1
            self.view.update(self.rows(), elapsed, self.opts.duration_s)
            time.sleep(0.1)
        self.stop_reason = f"signal {signal.Signals(self._stop[0]).name}"
        return 0

    # -- reporting ---------------------------------------------------------------------------

    def _on_event(self, e: Event) -> None:
        line = f"{e.time_s - self.t0_epoch:8.2f}s {e.name} {e.kind} {e.detail}"
        self._events.write(line + "\n")
        self._events.flush()
        if e.kind in ("exited", "restarting", "unhealthy", "failed", "stalled", "unpaused"):
            self.view.announce(line)

    def rows(self) -> list[AircraftRow]:
        """The status view's rows."""
        seen = self.recorder.snapshot()
        return [self._row(a, seen[a.callsign]) for a in self.scenario.aircraft]

    def _row(self, a: AircraftSpec, seen: Any) -> AircraftRow:
        s = seen.state
        server = self.supervisor.children.get(wiring.server_name(a.callsign))
        agent = self.supervisor.children.get(wiring.agent_name(a.callsign))
        restarts = (server.restarts if server else 0) + (agent.restarts if agent else 0)
        policy = self.policies[a.callsign][0]
        pilot = "stand-in" if self.standin.engaged(a.callsign) else Path(policy).stem
        if s is None:
            return AircraftRow(a.callsign, a.role, None, None, None, None, None, None, seen.rate_hz, pilot,
                               server.state if server else "-", restarts)
        return AircraftRow(a.callsign, a.role, s.lat_deg, s.lon_deg, s.alt_m, s.airspeed_mps,
                           math.degrees(s.heading_rad) % 360.0, seen.slot_distance_m, seen.rate_hz, pilot,
                           server.state if server else "-", restarts)

    def _write_scenario(self) -> None:
        ports = {cs: {k: v for k, v in vars(p).items() if v is not None} for cs, p in self.plan.ports}
        doc = runfolder.scenario_doc(self.scenario, ports)
        doc["viewer"] = self.opts.viewer
        if self.plan.cockpit is not None:
            doc["cockpit_ports"] = vars(self.plan.cockpit)
        runfolder.write_json(self.folder.scenario_path, doc)

    def _write_summary(self) -> None:
        rec = self.recorder
        aircraft = []
        for a in self.scenario.aircraft:
            aircraft.append({"callsign": a.callsign, "role": a.role, "model": a.model, "server": a.server,
                             "policy": self.policies[a.callsign][0], "flight_log": f"flight/{a.callsign}.csv",
                             "rows": rec.rows(a.callsign),
                             "stand_in_datagrams": self.standin.datagrams[a.callsign]})
        summary = {
            "scenario": self.scenario.name,
            "run_dir": str(self.folder.root),
            "duration_s": round(time.monotonic() - self.t0, 3),
            "released_s": None if self.released_at is None else round(self.released_at - self.t0, 3),
            "flown_s": None if self.released_at is None or self.stopped_at is None
            else round(self.stopped_at - self.released_at, 3),
            "stop_reason": self.stop_reason,
            "aircraft": aircraft,
            "trackers": [runfolder.tracker_stats(a.callsign, rec.distances(a.callsign))
                         for a in self.scenario.trackers],
            "restarts": self.supervisor.restarts(),
            "stalls": {name: self.stalls.counts.get(name, 0) for name in self.supervisor.children},
        }
        if self.opts.learn:
            summary["learn"] = self._learn_summary()
        runfolder.write_json(self.folder.summary_path, summary)

    def _learn_summary(self) -> dict[str, Any]:
        status_path = self.learn_dir / "status.json"
        try:
            status = json.loads(status_path.read_text())
        except (OSError, ValueError):
            status = {}
        return {"checkpoint": str(self.learn_dir / "checkpoint.pt"),
                "tracker_policy": str(self.learn_dir / "tracker_policy.pt"),
                "tensorboard": str(self.learn_dir / "tb"), "init": self.learn_init,
                "start": status.get("start"), "updates": status.get("updates"),
                "env_steps": status.get("env_steps"), "rejected": status.get("rejected"),
                "episodes": status.get("episodes"), "hyper": status.get("hyper")}


def learn_init(opts: UpOptions, s: Scenario, policies: dict[str, tuple[str, str]]) -> str | None:
    """What the learner starts from: ``--learn-from``, else the first tracker's policy file (the
    shipped one with ``policy = "auto"``), else None (fresh weights)."""
    if opts.learn_from is not None:
        return str(opts.learn_from.resolve())
    files = [policies[a.callsign][0] for a in s.trackers
             if policies[a.callsign][0] not in ("scripted", "learn")]
    if files:
        return files[0]
    shipped = shipped_policy("tracker")
    return str(shipped) if shipped.exists() else None


@contextmanager
def _signals_to(flag: list[int]) -> Iterator[None]:
    """SIGINT and SIGTERM append to ``flag`` instead of killing us, for a clean shutdown."""
    def handler(signum: int, frame: object) -> None:
        flag.append(signum)

    old = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)


class _Mgmt:
    """A management client for pause and resume (one UDP socket, JSON requests, replies awaited)."""

    def __init__(self) -> None:
        import socket

        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1", 0))
        self._lock = __import__("threading").Lock()

    def request(self, addr: tuple[str, int], op: str, tries: int = 3) -> bool:
        """Send ``{"op": op}`` until ``{"ok": true}`` comes back (``tries`` times at most)."""
        return not self.request_all([addr], op, tries)

    def request_all(self, addrs: list[tuple[str, int]], op: str, tries: int = 3) -> list[tuple[str, int]]:
        """The same to many servers at once (sent back to back); the addresses that never replied."""
        data = json.dumps({"op": op}).encode()
        waiting = set(addrs)
        with self._lock:
            for _ in range(tries):
                if not waiting:
                    break
                for addr in waiting:
                    self._sock.sendto(data, addr)
                deadline = time.monotonic() + MGMT_TIMEOUT_S
                while waiting and time.monotonic() < deadline:
                    self._sock.settimeout(max(0.01, deadline - time.monotonic()))
                    try:
                        reply, sender = self._sock.recvfrom(65536)
                    except (TimeoutError, OSError):
                        continue
                    try:
                        ok = json.loads(reply).get("ok") is True
                    except (ValueError, AttributeError):
                        ok = False
                    if ok:
                        waiting.discard((sender[0], sender[1]))
        return [a for a in addrs if a in waiting]

    def close(self) -> None:
        """Close the socket."""
        self._sock.close()


def up(opts: UpOptions) -> int:
    """Run ``testbed up``; returns the exit code (``UpError`` for problems before flying)."""
    stop: list[int] = []
    with _signals_to(stop):
        s = prepare(opts)
        view = StatusView("quiet" if opts.quiet else "auto")
        view.announce(f"testbed up: {s.name}: {len(s.aircraft)} aircraft "
                      f"({', '.join(a.callsign for a in s.aircraft)}), one server and one agent each"
                      + (", and the online learner" if opts.learn else "")
                      + (f"; {opts.duration_s:g} s of flight" if opts.duration_s is not None
                         else "; Ctrl-C stops"))
        run = Run(opts, s, view, stop)
        with view:
            code = run.fly()
    summary = json.loads(run.folder.summary_path.read_text())
    if opts.quiet:
        view.final(json.dumps({"summary": str(run.folder.summary_path), "exit": code}))
    else:
        for t in summary["trackers"]:
            mean = t["mean_slot_distance_m"]
            within = t["time_within_150m_frac"]
            view.final(f"{t['callsign']}: mean slot distance {mean if mean is None else round(mean)} m, "
                       f"time within 150 m {'-' if within is None else f'{100 * within:.0f} %'}")
        view.final(f"run folder: {run.folder.root}  summary: {run.folder.summary_path}")
    return code
