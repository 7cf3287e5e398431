"""Faults around ``testbed up`` that need no flight: bad scenarios, signals during start-up, the
parent-death signal of children, stall detection, the supervisor's ready hook, interruption and
inherited sockets. (The flying ones are in ``test_up_e2e.py``.)"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from testbed.cli import main
from testbed.run import scenario
from testbed.run.stalls import StallWatch, process_stopped
from testbed.run.supervisor import Child, Interrupted, ProcessSpec, Supervisor
from tests.procfs import alive as _alive

PY = sys.executable
DEFAULT = scenario.default_path().read_text()
TRACKER = DEFAULT[DEFAULT.rindex("[[aircraft]]"):]


def one_line_error(result: object) -> str:
    stderr = result.stderr  # type: ignore[attr-defined]
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1, stderr
    return str(lines[0])


def up_with(tmp_path: Path, toml: str) -> tuple[int, str]:
    path = tmp_path / "s.toml"
    path.write_text(toml)
    result = CliRunner().invoke(main, ["up", "--scenario", str(path), "--run-dir", str(tmp_path / "run")])
    return result.exit_code, one_line_error(result)


# -- scenario files --------------------------------------------------------------------------------


def test_a_host_that_is_not_this_machine_is_one_line(tmp_path: Path) -> None:
    code, line = up_with(tmp_path, DEFAULT.replace('host = "127.0.0.1"', 'host = "192.0.2.7"'))
    assert code == 2
    assert line.startswith(f"testbed up: error: {tmp_path / 's.toml'}: ports.host: '192.0.2.7' "
                           "(192.0.2.7) is not an address of this machine")
    assert not (tmp_path / "run").exists()


def test_an_unresolvable_host_is_one_line(tmp_path: Path) -> None:
    code, line = up_with(tmp_path, DEFAULT.replace('host = "127.0.0.1"', 'host = "no-such-host.invalid"'))
    assert code == 2
    assert line.startswith(f"testbed up: error: {tmp_path / 's.toml'}: ports.host: 'no-such-host.invalid' "
                           "does not resolve to an IPv4 address")


def test_deeply_nested_arrays_are_one_line(tmp_path: Path) -> None:
    code, line = up_with(tmp_path, DEFAULT + "\n[extra]\nx = " + "[" * 3000 + "]" * 3000 + "\n")
    assert code == 2
    nested = "invalid TOML: arrays or tables nested too deeply"
    assert line == f"testbed up: error: {tmp_path / 's.toml'}: {nested}"


def test_the_aircraft_limit_is_checked_before_any_aircraft_is_read(tmp_path: Path) -> None:
    # aircraft[1] is broken: the limit, checked first, is what is reported.
    broken = TRACKER.replace('role = "tracker"', 'role = "wingman"')
    many = DEFAULT + "".join(TRACKER.replace('"TRK2"', f'"K{i}"') if i else broken for i in range(1000))
    code, line = up_with(tmp_path, many)
    assert code == 2
    assert line == (f"testbed up: error: {tmp_path / 's.toml'}: aircraft: 1003 aircraft exceed the limit of "
                    f"{scenario.MAX_AIRCRAFT}")
    with pytest.raises(scenario.ScenarioError, match="exceed the limit of 65 aircraft"):
        scenario.with_trackers(scenario.load(), scenario.MAX_AIRCRAFT)
    assert len(scenario.with_trackers(scenario.load(), scenario.MAX_AIRCRAFT - 1).aircraft) == 65


@pytest.mark.process
def test_sigterm_during_start_up_stops_the_run_before_the_agents(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    argv = [PY, "-m", "testbed.cli", "up", "--base-port", "0", "--run-dir", str(run_dir), "--quiet"]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not (run_dir / "logs").exists():  # the first server is starting
            assert time.monotonic() < deadline and proc.poll() is None
            time.sleep(0.02)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["stop_reason"] == "signal SIGTERM"
    assert summary["released_s"] is None
    assert "agent-" not in (run_dir / "events.log").read_text()  # stopped before any agent started


# -- children die with testbed up ------------------------------------------------------------------


@pytest.mark.process
def test_an_agent_keeps_the_supervisors_sigkill_parent_death_signal() -> None:
    from agents.link.process_lifetime import die_with_parent_killed

    code = ("from agents.link.process_lifetime import die_with_parent_unless_set, parent_death_signal\n"
            "die_with_parent_unless_set()\nprint(parent_death_signal())")
    kept = subprocess.run([PY, "-c", code], capture_output=True, text=True, preexec_fn=die_with_parent_killed,
                          timeout=60)
    alone = subprocess.run([PY, "-c", code], capture_output=True, text=True, timeout=60)
    assert kept.stdout.split() == [str(int(signal.SIGKILL))]
    assert alone.stdout.split() == [str(int(signal.SIGTERM))]  # started by hand: a clean SIGTERM


PARENT = """
import socket, subprocess, sys, time
from agents.link.process_lifetime import die_with_parent_killed
inbox = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
inbox.bind(("127.0.0.1", 0))
argv = [sys.executable, "-m", "testbed.run.agent_proc", "--role", "target", "--callsign", "T",
        "--ctrl", "127.0.0.1:9", "--mgmt", "127.0.0.1:9", "--state-listen", f"fd:{inbox.fileno()}"]
