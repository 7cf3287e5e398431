"""Server configuration: frozen dataclasses built once (by ``__main__`` or a test) and passed down."""

from __future__ import annotations

import ipaddress
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Literal

Addr = tuple[str, int]
Mode = Literal["lockstep", "realtime"]
SilencePolicy = Literal["hold", "neutral"]
LOCKSTEP_OWNER_TIMEOUT_S = 5.0
"""Lockstep's default ``owner_timeout_s``."""
REALTIME_OWNER_TIMEOUT_S = 0.25
"""Realtime's default ``owner_timeout_s`` (at most ``silence_timeout_s``)."""


def parse_addr(text: str) -> Addr:
    """``"host:port"`` (or ``"[v6]:port"``) -> ``(host, port)``; raises ValueError naming the text."""
    host, sep, port_text = text.rpartition(":")
    if not sep or not host:
        raise ValueError(f"address {text!r} is not HOST:PORT")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(f"address {text!r}: port {port_text!r} is not a number") from None
    if not 0 <= port <= 65535:
        raise ValueError(f"address {text!r}: port {port} is outside 0..65535")
    return host, port


def format_addr(addr: Addr) -> str:
    """``(host, port)`` -> ``"host:port"`` (IPv6 hosts in brackets)."""
    host, port = addr[0], addr[1]
    return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"


