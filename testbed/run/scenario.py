"""Scenario files (TOML) -> frozen ``Scenario`` dataclasses, with one-line errors.

A scenario names the aircraft (callsign, role, model, initial conditions, formation slot, policy,
server), the rates, the ports and the target's course. ``load(path)`` / ``loads(text, source)``
parse and validate; every problem raises ``ScenarioError("FILE: KEY: problem")`` on one line.
``with_trackers(scenario, n)`` rebuilds the swarm with n trackers in two columns behind the target.
"""

from __future__ import annotations

import math
import re
import socket
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Any

ROLES = ("target", "tracker")
SERVERS = ("fdm", "flightgear")
CALLSIGN_RE = re.compile(r"^[A-Za-z0-9_-]{1,7}$")  # FlightGear MP: callsign[8], NUL-terminated
EARTH_RADIUS_M = 6_371_000.0
MAX_AIRCRAFT = 65
"""Most aircraft in one scenario (a target and 64 trackers, as ``testbed up --trackers`` allows):
each one is two processes and six UDP ports on one machine, checked before anything is parsed further."""


class ScenarioError(ValueError):
    """A scenario file is malformed; the message is one line: ``FILE: KEY: problem``."""


@dataclass(frozen=True)
class InitialConditions:
    """Where and how an aircraft starts (FlightGear units, as on the fdm_server command line)."""

    lat_deg: float
    lon_deg: float
    alt_ft: float
    heading_deg: float
    speed_kt: float


@dataclass(frozen=True)
class SlotSpec:
    """A tracker's formation slot relative to the target: metres aft, right and up."""

    aft_m: float
    right_m: float
    up_m: float = 0.0


@dataclass(frozen=True)
class AircraftSpec:
    """One aircraft of the scenario."""

    callsign: str
    role: str
    """``target`` or ``tracker``."""
    model: str
    initial: InitialConditions
    slot: SlotSpec | None
    """Formation slot (trackers only)."""
    policy: str
    """``auto`` (shipped policy if present, else scripted), ``scripted``, or a policy file path."""
    server: str
    """``fdm`` (the testbed's fdm_server) or ``flightgear`` (headless FlightGear)."""


@dataclass(frozen=True)
class Rates:
    """Physics, decision and state-stream rates in Hz."""

    physics_hz: int = 120
    agent_hz: int = 10
    state_hz: int = 30

    @property
    def frames_per_step(self) -> int:
        """Physics frames per agent decision."""
        return max(1, round(self.physics_hz / self.agent_hz))


@dataclass(frozen=True)
class Ports:
    """Port plan: aircraft i uses ``base + i * stride + offset``; ``base = 0`` picks free ports."""

    host: str = "127.0.0.1"
    base: int = 0
    stride: int = 10
    ctrl: int = 0
    """Offset of the server's control (input) port."""
    mgmt: int = 1
    """Offset of the server's management port."""
    agent: int = 2
    """Offset of the port where the aircraft's agent receives its own state."""
    target: int = 3
    """Offset of the port where a tracker's agent receives the target's state."""
    recorder: int = 4
    """Offset of the port where the recorder receives this aircraft's state."""
    peers: int = 5
    """Offset of the port where a tracker's agent receives the other trackers' state (learned policies)."""

    def port(self, index: int, offset: int) -> int:
        """The fixed port for aircraft ``index`` and one of the offsets (``base`` must be set)."""
        return self.base + index * self.stride + offset


@dataclass(frozen=True)
class CourseSpec:
    """The target's seeded course."""

    seed: int = 1
    duration_s: float = 600.0


REWARD_MODES = ("dense", "delayed", "sparse")  # agents.envs.rewards.REWARD_MODES, without importing agents
ONLINE_SRCW_PRESETS = ("paper", "multiplicative", "warm-start", "paper-entropy-0")  # agents.rl.srcw.PRESETS


