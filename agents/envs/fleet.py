"""The environments' only link to aircraft: lockstep fdm_servers over UDP, started or attached.

``Fleet`` owns one ``LockstepClient`` per aircraft. It starts its own ``python -m fdm_server``
processes on ephemeral loopback ports (``agents.link.servers``) unless given addresses of running
servers, and ``close()`` stops exactly what it started. ``step`` sends every aircraft's controls
first and then gathers every reply, so the servers integrate in parallel; ``send`` and ``receive``
are its two halves, for callers that step several fleets at once (``agents.rl.a2c.EnvSet``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from agents.link.aircraft_state import AircraftState, Controls
from agents.link.fdm_client import DEFAULT_RETRIES, Addr, LockstepClient
from agents.link.servers import ServerProcess, start_server

FT_PER_M = 1.0 / 0.3048

KT_PER_MPS = 3600.0 / 1852.0


MAX_AIRCRAFT_PER_SERVER = 32
"""The most aircraft one fdm_server process serves (its ``--aircraft-count`` limit)."""


@dataclass(frozen=True, slots=True)
class LinkConfig:
    """How the environments reach their servers."""

    attach: tuple[tuple[Addr, Addr], ...] = ()
    """(controls, management) addresses of running lockstep servers, one per aircraft (target
    first); empty: start our own servers. An attached server must run ``physics_hz`` and
    ``frames_per_step`` as configured here."""
    aircraft: str = "c172p"
    """JSBSim model of the servers we start."""
    physics_hz: float = 120.0
    """JSBSim integration rate of the servers we start."""
    frames_per_step: int = 12
    """Physics frames per decision (120 Hz / 12 = 10 Hz decisions)."""
    timeout_s: float = 0.5
    """Ceiling of the client's adaptive resend timeout (its value before a round trip is measured)."""
    retries: int = DEFAULT_RETRIES
    """Resends before ``FdmTimeout`` (the client's default survives 20 % loss each way)."""
    keep_trim: bool = True
    """Keep the trim each reset found (elevator, aileron, rudder trim) under every command, so a
    neutral surface action is trimmed flight."""
    aircraft_per_server: int = 1
    """Aircraft each started server process serves (``fdm_server --aircraft-count``): 1 is one
    process per aircraft; more lets one process wake-up answer several aircraft of a step, for
    training (``bench/swarm_throughput.py``). Each aircraft keeps its own ports, JSBSim and owner."""
    spin_us: float = 0.0
    """Busy-poll this many microseconds for each reply, client and started servers alike
    (``--spin-us``), before blocking: about twice the steps per second of one aircraft, at the
    price of a core kept busy on each side (bench/lockstep.py, docs/results.md). For one or two
    aircraft on a machine with a core each; 0 (the default) blocks, which suits fleets."""

    @property
    def dt_s(self) -> float:
        """Seconds per decision."""
        return self.frames_per_step / self.physics_hz

    def __post_init__(self) -> None:
        if self.frames_per_step < 1 or self.physics_hz <= 0.0:
            raise ValueError(
                f"frames_per_step {self.frames_per_step} and physics_hz {self.physics_hz} must be positive"
            )
        if not 0.0 <= self.spin_us <= 1e6:
            raise ValueError(f"spin_us {self.spin_us} must be in 0..1e6 microseconds")
        if not 1 <= self.aircraft_per_server <= MAX_AIRCRAFT_PER_SERVER:
            raise ValueError(f"aircraft_per_server {self.aircraft_per_server} must be in "
                             f"1..{MAX_AIRCRAFT_PER_SERVER}")


@dataclass(frozen=True, slots=True)
class StartState:
    """Initial conditions of one aircraft, SI (converted to the management channel's units here)."""

    lat_deg: float
    lon_deg: float
    alt_m: float
    heading_deg: float
    speed_mps: float
    """Calibrated airspeed."""

    def ic(self) -> dict[str, object]:
        """The management channel's ``set_ic`` fields."""
        return {
            "lat_deg": self.lat_deg,
            "lon_deg": self.lon_deg,
            "alt_ft": self.alt_m * FT_PER_M,
            "heading_deg": self.heading_deg % 360.0,
            "speed_kt": self.speed_mps * KT_PER_MPS,
            "trim": True,
        }


