"""End to end: ``testbed up`` as a real process with real fdm_servers and agents on loopback.

Each run is about 20 s of real time (realtime mode cannot go faster): the default scenario, free
ports (``--base-port 0``) so parallel runs do not clash.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from testbed.run import runfolder
from tests.procfs import alive

pytestmark = [pytest.mark.slow, pytest.mark.process]

CONTRACT_TRACKER_KEYS = {"callsign", "mean_slot_distance_m", "p95_slot_distance_m", "time_within_150m_frac"}


def up(run_dir: Path, *args: str) -> subprocess.Popen[str]:
    argv = [sys.executable, "-m", "testbed.cli", "up", "--base-port", "0", "--run-dir", str(run_dir), *args]
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def started(run_dir: Path) -> dict[str, list[int]]:
    """Pids of every start of every process, from events.log."""
    pids: dict[str, list[int]] = {}
    path = run_dir / "events.log"
    if path.exists():
        for line in path.read_text().splitlines():
            parts = line.split()
            if len(parts) >= 5 and parts[2] == "started":
                pids.setdefault(parts[1], []).append(int(parts[4]))
    return pids


def wait_for(predicate: object, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():  # type: ignore[operator]
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.1)


def metres(a: dict[str, str], b: dict[str, str]) -> float:
    dn = (float(b["lat_deg"]) - float(a["lat_deg"])) * 111_320.0
    de = (float(b["lon_deg"]) - float(a["lon_deg"])) * 111_320.0 * math.cos(math.radians(float(a["lat_deg"])))
    return math.hypot(dn, de)


def assert_nothing_left(run_dir: Path) -> None:
    pids = [pid for runs in started(run_dir).values() for pid in runs]
    assert len(pids) >= 6
    deadline = time.monotonic() + 30.0  # a deadline for a busy machine, not a speed
    while any(alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert [p for p in pids if alive(p)] == []


FLOWN_S = 20.0
"""Simulated seconds every aircraft of the default-scenario run flies before it is stopped."""


def test_up_flies_the_default_scenario_and_cleans_up(tmp_path: Path) -> None:
    # As the README's first command runs it (until Ctrl-C / SIGTERM), stopped once every aircraft
    # has flown FLOWN_S of sim time: what is checked is flight, not what a loaded machine's wall
    # clock allowed (--duration has its own tests below).
    run_dir = tmp_path / "run"
    proc = up(run_dir, "--quiet")
    try:
        logs = [run_dir / "flight" / f"{cs}.csv" for cs in ("TGT", "TRK1", "TRK2")]
        wait_for(lambda: all(max(sim_times(p), default=0.0) >= FLOWN_S for p in logs), 300)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    lines = out.splitlines()
    assert len(lines) == 1  # quiet: one line, naming the summary
    assert json.loads(lines[0]) == {"summary": str(run_dir / "summary.json"), "exit": 0}

    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["stop_reason"] == "signal SIGTERM"
    assert summary["flown_s"] > 0.0 and summary["duration_s"] >= summary["flown_s"]
    assert {a["callsign"] for a in summary["aircraft"]} == {"TGT", "TRK1", "TRK2"}
    assert [t["callsign"] for t in summary["trackers"]] == ["TRK1", "TRK2"]
    assert all(CONTRACT_TRACKER_KEYS <= set(t) for t in summary["trackers"])
    assert summary["restarts"] == dict.fromkeys(
        ["fdm-TGT", "fdm-TRK1", "fdm-TRK2", "agent-TGT", "agent-TRK1", "agent-TRK2"], 0)
    for a in summary["aircraft"]:
        rows = runfolder.read_flight_log(run_dir / a["flight_log"])
        sim = [float(r["sim_time_s"]) for r in rows]
        assert max(sim) >= FLOWN_S  # the server flew (sim time, whatever the load did to rates)
        assert metres(rows[0], rows[-1]) > 25.0 * FLOWN_S  # it flew (~50 m/s)
        assert float(rows[-1]["alt_m"]) > 500.0  # and stayed in the air
    for t in summary["trackers"]:
        rows = runfolder.read_flight_log(run_dir / "flight" / f"{t['callsign']}.csv")
        d = [float(r["slot_distance_m"]) for r in rows if r["slot_distance_m"]]
        first, last = sum(d[:30]) / 30, sum(d[-30:]) / 30
        # Ended nearer the slot than it started. The margin is modest on purpose: the shipped
        # A3C trackers close ~30-110 m in these 20 s depending on the course (and on how promptly a
        # loaded machine runs their decisions).
        assert last < first - 10.0, (t["callsign"], first, last)
        assert 0.0 <= t["time_within_150m_frac"] <= 1.0
        assert t["p95_slot_distance_m"] >= t["mean_slot_distance_m"] * 0.9
    resolved = json.loads((run_dir / "scenario.json").read_text())
    assert all(set(a["ports"]) >= {"ctrl", "mgmt", "agent", "recorder"} for a in resolved["aircraft"])
    assert sorted(p.name for p in (run_dir / "logs").iterdir()) == sorted(
        f"{kind}-{cs}.log" for kind in ("fdm", "agent") for cs in ("TGT", "TRK1", "TRK2"))
    assert_nothing_left(run_dir)


def events(run_dir: Path) -> list[tuple[str, str]]:
    """(process, kind) of every line of events.log, in order."""
    path = run_dir / "events.log"
    out = []
    for line in (path.read_text().splitlines() if path.exists() else []):
        parts = line.split()
        if len(parts) >= 3:
            out.append((parts[1], parts[2]))
    return out


def released(run_dir: Path) -> bool:
    return ("run", "released") in events(run_dir)


def sim_times(path: Path) -> list[float]:
    """``sim_time_s`` of every complete row of a flight log that is still being written."""
    return [sim for _, sim in timed_sim(path)]


def timed_sim(path: Path) -> list[tuple[float, float]]:
    """(``time_s``, ``sim_time_s``) of every complete row of a flight log that is still being written."""
    out = []
    for line in (path.read_text().splitlines()[1:] if path.exists() else []):
        cells = line.split(",")
        try:
            out.append((float(cells[0]), float(cells[1])))
        except (IndexError, ValueError):
            continue
    return out


def restarted_and_flew(path: Path, flown_s: float) -> bool:
    """The flight log shows a new server (its clock went back) that has flown ``flown_s`` since."""
    t = sim_times(path)
    drops = [i for i in range(1, len(t)) if t[i] < t[i - 1]]
    return bool(drops) and t[-1] - t[drops[-1]] >= flown_s


def test_killed_server_and_agent_are_restarted(tmp_path: Path) -> None:
    # Driven by what happens, not by wall time: the run lasts until the restarted server has flown.
    run_dir = tmp_path / "run"
    proc = up(run_dir, "--quiet")
    try:
        wait_for(lambda: released(run_dir), 120)
        trk1 = run_dir / "flight" / "TRK1.csv"
        wait_for(lambda: max(sim_times(trk1), default=0.0) > 2.0, 120)  # the first server has flown
        pids = started(run_dir)
        os.kill(pids["fdm-TRK1"][0], signal.SIGKILL)
        os.kill(pids["agent-TRK2"][0], signal.SIGKILL)
        wait_for(lambda: len(started(run_dir).get("fdm-TRK1", [])) == 2
                 and len(started(run_dir).get("agent-TRK2", [])) == 2, 120)
        wait_for(lambda: restarted_and_flew(trk1, 2.0), 120)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["restarts"]["fdm-TRK1"] == 1 and summary["restarts"]["agent-TRK2"] == 1
    assert summary["restarts"]["fdm-TGT"] == 0
    pids = started(run_dir)
    assert len(pids["fdm-TRK1"]) == 2 and pids["fdm-TRK1"][0] != pids["fdm-TRK1"][1]
    rows = runfolder.read_flight_log(run_dir / "flight" / "TRK1.csv")
    # The new server's clock started again from 0 (and it flew: the wait above).
    sim = [float(r["sim_time_s"]) for r in rows]
    assert any(b < a for a, b in zip(sim, sim[1:], strict=False))
    # It resumed where the old one was, not at the scenario's start: no jump of more than 200 m.
    jumps = [metres(a, b) for a, b in zip(rows, rows[1:], strict=False)]
    assert max(jumps) < 200.0
    # The stand-in flew TRK2 while its agent was down.
    trk2 = next(a for a in summary["aircraft"] if a["callsign"] == "TRK2")
    assert trk2["stand_in_datagrams"] > 0
    assert ("agent-TRK2", "exited") in events(run_dir)
    assert_nothing_left(run_dir)


def test_kill_9_of_up_leaves_no_process_even_a_stopped_one(tmp_path: Path) -> None:
    # A stopped child cannot act on a catchable signal: only the supervisor's SIGKILL reaches it.
    run_dir = tmp_path / "run"
    proc = up(run_dir, "--quiet")
    pids: list[int] = []
    try:
        wait_for(lambda: released(run_dir), 120)
        by_name = started(run_dir)
        pids = [p for runs in by_name.values() for p in runs]
        os.kill(by_name["agent-TRK1"][0], signal.SIGSTOP)
        os.kill(by_name["fdm-TRK2"][0], signal.SIGSTOP)
        proc.kill()
        proc.wait(10)
        deadline = time.monotonic() + 30.0  # a deadline for a busy machine: the point is that they go
        while any(alive(p) for p in pids) and time.monotonic() < deadline:
            time.sleep(0.05)
        left = [p for p in pids if alive(p)]
    finally:
        proc.kill()
        for p in pids:
            with contextlib.suppress(ProcessLookupError):
                os.kill(p, signal.SIGKILL)
    assert len(pids) == 6
    assert left == []


def test_stalls_are_logged_counted_and_the_stand_in_covers_a_stalled_agent(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    proc = up(run_dir, "--quiet")
    try:
        wait_for(lambda: released(run_dir), 120)
        pids = started(run_dir)
        server, agent = pids["fdm-TRK1"][0], pids["agent-TRK2"][0]
        def count(process: str, kind: str) -> int:  # a loaded machine may stall a process on its own too
            return events(run_dir).count((process, kind))

        stalled, resumed = count("fdm-TRK1", "stalled"), count("fdm-TRK1", "resumed")
        os.kill(server, signal.SIGSTOP)
        try:
            wait_for(lambda: count("fdm-TRK1", "stalled") > stalled, 30)
        finally:
            time.sleep(0.5)
            os.kill(server, signal.SIGCONT)
        wait_for(lambda: count("fdm-TRK1", "resumed") > resumed, 30)
        stalled, resumed = count("agent-TRK2", "stalled"), count("agent-TRK2", "resumed")
        os.kill(agent, signal.SIGSTOP)
        try:
            wait_for(lambda: count("agent-TRK2", "stalled") > stalled, 30)
            stand_in_rows = run_dir / "flight" / "TRK2.csv"
            before = len(sim_times(stand_in_rows))
            wait_for(lambda: len(sim_times(stand_in_rows)) > before + 30, 30)  # it kept flying
        finally:
            os.kill(agent, signal.SIGCONT)
        wait_for(lambda: count("agent-TRK2", "resumed") > resumed, 30)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    summary = json.loads((run_dir / "summary.json").read_text())
    for process in ("fdm-TRK1", "agent-TRK2"):  # counted as logged: ours, and any the load caused
        assert summary["stalls"][process] == events(run_dir).count((process, "stalled")) >= 1
    assert summary["restarts"] == dict.fromkeys(summary["restarts"], 0)  # a stall is not a death
    trk2 = next(a for a in summary["aircraft"] if a["callsign"] == "TRK2")
    assert trk2["stand_in_datagrams"] > 0  # the stand-in flew TRK2 while its agent was stopped
    assert_nothing_left(run_dir)


def test_servers_wait_paused_for_the_agents_and_ports_are_the_ones_reported(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    proc = up(run_dir, "--quiet")
    logs = [run_dir / "flight" / f"{cs}.csv" for cs in ("TGT", "TRK1", "TRK2")]

    def flew_past_its_hold(path: Path, release_s: float) -> bool:
        rows = timed_sim(path)
        held = [sim for t, sim in rows if t < release_s - 0.5]
        flown = [sim for t, sim in rows if t > release_s + 0.5]
        return bool(held) and bool(flown) and max(flown) > max(held) + 2.0

    try:  # stopped once every aircraft has flown 2 s of sim time past its hold, not after a duration
        wait_for(lambda: released(run_dir), 120)
        lines = (run_dir / "events.log").read_text().splitlines()  # "5.26s run released ..."
        release_s = next(float(line.split()[0].rstrip("s")) for line in lines
                         if line.split()[1:3] == ["run", "released"])
        wait_for(lambda: all(flew_past_its_hold(p, release_s) for p in logs), 120)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    kinds = events(run_dir)
    release = kinds.index(("run", "released"))
    assert all(kinds.index((f"agent-{cs}", "started")) < release for cs in ("TGT", "TRK1", "TRK2"))
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["released_s"] is not None and summary["flown_s"] > 0.0
    for a in summary["aircraft"]:
        rows = runfolder.read_flight_log(run_dir / a["flight_log"])
        held = [float(r["sim_time_s"]) for r in rows if float(r["time_s"]) < summary["released_s"] - 0.5]
        flown = [float(r["sim_time_s"]) for r in rows if float(r["time_s"]) > summary["released_s"] + 0.5]
        # Held at its initial conditions until the release (its clock stopped once the pause request
        # arrived: however late that was on a loaded machine, the last held states agree), then flying.
        assert len(held) >= 3 and len(set(held[-3:])) == 1, (a["callsign"], held[-5:])
        assert flown and max(flown) > max(held) + 2.0, a["callsign"]
    # The ports in scenario.json are the ones the servers bound and reported on READY.
    resolved = json.loads((run_dir / "scenario.json").read_text())
    for a in resolved["aircraft"]:
        log = (run_dir / "logs" / f"fdm-{a['callsign']}.log").read_text()
        ready = json.loads(next(line for line in log.splitlines() if line.startswith("READY "))[6:])
        assert ready["ctrl"] == f"127.0.0.1:{a['ports']['ctrl']}"
        assert ready["mgmt"] == f"127.0.0.1:{a['ports']['mgmt']}"
    assert_nothing_left(run_dir)


def test_sigterm_stops_everything_cleanly(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    proc = up(run_dir)
    try:
        wait_for(lambda: "agent-TRK2" in started(run_dir), 120)  # a bound on start-up, not a speed
        time.sleep(2.0)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["stop_reason"] == "signal SIGTERM"
    assert "run folder:" in out and "summary.json" in out
    assert out.count("\n") < 20  # not a TTY: no live redraws
    assert_nothing_left(run_dir)


def test_viewer_receives_every_aircraft_as_multiplayer_traffic(tmp_path: Path) -> None:
    from protocol import multiplayer

    viewer = _low_port_socket()  # FlightGear MP ports are signed shorts: the testbed refuses > 32767
    port = viewer.getsockname()[1]
    run_dir = tmp_path / "run"
    proc = up(run_dir, "--duration", "12", "--quiet", "--viewer", f"127.0.0.1:{port}")
    callsigns: set[str] = set()
    try:
        deadline = time.monotonic() + 60
        while callsigns != {"TGT", "TRK1", "TRK2"} and time.monotonic() < deadline:
            try:
                data = viewer.recv(65536)
            except TimeoutError:
                continue
            callsigns.add(multiplayer.decode_header(data).callsign)
        out, err = proc.communicate(timeout=240)  # start-up, release, 12 s of flight
    finally:
        proc.kill()
        viewer.close()
    assert callsigns == {"TGT", "TRK1", "TRK2"}
    assert proc.returncode == 0, err
    assert_nothing_left(run_dir)


def _low_port_socket() -> socket.socket:
    """A UDP socket bound to a random free port in [20000, 32767], timeout 0.5 s."""
    import random

    for _ in range(100):
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind(("127.0.0.1", random.randint(20000, 32767)))
        except OSError:
            sock.close()
            continue
        sock.settimeout(0.5)
        return sock
    raise OSError("no free port below 32768")


def test_up_says_what_it_starts_then_shows_a_status_line_at_the_release(tmp_path: Path) -> None:
    proc = up(tmp_path / "run", "--duration", "1")
    out, err = proc.communicate(timeout=240)
    assert proc.returncode == 0, err
    lines = out.splitlines()
    order = ["testbed up: default: 3 aircraft (TGT, TRK1, TRK2)",
             "starting 3 fdm_server processes: TGT, TRK1, TRK2", "servers ready; starting 3 agent processes",
             "every agent is up: released the aircraft", "[t="]
    found = [next(i for i, line in enumerate(lines) if line.startswith(prefix)) for prefix in order]
    assert found == sorted(found), lines
    assert found[0] == 0  # the first thing it prints, before any process is started
    assert lines[-1].startswith("run folder: ")
