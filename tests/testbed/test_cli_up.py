"""``testbed up`` through click's CliRunner: help, and every way it refuses to start (one line, exit 2)."""

from __future__ import annotations

import socket
from pathlib import Path

from click.testing import CliRunner

from testbed.cli import main
from testbed.run import scenario


def test_up_help_lists_every_option() -> None:
    result = CliRunner().invoke(main, ["up", "--help"])
    assert result.exit_code == 0
    for option in ("--scenario", "--trackers", "--duration", "--run-dir", "--viewer", "--server", "--learn",
                   "--quiet", "--base-port"):
        assert option in result.output
    assert "Examples:" in result.output


def one_line_error(result: object) -> str:
    stderr = result.stderr  # type: ignore[attr-defined]
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1, stderr
    return lines[0]


def test_bad_scenario_file_is_one_line_and_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(scenario.default_path().read_text().replace('role = "tracker"', 'role = "chaser"', 1))
    result = CliRunner().invoke(main, ["up", "--scenario", str(bad), "--run-dir", str(tmp_path / "run")])
    assert result.exit_code == 2
    line = one_line_error(result)
    assert line == f"testbed up: error: {bad}: aircraft[1].role: 'chaser' is not one of target, tracker"
    assert not (tmp_path / "run").exists()  # nothing was started or written


def test_taken_port_is_one_line_and_exit_2(tmp_path: Path) -> None:
    holder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    holder.bind(("127.0.0.1", 0))
    port = holder.getsockname()[1]
    try:
        # Aircraft 0's mgmt port (offset 1) is the one we hold.
        args = ["up", "--base-port", str(port - 1), "--run-dir", str(tmp_path / "r")]
        result = CliRunner().invoke(main, args)
    finally:
        holder.close()
    assert result.exit_code == 2
    assert f"UDP port {port} (TGT mgmt) on 127.0.0.1 is not free" in one_line_error(result)


def test_pieces_not_available_yet_say_so(tmp_path: Path) -> None:
    runner = CliRunner()
    # (--server flightgear works now: tests/testbed/test_up_flightgear.py)
    for args, what in ((["--learn-from", "x.pt"], "--learn-from: only with --learn"),
                       (["--learn", "--learn-from", "/none.pt"], "--learn-from /none.pt: no such file"),
                       (["--learn", "--trackers", "0"], "--learn: the scenario has no trackers"),
                       (["--viewer", "127.0.0.1:40000"], "must be below 32768"),
                       (["--viewer", "nowhere"], "--viewer: 'nowhere' is not HOST:PORT"),
                       (["--base-port", "80"], "--base-port 80: a privileged port")):
        result = runner.invoke(main, ["up", "--run-dir", str(tmp_path / "r"), *args])
        assert result.exit_code == 2, args
        assert what in one_line_error(result)


def test_missing_scenario_file(tmp_path: Path) -> None:
    result = CliRunner().invoke(main, ["up", "--scenario", str(tmp_path / "none.toml")])
    assert result.exit_code == 2
    assert "none.toml: cannot read" in one_line_error(result)


def test_unreadable_policy_file_stops_the_run_with_the_agents_error(tmp_path: Path) -> None:
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a policy")
    toml = scenario.default_path().read_text().replace('policy = "auto"', f'policy = "{junk}"', 1)
    path = tmp_path / "s.toml"
    path.write_text(toml.replace("base = 5500", "base = 0"))
    result = CliRunner().invoke(main, ["up", "--scenario", str(path), "--run-dir", str(tmp_path / "run"),
                                       "--duration", "30"])
    assert result.exit_code == 2
    line = one_line_error(result)
    assert line.startswith("testbed up: error: agent-TGT exited with code 2: agent_proc: error: ")
    assert "junk.pt is not a readable policy file" in line
    # The servers it had started were stopped, and the run folder says what happened.
    events = (tmp_path / "run" / "events.log").read_text()
    assert "fdm-TGT started" in events and "fdm-TGT stopped" in events
    assert (tmp_path / "run" / "summary.json").exists()
