"""Start, watch, restart with back-off and stop every process of a run.

Each child runs in its own process group (so a stop reaches its children too) and gets
``PR_SET_PDEATHSIG`` = SIGKILL, so even a ``kill -9`` of the supervisor leaves no orphan. Output
(stdout and stderr merged) goes line by line to the child's log file; a child may announce
readiness with a line starting with ``ready_prefix`` (fdm_server prints ``READY {json}``).

The supervisor is driven by ``tick()`` from one thread, the one that created it: Linux delivers
the parent-death signal when the *thread* that forked the child exits, so every start and restart
must happen on a thread that lives as long as the run (the main thread).
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from agents.link.process_lifetime import die_with_parent_killed


class StartError(RuntimeError):
    """A child exited or stayed silent before it was ready; the message says why in one line."""


class Interrupted(StartError):
    """The supervisor's owner asked to stop (a signal) while a child was starting."""


@dataclass(frozen=True)
class ProcessSpec:
    """How to run one child."""

    name: str
    argv: tuple[str, ...]
    log_path: Path
    ready_prefix: str | None = None
    """Wait for a stdout line starting with this before the child counts as started."""
    ready_timeout_s: float = 30.0
    restart: bool = True
    env: tuple[tuple[str, str], ...] = ()
    """Extra environment variables."""
    pass_fds: tuple[int, ...] = ()
    """File descriptors the child inherits (sockets the supervisor's owner bound and keeps)."""


@dataclass(frozen=True)
class Backoff:
    """Restart policy: delays grow ``initial_s * factor**n`` up to ``max_s``."""

    initial_s: float = 0.5
    factor: float = 2.0
    max_s: float = 8.0
    reset_after_s: float = 15.0
    """A child that ran this long gets its back-off reset."""
    max_restarts: int = 20
    """After this many restarts the child is marked failed and left down."""
    health_grace_s: float = 5.0
    """Health checks start this long after a (re)start."""
    unhealthy_s: float = 3.0
    """A child failing its health check this long is killed (and restarted)."""


@dataclass(frozen=True)
class Event:
    """Something that happened to a child."""

    time_s: float
    name: str
    kind: str
    """started, exited, unhealthy, restarting, failed, stopped."""
    detail: str = ""


HealthCheck = Callable[[], bool]


@dataclass
class Child:
    """A supervised child and its bookkeeping."""

    spec: ProcessSpec
    health: HealthCheck | None
    respawn: Callable[[], ProcessSpec] | None = None
    """Builds the spec of each restart (e.g. from the aircraft's last known state)."""
    proc: subprocess.Popen[bytes] | None = None
    state: str = "stopped"
    """running, backoff, failed, stopped."""
    restarts: int = 0
    started_at: float = 0.0
    restart_at: float = 0.0
    delay_s: float = 0.0
    unhealthy_since: float | None = None
    ready_line: str = ""
    tail: deque[str] = field(default_factory=lambda: deque(maxlen=20))

    @property
    def pid(self) -> int | None:
        """Pid of the current process, if one runs."""
        return self.proc.pid if self.proc is not None else None


