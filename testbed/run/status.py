"""The live status view of ``testbed up`` (rich), a plain mode for pipes, and the quiet mode.

* ``live``  (stdout is a terminal): a rich table redrawn twice a second -- each aircraft's position,
  altitude, speed, distance to its slot, state packet rate, who flies it, restarts.
* ``plain`` (stdout is not a terminal): announcements and events as they happen, and one status
  line every ``plain_every_s`` seconds -- no cursor tricks, no spam in a log file.
* ``quiet``: nothing until the end, then one line of JSON naming the summary.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass
from typing import IO

from rich import box
from rich.console import Console
from rich.live import Live
from rich.table import Table


@dataclass(frozen=True)
class AircraftRow:
    """What the view shows for one aircraft."""

    callsign: str
    role: str
    lat_deg: float | None
    lon_deg: float | None
    alt_m: float | None
    airspeed_mps: float | None
    heading_deg: float | None
    slot_distance_m: float | None
    rate_hz: float
    pilot: str
    """Who flies it now: the agent's policy, or ``stand-in`` while the agent is down."""
    server: str
    """The server process state (running, backoff, failed, stopped)."""
    restarts: int


def _fmt(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def table(rows: list[AircraftRow], elapsed_s: float, duration_s: float | None) -> Table:
    """The status table (fits 80 columns)."""
    limit = f" / {duration_s:.0f}" if duration_s else ""
    t = Table(title=f"testbed up  t = {elapsed_s:.0f}{limit} s", title_justify="left", box=box.SIMPLE_HEAD,
              pad_edge=False, show_edge=False, padding=(0, 1, 0, 0))
    for name in ("aircraft", "lat", "lon", "alt m", "kt", "hdg", "slot m", "Hz", "pilot", "server", "rst"):
        t.add_column(name, justify="left" if name in ("aircraft", "pilot", "server") else "right",
                     no_wrap=True)
    for r in rows:
        t.add_row(r.callsign, _fmt(r.lat_deg, ".4f"), _fmt(r.lon_deg, ".4f"), _fmt(r.alt_m, ".0f"),
                  _fmt(None if r.airspeed_mps is None else r.airspeed_mps / 0.514444, ".0f"),
                  _fmt(r.heading_deg, "03.0f"),
                  "target" if r.role == "target" else _fmt(r.slot_distance_m, ".0f"), f"{r.rate_hz:.0f}",
                  r.pilot, "up" if r.server == "running" else r.server, str(r.restarts))
    return t


def plain_line(rows: list[AircraftRow], elapsed_s: float) -> str:
    """One compact status line for logs."""
    parts = []
    for r in rows:
        slot = "" if r.slot_distance_m is None else f" slot {r.slot_distance_m:.0f}m"
        parts.append(f"{r.callsign} {_fmt(r.alt_m, '.0f')}m {r.rate_hz:.0f}Hz{slot}")
    return f"[t={elapsed_s:5.0f}s] " + "; ".join(parts)


class StatusView:
    """Shows the run; ``mode`` is ``live``, ``plain`` or ``quiet`` (``auto`` picks live or plain)."""

    def __init__(self, mode: str = "auto", out: IO[str] | None = None, plain_every_s: float = 10.0) -> None:
        self.out = out if out is not None else sys.stdout
        if mode == "auto":
            mode = "live" if self.out.isatty() else "plain"
        self.mode = mode
        self.plain_every_s = plain_every_s
        self._last_plain = -math.inf  # the first status line is printed at once
        self._console = Console(file=self.out, highlight=False)
        self._live: Live | None = None

    def __enter__(self) -> StatusView:
        if self.mode == "live":
            self._live = Live(Table(), console=self._console, refresh_per_second=2, transient=False)
            self._live.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._live is not None:
            self._live.__exit__(None, None, None)
            self._live = None

    def announce(self, message: str) -> None:
        """A one-off message (which policy flies what, events): printed unless quiet."""
        if self.mode == "quiet":
            return
        if self._live is not None:
            self._live.console.print(message, markup=False)
        else:
            print(message, file=self.out, flush=True)

    def update(self, rows: list[AircraftRow], elapsed_s: float, duration_s: float | None) -> None:
        """Redraw (live) or, every ``plain_every_s``, print a status line (plain)."""
        if self._live is not None:
            self._live.update(table(rows, elapsed_s, duration_s))
        elif self.mode == "plain" and time.monotonic() - self._last_plain >= self.plain_every_s:
            self._last_plain = time.monotonic()
            print(plain_line(rows, elapsed_s), file=self.out, flush=True)

    def final(self, line: str) -> None:
        """The last line of the run (printed in every mode)."""
        print(line, file=self.out, flush=True)
