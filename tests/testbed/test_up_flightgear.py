"""End to end: ``testbed up`` with the target flown by a real headless FlightGear (``--fdm=jsb``, c172p).

One run: the target's server is FlightGear (``server = "flightgear"``), the tracker's our
fdm_server; the same agents fly both. Checks the FlightGear aircraft flew (its flight log, from
the recorder), the tracker closed on its slot behind it (FlightGear's state reached the tracker
agent), FlightGear's own multiplayer output reached a viewer port, and nothing of the run (fgfs,
Xvfb, dbus-daemon, agents, servers) is left running. Never skipped: without FlightGear it fails
with the one-line error naming the packages to install.

The navigation cache is seeded from ``$TESTBED_FG_HOME`` or, when the conformance suite ran first
in this session, from its session FG_HOME, so the ~2 min cache build is paid once per session.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from protocol import multiplayer
from testbed.fg import server as fg_server
from testbed.run import runfolder, scenario, wiring
from testbed.run.codecs import state_decoder
from testbed.run.recorder import Recorder
from tests.testbed.test_up_e2e import _low_port_socket, alive, metres, sim_times, started

DURATION_S = 400  # a ceiling only: the tests stop their runs themselves (SIGTERM) on what they see
FLY_S = 60.0  # simulated seconds of FlightGear's flight in TGT's log before the test stops the run

SCENARIO = """
name = "fg-target"
[ports]
base = 0
[[aircraft]]
callsign = "TGT"
role = "target"
policy = "TARGET_POLICY"
server = "flightgear"
initial = { lat_deg = 37.6189, lon_deg = -122.3750, alt_ft = 3000, heading_deg = 280, speed_kt = 95 }
[[aircraft]]
callsign = "TRK1"
role = "tracker"
policy = "scripted"
server = "fdm"
slot = { aft_m = 60, right_m = 40, up_m = 0 }
initial = { lat_deg = 37.619458, lon_deg = -122.372455, alt_ft = 3000, heading_deg = 280, speed_kt = 95 }
"""


def _run_processes(run_dir: Path) -> list[int]:
    """Live (non-zombie) processes whose command line or process group belongs to this run."""
    groups = {pid for pids in started(run_dir).values() for pid in pids}
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            cmd = Path(f"/proc/{entry}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            pgid = os.getpgid(int(entry))
        except (OSError, ProcessLookupError):
            continue
        if (str(run_dir) in cmd or pgid in groups) and alive(int(entry)):
            found.append(int(entry))
    return found


@pytest.mark.slow
@pytest.mark.flightgear
# "auto": the shipped A2C target policy (agents/policies/target_a2c.pt), trained on our lockstep server.
# It needs fg_server's low-latency FlightGear (120 fps drawing nothing, input polled every frame): at
# FlightGear's old 30 fps under Xvfb it fell into an aileron limit cycle and, on a loaded machine, bled
# its airspeed toward 30 m/s within the 60 s (see testbed/fg/server.py). The scripted pilot flies a
# FlightGear target in test_kill_9_of_up_takes_the_flightgear_tree_with_it.
@pytest.mark.parametrize("target_policy", ["auto"])
def test_up_flies_a_flightgear_target_with_an_fdm_tracker(tmp_path: Path, nav_cache: Path,
                                                          target_policy: str) -> None:
    scenario = tmp_path / "fg.toml"
    scenario.write_text(SCENARIO.replace("TARGET_POLICY", target_policy))
    run_dir = tmp_path / "run"
    viewer = _low_port_socket()
    t_start = time.time()
    argv = [sys.executable, "-m", "testbed.cli", "up", "--scenario", str(scenario),
            "--duration", str(DURATION_S), "--quiet", "--base-port", "0", "--run-dir", str(run_dir),
            "--viewer", f"127.0.0.1:{viewer.getsockname()[1]}"]
    env = dict(os.environ, TESTBED_FG_HOME=str(nav_cache))
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    callsigns: set[str] = set()
    log, flying_since = run_dir / "logs" / "fdm-TGT.log", None
    tgt_log = run_dir / "flight" / "TGT.csv"

    def flown_s() -> float:
        t = sim_times(tgt_log)
        return t[-1] - t[0] if t else 0.0

    try:
        # Fly until TGT's log holds FLY_S of FlightGear's sim time (its start takes 20-90 s here,
        # and a loaded machine slows its clock), then SIGTERM.
        while proc.poll() is None and (flying_since is None or flown_s() < FLY_S):
            if flying_since is None and log.exists() and "\nREADY " in "\n" + log.read_text():
                flying_since = time.monotonic()
            try:
                callsigns.add(multiplayer.decode_header(viewer.recv(65536)).callsign)
            except TimeoutError:
                continue
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
        viewer.close()
    assert proc.returncode == 0, err
    assert json.loads(out.splitlines()[-1]) == {"summary": str(run_dir / "summary.json"), "exit": 0}
    assert flying_since is not None
    assert callsigns == {"TGT", "TRK1"}  # FlightGear's own --multiplay=out reached the viewer

    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["stop_reason"] == "signal SIGTERM"
    assert {a["callsign"]: a["server"] for a in summary["aircraft"]} == {"TGT": "flightgear", "TRK1": "fdm"}
    assert summary["restarts"] == {"fdm-TGT": 0, "fdm-TRK1": 0, "agent-TGT": 0, "agent-TRK1": 0}
    ready = next(line for line in (run_dir / "logs" / "fdm-TGT.log").read_text().splitlines()
                 if line.startswith("READY "))
    assert json.loads(ready[6:])["server"] == "flightgear"
    # fgfs bound port 0 for its control input; the port it got was read back and given to the agent
    fg_ctrl = json.loads(ready[6:])["ctrl"]
    assert fg_ctrl.startswith("127.0.0.1:") and int(fg_ctrl.rsplit(":", 1)[1]) > 0, fg_ctrl
    agent = next(line for line in (run_dir / "logs" / "agent-TGT.log").read_text().splitlines()
                 if line.startswith("READY "))
    assert json.loads(agent[6:])["ctrl"] == fg_ctrl
    flown_by = json.loads(agent[6:])["policy"]
    assert (flown_by == "scripted") if target_policy == "scripted" else flown_by.endswith("target_a2c.pt")

    rows = runfolder.read_flight_log(run_dir / "flight" / "TGT.csv")
    assert len(rows) > 50, len(rows)
    assert float(rows[0]["sim_time_s"]) > 0.0  # FlightGear's frozen pre-flight states are not logged
    assert metres(rows[0], rows[-1]) > 600.0  # FlightGear's aircraft went somewhere (the course turns)
    path_m = sum(metres(a, b) for a, b in zip(rows, rows[1:], strict=False))
    assert path_m > 2000.0, path_m  # ~50 m/s for 60 s of flight
    sim = [float(r["sim_time_s"]) for r in rows]
    assert sim[-1] >= sim[0] + FLY_S, (sim[0], sim[-1])
    for r in rows:
        assert 700.0 < float(r["alt_m"]) < 1200.0, r  # 3000 ft = 914 m start; the course stays near it
        # ~50 m/s (95 kt) cruise; the floor is 1.2x the c172p's clean stall (48 kt, 24.7 m/s). A
        # loaded machine (load 6) saw the policy climb through a turn at 33.8 m/s.
        assert 30.0 < float(r["airspeed_mps"]) < 75.0, r
        # No bound on the bank: the agent flies FlightGear in real time, so how well it flies depends on
        # the machine's load (measured peaks: 20-25 deg quiet, 42-55 at load 5, 82 and 92 at load 11-27,
        # altitude and airspeed still within the bands above). A spiral or a crash leaves those bands.
    # The agent's controls reached FlightGear: it banked into the course's turns (the course banks ~18 deg);
    # left alone, trimmed at 0.75 throttle, the aircraft holds its wings near level.
    assert max(abs(float(r["roll_deg"])) for r in rows) > 10.0

    trk = next(t for t in summary["trackers"] if t["callsign"] == "TRK1")
    released_s = summary["released_s"]  # the figures count from the release; the log starts before it
    d = [float(r["slot_distance_m"]) for r in runfolder.read_flight_log(run_dir / "flight" / "TRK1.csv")
         if r["slot_distance_m"] and float(r["time_s"]) >= released_s]
    assert len(d) > 60 and abs(trk["samples"] - len(d)) <= 1  # released_s is rounded to the ms
    first, last = sum(d[:20]) / 20, sum(d[-20:]) / 20
    assert last < first - 50.0, (first, last)  # it followed FlightGear's aircraft (~200 m -> ~10 m)

    deadline = time.monotonic() + 30.0  # a deadline for a busy machine
    while _run_processes(run_dir) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert _run_processes(run_dir) == []
    homes = Path(tempfile.gettempdir()).glob("testbed-fg-TGT-*")
    leftover = [p for p in homes if p.stat().st_mtime >= t_start]
    assert leftover == []  # the temporary FG_HOME went with its FlightGear


# -- the wiring of a FlightGear server (no FlightGear needed) ---------------------------------------

def _fg_plan(viewer: str | None = None) -> tuple[wiring.Plan, scenario.Scenario]:
    s = scenario.loads(SCENARIO, "fg.toml")
    return wiring.plan(s, viewer), s


def _values(argv: tuple[str, ...], flag: str) -> list[str]:
    return [argv[i + 1] for i, arg in enumerate(argv) if arg == flag]


def test_flightgear_server_gets_the_routes_of_the_fdm_server(tmp_path: Path) -> None:
    plan, s = _fg_plan("127.0.0.1:25000")
    fdm = wiring.server_argv(plan, s.target, s.target.initial, s.course.seed)
    fg = fg_server.plan_argv(plan, s.target, s.target.initial, tmp_path)
    assert fg[1:3] == ("-m", "testbed.fg.server")
    tgt, trk = plan.of("TGT"), plan.of("TRK1")
    assert _values(fg, "--state-to") == _values(fdm, "--state-to") == [
        f"127.0.0.1:{tgt.agent}", f"127.0.0.1:{tgt.recorder}", f"127.0.0.1:{trk.target}"]
    assert _values(fg, "--listen") == [f"127.0.0.1:{tgt.ctrl}"]
    assert _values(fg, "--mp-to") == ["127.0.0.1:25000"] and _values(fg, "--callsign") == ["TGT"]
    assert _values(fg, "--alt-ft") == ["3000.0"] and _values(fg, "--heading-deg") == ["280.00"]


def test_fgfs_options_one_output_channel_per_destination_and_multiplayer(tmp_path: Path) -> None:
    plan, s = _fg_plan("127.0.0.1:25000")
    argv = fg_server.plan_argv(plan, s.target, s.target.initial, tmp_path)
    args = fg_server._parser().parse_args(argv[3:])
    opts = fg_server.fgfs_options(args, probe_port=4242)
    outs = [o for o in opts if o.startswith("--generic=socket,out,")]
    dests = [*_values(argv, "--state-to"), "127.0.0.1:4242"]  # every route, then the READY probe
    assert outs == [f"--generic=socket,out,30,{d.replace(':', ',')},udp,testbed-state" for d in dests]
    # Low control latency: the input is polled every frame of a 120 fps FlightGear that draws nothing.
    assert f"--generic=socket,in,120,127.0.0.1,{plan.of('TGT').ctrl},udp,testbed-ctrls" in opts
    assert {f"--prop:bool:/sim/rendering/draw-mask/{layer}=false"
            for layer in ("terrain", "models", "aircraft", "clouds")} <= set(opts)
    drawn = fg_server.fgfs_options(fg_server._parser().parse_args([*argv[3:], "--draw"]), probe_port=4242)
    assert not [o for o in drawn if "draw-mask" in o]
    assert fg_server.flightgear_config(args, tmp_path, "testbed-c172p", opts).max_fps == 120
    assert "--multiplay=out,10,127.0.0.1,25000" in opts and "--callsign=TGT" in opts
    mp_in = next(o for o in opts if o.startswith("--multiplay=in,"))
    assert int(mp_in.rsplit(",", 1)[1]) < 32768  # FlightGear keeps MP ports in a signed short
    assert "--prop:bool:/sim/presets/running=true" in opts and "--altitude=3000.0" in opts


def test_recorder_drops_flightgear_preflight_states(tmp_path: Path) -> None:
    from tests.testbed.test_recorder import datagram

    plan, s = _fg_plan()
    rec = Recorder(s.aircraft, {cs: (plan.host, 0) for cs, _ in plan.ports}, runfolder.create(tmp_path / "r"),
                   state_decoder(), time.monotonic())
    try:
        for cs in ("TGT", "TRK1"):
            rec.feed(cs, datagram(37.6, -122.4, 3000, 0.0, 0.0), time.monotonic())  # sim clock 0
        assert rec.rows("TGT") == 0 and rec.snapshot()["TGT"].state is None  # FlightGear: not flying yet
        assert rec.rows("TRK1") == 1  # fdm_server: its first state is at t = 0
        rec.feed("TGT", datagram(37.6, -122.4, 3000, 0.0, 0.5), time.monotonic())
        assert rec.rows("TGT") == 1
    finally:
        rec.close()


def test_aircraft_is_the_jsbsim_packages_model_as_a_flightgear_aircraft(tmp_path: Path) -> None:
    import jsbsim

    name = fg_server.install_aircraft(tmp_path, "c172p", "Aircraft/c172p/Models/c172p.xml")
    assert name == "testbed-c172p"
    fdm = Path(jsbsim.get_default_root_dir()) / "aircraft" / "c172p" / "c172p.xml"
    assert (tmp_path / name / f"{name}.xml").read_text() == fdm.read_text()  # the FDM fdm_server flies
    engines = sorted(p.name for p in (tmp_path / name / "Engines").iterdir())
    assert engines == ["eng_io320.xml", "prop_75in2f.xml"]
    setfile = (tmp_path / name / f"{name}-set.xml").read_text()
    assert f"<aero>{name}</aero>" in setfile and "<flight-model>jsb</flight-model>" in setfile
    with pytest.raises(FileNotFoundError, match="no JSBSim aircraft 'nope'"):
        fg_server.install_aircraft(tmp_path, "nope", "x")


def test_nav_cache_is_seeded_and_kept(tmp_path: Path) -> None:
    cache, home = tmp_path / "cache", tmp_path / "home"
    assert not fg_server.seed_home(home, cache)  # cold: nothing to seed
    (home / "navdata_2020_3.cache").write_bytes(b"built")
    fg_server.keep_cache(home, cache)
    assert (cache / "navdata_2020_3.cache").read_bytes() == b"built"
    other = tmp_path / "home2"
    assert fg_server.seed_home(other, cache) and (other / "navdata_2020_3.cache").read_bytes() == b"built"


@pytest.mark.slow
@pytest.mark.flightgear
def test_kill_9_of_up_takes_the_flightgear_tree_with_it(tmp_path: Path, nav_cache: Path) -> None:
    # testbed up dies with no cleanup: the FlightGear wrapper's parent-death signal (SIGTERM) must
    # stop fgfs, Xvfb and dbus-daemon, and remove the temporary FG_HOME.
    scenario = tmp_path / "fg.toml"
    scenario.write_text(SCENARIO.replace("TARGET_POLICY", "scripted"))
    run_dir = tmp_path / "run"
    argv = [sys.executable, "-m", "testbed.cli", "up", "--scenario", str(scenario), "--duration",
            str(DURATION_S), "--quiet", "--base-port", "0", "--run-dir", str(run_dir)]
    t_start = time.time()
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env=dict(os.environ, TESTBED_FG_HOME=str(nav_cache)))
    log, tree = run_dir / "logs" / "fdm-TGT.log", []
    try:
        deadline = time.monotonic() + DURATION_S
        flight = run_dir / "flight" / "TGT.csv"
        while time.monotonic() < deadline and proc.poll() is None:  # flying: 5 s of FlightGear's states
            if log.exists() and "\nREADY " in "\n" + log.read_text() and flight.exists():
                with contextlib.suppress(ValueError, KeyError):  # a row being written
                    sim = [float(r["sim_time_s"]) for r in runfolder.read_flight_log(flight)]
                    if sim and sim[-1] > sim[0] + 5.0:
                        break
            time.sleep(0.5)
        assert proc.poll() is None, "testbed up ended before FlightGear flew"
        tree = _run_processes(run_dir)
        fgfs = [p for p in tree if Path(f"/proc/{p}/comm").read_text().strip() == "fgfs"]
        assert fgfs, "no fgfs process among the run's processes"
        proc.kill()
        proc.wait(10)
        killed = time.monotonic()
        gone_after = None
        while time.monotonic() < killed + 60.0:  # a deadline for a busy machine: the point is that they go
            if not _run_processes(run_dir):
                gone_after = time.monotonic() - killed
                break
            time.sleep(0.05)
    finally:
        proc.kill()
        for p in _run_processes(run_dir):
            with contextlib.suppress(ProcessLookupError):
                os.kill(p, signal.SIGKILL)
    assert gone_after is not None, f"still running 60 s after kill -9: {_run_processes(run_dir)}"
    print(f"the FlightGear tree ({len(tree)} processes) was gone {gone_after:.2f} s after kill -9")
    homes = Path(tempfile.gettempdir()).glob("testbed-fg-TGT-*")
    assert [p for p in homes if p.stat().st_mtime >= t_start] == []
