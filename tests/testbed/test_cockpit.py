"""``testbed up --cockpit``: the scenario key, the wiring, the fgfs command line, and a whole run in
which a stand-in for FlightGear (real sockets, FlightGear's own wire formats) flies one aircraft."""

from __future__ import annotations

import csv
import json
import os
import shlex
import signal
import socket
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest

from fdm_server import native_ctrls
from protocol import multiplayer, net_fdm
from testbed.run import scenario, wiring

TOML = scenario.default_path().read_text()


def _argv_value(argv: tuple[str, ...] | list[str], option: str) -> list[str]:
    return [argv[i + 1] for i, a in enumerate(argv) if a == option]


def test_the_scenario_key_names_one_fdm_aircraft() -> None:
    s = scenario.loads('cockpit = "trk1"\n' + TOML, "s.toml")
    assert s.cockpit == "TRK1"  # spelled as the scenario spells it
    with pytest.raises(scenario.ScenarioError, match=r"s.toml: cockpit: no aircraft 'NOPE' in the scenario"):
        scenario.loads('cockpit = "NOPE"\n' + TOML, "s.toml")
    fg = TOML.replace('server = "fdm"', 'server = "flightgear"', 2)
    with pytest.raises(scenario.ScenarioError, match="only an fdm_server aircraft can be flown"):
        scenario.loads('cockpit = "TRK1"\n' + fg, "s.toml")
    with pytest.raises(scenario.ScenarioError, match="--cockpit: no aircraft 'X'"):
        scenario.with_cockpit(scenario.load(), "X")


def test_the_cockpit_server_listens_for_fgnetctrls_and_the_others_send_it_multiplayer() -> None:
    s = scenario.with_cockpit(scenario.load(), "TRK1")
    plan = wiring.plan(s)
    cockpit = plan.cockpit
    assert cockpit is not None and cockpit.callsign == "TRK1"
    assert len({cockpit.fdm, cockpit.ctrls, cockpit.mp_in, cockpit.mp_out}) == 4
    assert max(cockpit.mp_in, cockpit.mp_out) < 32768
    trk1 = wiring.server_argv(plan, s.aircraft[1], s.aircraft[1].initial, 1)
    assert _argv_value(trk1, "--native-ctrls-listen") == [f"127.0.0.1:{cockpit.ctrls}"]
    assert _argv_value(trk1, "--native-fdm-to") == [f"127.0.0.1:{cockpit.fdm}"]
    assert f"127.0.0.1:{plan.of('TRK1').agent}" not in _argv_value(trk1, "--state-to")  # no agent
    assert _argv_value(trk1, "--mp-to") == []
    for a in (s.aircraft[0], s.aircraft[2]):
        argv = wiring.server_argv(plan, a, a.initial, 1)
        assert _argv_value(argv, "--mp-to") == [f"127.0.0.1:{cockpit.mp_in}"]
        assert _argv_value(argv, "--native-ctrls-listen") == []
    fgfs = wiring.cockpit_argv(plan)
    assert "--fdm=external" in fgfs and "--callsign=TRK1" in fgfs
    assert f"--native-fdm=socket,in,30,127.0.0.1,{cockpit.fdm},udp" in fgfs
    assert f"--native-ctrls=socket,out,30,127.0.0.1,{cockpit.ctrls},udp" in fgfs
    assert f"--multiplay=in,10,127.0.0.1,{cockpit.mp_in}" in fgfs
    assert f"--multiplay=out,10,127.0.0.1,{cockpit.mp_out}" in fgfs
    assert wiring.cockpit_argv(plan, headless=True)[:4] == ["dbus-run-session", "--", "xvfb-run", "-a"]
    # fixed ports: the slot after the learner's
    fixed = wiring.plan(replace(s, ports=replace(s.ports, base=5500)))
    assert fixed.cockpit is not None and fixed.cockpit.fdm == 5500 + 4 * 10


