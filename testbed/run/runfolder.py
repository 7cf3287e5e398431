"""The run folder: flight logs (CSV), the resolved scenario, process logs and ``summary.json``.

Layout (``runs/<UTC timestamp>/`` unless ``--run-dir`` names it)::

    scenario.json        the resolved scenario: every aircraft, rate and the ports actually used
    flight/<CS>.csv      one row per state datagram of aircraft CS (see ``FLIGHT_COLUMNS``)
    logs/<process>.log   stdout and stderr of every process (fdm-<CS>, agent-<CS>)
    events.log           supervisor events: starts, exits, restarts, health-check kills
    summary.json         duration, aircraft, per-tracker slot statistics, restarts
"""

from __future__ import annotations

import csv
import json
import math
import os
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import IO, Any

from testbed.run.scenario import Scenario

FLIGHT_COLUMNS = (
    "time_s",  # seconds since the run started (wall clock), common to every aircraft
    "sim_time_s",  # the server's /sim/time/elapsed-sec (restarts from 0 when a server restarts)
    "lat_deg", "lon_deg", "alt_m", "roll_deg", "pitch_deg", "heading_deg", "airspeed_mps",
    "groundspeed_mps",
    "slot_distance_m",  # trackers only: distance to the formation slot behind the target's latest state
)
WITHIN_M = 150.0


@dataclass(frozen=True)
class RunFolder:
    """Paths of one run's folder."""

    root: Path

    @property
    def flight_dir(self) -> Path:
        """Per-aircraft flight logs."""
        return self.root / "flight"

    @property
    def logs_dir(self) -> Path:
        """Per-process logs."""
        return self.root / "logs"

    @property
    def summary_path(self) -> Path:
        """``summary.json``."""
        return self.root / "summary.json"

    @property
    def scenario_path(self) -> Path:
        """The resolved scenario (JSON)."""
        return self.root / "scenario.json"

    @property
    def events_path(self) -> Path:
        """Supervisor events, one per line."""
        return self.root / "events.log"

    def flight_log(self, callsign: str) -> Path:
        """CSV flight log of one aircraft."""
        return self.flight_dir / f"{callsign}.csv"

    def process_log(self, name: str) -> Path:
        """Log file of one process."""
        return self.logs_dir / f"{name}.log"


def create(run_dir: str | Path | None, base: str | Path = "runs") -> RunFolder:
    """Make the run folder (``base/<UTC timestamp>`` by default); an existing non-empty one is refused."""
    if run_dir is None:
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        root = Path(base) / stamp
        n = 1
        while root.exists():
            n += 1
            root = Path(base) / f"{stamp}-{n}"
    else:
        root = Path(run_dir)
        if root.exists() and any(root.iterdir()):
            raise FileExistsError(f"run folder {root} exists and is not empty")
    folder = RunFolder(root)
    folder.flight_dir.mkdir(parents=True, exist_ok=True)
    folder.logs_dir.mkdir(parents=True, exist_ok=True)
    return folder


def write_json(path: Path, doc: Any) -> None:
    """Write JSON atomically (a reader never sees half a file)."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def scenario_doc(scenario: Scenario, ports: dict[str, dict[str, int]]) -> dict[str, Any]:
    """The resolved scenario as JSON-able data, with the ports each aircraft actually uses."""
    doc = asdict(scenario)
    doc["aircraft"] = [{**asdict(a), "ports": ports.get(a.callsign, {})} for a in scenario.aircraft]
    return doc


class FlightLog:
    """CSV writer for one aircraft's flight log."""

    def __init__(self, path: Path) -> None:
        self._file: IO[str] = open(path, "w", newline="", encoding="utf-8")  # noqa: SIM115
        self._csv = csv.writer(self._file)
        self._csv.writerow(FLIGHT_COLUMNS)
        self.rows = 0

    def write(self, values: Sequence[float | None]) -> None:
        """One row, in ``FLIGHT_COLUMNS`` order; None is written as an empty cell."""
        self._csv.writerow(["" if v is None else f"{v:.7f}" if isinstance(v, float) else v for v in values])
        self.rows += 1
        if self.rows % 30 == 0:
            self._file.flush()

    def flush(self) -> None:
        """Push buffered rows to disk."""
        if not self._file.closed:
            self._file.flush()

    def close(self) -> None:
        """Flush and close."""
        self._file.close()


def percentile(values: Sequence[float], q: float) -> float:
    """The q-th percentile (0..100), linear interpolation between order statistics (numpy's default)."""
    if not values:
        return math.nan
    ordered = sorted(values)
    pos = (len(ordered) - 1) * q / 100.0
    lo = math.floor(pos)
    hi = min(lo + 1, len(ordered) - 1)
    return ordered[lo] + (ordered[hi] - ordered[lo]) * (pos - lo)


def tracker_stats(callsign: str, distances_m: Sequence[float]) -> dict[str, Any]:
    """Slot-distance statistics over a tracker's state samples (uniform in time: the state rate).

    ``time_within_150m_frac`` is the fraction of samples within 150 m of the slot.
    """
    n = len(distances_m)
    if n == 0:
        return {"callsign": callsign, "samples": 0, "mean_slot_distance_m": None,
                "p95_slot_distance_m": None, "time_within_150m_frac": None,
                "initial_slot_distance_m": None, "final_slot_distance_m": None}
    return {
        "callsign": callsign,
        "samples": n,
        "mean_slot_distance_m": sum(distances_m) / n,
        "p95_slot_distance_m": percentile(distances_m, 95.0),
        "time_within_150m_frac": sum(1 for d in distances_m if d <= WITHIN_M) / n,
        "initial_slot_distance_m": distances_m[0],
        "final_slot_distance_m": distances_m[-1],
    }


def read_flight_log(path: Path) -> list[dict[str, str]]:
    """Rows of a flight log as dicts keyed by column name."""
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))
