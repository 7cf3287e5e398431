"""PNG plots of a run folder and of training logs (``testbed plot``).

* ``trajectories.png`` -- 3D trajectories of the target and every tracker in distinct colours, in a
  local east/north/up frame around the target's first position (the paper's Fig. 11).
* ``slot_distance.png`` -- each tracker's distance to its formation slot over time.
* ``training.png`` -- the paper's eight training curves (Figs. 7-8) from TensorBoard event files,
  when the folder (or any folder below it) holds some.

matplotlib runs with the Agg backend: no display needed.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path

EARTH_RADIUS_M = 6_371_000.0


class PlotError(Exception):
    """The folder has nothing that can be plotted, or a file in it is unreadable."""


@dataclass(frozen=True)
class Track:
    """One aircraft's flight log, as columns."""

    callsign: str
    role: str
    time_s: list[float]
    lat_deg: list[float]
    lon_deg: list[float]
    alt_m: list[float]
    slot_distance_m: list[float | None]


def read_tracks(run_dir: Path) -> list[Track]:
    """Every ``flight/<CS>.csv`` of a run folder; roles come from ``scenario.json`` when present."""
    flight = run_dir / "flight"
    files = sorted(flight.glob("*.csv")) if flight.is_dir() else []
    if not files:
        raise PlotError(f"{run_dir}: no flight logs (expected flight/<callsign>.csv)")
    roles = _roles(run_dir / "scenario.json")
    return [_read_track(path, roles.get(path.stem, "tracker")) for path in files]


def _roles(scenario_json: Path) -> dict[str, str]:
    try:
        data = json.loads(scenario_json.read_text())
    except (OSError, ValueError):
        return {}
    aircraft = data.get("aircraft", []) if isinstance(data, dict) else []
    return {a["callsign"]: a.get("role", "tracker")
            for a in aircraft if isinstance(a, dict) and "callsign" in a}


def _read_track(path: Path, role: str) -> Track:
    cols: dict[str, list[float]] = {k: [] for k in ("time_s", "lat_deg", "lon_deg", "alt_m")}
    slot: list[float | None] = []
    try:
        with path.open(newline="") as fh:
            for row in csv.DictReader(fh):
                for key in cols:
                    cols[key].append(float(row[key]))
                value = row.get("slot_distance_m") or ""
                slot.append(float(value) if value else None)
    except (OSError, KeyError, ValueError) as exc:
        raise PlotError(f"{path}: unreadable flight log ({exc})") from exc
    if not cols["time_s"]:
        raise PlotError(f"{path}: empty flight log")
    return Track(path.stem, role, cols["time_s"], cols["lat_deg"], cols["lon_deg"], cols["alt_m"], slot)


def local_enu(track: Track, lat0_deg: float, lon0_deg: float, alt0_m: float) -> tuple[list[float], ...]:
    """East, north, up in metres around a reference point (flat earth: fine over a few km)."""
    cos_lat = math.cos(math.radians(lat0_deg))
    east = [math.radians(lon - lon0_deg) * EARTH_RADIUS_M * cos_lat for lon in track.lon_deg]
    north = [math.radians(lat - lat0_deg) * EARTH_RADIUS_M for lat in track.lat_deg]
    up = [alt - alt0_m for alt in track.alt_m]
    return east, north, up


def plot_run(run_dir: Path, out_dir: Path | None = None) -> list[Path]:
    """Write the run's PNGs (and training curves if event files are there); return their paths."""
    import matplotlib

    matplotlib.use("Agg")
    out = out_dir or run_dir
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    has_logs = any((run_dir / "flight").glob("*.csv")) if (run_dir / "flight").is_dir() else False
    tracks = read_tracks(run_dir) if has_logs else []  # a damaged log is an error, not "nothing to plot"
    if tracks:
        written += [_plot_trajectories(tracks, out / "trajectories.png"),
                    _plot_slot_distance(tracks, out / "slot_distance.png")]
    events = sorted(run_dir.rglob("events.out.tfevents.*"))
    if events:
        written.append(plot_training(events[0].parent, out / "training.png"))
    if not written:
        raise PlotError(f"{run_dir}: neither flight logs nor TensorBoard event files to plot")
    return written


def _plot_trajectories(tracks: list[Track], path: Path) -> Path:
    import matplotlib.pyplot as plt

    ref = next((t for t in tracks if t.role == "target"), tracks[0])
    origin = (ref.lat_deg[0], ref.lon_deg[0], ref.alt_m[0])
    fig = plt.figure(figsize=(8, 6))
    ax = fig.add_subplot(projection="3d")
    colours = plt.get_cmap("tab10")
    for i, track in enumerate(sorted(tracks, key=lambda t: (t.role != "target", t.callsign))):
        east, north, up = local_enu(track, *origin)
        style = {"linewidth": 2.2} if track.role == "target" else {"linewidth": 1.2}
        ax.plot(east, north, up, color=colours(i % 10), label=f"{track.callsign} ({track.role})", **style)
        ax.scatter([east[0]], [north[0]], [up[0]], color=colours(i % 10), marker="o", s=12)
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_zlabel("up (m)")
    ax.set_title("Trajectories of target and trackers")
    ax.legend(loc="upper left", fontsize="small")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _plot_slot_distance(tracks: list[Track], path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4))
    for track in tracks:
        points = [(t, d) for t, d in zip(track.time_s, track.slot_distance_m, strict=True) if d is not None]
        if points:
            ax.plot([p[0] for p in points], [p[1] for p in points], label=track.callsign)
    ax.axhline(150.0, color="grey", linestyle="--", linewidth=0.8, label="150 m")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("distance to formation slot (m)")
    ax.set_yscale("symlog", linthresh=50.0)
    ax.legend(fontsize="small")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_training(log_dir: Path, path: Path) -> Path:
    """The paper's eight training curves from the TensorBoard events in ``log_dir``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from agents.rl.tensorboard import PAPER_METRICS, read_scalars

    scalars = read_scalars(log_dir)
    fig, axes = plt.subplots(2, 4, figsize=(14, 6))
    for ax, tag in zip(axes.flat, PAPER_METRICS, strict=True):
        series = scalars.get(tag, [])
        if series:
            ax.plot([s for s, _ in series], [v for _, v in series], linewidth=1.0)
        else:
            ax.text(0.5, 0.5, "not logged", ha="center", va="center", transform=ax.transAxes, color="grey")
        ax.set_title(tag.split("/")[-1].replace("_", " "), fontsize="medium")
        ax.set_xlabel("step", fontsize="small")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