@dataclass(frozen=True, slots=True)
class InitialConditions:
    """Where and how an episode starts: in the air, engine running, trimmed unless told not to."""

    lat_deg: float = 37.6189
    """Geodetic latitude, deg (default: near San Francisco International, FlightGear's home)."""
    lon_deg: float = -122.3750
    """Longitude, deg."""
    alt_ft: float = 3000.0
    """Altitude above sea level, ft."""
    heading_deg: float = 0.0
    """True heading, deg."""
    speed_kt: float = 100.0
    """Calibrated airspeed, kt."""
    trim: bool = True
    """Run JSBSim's full trim at reset; on failure the untrimmed state is used and reported."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name != "trim" and not (isinstance(value, int | float) and math.isfinite(value)):
                raise ValueError(f"initial condition {f.name} = {value!r} is not a finite number")
        if not -90.0 <= self.lat_deg <= 90.0:
            raise ValueError(f"initial condition lat_deg = {self.lat_deg} is outside -90..90")
        if not -180.0 <= self.lon_deg <= 360.0:
            raise ValueError(f"initial condition lon_deg = {self.lon_deg} is outside -180..360")
        if not -360.0 <= self.heading_deg <= 720.0:
            raise ValueError(f"initial condition heading_deg = {self.heading_deg} is outside -360..720")
        if not -1000.0 <= self.alt_ft <= 100000.0:
            raise ValueError(f"initial condition alt_ft = {self.alt_ft} is outside -1000..100000")
        if not 0.0 <= self.speed_kt <= 2000.0:
            raise ValueError(f"initial condition speed_kt = {self.speed_kt} is outside 0..2000")
        if not isinstance(self.trim, bool):
            raise ValueError(f"initial condition trim = {self.trim!r} is not true/false")

    def updated(self, changes: Mapping[str, object]) -> InitialConditions:
        """A copy with ``changes`` applied; unknown keys or bad values raise ValueError."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise ValueError(f"unknown initial condition(s) {unknown}; known: {sorted(known)}")
        return replace(self, **changes)  # type: ignore[arg-type]

    def to_dict(self) -> dict[str, object]:
        """Plain dict (for JSON replies)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


def _default_protocol(name: str) -> Path:
    from protocol import xml_path

    return xml_path(name)


@dataclass(frozen=True, slots=True)
class ServerConfig:
    """Everything one fdm_server process needs; see ``python -m fdm_server --help``."""

    aircraft: str = "c172p"
    ic: InitialConditions = field(default_factory=InitialConditions)
    listen: Addr = ("127.0.0.1", 5600)
    """Controls in (port 0: ephemeral)."""
    mgmt: Addr | None = None
    """Management channel; None: listen host, listen port + 100 (ephemeral when listen port is 0)."""
    state_to: tuple[Addr, ...] = ()
    ctrls_protocol: Path = field(default_factory=lambda: _default_protocol("testbed-ctrls"))
    state_protocol: Path = field(default_factory=lambda: _default_protocol("testbed-state"))
    mode: Mode = "lockstep"
    physics_hz: float = 120.0
    frames_per_step: int = 12
    state_hz: float = 30.0
    native_fdm_to: tuple[Addr, ...] = ()
    mp_to: tuple[Addr, ...] = ()
    native_ctrls_listen: Addr | None = None
    """Realtime: a second controls input speaking FGNetCtrls v27 (FlightGear's ``--native-ctrls``);
    None: none. Its sender is one more controls sender to the ownership rule (port 0: ephemeral)."""
    callsign: str = "SWARM1"
    model_path: str = "Aircraft/c172p/Models/c172p.xml"
    on_silence: SilencePolicy = "hold"
    silence_timeout_s: float = 1.0
    owner_timeout_s: float | None = None
    """After this long without an accepted datagram from the aircraft's owner, another controls
    sender may take it over (see ``core``: ownership). None: 5 s in lockstep (a client may think
    between steps); in realtime 0.25 s, or ``silence_timeout_s`` if shorter (a realtime owner
    streams: a stand-in pilot or a restarted agent takes over a quarter of a second after the
    previous pilot stopped, and a stray sender still cannot cut into a live stream)."""
    allow: tuple[str, ...] = ()
    """Allowed control sender networks ("127.0.0.1", "10.0.0.0/8"); empty: any loopback sender."""
    mgmt_allow: tuple[str, ...] = ()
    """Allowed management sender networks, independent of ``allow``; empty: any loopback sender.
    Subscription destinations must be in it too."""
    seed: int = 0
    max_catchup_frames: int = 4
    """Realtime: at most this many overdue frames are run per call before I/O is served again."""
    max_lag_s: float = 0.25
    """Realtime: a backlog beyond this is dropped (the clock re-anchors) rather than replayed."""
    jsbsim_root: Path | None = None
    """JSBSim root holding aircraft/; None: the jsbsim package's own data."""
    spin_s: float = 0.0
    """Lockstep: after each reply, poll the controls socket without sleeping for this long before
    blocking again. Waking a blocked process costs tens of microseconds on a VM; a client that sends
    its next step within the window is served with no wake-up. Costs up to this much CPU per step."""

    def __post_init__(self) -> None:
        if self.mode not in ("lockstep", "realtime"):
            raise ValueError(f"mode {self.mode!r} is not lockstep or realtime")
        if self.on_silence not in ("hold", "neutral"):
            raise ValueError(f"on_silence {self.on_silence!r} is not hold or neutral")
        for name in ("physics_hz", "state_hz", "silence_timeout_s", "max_lag_s", "owner_timeout"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} = {value} must be a positive number")
        if not (math.isfinite(self.spin_s) and 0.0 <= self.spin_s <= 0.1):
            raise ValueError(f"spin_s = {self.spin_s} must be between 0 and 0.1 s")
        if self.frames_per_step < 1 or self.max_catchup_frames < 1:
            raise ValueError("frames_per_step and max_catchup_frames must be at least 1")
        if not self.callsign or len(self.callsign) > 7:
            raise ValueError(f"callsign {self.callsign!r} must be 1 to 7 characters (FlightGear MP)")
        if self.mgmt is None and self.listen[1] > 65535 - 100:
            raise ValueError(f"--listen port {self.listen[1]} + 100 is no port: give --mgmt explicitly")
        self._check_inputs()

    def _check_inputs(self) -> None:
        if self.native_ctrls_listen is not None and self.mode != "realtime":
            raise ValueError("--native-ctrls-listen needs --mode realtime: FlightGear streams its "
                             "controls in real time and has no lockstep step to answer")
        for option, nets in (("--allow", self.allow), ("--mgmt-allow", self.mgmt_allow)):
            for net in nets:
                try:
                    ipaddress.ip_network(net, strict=False)
                except ValueError:
                    raise ValueError(f"{option} {net!r} is not an IP address or network") from None

    @property
    def owner_timeout(self) -> float:
        """``owner_timeout_s`` with the mode's default filled in."""
        if self.owner_timeout_s is not None:
            return self.owner_timeout_s
        if self.mode == "lockstep":
            return LOCKSTEP_OWNER_TIMEOUT_S
        return min(REALTIME_OWNER_TIMEOUT_S, self.silence_timeout_s)

    @property
    def mgmt_addr(self) -> Addr:
        """The management address to bind."""
        if self.mgmt is not None:
            return self.mgmt
        port = self.listen[1]
        return (self.listen[0], port + 100 if port else 0)

    @property
    def dt_s(self) -> float:
        """One physics frame, s."""
        return 1.0 / self.physics_hz
