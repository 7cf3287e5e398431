"""``testbed plot`` on a run folder made by really flying: a short lockstep SwarmEnv episode (three
fdm_servers over UDP) written in ``testbed.run.runfolder``'s CSV format, plus real TensorBoard events."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from testbed.cli import main
from testbed.run.plot import (
    PlotError,
    plot_run,
    read_tracks,
    slot_distance_figure,
    training_figure,
    trajectory_figure,
    vertical_exaggeration,
)
from testbed.run.runfolder import FLIGHT_COLUMNS, FlightLog, write_json

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
CALLSIGNS = ("TGT", "TRK1", "TRK2")


def _row(t_s: float, state: object, slot_m: float | None) -> list[float | None]:
    s = state
    values = {"time_s": t_s, "sim_time_s": s.time_s, "lat_deg": s.lat_deg, "lon_deg": s.lon_deg,  # type: ignore[attr-defined]
              "alt_m": s.alt_m, "roll_deg": math.degrees(s.roll_rad),  # type: ignore[attr-defined]
              "pitch_deg": math.degrees(s.pitch_rad), "heading_deg": math.degrees(s.heading_rad),  # type: ignore[attr-defined]
              "airspeed_mps": s.airspeed_mps, "groundspeed_mps": s.groundspeed_mps,  # type: ignore[attr-defined]
              "slot_distance_m": slot_m}
    return [values[c] for c in FLIGHT_COLUMNS]


def fly_run_folder(root: Path, seconds: float = 20.0, seed: int = 7) -> Path:
    """Fly target + 2 trackers for ``seconds`` and write flight/<CS>.csv and scenario.json."""
    from agents.envs import SwarmEnv, SwarmEnvConfig

    (root / "flight").mkdir(parents=True)
    write_json(root / "scenario.json", {"aircraft": [
        {"callsign": cs, "role": "target" if i == 0 else "tracker"} for i, cs in enumerate(CALLSIGNS)]})
    logs = [FlightLog(root / "flight" / f"{cs}.csv") for cs in CALLSIGNS]
    env = SwarmEnv(SwarmEnvConfig(n_trackers=2, episode_s=seconds))
    try:
        _, infos = env.reset(seed=seed)
        t0 = env.target_state.time_s
        while True:
            t = env.target_state.time_s - t0
            logs[0].write(_row(t, env.target_state, None))
            for i, agent in enumerate(env.possible_agents):
                logs[i + 1].write(_row(t, env.tracker_states[i], infos[agent]["slot_distance_m"]))
            if not env.agents:
                break
            _, _, _, _, infos = env.step({})
    finally:
        env.close()
        for log in logs:
            log.close()
    return root


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return fly_run_folder(tmp_path_factory.mktemp("run"))


def assert_real_png(path: Path, min_bytes: int = 15_000) -> None:
    import matplotlib.image

    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC, path
    assert len(data) > min_bytes, (path, len(data))
    pixels = matplotlib.image.imread(path)
    assert pixels.shape[0] > 300 and pixels.shape[1] > 500
    # not a blank canvas: many distinct colours (lines in several colours, text, axes)
    colours = np.unique((pixels[..., :3] * 255).astype(np.uint8).reshape(-1, 3), axis=0)
    assert len(colours) > 50, (path, len(colours))


def test_the_flown_folder_reads_back(run_folder: Path) -> None:
    tracks = {t.callsign: t for t in read_tracks(run_folder)}
    assert set(tracks) == set(CALLSIGNS)
    assert tracks["TGT"].role == "target" and tracks["TRK1"].role == "tracker"
    assert len(tracks["TGT"].time_s) == 201  # the start and 200 decisions of 0.1 s
    moved = [abs(t.lat_deg[-1] - t.lat_deg[0]) + abs(t.lon_deg[-1] - t.lon_deg[0]) for t in tracks.values()]
    assert min(moved) > 1e-3  # every aircraft flew > ~100 m in 20 s
    assert all(d is not None and d > 0 for d in tracks["TRK2"].slot_distance_m)


def test_plot_command_writes_the_run_pngs(run_folder: Path, tmp_path: Path) -> None:
    out = tmp_path / "plots"
    result = CliRunner().invoke(main, ["plot", str(run_folder), "--out", str(out)])
    assert result.exit_code == 0, result.output
    printed = [Path(line) for line in result.stdout.splitlines() if line.strip()]
    assert printed == [out / "trajectories.png", out / "slot_distance.png"]
    for path in printed:
        assert_real_png(path)


def _training_run(root: Path, seed: int, extra: dict[str, float] | None = None) -> Path:
    from agents.rl.tensorboard import PAPER_METRICS, TensorBoardLogger

    with TensorBoardLogger(root / "tb") as tb:
        for step in range(0, 2000 + 100 * seed, 100):
            tb.scalars({tag: math.sin(step / 300 + k) + k + 0.1 * seed for k, tag in enumerate(PAPER_METRICS)}
                       | (extra or {}), step)
    return root


def test_training_curves_from_real_tensorboard_events(tmp_path: Path) -> None:
    import matplotlib.pyplot as plt

    run = _training_run(tmp_path / "train", 0, {"target/heading_error_deg": 3.0})
    paths = plot_run(run)
    assert paths == [run / "training.png"]
    assert_real_png(paths[0])
    fig = training_figure([run])
    titles = [ax.get_title() for ax in fig.axes]
    assert titles == ["(a) Actor loss", "(b) Episode length mean", "(c) FPS", "(d) Cumulative reward",
                      "(e) Learning rate", "(f) Entropy loss", "(g) Critic loss", "(h) Entropy"]
    units = [ax.get_ylabel() for ax in fig.axes]
    assert units[2] == "environment steps / s" and "nats" in units[7] and all(units)
    assert all(ax.get_xlabel() == "environment steps" for ax in fig.axes)
    assert "A2C" in fig._suptitle.get_text()  # the target's tags name the algorithm
    plt.close(fig)


def test_several_seeds_are_a_band_and_algorithms_overlay(tmp_path: Path) -> None:
    import matplotlib.pyplot as plt

    seeds = [_training_run(tmp_path / f"srcw{s}", s, {"srcw/icm_beta": 0.3}) for s in range(3)]
    other = _training_run(tmp_path / "a2c", 0, {"target/heading_error_deg": 3.0})
    fig = training_figure([*seeds, other])
    ax = fig.axes[0]
    labels = [line.get_label() for line in ax.get_lines()]
    assert labels == ["A3C-ICM-SRCW (3 seeds, mean)", "A2C"]
    assert len(ax.collections) == 1  # one band: the three seeds'
    band = ax.collections[0].get_paths()[0].vertices[:, 1]
    assert band.max() > band.min()  # the seeds differ, so the band has width
    assert "A3C-ICM-SRCW, A2C" in fig._suptitle.get_text()
    plt.close(fig)
    out = tmp_path / "fig"
    result = CliRunner().invoke(main, ["plot", *map(str, seeds), "--out", str(out), "--algorithm", "ours"])
    assert result.exit_code == 0, result.output
    assert [Path(x) for x in result.stdout.split()] == [out / "training.png"]
    assert_real_png(out / "training.png")


def test_trajectory_states_its_vertical_exaggeration_and_slot_ticks_are_plain(run_folder: Path) -> None:
    import matplotlib.pyplot as plt

    assert vertical_exaggeration(1000.0, 400.0) == 1.0
    assert vertical_exaggeration(1000.0, 30.0) == 10.0  # 0.25 * 1000 / 30 = 8.3 -> 10
    assert vertical_exaggeration(1000.0, 100.0) == 5.0  # 2.5 -> 5
    tracks = read_tracks(run_folder)
    fig, k = trajectory_figure(tracks)
    title = fig.axes[0].get_title()
    assert (f"vertical exaggeration x{k:g}" in title) if k != 1.0 else ("true vertical scale" in title)
    plt.close(fig)
    fig = slot_distance_figure(tracks)
    fig.canvas.draw()
    ax = fig.axes[0]
    ticks = [t for t in ax.get_yticks() if ax.get_ylim()[0] <= t <= ax.get_ylim()[1]]
    assert ticks and all(t in (1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10_000) for t in ticks)
    labels = [lab.get_text() for lab in ax.get_yticklabels() if lab.get_text()]
    assert labels and all(lab.replace(",", "").isdigit() for lab in labels)  # "200", "1,000": no 10^x
    plt.close(fig)


def test_a_folder_with_nothing_to_plot_is_one_clear_error(tmp_path: Path) -> None:
    result = CliRunner().invoke(main, ["plot", str(tmp_path)])
    assert result.exit_code == 1
    assert "neither flight logs nor TensorBoard event files" in result.stderr
    with pytest.raises(PlotError, match="no flight logs"):
        read_tracks(tmp_path)


def test_a_damaged_flight_log_names_the_file(run_folder: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad"
    (bad / "flight").mkdir(parents=True)
    (bad / "flight" / "TRK1.csv").write_text("time_s,lat_deg,lon_deg,alt_m\n0,37.6,not-a-number,900\n")
    with pytest.raises(PlotError, match="TRK1.csv: unreadable flight log"):
        read_tracks(bad)
    result = CliRunner().invoke(main, ["plot", str(bad)])
    assert result.exit_code == 1 and "TRK1.csv: unreadable flight log" in result.stderr
    assert not list(bad.glob("*.png"))
    assert json.loads((run_folder / "scenario.json").read_text())["aircraft"][0]["role"] == "target"
