"""Every ``testbed`` command other than ``up`` through click's CliRunner, on the real parts:
fdm_server, protocol.generic, FlightGear's own protocol files, the bench scripts, lockstep servers
for ``eval`` and a (tiny) real A2C training run for ``train target``."""

from __future__ import annotations

import filecmp
import json
import math
from pathlib import Path

import pytest
from click.testing import CliRunner, Result

from protocol import generic, xml_path
from testbed.cli import main
from testbed.fg.install import PROTOCOL_NAMES

FG_PLAYBACK = Path("/usr/share/games/flightgear/Protocol/playback.xml")
BENCH_KEYS = {"name", "value", "unit", "baseline", "baseline_value", "ratio"}


def invoke(*args: str) -> Result:
    return CliRunner().invoke(main, list(args), prog_name="testbed")


def one_line(text: str) -> str:
    lines = [line for line in text.splitlines() if line.strip()]
    assert len(lines) == 1, text
    return lines[0]


# ---------------------------------------------------------------------------------------------- help


@pytest.mark.parametrize("command", [
    ["protocol"], ["protocol", "show"], ["protocol", "lint"], ["fg"], ["fg", "install"], ["fg", "command"],
    ["bench"], ["plot"], ["eval"], ["train"], ["train", "target"], ["train", "trackers"],
])
def test_every_command_has_help_with_examples(command: list[str]) -> None:
    result = invoke(*command, "--help")
    assert result.exit_code == 0, result.output
    assert "Usage: testbed " + " ".join(command) in result.stdout
    assert "Example" in result.stdout


def test_top_level_help_lists_every_command() -> None:
    result = invoke("--help")
    assert result.exit_code == 0
    for name in ("up", "fdm", "protocol", "fg", "bench", "plot", "eval", "train"):
        assert f"  {name} " in result.stdout


# ----------------------------------------------------------------------------------------------- fdm


def test_fdm_help_is_the_servers() -> None:
    result = invoke("fdm", "--help")
    assert result.exit_code == 0
    assert "usage: python -m fdm_server" in result.stdout
    for option in ("--aircraft", "--listen", "--mgmt", "--mode", "--frames-per-step", "--mp-to",
                   "--callsign"):
        assert option in result.stdout
    assert "examples (testbed fdm is python -m fdm_server):" in result.stdout


def test_fdm_bad_aircraft_is_one_line_and_exit_2() -> None:
    result = invoke("fdm", "--aircraft", "no_such_plane", "--listen", "127.0.0.1:0", "--mgmt", "127.0.0.1:0")
    assert result.exit_code == 2
    line = one_line(result.stderr)
    assert line.startswith("fdm_server: error: unknown aircraft 'no_such_plane'")
    assert result.stdout == ""  # no READY line


# ------------------------------------------------------------------------------------------ protocol


@pytest.mark.parametrize(("name", "section"), [("testbed-state", "output"), ("testbed-ctrls", "input")])
def test_protocol_show_lists_every_chunk_and_the_record_size(name: str, section: str) -> None:
    path = xml_path(name)
    direction = getattr(generic.load(path), section)
    result = invoke("protocol", "show", str(path))
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    assert lines[0] == f"{direction.section.source} {section} (binary)"
    for entry in direction.layout():
        if entry.node:  # every chunk: its offset, size, type and node on one line
            row = next(line for line in lines if line.endswith(f"  {entry.node}"))
            assert row.split()[:3] == [str(entry.byte_offset), str(entry.size), entry.type]
    sizes = [line for line in lines if line.startswith("record size:")]
    assert len(sizes) == 1 and sizes[0].split()[2] == str(direction.record_size)
    assert direction.record_size == sum(e.size for e in direction.layout() if e.node)


def test_protocol_show_ascii_and_a_bad_file(tmp_path: Path) -> None:
    ascii_path = xml_path("testbed-state-ascii")
    result = invoke("protocol", "show", str(ascii_path))
    assert result.exit_code == 0 and "(ASCII)" in result.stdout and "record size" not in result.stdout
    assert "/testbed/lockstep/episode" in result.stdout
    bad = tmp_path / "bad.xml"
    bad.write_text("<PropertyList><generic><output><chunk>")
    result = invoke("protocol", "show", str(bad))
    assert result.exit_code == 1
    assert "bad.xml" in one_line(result.stderr)
    missing = invoke("protocol", "show", str(tmp_path / "missing.xml"))
    assert missing.exit_code == 1 and "missing.xml" in one_line(missing.stderr)