class Fleet:
    """``n`` aircraft on lockstep servers; ``reset``, ``step``, ``close``."""

    def __init__(self, n: int, link: LinkConfig) -> None:
        if link.attach and len(link.attach) != n:
            raise ValueError(f"{n} aircraft need {n} attach addresses, got {len(link.attach)}")
        self.link = link
        self.servers: list[ServerProcess] = []
        self.clients: list[LockstepClient] = []
        self._trims: list[Controls] = []
        try:
            addrs = list(link.attach) or self._start(n)
            for ctrl, mgmt in addrs:
                self.clients.append(
                    LockstepClient(ctrl, mgmt, timeout_s=link.timeout_s, retries=link.retries,
                                   spin_s=link.spin_us * 1e-6)
                )
        except BaseException:
            self.close()
            raise
        self._trims = [Controls() for _ in self.clients]

    def _start(self, n: int) -> list[tuple[Addr, Addr]]:
        """Start server processes for ``n`` aircraft (``aircraft_per_server`` each, the last with the
        rest); their (controls, management) addresses in order."""
        link = self.link
        per = link.aircraft_per_server
        addrs: list[tuple[Addr, Addr]] = []
        for first in range(0, n, per):
            count = min(per, n - first)
            args = ["--aircraft", link.aircraft, "--physics-hz", repr(link.physics_hz),
                    "--frames-per-step", str(link.frames_per_step), "--spin-us", repr(link.spin_us)]
            if count > 1:
                args += ["--aircraft-count", str(count)]
            server = start_server(args, mode="lockstep")
            self.servers.append(server)
            addrs += server.hosted
        return addrs

    def __len__(self) -> int:
        return len(self.clients)

    def reset(self, starts: Sequence[StartState]) -> list[AircraftState]:
        """New episode on every server at its start state; returns the first states."""
        if len(starts) != len(self.clients):
            raise ValueError(f"{len(self.clients)} aircraft need {len(starts)} start states")
        states = [client.reset(start.ic()) for client, start in zip(self.clients, starts, strict=True)]
        self._trims = [client.trim_controls for client in self.clients]
        return states

    def set_control_delay(self, frames: Sequence[int]) -> None:
        """Per aircraft: fly the first ``frames[i]`` physics frames of every step on the previous
        controls (the servers' ``set_control_delay``; a simulated link latency, kept across resets)."""
        if len(frames) != len(self.clients):
            raise ValueError(f"{len(self.clients)} aircraft need {len(frames)} control delays")
        for client, k in zip(self.clients, frames, strict=True):
            client.mgmt("set_control_delay", frames=int(k))

    def send(self, controls: Sequence[Controls]) -> None:
        """Send every aircraft its controls; the servers start integrating. Collect with ``receive``."""
        if len(controls) != len(self.clients):
            raise ValueError(f"{len(self.clients)} aircraft need {len(controls)} controls")
        keep_trim = self.link.keep_trim
        for client, c, trim in zip(self.clients, controls, self._trims, strict=True):
            client.send(c.with_trims(trim) if keep_trim else c)

    def receive(self) -> list[AircraftState]:
        """Gather every aircraft's reply to the last ``send``."""
        return [client.receive() for client in self.clients]

    def step(self, controls: Sequence[Controls]) -> list[AircraftState]:
        """Send every aircraft its controls, then gather every reply."""
        self.send(controls)
        return self.receive()

    def close(self) -> None:
        """Close every client and stop every server this fleet started (idempotent)."""
        for client in self.clients:
            client.close()
        self.clients = []
        for server in self.servers:
            server.close()
        self.servers = []


class FleetOwner:
    """Base of the environments: the ``Fleet`` they start on their first ``reset`` and own until ``close()``.

    Nothing runs before the first ``reset``, and pickling drops the live fleet (processes and
    sockets do not travel): an env can be built in one process, pickled into a subprocess vector
    env and reset there, which starts its own servers. A closed or unpickled env starts a new fleet
    on its next ``reset``; ``step`` before that refuses.
    """

    _fleet: Fleet | None
    _fleet_size: int
    _fleet_link: LinkConfig

    def _init_fleet(self, n: int, link: LinkConfig) -> None:
        """Remember what to start; nothing starts here."""
        self._fleet = None
        self._fleet_size = n
        self._fleet_link = link

    def _start_fleet(self) -> Fleet:
        """The running fleet, started (or attached) first if there is none."""
        if self._fleet is None:
            self._fleet = Fleet(self._fleet_size, self._fleet_link)
            self._fleet_started()
        return self._fleet

    def _fleet_started(self) -> None:
        """Hook: a new fleet is up (its servers know nothing an earlier fleet was told)."""

    def _require_fleet(self) -> Fleet:
        if self._fleet is None:
            raise RuntimeError(
                f"{type(self).__name__} has no servers running (closed, unpickled or never reset): "
                "call reset() first"
            )
        return self._fleet

    def close(self) -> None:
        """Stop the servers this env started (idempotent); a later ``reset`` starts new ones."""
        if self._fleet is not None:
            self._fleet.close()
            self._fleet = None

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_fleet"] = None  # live processes and sockets stay where they are
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
