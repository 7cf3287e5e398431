"""The supervisor with real child processes: readiness, restart with back-off, health kills, shutdown."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from testbed.run.supervisor import Backoff, Event, ProcessSpec, StartError, Supervisor
from tests.procfs import alive

PY = sys.executable


def spec(tmp_path: Path, name: str, code: str, **kw: object) -> ProcessSpec:
    return ProcessSpec(name=name, argv=(PY, "-c", code), log_path=tmp_path / f"{name}.log", **kw)  # type: ignore[arg-type]


def run_ticks(sup: Supervisor, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        sup.tick()
        time.sleep(0.02)


def tick_until(sup: Supervisor, done: object, timeout_s: float = 20.0) -> None:
    """Tick until ``done()``; generous timeouts because a loaded machine starts interpreters slowly."""
    deadline = time.monotonic() + timeout_s
    while not done():  # type: ignore[operator]
        assert time.monotonic() < deadline, "timed out"
        run_ticks(sup, 0.05)


READY = "import time; print('READY {\"x\": 1}', flush=True); time.sleep(60)"


def test_ready_line_is_waited_for_and_output_logged(tmp_path: Path) -> None:
    sup = Supervisor()
    try:
        code = "import time; print('loading', flush=True); time.sleep(0.3); " + READY
        child = sup.start(spec(tmp_path, "srv", code, ready_prefix="READY "))
        assert child.ready_line == 'READY {"x": 1}'
        assert child.pid is not None and alive(child.pid)
        assert "loading" in (tmp_path / "srv.log").read_text()
    finally:
        sup.stop_all()
    assert not alive(child.pid)


def test_child_that_fails_to_start_gives_its_error_line(tmp_path: Path) -> None:
    sup = Supervisor()
    code = "import sys; print('fdm_server: error: port 5500 is taken', file=sys.stderr); sys.exit(2)"
    with pytest.raises(StartError, match=r"srv exited with code 2: fdm_server: error: port 5500 is taken"):
        sup.start(spec(tmp_path, "srv", code, ready_prefix="READY "))
    with pytest.raises(StartError, match=r"not ready after 0.5 s"):
        sup.start(spec(tmp_path, "mute", "import time; time.sleep(30)", ready_prefix="READY ",
                       ready_timeout_s=0.5))
    sup.stop_all()


def test_dying_child_is_restarted_with_growing_back_off(tmp_path: Path) -> None:
    events: list[Event] = []
    policy = Backoff(initial_s=0.2, factor=2.0, max_s=0.8, reset_after_s=30.0)
    sup = Supervisor(policy, on_event=events.append)
    try:
        sup.start(spec(tmp_path, "flaky", "import time; time.sleep(0.1)"))
        tick_until(sup, lambda: sup.restarts()["flaky"] >= 3)
        delays = [float(e.detail.split()[1]) for e in events if e.kind == "restarting"]
        assert sup.restarts()["flaky"] >= 3
        assert delays[:4] == [0.2, 0.4, 0.8, 0.8][: len(delays[:4])]
        assert len(delays) >= 3
    finally:
        sup.stop_all()


def test_killed_child_comes_back_with_a_new_pid(tmp_path: Path) -> None:
    sup = Supervisor(Backoff(initial_s=0.1))
    try:
        child = sup.start(spec(tmp_path, "srv", READY, ready_prefix="READY "))
        first = child.pid
        assert first is not None
        os.kill(first, signal.SIGKILL)
        tick_until(sup, lambda: child.restarts == 1 and child.state == "running")
        assert child.state == "running" and child.restarts == 1
        assert child.pid is not None and child.pid != first and alive(child.pid)
    finally:
        sup.stop_all()


def test_child_failing_its_health_check_is_killed_and_restarted(tmp_path: Path) -> None:
    healthy = {"ok": True}
    sup = Supervisor(Backoff(initial_s=0.1, health_grace_s=0.2, unhealthy_s=0.3))
    try:
        child = sup.start(spec(tmp_path, "srv", READY, ready_prefix="READY "), health=lambda: healthy["ok"])
        first = child.pid
        run_ticks(sup, 0.6)
        assert child.pid == first  # healthy: left alone
        healthy["ok"] = False
        tick_until(sup, lambda: child.restarts == 1)
        healthy["ok"] = True
        run_ticks(sup, 0.3)
        assert child.restarts == 1 and child.pid != first
        assert first is not None and not alive(first)
        assert any(e.kind == "unhealthy" for e in sup.events)
    finally:
        sup.stop_all()


def test_gives_up_after_max_restarts(tmp_path: Path) -> None:
    sup = Supervisor(Backoff(initial_s=0.05, max_s=0.05, max_restarts=2))
    sup.start(spec(tmp_path, "dies", "raise SystemExit(3)"))
    tick_until(sup, sup.failed)
    assert sup.failed() == ["dies"] and sup.restarts()["dies"] == 2
    sup.stop_all()


def test_stop_all_ends_children_and_grandchildren(tmp_path: Path) -> None:
    sup = Supervisor()
    # The child starts a grandchild that ignores SIGTERM; the group SIGKILL must still reach it.
    code = ("import subprocess, sys, time; "
            "g = subprocess.Popen([sys.executable, '-c', "
            "'import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); time.sleep(60)']); "
            "print('READY', g.pid, flush=True); time.sleep(60)")
    child = sup.start(spec(tmp_path, "parent", code, ready_prefix="READY"))
    grandchild = int(child.ready_line.split()[1])
    assert alive(grandchild)
    t0 = time.monotonic()
    sup.stop_all(timeout_s=1.0)
    assert time.monotonic() - t0 < 30.0  # the SIGKILL after 1 s, not the grandchild's 60 s sleep
    assert child.pid is not None and not alive(child.pid)
    deadline = time.monotonic() + 30.0  # a deadline for a busy machine
    while alive(grandchild) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not alive(grandchild)
    assert [e.kind for e in sup.events][-1] == "stopped"


def test_children_die_with_a_killed_supervisor(tmp_path: Path) -> None:
    script = (
        "import sys, time; from pathlib import Path; from testbed.run.supervisor import *; "
        "s = Supervisor(); "
        f"c = s.start(ProcessSpec('k', (sys.executable, '-c', {READY!r}), Path({str(tmp_path / 'k.log')!r}), "
        "ready_prefix='READY')); print(c.pid, flush=True); time.sleep(60)"
    )
    boss = subprocess.Popen([PY, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert boss.stdout is not None
        pid = int(boss.stdout.readline())
        assert alive(pid)
        boss.kill()  # SIGKILL: no cleanup code runs, only PR_SET_PDEATHSIG can end the child
        boss.wait()
        deadline = time.monotonic() + 30.0  # a deadline for a busy machine (the child sleeps 60 s)
        while alive(pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not alive(pid)
    finally:
        boss.kill()
        boss.wait()