def test_protocol_lint_finds_flightgear_pitfalls_in_playback_xml() -> None:
    result = invoke("protocol", "lint", str(FG_PLAYBACK))
    assert result.exit_code == 1
    findings = result.stdout.splitlines()
    expected = generic.lint(generic.load(FG_PLAYBACK))
    assert len(findings) == len(expected) > 0
    assert all("[format-type]" in line for line in findings if "engine-pump" in line)
    assert f"{len(expected)} finding(s)" in result.stderr


@pytest.mark.parametrize("name", PROTOCOL_NAMES)
def test_protocol_lint_passes_the_testbed_files(name: str) -> None:
    result = invoke("protocol", "lint", str(xml_path(name)))
    assert result.exit_code == 0, result.output
    assert "no FlightGear pitfalls found" in result.stdout


def test_protocol_lint_bi_direction_is_a_finding() -> None:
    result = invoke("protocol", "lint", "--direction", "bi", str(xml_path("testbed-state")))
    assert result.exit_code == 1
    assert "[direction-bi]" in result.stdout


# ------------------------------------------------------------------------------------------------ fg


def test_fg_install_copies_identical_files_then_says_unchanged(tmp_path: Path) -> None:
    first = invoke("fg", "install", "--fg-root", str(tmp_path))
    assert first.exit_code == 0, first.output
    for name in PROTOCOL_NAMES:
        installed = tmp_path / "Protocol" / f"{name}.xml"
        assert filecmp.cmp(installed, xml_path(name), shallow=False)
    assert [line.split()[0] for line in first.stdout.splitlines()] == ["copied"] * len(PROTOCOL_NAMES)
    second = invoke("fg", "install", "--fg-root", str(tmp_path))
    assert second.exit_code == 0
    assert [line.split()[0] for line in second.stdout.splitlines()] == ["unchanged"] * len(PROTOCOL_NAMES)
    (tmp_path / "Protocol" / "testbed-state.xml").write_text("<PropertyList/>")
    third = invoke("fg", "install", "--fg-root", str(tmp_path))
    assert "replaced  testbed-state.xml" in third.stdout
    assert filecmp.cmp(tmp_path / "Protocol" / "testbed-state.xml", xml_path("testbed-state"), shallow=False)


def test_fg_install_into_a_missing_root_is_one_line(tmp_path: Path) -> None:
    result = invoke("fg", "install", "--fg-root", str(tmp_path / "nope"))
    assert result.exit_code == 1
    assert "does not exist" in one_line(result.stderr)


def test_fg_command_prints_the_viewer_line() -> None:
    result = invoke("fg", "command", "--mp-in-port", "32767", "--mp-out-port", "5001")
    assert result.exit_code == 0
    line = one_line(result.stdout)
    assert line.startswith("/usr/games/fgfs ")
    assert "--multiplay=in,10,127.0.0.1,32767" in line and "--multiplay=out,10,127.0.0.1,5001" in line
    headless = invoke("fg", "command", "--headless")
    assert headless.stdout.startswith("dbus-run-session -- xvfb-run")


@pytest.mark.parametrize("option", ["--mp-in-port", "--mp-out-port"])
def test_fg_command_rejects_ports_from_32768(option: str) -> None:
    result = invoke("fg", "command", option, "32768")
    assert result.exit_code == 2
    assert "32768" in result.stderr and "1..32767" in result.stderr
    assert result.stdout == ""


# --------------------------------------------------------------------------------------------- bench


def test_bench_codec_quick_json_is_one_list_of_contract_rows() -> None:
    result = invoke("bench", "codec", "--quick", "--json")
    assert result.exit_code == 0, result.output
    rows = json.loads(result.stdout)  # the whole of stdout is the one document
    assert isinstance(rows, list) and len(rows) >= 2
    for row in rows:
        assert BENCH_KEYS <= set(row), row
        assert row["bench"] == "codec" and row["unit"] == "us"
        assert row["value"] > 0 and row["baseline_value"] > 0
        assert row["ratio"] == pytest.approx(row["value"] / row["baseline_value"], rel=0.02)
    assert {r["name"] for r in rows} >= {"generic.testbed-state.encode", "generic.testbed-state.decode"}


def test_bench_swarm_throughput_rows_are_against_the_in_process_ceiling() -> None:
    result = invoke("bench", "swarm_throughput", "--quick", "--json")
    assert result.exit_code == 0, result.output
    rows = json.loads(result.stdout)
    assert [r["name"] for r in rows] == ["ceiling: JSBSim in-process", "swarm env, 2 processes",
                                         "A3C-ICM on the swarm", "swarm env, 3 aircraft/server",
                                         "A3C-ICM, 3 aircraft/server", "swarm env, 2 swarms/process",
                                         "A3C-ICM, 2 swarms/worker"]
    for row in rows:
        assert BENCH_KEYS <= set(row) and row["bench"] == "swarm_throughput", row
        assert row["unit"] == "swarm_steps/s" and row["value"] > 0
        assert row["baseline"] == "ceiling: JSBSim in-process" and row["baseline_value"] == rows[0]["value"]
    assert rows[0]["ratio"] == 1.0