agent = subprocess.Popen(argv, stdout=subprocess.PIPE, text=True, preexec_fn=die_with_parent_killed,
                         pass_fds=(inbox.fileno(),))
ready = agent.stdout.readline()
print(agent.pid, inbox.getsockname()[1], ready, flush=True)
time.sleep(60)
"""


@pytest.mark.process
def test_a_stopped_agent_dies_with_its_killed_parent() -> None:
    # The supervisor's way of starting an agent, then a kill -9 of the parent while the agent is
    # stopped: only a SIGKILL parent-death signal reaches a stopped process (a SIGTERM stays pending).
    parent = subprocess.Popen([PY, "-c", PARENT], stdout=subprocess.PIPE, text=True)
    agent = 0
    try:
        assert parent.stdout is not None
        pid, port, ready = parent.stdout.readline().split(" ", 2)
        agent = int(pid)
        assert ready.startswith("READY ")
        assert json.loads(ready[6:])["state"] == f"127.0.0.1:{port}"  # it took over the inherited socket
        os.kill(agent, signal.SIGSTOP)
        parent.kill()
        parent.wait()
        deadline = time.monotonic() + 30.0  # a deadline for a busy machine: the point is that it goes
        while _alive(agent) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(agent)
    finally:
        parent.kill()
        if agent and _alive(agent):
            os.kill(agent, signal.SIGKILL)


# -- stalls ----------------------------------------------------------------------------------------


def test_stall_watch_emits_once_per_stall_and_counts() -> None:
    events: list[tuple[str, str, str]] = []
    watch = StallWatch(lambda *e: events.append(e))
    for t, silent in [(0.0, 0.0), (0.5, 0.5), (1.1, 1.1), (1.5, 1.5), (2.0, 0.0), (3.0, 1.0), (3.2, 0.1)]:
        watch.observe("fdm-A", silent, t)
    assert [(n, k) for n, k, _ in events] == [("fdm-A", "stalled"), ("fdm-A", "resumed"),
                                              ("fdm-A", "stalled"), ("fdm-A", "resumed")]
    assert watch.counts == {"fdm-A": 2} and not watch.stalled("fdm-A")
    watch.observe("agent-B", 2.0, 5.0)
    assert watch.stalled("agent-B")
    watch.forget("agent-B")  # it exited: no resumed event, the stall still counted
    assert not watch.stalled("agent-B") and watch.counts["agent-B"] == 1


@pytest.mark.process
def test_process_stopped_sees_sigstop() -> None:
    proc = subprocess.Popen(["sleep", "30"])
    try:
        assert not process_stopped(proc.pid)
        os.kill(proc.pid, signal.SIGSTOP)
        deadline = time.monotonic() + 10
        while not process_stopped(proc.pid):
            assert time.monotonic() < deadline
            time.sleep(0.01)
        os.kill(proc.pid, signal.SIGCONT)
        while process_stopped(proc.pid):
            assert time.monotonic() < deadline
            time.sleep(0.01)
    finally:
        proc.kill()
        proc.wait()
    assert not process_stopped(proc.pid)  # gone: not stopped


# -- supervisor ------------------------------------------------------------------------------------


@pytest.mark.process
def test_on_ready_runs_before_start_returns_and_children_inherit_sockets(tmp_path: Path) -> None:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    seen: list[str] = []

    def on_ready(child: Child) -> None:
        seen.append(child.ready_line)

    code = ("import socket, sys, time; s = socket.socket(fileno=int(sys.argv[1])); "
            "print('READY', s.getsockname()[1], flush=True); time.sleep(30)")
    sup = Supervisor(on_ready=on_ready)
    try:
        sup.start(ProcessSpec("c", (PY, "-c", code, str(sock.fileno())), tmp_path / "c.log",
                              ready_prefix="READY", pass_fds=(sock.fileno(),)))
        assert seen == [f"READY {sock.getsockname()[1]}"]
    finally:
        sup.stop_all()
        sock.close()


@pytest.mark.process
def test_an_interrupted_start_kills_the_child_and_raises(tmp_path: Path) -> None:
    stop: list[int] = []
    sup = Supervisor(interrupted=lambda: bool(stop))
    code = "import time; time.sleep(60)"
    stop.append(15)
    with pytest.raises(Interrupted, match="c: stopped while starting"):
        sup.start(ProcessSpec("c", (PY, "-c", code), tmp_path / "c.log", ready_prefix="READY"))
    child = sup.children["c"]
    assert child.proc is not None and child.proc.poll() is not None and child.state == "stopped"


# -- protocol files --------------------------------------------------------------------------------


def _bad_ctrls(kind: str) -> str:
    from protocol import xml_path

    src = xml_path("testbed-ctrls").read_text()
    if kind == "min-above-max":
        return src.replace("<min>-1</min>", "<min>2</min>", 1)
    if kind == "limit-not-finite":
        return src.replace("<min>-1</min>", "<min>nan</min>", 1)
    if kind == "unknown-type":
        return src.replace("<type>float</type>", "<type>quaternion</type>", 1)
    # too-long: a record larger than any UDP datagram (65507 bytes)
    first = src[src.index("<chunk>"):src.index("</chunk>") + len("</chunk>")]
    extra = "".join(first.replace("aileron", f"x{i}").replace("<type>float</type>", "<type>double</type>")
                    for i in range(8200))
    return src.replace(first, first + extra, 1)


@pytest.mark.parametrize("kind", ["min-above-max", "limit-not-finite", "unknown-type", "too-long"])
def test_a_protocol_file_that_cannot_work_is_a_lint_error_and_refused_in_one_line(
        tmp_path: Path, kind: str) -> None:
    from protocol import generic, xml_path
    from testbed.run.up import PROTOCOL_FILES, UpError, check_protocols

    path = tmp_path / "testbed-ctrls.xml"
    path.write_text(_bad_ctrls(kind))
    findings = generic.lint(generic.load(path), "in")
    assert [f.code for f in findings if f.severity == "error"] == [kind]
    result = CliRunner().invoke(main, ["protocol", "lint", str(path)])
    assert result.exit_code != 0 and f"[{kind}]" in result.output
    (tmp_path / "testbed-state.xml").write_text(xml_path("testbed-state").read_text())
    with pytest.raises(UpError) as info:
        check_protocols(PROTOCOL_FILES, root=tmp_path)
    message = str(info.value)
    assert message.startswith(f"{path}: error: input chunk ") or message.startswith(f"{path}: error: input: ")
    assert f"[{kind}]" in message and "\n" not in message
    check_protocols(PROTOCOL_FILES)  # the shipped files pass