@dataclass(frozen=True)
class LearnSpec:
    """``testbed up --learn``: how the trackers learn online (``agents.rl.a3c.online.learner``)."""

    reward_mode: str = "dense"
    """Extrinsic tracker reward (``agents.envs.rewards``): dense, delayed or sparse."""
    t_max: int = 20
    """Decisions per rollout, i.e. per gradient a tracker sends (2 s at 10 Hz)."""
    checkpoint_every: int = 20
    """Learner checkpoint every this many applied updates (and always at shutdown)."""
    episode_s: float = 30.0
    """Flight time that counts as one episode for SRCW and the episode curves."""
    srcw: str = "paper"
    """SRCW preset of the online learner (``agents.rl.srcw``): one of ``ONLINE_SRCW_PRESETS``."""


@dataclass(frozen=True)
class Scenario:
    """A whole scenario, validated."""

    name: str
    aircraft: tuple[AircraftSpec, ...]
    rates: Rates
    ports: Ports
    course: CourseSpec
    source: str
    learn: LearnSpec = LearnSpec()
    cockpit: str | None = None
    """Callsign of the aircraft a person flies from FlightGear's cockpit (no agent is started for
    it; ``testbed up --cockpit``), or None."""

    @property
    def target(self) -> AircraftSpec:
        """The one target aircraft."""
        return next(a for a in self.aircraft if a.role == "target")

    @property
    def trackers(self) -> tuple[AircraftSpec, ...]:
        """The tracker aircraft, in file order."""
        return tuple(a for a in self.aircraft if a.role == "tracker")


def default_path() -> Path:
    """Path of the built-in scenario."""
    return Path(str(resources.files("testbed") / "scenarios" / "default.toml"))