def test_bench_swarm_throughput_cpu_split_counts_the_process_and_its_servers() -> None:
    from bench.swarm_throughput import cpu_split

    split = cpu_split(200, 2)
    assert split["swarms"] == 2
    # JSBSim runs in the servers, not in the stepping process: both spend CPU on every step
    assert split["process_us"] > 0 and split["servers_us"] > 0 and split["wall_us"] > 0


def test_bench_swarm_throughput_training_split_accounts_for_every_process() -> None:
    from bench.swarm_throughput import training_cpu_split

    split = training_cpu_split(1600)
    # the ceiling's JSBSim, the random-action env and its servers, A3C's workers, servers and parent
    for key in ("jsbsim_us", "env_process_us", "env_servers_us", "a3c_workers_us", "a3c_servers_us",
                "a3c_parent_us"):
        assert split[key] > 0, (key, split)
    # an A3C worker steps the same env and acts and learns besides
    assert split["learning_us"] == split["a3c_workers_us"] - split["env_process_us"] > 0, split
    assert 0 < split["bound"] < 1


def test_bench_unknown_name_is_a_usage_error() -> None:
    result = invoke("bench", "nosuch")
    assert result.exit_code == 2
    assert "nosuch" in result.stderr


# ---------------------------------------------------------------------------------------------- eval


def test_eval_json_one_episode() -> None:
    result = invoke("eval", "--episodes", "1", "--duration", "10", "--json")
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert doc["config"]["episodes"] == 1 and doc["config"]["trackers"] == 2
    assert doc["config"]["duration_s"] == 10.0
    assert [t["tracker"] for t in doc["trackers"]] == ["tracker_0", "tracker_1"]
    keys = ("mean_slot_distance_m", "p95_slot_distance_m", "time_within_150m_frac", "mean_episode_reward")
    for row in [*doc["trackers"], doc["overall"]]:
        for key in keys:
            assert isinstance(row[key], float) and math.isfinite(row[key]), (key, row)
        assert row["p95_slot_distance_m"] >= row["mean_slot_distance_m"] * 0.5 > 0
        assert 0.0 <= row["time_within_150m_frac"] <= 1.0
    assert doc["overall"]["samples"] == sum(t["samples"] for t in doc["trackers"]) > 0
    # who flew is said on stderr, and recorded
    assert f"trackers flown by {doc['pilots']['trackers']['reason']}" in result.stderr
    assert f"target flown by {doc['pilots']['target']['reason']}" in result.stderr


def test_eval_table_and_bad_options(tmp_path: Path) -> None:
    table = invoke("eval", "--episodes", "1", "--duration", "2", "--trackers", "1",
                   "--tracker-policy", "scripted", "--target-policy", "scripted", "--reward-mode", "delayed")
    assert table.exit_code == 0, table.output
    lines = table.stdout.splitlines()
    assert lines[0].startswith("1 episode(s) of 2 s, 1 tracker(s), reward delayed, seeds 900000..900000")
    assert "scripted FormationGuidance (asked for)" in lines[1]
    assert "scripted Autopilot (asked for)" in lines[2]
    assert [line.split()[0] for line in lines[4:-1]] == ["tracker_0", "all"]
    assert float(lines[-2].split()[1]) > 0.0
    # a 2 s episode has no steady state (from 30 s) and no join: shown as "-", and the legend says why
    assert lines[-2].split()[4:6] == ["-", "-"]
    assert lines[-1].startswith("steady m: mean slot distance from 30 s on")
    missing = invoke("eval", "--tracker-policy", str(tmp_path / "none.pt"))
    assert missing.exit_code == 2
    assert "none.pt: no such file" in missing.stderr
    bad = invoke("eval", "--reward-mode", "shaped")
    assert bad.exit_code == 2 and "shaped" in bad.stderr


# --------------------------------------------------------------------------------------------- train


