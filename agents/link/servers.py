"""Start fdm_server processes on free loopback ports and make sure none outlives its parent.

``start_server`` launches ``python -m fdm_server`` with ``--listen 127.0.0.1:0 --mgmt 127.0.0.1:0``
(unless the arguments name their own addresses), reads the one ``READY {json}`` line the server
prints (with a timeout; on failure the error quotes the server's stderr tail) and returns a
``ServerProcess`` holding the actual addresses::

    with start_server(["--alt-ft", "4000"]) as server:
        client = LockstepClient(server.ctrl_addr, server.mgmt_addr)

Never orphaned: each child gets ``PR_SET_PDEATHSIG = SIGTERM`` on Linux (the kernel stops it when
the parent dies, even by SIGKILL; note that this fires when the *thread* that started it exits, so
start servers from a long-lived thread), it stays in the parent's session, and an ``atexit`` hook
plus a per-object finalizer stop whatever is still running.
"""

from __future__ import annotations

import atexit
import json
import os
import select
import signal
import subprocess
import sys
import tempfile
import time
import weakref
from collections.abc import Sequence
from dataclasses import fields
from pathlib import Path
from typing import IO, Any

from agents.link.process_lifetime import die_with_parent
from fdm_server.config import Addr, ServerConfig, format_addr, parse_addr

_LIVE: weakref.WeakSet[ServerProcess] = weakref.WeakSet()


class ServerStartError(RuntimeError):
    """The server did not print READY in time, or exited; the message includes its stderr tail."""


READY_TIMEOUT_S = 120.0
"""How long ``start_server(s)`` waits for a server's READY line. A server that fails to start exits
and is reported at once (its stderr tail in the error), so this bounds only a server that hangs.
Starting Python and JSBSim usually takes 1-2 s, but on a 2-core machine at load 10 (two training
runs and the test suite) a restarted Ray worker's server printed nothing for 30 s."""


def config_to_args(config: ServerConfig) -> list[str]:
    """Command-line arguments that reproduce ``config`` (``python -m fdm_server`` options)."""
    ic = config.ic
    args = [
        "--aircraft", config.aircraft,
        "--lat-deg", repr(ic.lat_deg), "--lon-deg", repr(ic.lon_deg), "--alt-ft", repr(ic.alt_ft),
        "--heading-deg", repr(ic.heading_deg), "--speed-kt", repr(ic.speed_kt),
        "--trim" if ic.trim else "--no-trim",
        "--listen", format_addr(config.listen), "--mgmt", format_addr(config.mgmt_addr),
        "--ctrls-protocol", str(config.ctrls_protocol), "--state-protocol", str(config.state_protocol),
        "--mode", config.mode, "--physics-hz", repr(config.physics_hz),
        "--frames-per-step", str(config.frames_per_step), "--state-hz", repr(config.state_hz),
        "--callsign", config.callsign, "--model-path", config.model_path,
        "--on-silence", config.on_silence, "--silence-timeout-s", repr(config.silence_timeout_s),
        "--seed", str(config.seed),
    ]
    for flag, addrs in (("--state-to", config.state_to), ("--native-fdm-to", config.native_fdm_to),
                        ("--mp-to", config.mp_to)):
        for addr in addrs:
            args += [flag, format_addr(addr)]
    for net in config.allow:
        args += ["--allow", net]
    for net in config.mgmt_allow:
        args += ["--mgmt-allow", net]
    if config.owner_timeout_s is not None:
        args += ["--owner-timeout-s", repr(config.owner_timeout_s)]
    if config.jsbsim_root is not None:
        args += ["--jsbsim-root", str(config.jsbsim_root)]
    return args


class ServerProcess:
    """A running ``python -m fdm_server`` child; a context manager that stops it on exit."""

    def __init__(self, proc: subprocess.Popen[bytes], stderr: IO[bytes], ready: dict[str, Any]) -> None:
        self.proc = proc
        self._stderr = stderr
        self.ready = ready
        """The READY line's JSON: ctrl, mgmt, pid, mode, aircraft."""
        self.ctrl_addr: Addr = parse_addr(ready["ctrl"])
        self.mgmt_addr: Addr = parse_addr(ready["mgmt"])
        self.hosted: list[tuple[Addr, Addr]] = [
            (parse_addr(h["ctrl"]), parse_addr(h["mgmt"])) for h in ready.get("hosted", [ready])]
        """(controls, management) address of every aircraft the process serves (``--aircraft-count``)."""
        self.pid: int = proc.pid
        self.mode: str = ready.get("mode", "")
        self._finalizer = weakref.finalize(self, _terminate, proc, stderr)
        _LIVE.add(self)

    def stderr_tail(self, lines: int = 20) -> str:
        """The last ``lines`` lines the server wrote to stderr."""
        return _tail(self._stderr, lines)

    def poll(self) -> int | None:
        """Exit code, or None while running."""
        return self.proc.poll()

    def stop(self, timeout_s: float = 5.0) -> int:
        """SIGTERM, wait up to ``timeout_s``, then SIGKILL; returns the exit code."""
        code = _terminate(self.proc, None, timeout_s)
        return code

    def close(self) -> None:
        """Stop the server and release its stderr file."""
        self.stop()
        self._finalizer()

    def __enter__(self) -> ServerProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"<ServerProcess pid={self.pid} ctrl={self.ready['ctrl']} mgmt={self.ready['mgmt']}>"


def _terminate(proc: subprocess.Popen[bytes], stderr: IO[bytes] | None, timeout_s: float = 5.0) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    if proc.stdout is not None:
        proc.stdout.close()
    if stderr is not None:
        stderr.close()
    return proc.returncode