class Supervisor:
    """Starts children, restarts the ones that die, stops them all."""

    def __init__(self, backoff: Backoff = Backoff(), on_event: Callable[[Event], None] | None = None,
                 on_ready: Callable[[Child], None] | None = None,
                 interrupted: Callable[[], bool] | None = None) -> None:
        """``on_ready(child)`` runs on a child's reader thread the moment its ready line arrives (before
        ``start`` returns); ``interrupted()`` true makes a start in progress raise ``Interrupted``."""
        self.backoff = backoff
        self.on_event = on_event
        self.on_ready = on_ready
        self.interrupted = interrupted
        self.children: dict[str, Child] = {}
        self.events: list[Event] = []
        self._lock = threading.Lock()

    # -- start -------------------------------------------------------------------------------

    def start(self, spec: ProcessSpec, health: HealthCheck | None = None,
              respawn: Callable[[], ProcessSpec] | None = None) -> Child:
        """Start a child and wait until it is ready; raises ``StartError`` if it is not.

        ``health`` is polled while it runs (False for ``unhealthy_s`` gets it killed and restarted);
        ``respawn`` gives the spec of every restart (default: the same spec again).
        """
        return self.start_many([(spec, health, respawn)])[0]

    def start_many(self, items: list[tuple[ProcessSpec, HealthCheck | None, Callable[[], ProcessSpec] | None]]
                   ) -> list[Child]:
        """Start several children at once, then wait until every one is ready (``StartError`` if not).

        They load in parallel (JSBSim start-up and trim take most of a second each), so a big swarm
        is up in about the time of its slowest member.
        """
        children = [Child(spec=spec, health=health, respawn=respawn) for spec, health, respawn in items]
        for child in children:
            self.children[child.spec.name] = child
        waits = [(child, self._spawn(child)) for child in children]
        for child, ready in waits:
            self._ready(child, ready)
        return children

    def _launch(self, child: Child) -> None:
        self._ready(child, self._spawn(child))

    def _ready(self, child: Child, ready: threading.Event) -> None:
        assert child.proc is not None
        if child.spec.ready_prefix is not None:
            self._wait_ready(child, child.proc, ready)
        child.started_at = time.monotonic()
        self._emit(child.spec.name, "started", f"pid {child.proc.pid}")

    def _spawn(self, child: Child) -> threading.Event:
        spec = child.spec
        spec.log_path.parent.mkdir(parents=True, exist_ok=True)
        log = open(spec.log_path, "ab")  # noqa: SIM115 - owned by the reader thread
        env = {**os.environ, "PYTHONUNBUFFERED": "1", **dict(spec.env)}
        try:
            proc = subprocess.Popen(
                spec.argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                env=env, process_group=0, preexec_fn=die_with_parent_killed, close_fds=True,
                pass_fds=spec.pass_fds,
            )
        except OSError as exc:
            log.close()
            child.state = "failed"
            raise StartError(f"{spec.name}: cannot run {spec.argv[0]}: {exc.strerror or exc}") from None
        child.proc, child.state, child.started_at = proc, "running", time.monotonic()
        child.unhealthy_since, child.ready_line = None, ""
        ready = threading.Event()
        threading.Thread(target=self._pump, args=(child, proc, log, ready), daemon=True,
                         name=f"log-{spec.name}").start()
        return ready

    def _wait_ready(self, child: Child, proc: subprocess.Popen[bytes], ready: threading.Event) -> None:
        deadline = time.monotonic() + child.spec.ready_timeout_s
        while not ready.wait(0.05):
            if self.interrupted is not None and self.interrupted():
                self._kill_group(proc)
                child.state = "stopped"
                raise Interrupted(f"{child.spec.name}: stopped while starting")
            if proc.poll() is not None:
                ready.wait(0.5)  # let the reader drain the last lines
                if ready.is_set():
                    break
                self._kill_group(proc)
                child.state = "stopped"
                raise StartError(f"{child.spec.name} exited with code {proc.returncode}: "
                                 f"{self.last_words(child)}")
            if time.monotonic() > deadline:
                self._kill_group(proc)
                child.state = "stopped"
                raise StartError(f"{child.spec.name} not ready after {child.spec.ready_timeout_s:g} s: "
                                 f"{self.last_words(child)}")

    def _pump(self, child: Child, proc: subprocess.Popen[bytes], log: IO[bytes],
              ready: threading.Event) -> None:
        assert proc.stdout is not None
        prefix = child.spec.ready_prefix
        with log:
            for raw in proc.stdout:
                log.write(raw)
                log.flush()
                line = raw.decode("utf-8", "replace").rstrip()
                child.tail.append(line)
                if prefix is not None and not ready.is_set() and line.startswith(prefix):
                    child.ready_line = line
                    if self.on_ready is not None:
                        self.on_ready(child)
                    ready.set()

    @staticmethod
    def last_words(child: Child) -> str:
        """The child's most telling recent output line (an error line if there is one)."""
        prefix = child.spec.ready_prefix
        lines = [line for line in child.tail if line.strip() and not (prefix and line.startswith(prefix))]
        errors = [line for line in lines if "error" in line.lower()]
        return (errors or lines or ["(no output)"])[-1]

    # -- watch -------------------------------------------------------------------------------

    def tick(self, now: float | None = None) -> None:
        """Reap dead children, run health checks, restart children whose back-off has elapsed."""
        now = time.monotonic() if now is None else now
        for child in list(self.children.values()):
            if child.state == "running":
                self._check_running(child, now)
            elif child.state == "backoff" and now >= child.restart_at:
                self._restart(child)

    def _check_running(self, child: Child, now: float) -> None:
        assert child.proc is not None
        code = child.proc.poll()
        if code is None:
            code = self._check_health(child, now)
            if code is None:
                return
        self._emit(child.spec.name, "exited", f"code {code}: {self.last_words(child)}")
        self._kill_group(child.proc)  # whatever it left behind in its group
        if not child.spec.restart:
            child.state = "stopped"
            return
        if child.restarts >= self.backoff.max_restarts:
            child.state = "failed"
            self._emit(child.spec.name, "failed", f"gave up after {child.restarts} restarts")
            return
        b = self.backoff
        ran_s = now - child.started_at
        child.delay_s = b.initial_s if ran_s >= b.reset_after_s or child.delay_s == 0 else \
            min(b.max_s, child.delay_s * b.factor)
        child.state, child.restart_at = "backoff", now + child.delay_s
        self._emit(child.spec.name, "restarting", f"in {child.delay_s:.1f} s")

    def _check_health(self, child: Child, now: float) -> int | None:
        """None while healthy; the exit code after killing a child that stayed unhealthy."""
        assert child.proc is not None
        if child.health is None or now - child.started_at < self.backoff.health_grace_s:
            return None
        if child.health():
            child.unhealthy_since = None
            return None
        if child.unhealthy_since is None:
            child.unhealthy_since = now
        if now - child.unhealthy_since < self.backoff.unhealthy_s:
            return None
        bad_s = now - child.unhealthy_since
        self._emit(child.spec.name, "unhealthy", f"failing health check for {bad_s:.1f} s")
        self._kill_group(child.proc)
        return child.proc.wait()

    def _restart(self, child: Child) -> None:
        child.restarts += 1
        if child.respawn is not None:
            child.spec = child.respawn()
        try:
            self._launch(child)
        except StartError as exc:
            # A failed start counts as a death at once: back off further, or give up.
            self._emit(child.spec.name, "exited", str(exc))
            b = self.backoff
            child.delay_s = min(b.max_s, max(child.delay_s, b.initial_s) * b.factor)
            child.state, child.restart_at = "backoff", time.monotonic() + child.delay_s
            if child.restarts >= b.max_restarts:
                child.state = "failed"
                self._emit(child.spec.name, "failed", f"gave up after {child.restarts} restarts")

    # -- stop --------------------------------------------------------------------------------

    def stop_all(self, timeout_s: float = 5.0) -> None:
        """SIGTERM every child's group (last started first), then SIGKILL what is left."""
        live = [c for c in reversed(list(self.children.values())) if c.proc is not None]
        for child in live:
            assert child.proc is not None
            child.state = "stopped"
            self._signal_group(child.proc, signal.SIGTERM)
        deadline = time.monotonic() + timeout_s
        for child in live:
            assert child.proc is not None
            with contextlib.suppress(subprocess.TimeoutExpired):
                child.proc.wait(max(0.0, deadline - time.monotonic()))
            self._kill_group(child.proc)
            self._emit(child.spec.name, "stopped", f"code {child.proc.returncode}")

    def restarts(self) -> dict[str, int]:
        """Restart count per child name."""
        return {name: c.restarts for name, c in self.children.items()}

    def failed(self) -> list[str]:
        """Names of children that were given up on."""
        return [name for name, c in self.children.items() if c.state == "failed"]

    @staticmethod
    def _signal_group(proc: subprocess.Popen[bytes], sig: signal.Signals) -> None:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, sig)

    def _kill_group(self, proc: subprocess.Popen[bytes]) -> None:
        self._signal_group(proc, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(5.0)

    def note(self, name: str, kind: str, detail: str) -> None:
        """Record an event the owner of the run observed (a stall, the release), beside the children's."""
        self._emit(name, kind, detail)

    def _emit(self, name: str, kind: str, detail: str) -> None:
        event = Event(time.time(), name, kind, detail)
        with self._lock:
            self.events.append(event)
        if self.on_event is not None:
            self.on_event(event)