@pytest.mark.process
def test_a_cockpit_flies_one_aircraft_of_a_running_swarm(tmp_path: Path) -> None:
    """``testbed up --cockpit TRK1``: no agent for TRK1; whoever speaks FGNetCtrls to the port the
    printed fgfs command names flies it, gets its FGNetFDM and sees TGT as multiplayer traffic."""
    run = tmp_path / "run"
    env = dict(os.environ, PYTHONPATH=os.getcwd())
    proc = subprocess.Popen([sys.executable, "-m", "testbed.cli", "up", "--trackers", "1",
                             "--cockpit", "TRK1", "--base-port", "0",
                             "--run-dir", str(run), "--quiet"],  # flies until the SIGTERM below
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    try:
        command_file = run / "cockpit-fgfs.txt"
        deadline = time.monotonic() + 120.0
        while not command_file.exists():
            assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
            assert time.monotonic() < deadline, "testbed up never wrote the cockpit command"
            time.sleep(0.2)
        argv = shlex.split(command_file.read_text())
        opts = {a.split("=", 1)[0]: a.split("=", 1)[1].split(",") for a in argv if "=" in a}
        fdm_port = int(opts["--native-fdm"][4])
        ctrls_port = int(opts["--native-ctrls"][4])
        mp_in = int([a for a in argv if a.startswith("--multiplay=in,")][0].rsplit(",", 1)[1])
        fdm_sock, mp_sock, ctrl_sock = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(3))
        fdm_sock.bind(("127.0.0.1", fdm_port))
        mp_sock.bind(("127.0.0.1", mp_in))
        ctrl_sock.bind(("127.0.0.1", 0))
        fdm_sock.settimeout(60.0)  # deadlines for a busy machine, not rates
        mp_sock.settimeout(60.0)
        stick = native_ctrls.encode({"/controls/flight/aileron": 0.6,
                                     "/controls/engines/engine/throttle": 0.8,
                                     "/controls/engines/engine/mixture": 1.0})
        first = net_fdm.decode(fdm_sock.recvfrom(4096)[0])
        other = multiplayer.decode(mp_sock.recvfrom(4096)[0])
        latest = first
        for _ in range(400):  # the pilot holds right stick; FlightGear sends its controls per frame
            ctrl_sock.sendto(stick, ("127.0.0.1", ctrls_port))
            latest = net_fdm.decode(fdm_sock.recvfrom(4096)[0])
            if latest.phi_rad > first.phi_rad + 0.3:
                break
        for sock in (fdm_sock, mp_sock, ctrl_sock):
            sock.close()
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 0, err.decode()
    assert other.callsign == "TGT"  # the swarm, as multiplayer traffic
    assert latest.phi_rad > first.phi_rad + 0.3  # the cockpit's stick rolled TRK1 right
    summary = json.loads((run / "summary.json").read_text())
    policies = {a["callsign"]: a["policy"] for a in summary["aircraft"]}
    assert policies["TRK1"] == "cockpit" and policies["TGT"] != "cockpit"
    assert not (run / "logs" / "agent-TRK1.log").exists() and (run / "logs" / "agent-TGT.log").exists()
    with open(run / "flight" / "TRK1.csv", newline="") as f:
        rolls = [float(row["roll_deg"]) for row in csv.DictReader(f) if row["roll_deg"]]
    assert max(rolls) > 15.0  # the recorder logged the cockpit's roll too


def test_up_names_a_bad_cockpit_in_one_line(tmp_path: Path) -> None:
    from click.testing import CliRunner

    from testbed.cli import main

    help_text = CliRunner().invoke(main, ["up", "--help"]).output
    assert "--cockpit CALLSIGN" in help_text and "--cockpit-start" in help_text
    for args, says in ((["--cockpit", "NOPE"], "--cockpit: no aircraft 'NOPE' in the scenario"),
                       (["--cockpit-start"], "--cockpit-start: no cockpit aircraft")):
        result = CliRunner().invoke(main, ["up", *args, "--run-dir", str(tmp_path / "run")])
        assert result.exit_code == 2
        lines = [line for line in result.stderr.splitlines() if line.strip()]
        assert len(lines) == 1 and lines[0].startswith("testbed up: error: ") and says in lines[0], lines
    assert not (tmp_path / "run").exists()