def _tail(stream: IO[bytes], lines: int) -> str:
    try:
        stream.seek(0)
        text = stream.read().decode("utf-8", "replace")
    except (OSError, ValueError):
        return ""
    return "\n".join(text.splitlines()[-lines:])


def _has_flag(args: Sequence[str], flag: str) -> bool:
    return any(a == flag or a.startswith(flag + "=") for a in args)


def start_server(
    config_or_args: ServerConfig | Sequence[str] | None = None,
    *,
    mode: str | None = None,
    ephemeral: bool = True,
    ready_timeout_s: float = READY_TIMEOUT_S,
    python: str = sys.executable,
    cwd: str | Path | None = None,
) -> ServerProcess:
    """Launch one server and wait for its READY line.

    ``config_or_args``: a ``ServerConfig``, a list of ``python -m fdm_server`` arguments, or None
    (all defaults). ``mode`` overrides the config's / arguments' mode when given (default:
    lockstep). With ``ephemeral`` (the default) the controls and management ports are ephemeral
    on 127.0.0.1 unless the arguments name ``--listen`` / ``--mgmt`` themselves (a config's
    addresses are replaced). Raises ``ServerStartError`` with the server's stderr tail.
    """
    return start_servers([config_or_args], mode=mode, ephemeral=ephemeral, ready_timeout_s=ready_timeout_s,
                         python=python, cwd=cwd)[0]


def start_servers(
    configs_or_args: Sequence[ServerConfig | Sequence[str] | None],
    *,
    mode: str | None = None,
    ephemeral: bool = True,
    ready_timeout_s: float = READY_TIMEOUT_S,
    python: str = sys.executable,
    cwd: str | Path | None = None,
) -> list[ServerProcess]:
    """Launch several servers at once (they load JSBSim in parallel), then wait for every READY.

    Same arguments as ``start_server``, one entry per server. If any fails, all are stopped and
    ``ServerStartError`` names the failing one.
    """
    launched = [_launch(_server_args(c, mode, ephemeral), python, cwd) for c in configs_or_args]
    started: list[ServerProcess] = []
    try:
        for proc, stderr, args in launched:
            started.append(_await_ready(proc, stderr, args, ready_timeout_s))
    except ServerStartError:
        for server in started:
            server.close()
        for proc, stderr, _ in launched[len(started) + 1:]:
            _terminate(proc, stderr, 2.0)
        raise
    return started


def _server_args(config_or_args: ServerConfig | Sequence[str] | None, mode: str | None,
                 ephemeral: bool) -> list[str]:
    if isinstance(config_or_args, ServerConfig):
        config = config_or_args
        if ephemeral:
            config = _replace(config, listen=(config.listen[0], 0), mgmt=(config.listen[0], 0))
        if mode is not None:
            config = _replace(config, mode=mode)
        return config_to_args(config)
    args = list(config_or_args or [])
    if ephemeral and not _has_flag(args, "--listen"):
        args += ["--listen", "127.0.0.1:0"]
    if ephemeral and not _has_flag(args, "--mgmt"):
        args += ["--mgmt", "127.0.0.1:0"]
    if mode is not None:
        args += ["--mode", mode]  # argparse: the last occurrence wins
    return args


def _launch(args: list[str], python: str, cwd: str | Path | None
            ) -> tuple[subprocess.Popen[bytes], IO[bytes], list[str]]:
    stderr = tempfile.TemporaryFile(prefix="fdm_server-stderr-")
    proc = subprocess.Popen(
        [python, "-m", "fdm_server", *args],
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=stderr,
        start_new_session=False, preexec_fn=die_with_parent if sys.platform == "linux" else None,
        cwd=cwd, env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    return proc, stderr, args


def _await_ready(proc: subprocess.Popen[bytes], stderr: IO[bytes], args: list[str],
                 timeout_s: float) -> ServerProcess:
    try:
        ready = _read_ready(proc, timeout_s)
    except ServerStartError as exc:
        _terminate(proc, None, 2.0)
        tail = _tail(stderr, 20)
        stderr.close()
        raise ServerStartError(f"{exc}; command: {' '.join(args)}; stderr:\n{tail}") from None
    return ServerProcess(proc, stderr, ready)


def _replace(config: ServerConfig, **changes: Any) -> ServerConfig:
    values = {f.name: getattr(config, f.name) for f in fields(config)}
    values.update(changes)
    return ServerConfig(**values)


def _read_ready(proc: subprocess.Popen[bytes], timeout_s: float) -> dict[str, Any]:
    assert proc.stdout is not None
    fd = proc.stdout.fileno()
    deadline = time.monotonic() + timeout_s
    buffer = b""
    while b"\n" not in buffer:
        left = deadline - time.monotonic()
        if left <= 0:
            raise ServerStartError(f"fdm_server printed no READY line within {timeout_s} s")
        ready, _, _ = select.select([fd], [], [], left)
        if not ready:
            continue
        chunk = os.read(fd, 4096)
        if not chunk:
            code = proc.wait()
            raise ServerStartError(f"fdm_server exited with code {code} before READY")
        buffer += chunk
    line = buffer.split(b"\n", 1)[0].decode("utf-8", "replace")
    if not line.startswith("READY "):
        raise ServerStartError(f"fdm_server's first line is not READY: {line[:200]!r}")
    try:
        ready_info: dict[str, Any] = json.loads(line[len("READY "):])
    except ValueError:
        raise ServerStartError(f"fdm_server's READY line is not JSON: {line[:200]!r}") from None
    return ready_info


@atexit.register
def _stop_all() -> None:
    for server in list(_LIVE):
        server.close()
