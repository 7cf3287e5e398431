"""Process lifecycle: clean stops on SIGINT/SIGTERM/shutdown, and no orphans when the parent dies."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest

from agents.link.fdm_client import LockstepClient
from agents.link.servers import ServerStartError, start_server, start_servers
from tests.procfs import alive as _alive


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signals_stop_cleanly(sig: signal.Signals) -> None:
    server = start_server()
    server.proc.send_signal(sig)
    assert server.proc.wait(10) == 0
    assert "Traceback" not in server.stderr_tail()
    server.close()


def test_shutdown_op_exits_zero() -> None:
    with start_server() as server, LockstepClient(server.ctrl_addr, server.mgmt_addr) as client:
        assert client.mgmt("shutdown")["shutdown"] is True
        assert server.proc.wait(10) == 0


def test_servers_die_with_a_killed_parent() -> None:
    parent = subprocess.Popen(
        [sys.executable, "-c",
         "import time; from agents.link.servers import start_servers;"
         "s = start_servers([[], []]); print(*(x.pid for x in s), flush=True); time.sleep(60)"],
        stdout=subprocess.PIPE, text=True,
    )
    assert parent.stdout is not None
    pids = [int(p) for p in parent.stdout.readline().split()]
    assert len(pids) == 2 and all(map(_alive, pids))
    parent.kill()  # SIGKILL: no atexit, no finalizers; only PR_SET_PDEATHSIG can save us
    parent.wait()
    deadline = time.monotonic() + 10
    while any(map(_alive, pids)) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(map(_alive, pids))


def test_start_error_quotes_the_server_stderr() -> None:
    with pytest.raises(ServerStartError, match="unknown aircraft 'nope'"):
        start_servers([[], ["--aircraft", "nope"]])