def test_train_help_shows_the_recipes_real_defaults() -> None:
    from agents.rl.a2c import Args as A2CArgs
    from agents.rl.a3c import Args as A3CArgs

    target = " ".join(invoke("train", "target", "--help").output.split())
    assert f"--num-steps INTEGER RANGE Rollout length per env. [default: {A2CArgs.num_steps};" in target
    assert f"[default: {A2CArgs.num_envs};" in target and f"[default: {A2CArgs.learning_rate};" in target
    trackers = " ".join(invoke("train", "trackers", "--help").output.split())
    assert f"Asynchronous workers. [default: {A3CArgs.workers};" in trackers
    assert f"Args.learning_rate, {A3CArgs.learning_rate:g}" in trackers
    assert "--log-std-max FLOAT Keep the policy's log-std <= this" in trackers
    assert "--no-obs-norm Hold the observation normaliser at mean 0, variance 1" in trackers
    assert "--lr-anneal / --no-lr-anneal Decay the actor-critic's learning rate linearly to 0" in trackers


def test_train_target_tiny_budget_writes_a_checkpoint_and_a_policy(tmp_path: Path) -> None:
    run = tmp_path / "run"
    result = invoke("train", "target", "--budget-s", "6", "--num-envs", "1", "--eval-episodes", "1",
                    "--run-dir", str(run))
    assert result.exit_code == 0, result.output
    from agents.policies import load_target_policy
    from agents.rl.checkpoints import load_checkpoint

    ckpt = load_checkpoint(run / "checkpoint.pt")
    assert ckpt.step > 0
    assert ckpt.config["args"]["num_envs"] == 1 and ckpt.config["args"]["budget_s"] == pytest.approx(6.0)
    assert list((run / "tb").glob("events.out.tfevents.*"))
    policy = load_target_policy(run / "policy.pt")
    card = json.loads((run / "policy.json").read_text())
    assert card["eval_seeds"] == [1_000_000]
    assert set(card["metrics"]) == {"a2c", "pid"}
    assert policy(__import__("numpy").zeros(18, "float32")).shape == (4,)


def test_train_options_are_mapped_onto_the_recipes(tmp_path: Path) -> None:
    from agents.rl.recipes import target, trackers
    from testbed.cli.train import target_options

    # testbed train target: the recipe's TargetOptions, with the first N of its own evaluation seeds
    opts = target_options(budget_s=30.0, run_dir=tmp_path, resume=False, seed=3, num_envs=2, num_steps=8,
                          learning_rate=1e-3, episode_s=60.0, eval_episodes=2, ship=True)
    assert (opts.budget_s, opts.run_dir, opts.seed, opts.num_envs, opts.num_steps, opts.lr, opts.episode_s,
            opts.eval_seeds, opts.ship, opts.resume) == (
        30.0, str(tmp_path), 3, 2, 8, 1e-3, (60.0,), (1_000_000, 1_000_001), True, False)
    # the card's command reproduces the options through the recipe's own command line
    assert target.parse(target.command(opts).split()[3:]) == opts
    assert target.parse(["--budget-min", "1.5", "--resume"]) == target.TargetOptions(budget_s=90.0,
                                                                                       resume=True)
    # testbed train trackers: the policy goes into the run folder; the shipped file only with --ship
    shipped = trackers.shipped_policy()
    assert trackers.TrackerOptions(run_dir=str(tmp_path)).policy_path() == tmp_path / "tracker_a3c.pt"
    assert trackers.TrackerOptions(ship=True).policy_path() == shipped
    assert trackers.TrackerOptions(out=str(tmp_path / "x.pt")).policy_path() == tmp_path / "x.pt"
    with pytest.raises(ValueError, match="ship or out"):
        trackers.TrackerOptions(ship=True, out=str(tmp_path / "x.pt"))
    with pytest.raises(ValueError, match="only ship writes it"):
        trackers.TrackerOptions(out=str(shipped))
    full = trackers.TrackerOptions(budget_s=60.0, run_dir=str(tmp_path), resume=True, seed=2, mode="a3c",
                                   workers=1, reward_mode="delayed", episode_s=30.0, warm_start_steps=100,
                                   learning_rate=1e-4, eval_episodes=2)
    assert trackers.parse(trackers.command(full).split()[3:]) == full
    assert trackers.parse(["--minutes", "2", "--reward-mode", "sparse"]) == trackers.TrackerOptions(
        budget_s=120.0, reward_mode="sparse")
    before = shipped.read_bytes() if shipped.exists() else None
    for argv in (["train", "trackers", "--ship", "--out", str(tmp_path / "x.pt")],
                 ["train", "trackers", "--out", str(shipped)]):
        refused = invoke(*argv)
        assert refused.exit_code == 2 and ("ship or out" in refused.stderr or "shipped" in refused.stderr)
    assert (shipped.read_bytes() if shipped.exists() else None) == before  # the shipped policy is untouched
    bad = invoke("train", "target", "--budget-s", "0")
    assert bad.exit_code == 2 and "--budget-s" in bad.stderr