def load(path: str | Path | None = None) -> Scenario:
    """Read and validate a scenario file (the built-in default when ``path`` is None)."""
    file = Path(path) if path is not None else default_path()
    try:
        text = file.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(f"{file}: cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise ScenarioError(f"{file}: not UTF-8 text") from None
    return loads(text, str(file))


def loads(text: str, source: str = "<scenario>") -> Scenario:
    """Parse and validate scenario TOML text; ``source`` names it in errors."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: invalid TOML: {' '.join(str(exc).split())}") from None
    except RecursionError:  # tomllib parses nested arrays and inline tables recursively
        raise ScenarioError(f"{source}: invalid TOML: arrays or tables nested too deeply") from None
    return _Parser(source).scenario(doc)


def cockpit_callsign(aircraft: tuple[AircraftSpec, ...], callsign: str) -> str:
    """The callsign (as the scenario spells it) of the aircraft ``callsign`` names for the cockpit;
    ValueError when no fdm-served aircraft has it (a FlightGear server has no FGNetCtrls input)."""
    for a in aircraft:
        if a.callsign.upper() == callsign.upper():
            if a.server != "fdm":
                raise ValueError(f"{a.callsign} has server = {a.server!r}; only an fdm_server aircraft "
                                 "can be flown from the cockpit")
            return a.callsign
    names = ", ".join(a.callsign for a in aircraft)
    raise ValueError(f"no aircraft {callsign!r} in the scenario (it has {names})")


def with_cockpit(scenario: Scenario, callsign: str | None) -> Scenario:
    """The scenario with ``callsign`` flown from the cockpit (None: as the file says)."""
    if callsign is None:
        return scenario
    try:
        return replace(scenario, cockpit=cockpit_callsign(scenario.aircraft, callsign))
    except ValueError as exc:
        raise ScenarioError(f"{scenario.source}: --cockpit: {exc}") from None


def with_trackers(scenario: Scenario, count: int) -> Scenario:
    """The same scenario with ``count`` trackers in two columns behind the target (``tracker_slot``)."""
    if count < 0:
        raise ScenarioError(f"{scenario.source}: --trackers: must be >= 0, got {count}")
    if count + 1 > MAX_AIRCRAFT:
        raise ScenarioError(f"{scenario.source}: --trackers: {count} trackers and the target exceed "
                            f"the limit of {MAX_AIRCRAFT} aircraft")
    template = scenario.trackers[0] if scenario.trackers else None
    target = scenario.target
    trackers = tuple(_v_tracker(target, template, k) for k in range(1, count + 1))
    return replace(scenario, aircraft=(target, *trackers))


def tracker_slot(k: int, spacing_aft_m: float = 60.0, spacing_right_m: float = 40.0) -> SlotSpec:
    """Slot of the k-th tracker (k >= 1): two columns behind the target, as
    ``agents.envs.geometry.default_slots`` lays them out."""
    from agents.envs.geometry import default_slots

    slot = default_slots(k, spacing_m=spacing_right_m, aft_m=spacing_aft_m)[k - 1]
    return SlotSpec(aft_m=slot.aft_m, right_m=slot.right_m, up_m=slot.up_m)


def offset_position(target: InitialConditions, slot: SlotSpec, extra_aft_m: float,
                    extra_right_m: float) -> InitialConditions:
    """Initial conditions displaced from the target by a slot plus an extra offset (flat earth)."""
    aft = slot.aft_m + extra_aft_m
    right = slot.right_m + extra_right_m
    hdg = math.radians(target.heading_deg)
    north = -aft * math.cos(hdg) - right * math.sin(hdg)
    east = -aft * math.sin(hdg) + right * math.cos(hdg)
    lat = target.lat_deg + math.degrees(north / EARTH_RADIUS_M)
    lon = target.lon_deg + math.degrees(east / (EARTH_RADIUS_M * math.cos(math.radians(target.lat_deg))))
    return replace(target, lat_deg=lat, lon_deg=lon, alt_ft=target.alt_ft + slot.up_m / 0.3048)


def _v_tracker(target: AircraftSpec, template: AircraftSpec | None, k: int) -> AircraftSpec:
    slot = tracker_slot(k)
    # Start each tracker well off its slot (further aft and outboard) so the run shows it closing in.
    side = 1.0 if slot.right_m >= 0 else -1.0
    initial = offset_position(target.initial, slot, extra_aft_m=150.0, extra_right_m=side * 60.0)
    return AircraftSpec(
        callsign=f"TRK{k}",
        role="tracker",
        model=template.model if template else target.model,
        initial=initial,
        slot=slot,
        policy=template.policy if template else "auto",
        server=template.server if template else target.server,
    )


class _Parser:
    """Walks the TOML document, checking every key; errors name the source and the key."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, problem: str) -> ScenarioError:
        return ScenarioError(f"{self.source}: {key}: {problem}")

    def scenario(self, doc: Mapping[str, Any]) -> Scenario:
        self.known(doc, "", {"name", "aircraft", "rates", "ports", "course", "learn", "cockpit"})
        name = self.string(doc, "name", "", "scenario")
        raw = doc.get("aircraft")
        if not isinstance(raw, list) or not raw:
            raise self.fail("aircraft", "need at least one [[aircraft]] table")
        if len(raw) > MAX_AIRCRAFT:
            raise self.fail("aircraft", f"{len(raw)} aircraft exceed the limit of {MAX_AIRCRAFT}")
        aircraft = tuple(self.aircraft(item, f"aircraft[{i}]") for i, item in enumerate(raw))
        self.check_swarm(aircraft)
        cockpit = None
        if "cockpit" in doc:
            cockpit = self.string(doc, "cockpit", "", None)
            try:
                cockpit = cockpit_callsign(aircraft, cockpit)
            except ValueError as exc:
                raise self.fail("cockpit", str(exc)) from None
        return Scenario(
            cockpit=cockpit,
            name=name,
            aircraft=aircraft,
            rates=self.rates(self.table(doc, "rates", "")),
            ports=self.ports(self.table(doc, "ports", "")),
            course=self.course(self.table(doc, "course", "")),
            source=self.source,
            learn=self.learn(self.table(doc, "learn", "")),
        )

    def check_swarm(self, aircraft: tuple[AircraftSpec, ...]) -> None:
        targets = [a for a in aircraft if a.role == "target"]
        if len(targets) != 1:
            found = len(targets)
            raise self.fail("aircraft", f"need exactly one aircraft with role = \"target\", found {found}")
        seen: set[str] = set()
        for i, a in enumerate(aircraft):
            if a.callsign.upper() in seen:
                raise self.fail(f"aircraft[{i}].callsign", f"duplicate callsign {a.callsign!r}")
            seen.add(a.callsign.upper())

    def aircraft(self, item: object, key: str) -> AircraftSpec:
        if not isinstance(item, dict):
            raise self.fail(key, "must be a table")
        self.known(item, key, {"callsign", "role", "model", "initial", "slot", "policy", "server"})
        callsign = self.string(item, "callsign", key, None)
        if not CALLSIGN_RE.match(callsign):
            raise self.fail(f"{key}.callsign", f"{callsign!r} must be 1-7 characters of A-Z a-z 0-9 _ -")
        role = self.choice(item, "role", key, ROLES, None)
        slot = self.slot(item, key, role)
        policy = self.string(item, "policy", key, "auto")
        return AircraftSpec(
            callsign=callsign,
            role=role,
            model=self.string(item, "model", key, "c172p"),
            initial=self.initial(self.table(item, "initial", key, required=True), f"{key}.initial"),
            slot=slot,
            policy=policy,
            server=self.choice(item, "server", key, SERVERS, "fdm"),
        )

    def slot(self, item: Mapping[str, Any], key: str, role: str) -> SlotSpec | None:
        if role == "target":
            if "slot" in item:
                raise self.fail(f"{key}.slot", "only trackers have a formation slot")
            return None
        table = self.table(item, "slot", key, required=True)
        k = f"{key}.slot"
        self.known(table, k, {"aft_m", "right_m", "up_m"})
        return SlotSpec(
            aft_m=self.number(table, "aft_m", k, None, -5000, 5000),
            right_m=self.number(table, "right_m", k, None, -5000, 5000),
            up_m=self.number(table, "up_m", k, 0.0, -1000, 1000),
        )

    def initial(self, table: Mapping[str, Any], key: str) -> InitialConditions:
        self.known(table, key, {"lat_deg", "lon_deg", "alt_ft", "heading_deg", "speed_kt"})
        return InitialConditions(
            lat_deg=self.number(table, "lat_deg", key, None, -89.0, 89.0),
            lon_deg=self.number(table, "lon_deg", key, None, -180.0, 180.0),
            alt_ft=self.number(table, "alt_ft", key, None, 100.0, 40000.0),
            heading_deg=self.number(table, "heading_deg", key, 0.0, 0.0, 360.0),
            speed_kt=self.number(table, "speed_kt", key, 90.0, 40.0, 300.0),
        )

    def rates(self, table: Mapping[str, Any]) -> Rates:
        self.known(table, "rates", {"physics_hz", "agent_hz", "state_hz"})
        rates = Rates(
            physics_hz=self.integer(table, "physics_hz", "rates", 120, 10, 2000),
            agent_hz=self.integer(table, "agent_hz", "rates", 10, 1, 200),
            state_hz=self.integer(table, "state_hz", "rates", 30, 1, 500),
        )
        if rates.agent_hz > rates.physics_hz:
            raise self.fail("rates.agent_hz", f"{rates.agent_hz} is above physics_hz = {rates.physics_hz}")
        return rates

    def ports(self, table: Mapping[str, Any]) -> Ports:
        self.known(table, "ports", {"host", "base", "stride", "ctrl", "mgmt", "agent", "target", "recorder",
                                    "peers"})
        ports = Ports(
            host=self.local_host(self.string(table, "host", "ports", "127.0.0.1")),
            base=self.integer(table, "base", "ports", 0, 0, 65535),
            stride=self.integer(table, "stride", "ports", 10, 1, 1000),
            ctrl=self.integer(table, "ctrl", "ports", 0, 0, 999),
            mgmt=self.integer(table, "mgmt", "ports", 1, 0, 999),
            agent=self.integer(table, "agent", "ports", 2, 0, 999),
            target=self.integer(table, "target", "ports", 3, 0, 999),
            recorder=self.integer(table, "recorder", "ports", 4, 0, 999),
            peers=self.integer(table, "peers", "ports", 5, 0, 999),
        )
        offsets = [ports.ctrl, ports.mgmt, ports.agent, ports.target, ports.recorder, ports.peers]
        if len(set(offsets)) != len(offsets):
            raise self.fail("ports", f"offsets ctrl/mgmt/agent/target/recorder/peers must differ: {offsets}")
        if max(offsets) >= ports.stride:
            raise self.fail("ports.stride", f"{ports.stride} must exceed every offset ({max(offsets)})")
        if 0 < ports.base < 1024:
            raise self.fail("ports.base", f"{ports.base} is a privileged port; use >= 1024 or 0 (automatic)")
        return ports

    def local_host(self, host: str) -> str:
        """``host`` if it names an IPv4 address of this machine (every process of a run binds it)."""
        try:
            infos = socket.getaddrinfo(host, None, socket.AF_INET, socket.SOCK_DGRAM)
        except (socket.gaierror, UnicodeError) as exc:
            problem = exc.strerror if isinstance(exc, socket.gaierror) and exc.strerror else str(exc)
            raise self.fail("ports.host", f"{host!r} does not resolve to an IPv4 address: {problem}") \
                from None
        address = str(infos[0][4][0])
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            try:
                probe.bind((address, 0))
            except OSError as exc:
                raise self.fail("ports.host", f"{host!r} ({address}) is not an address of this machine: "
                                f"{exc.strerror or exc}") from None
        return host

    def course(self, table: Mapping[str, Any]) -> CourseSpec:
        self.known(table, "course", {"seed", "duration_s"})
        return CourseSpec(
            seed=self.integer(table, "seed", "course", 1, 0, 2**31 - 1),
            duration_s=self.number(table, "duration_s", "course", 600.0, 1.0, 86400.0),
        )

    def learn(self, table: Mapping[str, Any]) -> LearnSpec:
        self.known(table, "learn", {"reward_mode", "t_max", "checkpoint_every", "episode_s", "srcw"})
        return LearnSpec(
            reward_mode=self.choice(table, "reward_mode", "learn", REWARD_MODES, "dense"),
            t_max=self.integer(table, "t_max", "learn", 20, 1, 1000),
            checkpoint_every=self.integer(table, "checkpoint_every", "learn", 20, 1, 100000),
            episode_s=self.number(table, "episode_s", "learn", 30.0, 1.0, 86400.0),
            srcw=self.choice(table, "srcw", "learn", ONLINE_SRCW_PRESETS, "paper"),
        )

    # -- typed accessors ---------------------------------------------------------------------

    def known(self, table: Mapping[str, Any], key: str, allowed: set[str]) -> None:
        for name in table:
            if name not in allowed:
                where = f"{key}.{name}" if key else name
                raise self.fail(where, f"unknown key (expected one of: {', '.join(sorted(allowed))})")

    def table(self, doc: Mapping[str, Any], name: str, key: str, required: bool = False) -> Mapping[str, Any]:
        where = f"{key}.{name}" if key else name
        value = doc.get(name)
        if value is None:
            if required:
                raise self.fail(where, "missing table")
            return {}
        if not isinstance(value, dict):
            raise self.fail(where, f"must be a table, got {type(value).__name__}")
        return value

    def string(self, table: Mapping[str, Any], name: str, key: str, default: str | None) -> str:
        where = f"{key}.{name}" if key else name
        value = table.get(name, default)
        if value is None:
            raise self.fail(where, "missing")
        if not isinstance(value, str) or not value:
            raise self.fail(where, f"must be a non-empty string, got {value!r}")
        return value

    def choice(self, table: Mapping[str, Any], name: str, key: str, options: tuple[str, ...],
               default: str | None) -> str:
        value = self.string(table, name, key, default)
        if value not in options:
            raise self.fail(f"{key}.{name}", f"{value!r} is not one of {', '.join(options)}")
        return value

    def number(self, table: Mapping[str, Any], name: str, key: str, default: float | None,
               lo: float, hi: float) -> float:
        where = f"{key}.{name}"
        value = table.get(name, default)
        if value is None:
            raise self.fail(where, "missing")
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise self.fail(where, f"must be a number, got {value!r}")
        if not lo <= value <= hi:
            raise self.fail(where, f"{value} is outside [{lo:g}, {hi:g}]")
        return float(value)

    def integer(self, table: Mapping[str, Any], name: str, key: str, default: int, lo: int, hi: int) -> int:
        where = f"{key}.{name}"
        value = table.get(name, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(where, f"must be a whole number, got {value!r}")
        if not lo <= value <= hi:
            raise self.fail(where, f"{value} is outside [{lo}, {hi}]")
        return value
