"""The exact fgfs command line for a FlightGear that watches the swarm as multiplayer traffic.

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
    for name, value in (
        ("lat", lat_deg),
        ("lon", lon_deg),
        ("altitude", altitude_ft),
        ("heading", heading_deg),
    ):
        if value is not None:
            argv.append(f"--{name}={value}")
    if headless:
        argv = ["dbus-run-session", "--", "xvfb-run", "-a", "-s", "-screen 0 640x480x24", *argv]
    return argv
