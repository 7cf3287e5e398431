"""The exact fgfs command lines for a FlightGear that watches the swarm as multiplayer traffic
(``viewer_command``) or flies one aircraft of it from the cockpit (``cockpit_command``).

FlightGear's multiplayer manager only runs when a transmit host is set, so even a pure viewer
needs both ``--multiplay=out,...`` (where it sends its own position; nobody has to listen) and
``--multiplay=in,...`` (where the testbed sends every aircraft). Both ports must be below 32768:
FlightGear keeps them in a signed short and a larger one silently disables multiplayer.
"""

from __future__ import annotations

from testbed.fg.headless import DEFAULT_FGFS
from testbed.fg.ports import PORT_MAX

MAX_CALLSIGN = 7  # the header holds 8 bytes including the terminating NUL


def _check_port(name: str, port: int) -> None:
    if not 1 <= port <= PORT_MAX:
        raise ValueError(
            f"{name}={port}: FlightGear multiplayer ports must be in 1..{PORT_MAX} "
            "(they are stored in a signed short)"
        )


def viewer_command(
    mp_in_port: int,
    mp_out_port: int,
    *,
    host: str = "127.0.0.1",
    callsign: str = "viewer",
    rate_hz: int = 10,
    aircraft: str = "ufo",
    airport: str | None = "KSFO",
    lat_deg: float | None = None,
    lon_deg: float | None = None,
    altitude_ft: float | None = None,
    heading_deg: float | None = None,
    fgfs: str = DEFAULT_FGFS,
    headless: bool = False,
) -> list[str]:
    """fgfs argv for a multiplayer viewer receiving on ``host:mp_in_port``.

    ``mp_out_port`` is where the viewer sends its own (ignored) position, on ``host``. Give
    ``lat_deg``/``lon_deg``/``altitude_ft`` to start the viewer's own aircraft near the swarm.
    ``headless=True`` wraps the command in ``dbus-run-session -- xvfb-run -a``.
    """
    _check_port("mp_in_port", mp_in_port)
    _check_port("mp_out_port", mp_out_port)
    if not callsign or len(callsign.encode()) > MAX_CALLSIGN:
        raise ValueError(f"callsign {callsign!r}: FlightGear sends at most {MAX_CALLSIGN} bytes")
    argv = [
        fgfs,
        "--fdm=null",
        f"--aircraft={aircraft}",
        f"--callsign={callsign}",
        f"--multiplay=out,{rate_hz},{host},{mp_out_port}",
        f"--multiplay=in,{rate_hz},{host},{mp_in_port}",
        "--disable-ai-traffic",
        "--disable-real-weather-fetch",
        "--timeofday=noon",
    ]
    if airport:
        argv.append(f"--airport={airport}")
    argv += _position(lat_deg=lat_deg, lon_deg=lon_deg, altitude_ft=altitude_ft, heading_deg=heading_deg)
    return _headless(argv) if headless else argv


def _position(**values: float | None) -> list[str]:
    """fgfs's position options (``--lat`` ...) for the values given; None leaves one out."""
    names = {"lat_deg": "lat", "lon_deg": "lon", "altitude_ft": "altitude", "heading_deg": "heading",
             "speed_kt": "vc"}
    return [f"--{names[k]}={v}" for k, v in values.items() if v is not None]


def _headless(argv: list[str]) -> list[str]:
    """``argv`` under a session bus and a virtual screen (DESIGN.md's headless recipe)."""
    return ["dbus-run-session", "--", "xvfb-run", "-a", "-s", "-screen 0 640x480x24", *argv]


def cockpit_command(
    fdm_port: int,
    ctrls_port: int,
    mp_in_port: int,
    mp_out_port: int,
    *,
    host: str = "127.0.0.1",
    callsign: str = "PILOT",
    aircraft: str = "c172p",
    lat_deg: float | None = None,
    lon_deg: float | None = None,
    altitude_ft: float | None = None,
    heading_deg: float | None = None,
    speed_kt: float | None = None,
    state_hz: int = 30,
    ctrls_hz: int = 30,
    mp_rate_hz: int = 10,
    fgfs: str = DEFAULT_FGFS,
    headless: bool = False,
) -> list[str]:
    """fgfs argv for a FlightGear whose cockpit flies one testbed aircraft.

    FlightGear's own flight model is off (``--fdm=external``): its aircraft is placed by the
    server's FGNetFDM arriving on ``host:fdm_port`` (``--native-fdm=socket,in``), and the pilot's
    controls go out as FGNetCtrls to the server's ``--native-ctrls-listen`` on ``host:ctrls_port``
    (``--native-ctrls=socket,out``). The rest of the swarm arrives as multiplayer traffic on
    ``mp_in_port`` (both multiplayer ports must be below 32768). ``callsign`` is FlightGear's own
    multiplayer callsign; give the aircraft's, so the cockpit and the swarm agree on its name.
    """
    _check_port("mp_in_port", mp_in_port)
    _check_port("mp_out_port", mp_out_port)
    for name, port in (("fdm_port", fdm_port), ("ctrls_port", ctrls_port)):
        if not 1 <= port <= 65535:
            raise ValueError(f"{name}={port}: not a port")
    if not callsign or len(callsign.encode()) > MAX_CALLSIGN:
        raise ValueError(f"callsign {callsign!r}: FlightGear sends at most {MAX_CALLSIGN} bytes")
    argv = [
        fgfs,
        "--fdm=external",
        f"--aircraft={aircraft}",
        f"--callsign={callsign}",
        f"--native-fdm=socket,in,{state_hz},{host},{fdm_port},udp",
        f"--native-ctrls=socket,out,{ctrls_hz},{host},{ctrls_port},udp",
        f"--multiplay=out,{mp_rate_hz},{host},{mp_out_port}",
        f"--multiplay=in,{mp_rate_hz},{host},{mp_in_port}",
        "--in-air",
        "--disable-ai-traffic",
        "--disable-real-weather-fetch",
        "--timeofday=noon",
    ]
    argv += _position(lat_deg=lat_deg, lon_deg=lon_deg, altitude_ft=altitude_ft, heading_deg=heading_deg,
                      speed_kt=speed_kt)
    return _headless(argv) if headless else argv
