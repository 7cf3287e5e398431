"""PNG plots of a run folder and of training logs (``testbed plot``).

* ``trajectories.png`` -- 3D trajectories of the target and every tracker in distinct colours, in a
  local east/north/up frame around the target's first position (the paper's Fig. 11). East and north
  share one scale; the vertical axis is stretched by a stated factor (the title says which) when the
  climb and descent would otherwise be a flat line.
* ``slot_distance.png`` -- each tracker's distance to its formation slot over time, on a log axis
  with ticks at 1-2-5 steps in metres.
* ``training.png`` -- the paper's eight training curves (Figs. 7(a)-(d), 8(e)-(h)) from TensorBoard
  event files, one labelled panel each with its unit, the algorithm named. Given several run folders
  (seeds), the runs of one algorithm are drawn as their mean with a band of +-1 standard deviation
  over a common step grid; several algorithms overlay in one figure.

matplotlib runs with the Agg backend: no display needed.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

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


def plot_run(run_dir: Path, out_dir: Path | None = None, algorithm: str | None = None) -> list[Path]:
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
    if event_dirs(run_dir):
        written.append(plot_training([run_dir], out / "training.png", algorithm))
    if not written:
        raise PlotError(f"{run_dir}: neither flight logs nor TensorBoard event files to plot")
    return written


def plot_runs(run_dirs: Sequence[Path], out_dir: Path | None = None,
              algorithm: str | None = None) -> list[Path]:
    """One folder: ``plot_run``. Several: their training curves overlaid in ``out_dir/training.png``
    (default: the first folder), seeds of one algorithm as a band."""
    if len(run_dirs) == 1:
        return plot_run(run_dirs[0], out_dir, algorithm)
    out = out_dir or run_dirs[0]
    out.mkdir(parents=True, exist_ok=True)
    return [plot_training(list(run_dirs), out / "training.png", algorithm)]


def event_dirs(run_dir: Path) -> list[Path]:
    """Every folder at or below ``run_dir`` that holds TensorBoard event files (one run each)."""
    return sorted({p.parent for p in run_dir.rglob("events.out.tfevents.*")})


def vertical_exaggeration(horizontal_m: float, vertical_m: float, min_ratio: float = 0.25) -> float:
    """The factor the up axis is stretched by so the vertical extent is drawn at least ``min_ratio`` of
    the horizontal one: 1 (true scale) when it already is, else the next 1-2-5 step above."""
    if vertical_m <= 0.0 or vertical_m >= min_ratio * horizontal_m:
        return 1.0
    need = min_ratio * horizontal_m / vertical_m
    decade = 10.0 ** math.floor(math.log10(need))
    return next(m * decade for m in (1.0, 2.0, 5.0, 10.0) if m * decade >= need)


def trajectory_figure(tracks: list[Track]) -> tuple[Any, float]:
    """The Fig. 11 plot and the vertical exaggeration it is drawn with."""
    import matplotlib.pyplot as plt

    ref = next((t for t in tracks if t.role == "target"), tracks[0])
    origin = (ref.lat_deg[0], ref.lon_deg[0], ref.alt_m[0])
    fig = plt.figure(figsize=(8, 6.5))
    ax = fig.add_subplot(projection="3d")
    colours = plt.get_cmap("tab10")
    all_e: list[float] = []
    all_n: list[float] = []
    all_u: list[float] = []
    for i, track in enumerate(sorted(tracks, key=lambda t: (t.role != "target", t.callsign))):
        east, north, up = local_enu(track, *origin)
        all_e += east
        all_n += north
        all_u += up
        style = {"linewidth": 2.2} if track.role == "target" else {"linewidth": 1.2}
        ax.plot(east, north, up, color=colours(i % 10), label=f"{track.callsign} ({track.role})", **style)
        ax.scatter([east[0]], [north[0]], [up[0]], color=colours(i % 10), marker="o", s=12)
    span_e = max(max(all_e) - min(all_e), 1.0)
    span_n = max(max(all_n) - min(all_n), 1.0)
    span_u = max(max(all_u) - min(all_u), 1.0)
    k = vertical_exaggeration(max(span_e, span_n), span_u)
    ax.set_box_aspect((span_e, span_n, span_u * k))  # east and north at one scale, up at k times it
    from matplotlib.ticker import MaxNLocator

    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(5))  # a short axis would crowd its labels together
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_zlabel("altitude above target start (m)")
    scale = "true vertical scale" if k == 1.0 else f"vertical exaggeration x{k:g}"
    ax.set_title(f"Trajectories of target and trackers ({scale})")
    ax.legend(loc="upper left", fontsize="small")
    fig.tight_layout()
    return fig, k


def _plot_trajectories(tracks: list[Track], path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig, _ = trajectory_figure(tracks)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


SLOT_TICKS_M = (1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10_000, 20_000, 50_000)


def slot_distance_figure(tracks: list[Track]) -> Any:
    """Distance to the formation slot over time, log axis with 1-2-5 ticks in metres."""
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FixedLocator, NullLocator, StrMethodFormatter

    fig, ax = plt.subplots(figsize=(8, 4))
    values: list[float] = []
    for track in tracks:
        points = [(t, max(d, 1.0)) for t, d in zip(track.time_s, track.slot_distance_m, strict=True)
                  if d is not None]
        if points:
            ax.plot([p[0] for p in points], [p[1] for p in points], label=track.callsign)
            values += [p[1] for p in points]
    ax.axhline(150.0, color="grey", linestyle="--", linewidth=0.8, label="150 m")
    ax.set_yscale("log")
    lo, hi = min(values + [150.0]), max(values + [150.0])
    ticks = [t for t in SLOT_TICKS_M if lo / 2.5 <= t <= hi * 2.5]
    ax.yaxis.set_major_locator(FixedLocator(ticks))
    ax.yaxis.set_major_formatter(StrMethodFormatter("{x:,.0f}"))
    ax.yaxis.set_minor_locator(NullLocator())
    ax.set_xlabel("time (s)")
    ax.set_ylabel("distance to formation slot (m)")
    ax.set_title("Trackers' distance to their formation slots")
    ax.legend(fontsize="small")
    ax.grid(alpha=0.3, which="major")
    fig.tight_layout()
    return fig


def _plot_slot_distance(tracks: list[Track], path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig = slot_distance_figure(tracks)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# -- training curves (Figs. 7-8) ----------------------------------------------------------------------
def algorithm_of(log_dir: Path, scalars: dict[str, list[tuple[int, float]]]) -> str:
    """The algorithm a run trained: the ``mode`` of its ``checkpoint.json`` when a folder at or above the
    event files has one, else what its tags show (SRCW, ICM, the A2C target's flight error)."""
    for folder in (log_dir, *log_dir.parents[:2]):
        try:
            config = json.loads((folder / "checkpoint.json").read_text()).get("config", {})
        except (OSError, ValueError, AttributeError):
            continue
        mode = config.get("mode") if isinstance(config, dict) else None
        if isinstance(mode, str):
            return mode.upper()
    tags = set(scalars)
    if any(t.startswith("srcw/") for t in tags):
        return "A3C-ICM-SRCW"
    if any(t.startswith("icm/") for t in tags):
        return "A3C-ICM"
    if any(t.startswith("target/") for t in tags):
        return "A2C"
    return "A3C"


def _on_grid(series: list[list[tuple[int, float]]], points: int = 200) -> tuple[Any, Any]:
    """Each series linearly interpolated onto one step grid over the steps all of them cover."""
    import numpy as np

    lo = max(s[0][0] for s in series)
    hi = min(s[-1][0] for s in series)
    if hi <= lo:  # no overlap: one series' steps are the grid
        lo, hi = series[0][0][0], series[0][-1][0]
    grid = np.linspace(lo, hi, points) if hi > lo else np.array([float(lo)])
    ys = np.stack([np.interp(grid, [p[0] for p in s], [p[1] for p in s]) for s in series])
    return grid, ys


def training_figure(run_dirs: Sequence[Path], algorithm: str | None = None) -> Any:
    """Figs. 7-8: eight labelled panels; runs grouped by algorithm, several seeds as mean +- 1 s.d."""
    import matplotlib.pyplot as plt

    from agents.rl.tensorboard import PANELS, PAPER_METRICS, read_scalars

    runs: dict[str, list[dict[str, list[tuple[int, float]]]]] = {}
    for run_dir in run_dirs:
        dirs = event_dirs(run_dir)
        if not dirs:
            raise PlotError(f"{run_dir}: no TensorBoard event files")
        for d in dirs:
            scalars = read_scalars(d, current_names=True)
            runs.setdefault(algorithm or algorithm_of(d, scalars), []).append(scalars)
    fig, axes = plt.subplots(2, 4, figsize=(16, 7.5))
    colours = plt.get_cmap("tab10")
    for ax, tag in zip(axes.flat, PAPER_METRICS, strict=True):
        letter, title, unit = PANELS[tag]
        drawn = False
        for i, (algo, group) in enumerate(runs.items()):
            series = [s[tag] for s in group if s.get(tag)]
            if not series:
                continue
            drawn = True
            c = colours(i % 10)
            if len(series) == 1:
                ax.plot([p[0] for p in series[0]], [p[1] for p in series[0]], color=c, linewidth=1.0,
                        label=algo)
            else:
                grid, ys = _on_grid(series)
                mean, sd = ys.mean(axis=0), ys.std(axis=0)
                ax.plot(grid, mean, color=c, linewidth=1.2, label=f"{algo} ({len(series)} seeds, mean)")
                ax.fill_between(grid, mean - sd, mean + sd, color=c, alpha=0.25, linewidth=0,
                                label=f"{algo} +-1 s.d.")
        if not drawn:
            ax.text(0.5, 0.5, "not logged", ha="center", va="center", transform=ax.transAxes, color="grey")
        ax.set_title(f"{letter} {title}", fontsize="medium")
        ax.set_ylabel(unit, fontsize="small")
        ax.set_xlabel("environment steps", fontsize="small")
        ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 4))
        ax.grid(alpha=0.3)
    handles, labels = next(((h, lab) for h, lab in (a.get_legend_handles_labels() for a in axes.flat) if h),
                           ([], []))
    if handles:
        fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 4), fontsize="small")
    fig.suptitle(f"Training of {', '.join(runs)}: Fig. 7 (a)-(d) and Fig. 8 (e)-(h) metrics")
    fig.tight_layout(rect=(0.0, 0.06, 1.0, 0.96))
    return fig


def plot_training(run_dirs: Sequence[Path] | Path, path: Path, algorithm: str | None = None) -> Path:
    """Write ``training_figure`` of ``run_dirs`` (one folder or several) to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dirs = [run_dirs] if isinstance(run_dirs, Path) else list(run_dirs)
    fig = training_figure(dirs, algorithm)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
