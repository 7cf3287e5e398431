"""End to end: ``testbed up --cockpit TRK1 --cockpit-start`` with a real headless FlightGear 2020.3.

The run starts the cockpit FlightGear itself (the printed command, under Xvfb); FlightGear's
FGNetCtrls must reach TRK1's server and make FlightGear its owner, no agent flies TRK1, and when
the run stops nothing of FlightGear (fgfs, Xvfb, dbus-daemon) nor its temporary FG_HOME is left.
The navigation cache is seeded from ``$TESTBED_FG_HOME`` (or a session one), as for FlightGear servers.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from agents.link.fdm_client import RealtimeClient
from tests.testbed.test_up_e2e import alive, started

pytestmark = [pytest.mark.flightgear, pytest.mark.process, pytest.mark.slow]


def _group_alive(pgid: int) -> bool:
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                if os.getpgid(int(entry)) == pgid and alive(int(entry)):
                    return True
            except (OSError, ProcessLookupError):
                continue
    return False


def test_up_starts_the_cockpit_flightgear_and_it_owns_its_aircraft(tmp_path: Path, nav_cache: Path) -> None:
    run = tmp_path / "run"
    t_start = time.time()
    argv = [sys.executable, "-m", "testbed.cli", "up", "--trackers", "1", "--cockpit", "TRK1",
            "--cockpit-start", "--base-port", "0", "--duration", "400", "--run-dir", str(run), "--quiet"]
    env = dict(os.environ, TESTBED_FG_HOME=str(nav_cache))
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)
    counters: dict[str, object] = {}
    try:
        deadline = time.monotonic() + 360.0
        mgmt = None
        while mgmt is None and time.monotonic() < deadline and proc.poll() is None:
            doc_path = run / "scenario.json"
            if (run / "cockpit-fgfs.txt").exists() and doc_path.exists():
                doc = json.loads(doc_path.read_text())
                ports = next(a["ports"] for a in doc["aircraft"] if a["callsign"] == "TRK1")
                if ports.get("mgmt"):
                    mgmt = ports
            time.sleep(0.5)
        assert mgmt is not None, "the run never reported TRK1's server ports"
        with RealtimeClient(("127.0.0.1", mgmt["ctrl"]), ("127.0.0.1", mgmt["mgmt"])) as client:
            while time.monotonic() < deadline and proc.poll() is None:  # FlightGear takes 20-120 s
                counters = client.mgmt("counters")
                if counters["native_ctrls_in"] and counters["owner"]:
                    break
                time.sleep(1.0)
        pids = started(run)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 0, err
    fg_log = (run / "logs" / "fgfs-cockpit.log").read_text()[-2000:]
    assert counters.get("native_ctrls_in"), (counters, fg_log)
    rejected = counters["rejected"]
    assert isinstance(rejected, dict) and rejected["nan"] == rejected["malformed"] == rejected["short"] == 0
    assert "fgfs-cockpit" in pids and "agent-TRK1" not in pids and "agent-TGT" in pids
    command = (run / "cockpit-fgfs.txt").read_text()
    assert command.startswith("dbus-run-session -- xvfb-run") and "--fdm=external" in command
    deadline = time.monotonic() + 10.0
    while _group_alive(pids["fgfs-cockpit"][0]) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _group_alive(pids["fgfs-cockpit"][0])  # fgfs, Xvfb and dbus-daemon went with the run
    homes = Path(tempfile.gettempdir()).glob("testbed-fg-cockpit-*")
    assert [p for p in homes if p.stat().st_mtime >= t_start] == []  # and its FG_HOME too
