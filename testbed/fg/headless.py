"""Run a real FlightGear 2020.3 headless: Xvfb + dbus, private FG_HOME, telnet property access.

The recipe (see README, "FlightGear (headless, conformance)")::

    FG_HOME=DIR dbus-run-session -- xvfb-run -a -s "-screen 0 640x480x24" /usr/games/fgfs --fdm=null ...

* ``dbus-run-session`` gives fgfs a session bus (without one it aborts at start).
* The first start with a fresh ``FG_HOME`` builds the navigation cache (``navdata_2020_3.cache``):
  about 25 s on an idle machine, up to two minutes on a loaded one. Later starts with the same
  ``FG_HOME`` take seconds, so reuse one ``FG_HOME`` for a whole test session (never run two
  FlightGears on one ``FG_HOME`` at once; ``--ignore-autosave`` keeps runs independent).
* The whole tree (dbus-daemon, xvfb-run, Xvfb, fgfs) lives in its own process group, which
  ``stop()`` terminates (SIGTERM, then SIGKILL) and waits for, so nothing is left behind.
* Properties are read and written through FlightGear's telnet property server
  (``--telnet=socket,bi,HZ,127.0.0.1,PORT,tcp``): ``get /path`` answers ``/path = 'value' (type)``.
* Ready means: the property server answers and ``/sim/signals/fdm-initialized`` is true.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import socket
import subprocess
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType

from testbed.fg.ports import free_port

APT_PACKAGES = {"fgfs": "flightgear", "xvfb-run": "xvfb", "xauth": "xauth", "dbus-run-session": "dbus"}
READY_PROPERTY = "/sim/signals/fdm-initialized"
DEFAULT_FGFS = "/usr/games/fgfs"

# Options that keep a headless FlightGear light on a shared 2-core machine; all exist in 2020.3.
LIGHT_OPTIONS: tuple[str, ...] = (
    "--disable-sound",
    "--disable-splash-screen",
    "--disable-terrasync",
    "--disable-ai-traffic",
    "--disable-real-weather-fetch",
    "--disable-random-objects",
    "--disable-random-vegetation",
    "--disable-random-buildings",
    "--disable-hud",
    "--ignore-autosave",
    "--timeofday=noon",
    # No AI scenario: the default nimitz_demo loads a carrier near KSFO and stalls the sim for
    # seconds ("none" names no scenario file; /sim/ai/scenarios-enabled=false does not stop it).
    # The AI subsystem itself stays on: multiplayer aircraft are AI models.
    "--prop:string:/sim/ai/scenario=none",
)


class FlightGearError(RuntimeError):
    """FlightGear failed to start, died, or its property server misbehaved."""


class FlightGearNotFound(FlightGearError):
    """A program the headless recipe needs (fgfs, xvfb-run, xauth, dbus-run-session) is missing."""

    def __init__(self, missing: list[str]) -> None:
        packages = " ".join(sorted({APT_PACKAGES[name] for name in missing}))
        super().__init__(
            f"FlightGear headless needs {', '.join(missing)}, not found on PATH (or /usr/games). "
            f"Install with: sudo apt-get install -y {packages}"
        )
        self.missing = missing


def find_programs(fgfs: str = DEFAULT_FGFS) -> dict[str, str]:
    """Absolute paths of fgfs, xvfb-run, xauth and dbus-run-session; FlightGearNotFound if any lack.

    Programs are looked up on $PATH plus /usr/games (where Debian puts fgfs); an explicit ``fgfs``
    path other than the default is used as given, with no fallback.
    """
    search = os.pathsep.join([os.environ.get("PATH", ""), "/usr/games"])
    found: dict[str, str] = {}
    missing: list[str] = []
    for name in APT_PACKAGES:
        if name == "fgfs":
            path = shutil.which(fgfs, path=search) or (
                shutil.which("fgfs", path=search) if fgfs == DEFAULT_FGFS else None
            )
        else:
            path = shutil.which(name, path=search)
        if path is None:
            missing.append(name)
        else:
            found[name] = path
    if missing:
        raise FlightGearNotFound(missing)
    return found


@dataclass(frozen=True)
class FlightGearConfig:
    """How to start one headless FlightGear."""

    fg_home: Path
    """Private FG_HOME; reuse it across starts of one session to skip the navigation-cache build."""
    fdm: str = "null"
    """``null`` (driven from outside), ``jsb`` (FlightGear's own JSBSim), ..."""
    aircraft: str = "ufo"
    airport: str | None = "KSFO"
    options: tuple[str, ...] = ()
    """Further fgfs options, passed verbatim (channels, ``--prop:...``, ``--lat=...``)."""
    data_dirs: tuple[Path, ...] = ()
    """Extra data directories (``--data=DIR``), searched before FG_ROOT, e.g. one with Protocol/*.xml."""
    telnet_port: int = 0
    """Property-server port; 0 picks a free one."""
    telnet_hz: int = 60
    geometry: tuple[int, int] = (320, 240)
    max_fps: int = 30
    """Frame-rate throttle (``/sim/frame-rate-throttle-hz``); channels run once per frame at most."""
    fgfs: str = DEFAULT_FGFS
    fg_root: Path | None = None
    startup_timeout_s: float = 300.0
    log_path: Path | None = None
    """Where fgfs's stdout/stderr go; default ``fg_home/../fgfs-<port>.log``."""
    light: bool = True
    """Add LIGHT_OPTIONS."""


@dataclass
class _Telnet:
    """A prompt-mode client of FlightGear's property server: one command, one reply ending in ``/> ``."""

    sock: socket.socket
    buffer: bytes = field(default=b"")

    def command(self, line: str, timeout_s: float = 30.0) -> str:
        if "\n" in line or "\r" in line:
            raise ValueError(f"a property-server command cannot hold a line break: {line!r}")
        self.sock.settimeout(timeout_s)
        self.sock.sendall(line.encode() + b"\r\n")
        while b"/> " not in self.buffer:
            chunk = self.sock.recv(65536)
            if not chunk:
                raise FlightGearError(f"property server closed the connection during {line!r}")
            self.buffer += chunk
        reply, _, self.buffer = self.buffer.partition(b"/> ")
        return reply.decode("utf-8", errors="replace")


_GET_REPLY = re.compile(r"^(?P<path>.*?) = '(?P<value>.*)' \((?P<type>[\w-]+)\)\s*$", re.DOTALL)


class FlightGear:
    """One headless FlightGear process tree. Use as a context manager, or start()/stop()."""

    def __init__(self, config: FlightGearConfig) -> None:
        self.config = config
        self.programs = find_programs(config.fgfs)
        self.telnet_port = config.telnet_port or free_port(udp=False)
        self.process: subprocess.Popen[bytes] | None = None
        self._telnet: _Telnet | None = None
        self.log_path = config.log_path or config.fg_home.parent / f"fgfs-{self.telnet_port}.log"
        self.startup_s: float | None = None

    # -- command line -------------------------------------------------------------------------
    def fgfs_options(self) -> list[str]:
        """The fgfs options (without the Xvfb/dbus wrapper)."""
        c = self.config
        opts = [f"--fdm={c.fdm}", f"--aircraft={c.aircraft}"]
        if c.airport:
            opts.append(f"--airport={c.airport}")
        if c.fg_root is not None:
            opts.append(f"--fg-root={c.fg_root}")
        if c.light:
            opts += LIGHT_OPTIONS
        opts += [
            f"--geometry={c.geometry[0]}x{c.geometry[1]}",
            f"--prop:double:/sim/frame-rate-throttle-hz={c.max_fps}",
            f"--telnet=socket,bi,{c.telnet_hz},127.0.0.1,{self.telnet_port},tcp",
        ]
        opts += [f"--data={d}" for d in c.data_dirs]
        return opts + list(c.options)

    def command(self) -> list[str]:
        """The full command: dbus-run-session -- xvfb-run ... fgfs OPTIONS."""
        w, h = self.config.geometry
        p = self.programs
        return [
            p["dbus-run-session"],
            "--",
            p["xvfb-run"],
            "-a",
            "-s",
            f"-screen 0 {w}x{h}x24",
            p["fgfs"],
            *self.fgfs_options(),
        ]

    # -- lifecycle ----------------------------------------------------------------------------
    def start(self) -> FlightGear:
        """Start FlightGear and wait until it is ready (FlightGearError with the log tail if not)."""
        if self.process is not None:
            raise FlightGearError("this FlightGear is already started")
        self.config.fg_home.mkdir(parents=True, exist_ok=True)
        env = dict(os.environ, FG_HOME=str(self.config.fg_home))
        t0 = time.monotonic()
        with open(self.log_path, "wb") as log:
            # start_new_session: own process group, so stop() reaches Xvfb and dbus-daemon too.
            self.process = subprocess.Popen(
                self.command(),
                env=env,
                stdout=log,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                start_new_session=True,
            )
        try:
            self._wait_ready(t0 + self.config.startup_timeout_s)
        except BaseException:
            self.stop()
            raise
        self.startup_s = time.monotonic() - t0
        return self

    def _check_alive(self) -> None:
        assert self.process is not None
        if self.process.poll() is not None:
            raise FlightGearError(
                f"fgfs exited with code {self.process.returncode} during start-up; "
                f"log {self.log_path}:\n{self.log_tail()}"
            )

    def _wait_ready(self, deadline: float) -> None:
        while time.monotonic() < deadline:
            self._check_alive()
            client = self._telnet or self._connect()
            self._telnet = client
            if client is not None:
                try:
                    if self.get(READY_PROPERTY) == "true":
                        return
                except (OSError, FlightGearError):
                    # the server can drop an early connection while FlightGear initialises: reconnect
                    client.sock.close()
                    self._telnet = None
            time.sleep(0.5)
        raise FlightGearError(
            f"FlightGear not ready after {self.config.startup_timeout_s:.0f} s "
            f"({READY_PROPERTY} never true); log {self.log_path}:\n{self.log_tail()}"
        )

    def _connect(self) -> _Telnet | None:
        try:
            sock = socket.create_connection(("127.0.0.1", self.telnet_port), timeout=2.0)
        except OSError:
            return None
        return _Telnet(sock)

    def stop(self, timeout_s: float = 15.0) -> None:
        """SIGTERM the whole process group, SIGKILL what is left after ``timeout_s``; wait for all."""
        if self._telnet is not None:
            self._telnet.sock.close()
            self._telnet = None
        if self.process is None:
            return
        pgid = self.process.pid
        _signal_group(pgid, signal.SIGTERM)
        if not _wait_group(self.process, pgid, timeout_s):
            _signal_group(pgid, signal.SIGKILL)
            _wait_group(self.process, pgid, 5.0)
        self.process = None

    def __enter__(self) -> FlightGear:
        return self.start()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop()

    def log_tail(self, lines: int = 30) -> str:
        try:
            text = self.log_path.read_text(errors="replace")
        except OSError:
            return "(no log)"
        return "\n".join(text.splitlines()[-lines:])

    # -- properties ---------------------------------------------------------------------------
    def _client(self) -> _Telnet:
        if self._telnet is None:
            raise FlightGearError("FlightGear is not running (call start())")
        return self._telnet

    def command_line(self, line: str) -> str:
        """Send one raw property-server command and return its reply (prompt stripped)."""
        return self._client().command(line)

    def get(self, path: str) -> str:
        """The property's value as FlightGear prints it ('' for a missing or empty node)."""
        reply = self.command_line(f"get {path}")
        match = _GET_REPLY.match(reply)
        if match is None:
            raise FlightGearError(f"unexpected property-server reply to 'get {path}': {reply!r}")
        return match.group("value")

    def get_float(self, path: str) -> float:
        text = self.get(path)
        try:
            return float(text)
        except ValueError:
            raise FlightGearError(f"property {path} is {text!r}, not a number") from None

    def get_bool(self, path: str) -> bool:
        return self.get(path) in ("true", "1")

    def set(self, path: str, value: float | int | bool | str) -> None:
        """Set a property with the matching typed setter (setb/seti/setd/set)."""
        if isinstance(value, bool):
            verb, text = "setb", "true" if value else "false"
        elif isinstance(value, int):
            verb, text = "seti", str(value)
        elif isinstance(value, float):
            verb, text = "setd", repr(value)
        else:
            verb, text = "set", value
        reply = self.command_line(f"{verb} {path} {text}")
        # set answers "/p = 'v' (type)", setd/setb/seti answer "/p v (type)"; errors answer otherwise.
        if not reply.startswith(path) or not reply.rstrip().endswith(")"):
            raise FlightGearError(f"property server refused '{verb} {path} {text}': {reply!r}")

    def run(self, fgcommand: str) -> None:
        """Run a FlightGear command (fgcommand) such as ``screen-capture``."""
        reply = self.command_line(f"run {fgcommand}")
        if "<completed>" not in reply:
            raise FlightGearError(f"fgcommand {fgcommand!r} failed: {reply!r}")

    def wait_for(self, path: str, want: str, timeout_s: float = 10.0) -> bool:
        """Poll a property until it reads ``want``; True if it did within ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.get(path) == want:
                return True
            time.sleep(0.1)
        return False

    def screenshot(self, directory: Path, timeout_s: float = 15.0) -> Path:
        """Save a PNG of FlightGear's window into ``directory`` (FlightGear's own screen-capture)."""
        directory.mkdir(parents=True, exist_ok=True)
        before = set(directory.glob("*.png"))
        self.set("/sim/paths/screenshot-dir", str(directory))
        self.run("screen-capture")
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            new = sorted(set(directory.glob("*.png")) - before)
            if new and new[-1].stat().st_size > 0:
                time.sleep(0.5)  # the PNG writer runs on another thread: let it finish the file
                return new[-1]
            time.sleep(0.2)
        raise FlightGearError(f"no screenshot appeared in {directory} within {timeout_s:.0f} s")


def _signal_group(pgid: int, sig: signal.Signals) -> None:
    try:
        os.killpg(pgid, sig)
    except ProcessLookupError:
        pass


def _wait_group(process: subprocess.Popen[bytes], pgid: int, timeout_s: float) -> bool:
    """Wait until the leader is reaped and no process of the group is left."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        process.poll()
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.1)
    return False


@contextmanager
def running(config: FlightGearConfig) -> Iterator[FlightGear]:
    """``with running(cfg) as fg:`` -- start, yield, always stop."""
    fg = FlightGear(config)
    fg.start()
    try:
        yield fg
    finally:
        fg.stop()
