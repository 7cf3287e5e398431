"""``python -m testbed.fg.server``: a headless FlightGear (``--fdm=jsb``) as one aircraft's server.

``testbed up`` starts this in place of ``fdm_server`` for an aircraft with ``server = "flightgear"``
(or every aircraft with ``--server flightgear``). It speaks the same wire: FlightGear reads the
testbed-ctrls datagrams on the aircraft's control port (``--listen``) and sends testbed-state to
every ``--state-to`` (one ``--generic=socket,out`` channel per destination: a FlightGear output
channel has exactly one address). The protocol files are copied into ``WORK/data/Protocol/`` and
given to fgfs as ``--data=WORK/data``; nothing is written into FG_ROOT.

* **Aircraft**: ``WORK/data/Aircraft/testbed-MODEL/`` (``--fg-aircraft``) holds the jsbsim
  package's MODEL (the FDM file fdm_server flies, with its engine files) as a FlightGear aircraft,
  shown with FlightGear's c172p 3D model. FlightGear's own c172p is a different, Nasal-driven
  model: its engine stutters through a starter sequence for ~10 s and it trims and handles
  differently, so the testbed's autopilot (tuned on the jsbsim model) flew it nose-high near the
  stall and spun it in one of three runs (measured); on the same FDM it flies the course.

* **Timing** (see "Control latency" below): FlightGear runs at ``--frame-hz`` (120) drawing
  nothing (``--draw`` to render), and polls the control input every frame (``--ctrl-hz`` 120).
* **No management channel**: FlightGear has none. Nothing in ``testbed up`` needs one (routes are
  fixed ``--state-to`` destinations; a restart starts from the aircraft's last known state, passed
  on the command line like fdm_server's initial conditions).
* **READY**: one more output channel streams to a probe socket of this process; once its states
  show a running sim clock and an engine running for ``ENGINE_SETTLE_S``, FlightGear flies and
  ``READY {json}`` is printed (fdm_server's line, ``"mgmt": null``, ``"server": "flightgear"``).
  ``--listen HOST:0`` (what ``testbed up --base-port 0`` gives): fgfs binds an ephemeral control
  port and READY's ``"ctrl"`` names it (read back from ``/proc``, ``testbed.fg.ports``); nothing
  picks a port for it. Only a viewer's multiplayer receive port is still picked (FlightGear cannot
  take 0 there).
  FlightGear's start (20-60 s; 2 min more for a navigation-cache build) is waited for up to
  ``--ready-timeout-s``.
* **Navigation cache**: each FlightGear gets a private, temporary FG_HOME (removed at exit; two
  FlightGears must never share one) seeded with ``navdata_*.cache`` from ``--nav-cache DIR`` (default
  ``$TESTBED_FG_HOME`` or ``~/.cache/swarm-testbed/fg-home``); a cache FlightGear builds is copied
  back there, so only the first start on a machine pays for the build.
* **Process group**: fgfs, Xvfb and dbus-daemon run in this process's own group (the supervisor's
  SIGTERM/SIGKILL of the group reaches them all). SIGTERM, SIGINT, or the death of the parent
  (``PR_SET_PDEATHSIG`` = SIGTERM) stop the whole tree: SIGTERM, SIGKILL after 3 s (0.5 s when the
  parent has died: nothing outlives ``testbed up`` by more than a second), exit 0.
* **Control latency**: FlightGear services its I/O channels once a frame, ahead of that frame's
  FDM update (measured: a datagram's echoed seq shows in the next state, its surface deflection
  one frame later), so a control waits for the next frame, moves the FDM in that frame and shows
  in the state sent the frame after: about 1.5 frames plus the wait for the next state.
  With scenery drawn under Xvfb at a 30 fps throttle fgfs makes only 18-28 fps on two shared
  cores, at 130 % CPU, and a control takes 59-63 ms (median) to show in the state, against 17 ms
  on fdm_server (realtime, 30 Hz state). A target policy trained lockstep without latency reacts
  to roll rate so strongly that ~20 ms of added delay turns it into an aileron limit cycle (full
  deflection flipping every 0.1 s decision), and 100-150 ms bleed its airspeed to 31-41 m/s; the
  shipped policy is trained with 0-50 ms of latency.
  Drawing nothing at 120 fps: 26-31 ms (median), 67 % CPU, the aileron at full deflection in
  7-19 % of decisions instead of 39-43 % (fdm_server: 3 %). FlightGear's frame hitches on a loaded
  machine (0.2-0.4 s) remain; nothing here makes FlightGear lockstep.
* Errors (FlightGear missing, fgfs dying during start, no state in time): one line
  ``fg_server: error: ...`` on stderr (with the fgfs log's path), exit code 2. fgfs's own output
  goes to ``WORK/fgfs.log``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import selectors
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn

from agents.link.process_lifetime import die_with_parent, stop_flag
from testbed.run.scenario import AircraftSpec, InitialConditions

if TYPE_CHECKING:
    from testbed.fg.headless import FlightGearConfig
    from testbed.run.wiring import Plan

NAV_CACHE_GLOB = "navdata_*.cache"
READY_TIMEOUT_S = 300.0
"""Default wait for the first state datagram: a cold navigation-cache build on a loaded machine."""
STOP_GRACE_S = 3.0
ORPHAN_GRACE_S = 0.5
"""SIGTERM grace when the supervisor is gone (its death stopped us): nothing may outlive ``testbed up``
by more than a second, so FlightGear gets half of it to close before SIGKILL."""
FRAME_HZ = 120
"""FlightGear's frame-rate throttle. Its channels run once a frame, its FDM catches up once a frame."""
CTRL_HZ = 120
"""Generic input poll rate: every frame (a channel is serviced at most once a frame)."""
DRAW_LAYERS = ("terrain", "models", "aircraft", "clouds")
"""``/sim/rendering/draw-mask/*`` switched off unless ``--draw``: nobody looks at this window."""


def default_nav_cache() -> Path:
    """``$TESTBED_FG_HOME`` (shared with the conformance suite) or ``~/.cache/swarm-testbed/fg-home``."""
    env = os.environ.get("TESTBED_FG_HOME")
    return Path(env) if env else Path.home() / ".cache" / "swarm-testbed" / "fg-home"


def _fail(message: str) -> NoReturn:
    print(f"fg_server: error: {message}", file=sys.stderr, flush=True)
    raise SystemExit(2)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fg_server", description=__doc__.split("\n")[0])
    p.add_argument("--aircraft", default="c172p", help="JSBSim aircraft of the jsbsim package")
    p.add_argument("--model-path", default="Aircraft/c172p/Models/c172p.xml",
                   help="FlightGear 3D model (also sent to multiplayer viewers)")
    p.add_argument("--callsign", required=True, help="also FlightGear's MP callsign (1-7 characters)")
    p.add_argument("--lat-deg", type=float, required=True)
    p.add_argument("--lon-deg", type=float, required=True)
    p.add_argument("--alt-ft", type=float, required=True)
    p.add_argument("--heading-deg", type=float, default=0.0)
    p.add_argument("--speed-kt", type=float, default=90.0)
    p.add_argument("--listen", required=True, help="HOST:PORT where FlightGear reads testbed-ctrls")
    p.add_argument("--state-to", action="append", default=[], help="HOST:PORT for testbed-state (repeatable)")
    p.add_argument("--state-hz", type=int, default=30)
    p.add_argument("--ctrl-hz", type=int, default=CTRL_HZ, help="control input polls a second")
    p.add_argument("--frame-hz", type=int, default=FRAME_HZ, help="FlightGear frame-rate throttle")
    p.add_argument("--draw", action="store_true", help="render the scenery (default: draw nothing)")
    p.add_argument("--mp-to", default=None, help="HOST:PORT of a FlightGear MP viewer (port < 32768)")
    p.add_argument("--work-dir", required=True, type=Path, help="data dir, private FG_HOME and fgfs.log")
    p.add_argument("--nav-cache", type=Path, default=None, help="where a warm navdata cache is kept")
    p.add_argument("--ready-timeout-s", type=float, default=READY_TIMEOUT_S)
    p.add_argument("--fgfs", default="/usr/games/fgfs")
    return p


def fgfs_options(args: argparse.Namespace, probe_port: int) -> tuple[str, ...]:
    """The fgfs options beyond the headless recipe: IC in the air, engine running, channels, MP."""
    from testbed.run.codecs import parse_addr

    host, port = parse_addr(args.listen)
    opts = [
        f"--lat={args.lat_deg:.7f}", f"--lon={args.lon_deg:.7f}", f"--altitude={args.alt_ft:.1f}",
        f"--vc={args.speed_kt:.1f}", f"--heading={args.heading_deg:.2f}", "--in-air",
        "--prop:bool:/sim/presets/running=true",  # FlightGear's JSBSim starts the engine running
        # Cruise power until the agent's first controls arrive (FlightGear's default is idle).
        "--prop:double:/controls/engines/engine/throttle=0.75",
        f"--generic=socket,in,{args.ctrl_hz},{host},{port},udp,testbed-ctrls",
    ]
    if not args.draw:
        opts += [f"--prop:bool:/sim/rendering/draw-mask/{layer}=false" for layer in DRAW_LAYERS]
    for dest in [*args.state_to, f"127.0.0.1:{probe_port}"]:
        dest_host, dest_port = parse_addr(dest)
        opts.append(f"--generic=socket,out,{args.state_hz},{dest_host},{dest_port},udp,testbed-state")
    if args.mp_to:
        opts += _multiplay(args.mp_to, args.callsign)
    return tuple(opts)


def flightgear_config(args: argparse.Namespace, home: Path, aircraft: str,
                      options: Sequence[str]) -> FlightGearConfig:
    """The headless FlightGear of this server: ``--fdm=jsb``, the installed aircraft, ``--frame-hz``."""
    from testbed.fg.headless import FlightGearConfig

    data = args.work_dir / "data"
    return FlightGearConfig(fg_home=home, fdm="jsb", aircraft=aircraft, airport=None,
                            options=(f"--fg-aircraft={data / 'Aircraft'}", *options),
                            data_dirs=(data,), fgfs=args.fgfs, max_fps=args.frame_hz)


def _multiplay(viewer: str, callsign: str) -> list[str]:
    # Without an "in" channel FlightGear binds its MP receive socket on the *transmit* port, which
    # the viewer on this host already holds: so give it a free one of its own (below 32768).
    from testbed.fg.ports import free_port
    from testbed.run.codecs import parse_addr

    host, port = parse_addr(viewer)
    return [f"--multiplay=out,10,{host},{port}", f"--multiplay=in,10,127.0.0.1,{free_port()}",
            f"--callsign={callsign}"]


def seed_home(home: Path, cache: Path) -> bool:
    """Copy a warm navigation cache from ``cache`` into the private ``home``; True if there was one."""
    home.mkdir(parents=True, exist_ok=True)
    found = False
    for src in cache.glob(NAV_CACHE_GLOB) if cache.is_dir() else ():
        if not (home / src.name).exists():
            shutil.copyfile(src, home / src.name)
        found = True
    return found


def keep_cache(home: Path, cache: Path) -> None:
    """Copy a navigation cache FlightGear built in ``home`` back to ``cache`` (atomically), if new there."""
    for src in home.glob(NAV_CACHE_GLOB):
        if (cache / src.name).exists():
            continue
        with contextlib.suppress(OSError):
            cache.mkdir(parents=True, exist_ok=True)
            tmp = cache / f".{src.name}.{os.getpid()}"
            shutil.copyfile(src, tmp)
            os.replace(tmp, cache / src.name)


AIRCRAFT_PREFIX = "testbed-"
SET_FILE = """<?xml version="1.0"?>
<!-- Written by testbed.fg.server: the jsbsim package's {model}, the FDM fdm_server flies. -->
<PropertyList>
  <sim>
    <description>testbed: JSBSim {model} (jsbsim package)</description>
    <flight-model>jsb</flight-model>
    <aero>{name}</aero>
    <model><path>{model_path}</path></model>
  </sim>
</PropertyList>
"""
_FILE_REF = re.compile(r"<(engine|thruster|system)\b[^>]*\bfile\s*=\s*\"([^\"]+)\"")


def install_aircraft(aircraft_dir: Path, model: str, model_path: str) -> str:
    """Make ``aircraft_dir/testbed-MODEL/`` a FlightGear aircraft flying the jsbsim package's MODEL.

    The same FDM file as fdm_server's (and the engine, thruster and system files it names), so the
    agents fly the aircraft they were tuned on; FlightGear's own c172p is a different, Nasal-driven
    model (its engine stutters through a starter sequence and its autopilot trim differs). Only
    the 3D model (``model_path``, also the multiplayer model path) is FlightGear's. Returns the
    aircraft name for ``--aircraft``.
    """
    import jsbsim

    root = Path(jsbsim.get_default_root_dir())
    source = root / "aircraft" / model / f"{model}.xml"
    if not source.is_file():
        raise FileNotFoundError(f"no JSBSim aircraft {model!r} in {root / 'aircraft'}")
    name = AIRCRAFT_PREFIX + model
    target = aircraft_dir / name
    (target / "Engines").mkdir(parents=True, exist_ok=True)
    text = source.read_text()
    (target / f"{name}.xml").write_text(text)
    for kind, ref in _FILE_REF.findall(text):
        folder, into = ("systems", "Systems") if kind == "system" else ("engine", "Engines")
        src = root / folder / f"{ref}.xml"
        if src.is_file():
            (target / into).mkdir(exist_ok=True)
            shutil.copyfile(src, target / into / src.name)
    (target / f"{name}-set.xml").write_text(SET_FILE.format(model=model, name=name, model_path=model_path))
    return name


class _Tree:
    """The dbus-run-session / xvfb-run / fgfs tree, in this process's group."""

    def __init__(self, command: list[str], home: Path, log_path: Path) -> None:
        self.log_path = log_path
        self.parent = os.getppid()  # the supervisor; another parent later means it has died
        env = dict(os.environ, FG_HOME=str(home))
        with open(log_path, "ab") as log:
            self.proc = subprocess.Popen(command, env=env, stdin=subprocess.DEVNULL, stdout=log,
                                         stderr=subprocess.STDOUT)

    def others(self) -> list[int]:
        """Pids of every other process of our group (fgfs, Xvfb, dbus-daemon, ...)."""
        me, pgid, out = os.getpid(), os.getpgid(0), []
        for entry in os.listdir("/proc"):
            if not entry.isdigit() or int(entry) == me:
                continue
            with contextlib.suppress(OSError, IndexError, ValueError):
                stat = Path(f"/proc/{entry}/stat").read_text()
                fields = stat.rsplit(")", 1)[1].split()
                if int(fields[2]) == pgid and fields[0] != "Z":
                    out.append(int(entry))
        return out

    def stop(self) -> None:
        """SIGTERM the tree, SIGKILL what is left after ``STOP_GRACE_S`` (``ORPHAN_GRACE_S`` when the
        supervisor has died)."""
        grace = ORPHAN_GRACE_S if os.getppid() != self.parent else STOP_GRACE_S
        for sig, wait_s in ((signal.SIGTERM, grace), (signal.SIGKILL, 2.0)):
            for pid in self.others():
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.kill(pid, sig)
            deadline = time.monotonic() + wait_s
            while time.monotonic() < deadline:
                self.proc.poll()
                if not self.others():
                    return
                time.sleep(0.1)

    def tail(self) -> str:
        """The fgfs log's last telling line (an error line if there is one)."""
        try:
            lines = [ln for ln in self.log_path.read_text(errors="replace").splitlines() if ln.strip()]
        except OSError:
            return "(no log)"
        errors = [ln for ln in lines[-40:] if "error" in ln.lower() or "fatal" in ln.lower()]
        return (errors or lines or ["(no output)"])[-1].strip()[:200]


ENGINE_SETTLE_S = 1.0
"""READY waits until the engine has run this long without a break (sim seconds)."""


def _flying(datagram: bytes) -> tuple[float, bool] | None:
    """(sim time, engine running) of a state whose sim clock runs, else None.

    FlightGear's first datagrams (tens of seconds, while scenery and the FDM load) carry sim time 0;
    then the c172p's engine, started by ``/sim/presets/running``, stutters for the first few seconds.
    """
    from testbed.run.codecs import state_decoder

    try:
        d = state_decoder()(datagram)
        t, running, rpm = (float(d[k]) for k in ("/sim/time/elapsed-sec", "/engines/engine/running",
                                                  "/engines/engine/rpm"))
    except Exception:  # noqa: BLE001 - whatever is not a good state datagram is not "flying"
        return None
    return (t, running >= 0.5 and rpm > 1500.0) if t > 0.0 else None


def _wait_first_state(probe: socket.socket, tree: _Tree, timeout_s: float, stop: list[int]) -> float:
    """Seconds until FlightGear flies with its engine running; exits 2 if fgfs dies or takes too long."""
    t0, engine_since = time.monotonic(), None
    sel = selectors.DefaultSelector()
    sel.register(probe, selectors.EVENT_READ)
    while not stop:
        seen = _flying(probe.recv(65536)) if sel.select(0.2) else None
        if seen is not None:
            sim_s, running = seen
            engine_since = (engine_since if engine_since is not None else sim_s) if running else None
            if engine_since is not None and sim_s - engine_since >= ENGINE_SETTLE_S:
                return time.monotonic() - t0
        if tree.proc.poll() is not None:
            tree.stop()
            _fail(f"fgfs exited with code {tree.proc.returncode} before flying: {tree.tail()} "
                  f"(log {tree.log_path})")
        if time.monotonic() - t0 > timeout_s:
            tree.stop()
            what = "no state datagram with a running sim clock and engine"
            _fail(f"{what} from FlightGear after {timeout_s:g} s: {tree.tail()} (log {tree.log_path})")
    tree.stop()
    raise SystemExit(0)


def run(argv: Sequence[str] | None = None) -> int:
    """Start FlightGear, print READY on its first state datagram, serve until stopped."""
    args = _parser().parse_args(argv)
    if os.getpgid(0) != os.getpid():
        os.setpgid(0, 0)  # our own group (the supervisor gives us one): stop() signals only our tree
    stop = stop_flag()
    die_with_parent()  # on the parent's death SIGTERM, not SIGKILL: the FlightGear tree is stopped cleanly
    work: Path = args.work_dir
    data, cache = work / "data", args.nav_cache or default_nav_cache()
    # FG_HOME holds a 170 MB navigation cache: a temporary dir, removed on exit, not the run folder.
    home = Path(tempfile.mkdtemp(prefix=f"testbed-fg-{args.callsign}-"))
    try:
        return _run(args, work, data, home, cache, stop)
    finally:
        shutil.rmtree(home, ignore_errors=True)


def _run(args: argparse.Namespace, work: Path, data: Path, home: Path, cache: Path, stop: list[int]) -> int:
    from testbed.fg.headless import FlightGear, FlightGearError
    from testbed.fg.install import install_protocols

    try:
        data.mkdir(parents=True, exist_ok=True)
        install_protocols(data)
        aircraft = install_aircraft(data / "Aircraft", args.aircraft, args.model_path)
        warm = seed_home(home, cache)
    except OSError as exc:
        _fail(f"cannot prepare {work}: {exc}")
    except ImportError:
        _fail("the jsbsim package is not installed (it provides the aircraft's FDM files)")
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    probe.setblocking(False)
    try:
        config = flightgear_config(args, home, aircraft, fgfs_options(args, probe.getsockname()[1]))
        command = FlightGear(config).command()
    except (ValueError, FlightGearError) as exc:
        _fail(str(exc))
    print(f"fg_server: {args.callsign}: starting FlightGear ({'warm' if warm else 'cold: building the'}"
          f" navigation cache), fgfs log {work / 'fgfs.log'}", flush=True)
    tree = _Tree(command, home, work / "fgfs.log")
    waited = _wait_first_state(probe, tree, args.ready_timeout_s, stop)
    keep_cache(home, cache)
    ctrl = _ctrl_address(args.listen, tree, config.options)
    print("READY " + json.dumps({"ctrl": ctrl, "mgmt": None, "pid": os.getpid(), "mode": "realtime",
                                 "aircraft": args.aircraft, "server": "flightgear",
                                 "fgfs_pid": tree.proc.pid, "start_s": round(waited, 1)}), flush=True)
    return _serve(probe, tree, stop)


def _ctrl_address(listen: str, tree: _Tree, options: Sequence[str]) -> str:
    """``HOST:PORT`` where FlightGear reads controls: ``listen``, with the port it bound for port 0.

    With port 0 fgfs binds an ephemeral port; it is its one receiving UDP socket on HOST, apart from
    the multiplayer receive port (named in ``options``). Exits 2 when that is not exactly one port.
    """
    from testbed.fg.ports import unconnected_udp_ports
    from testbed.run.codecs import parse_addr

    host, port = parse_addr(listen)
    if port != 0:
        return listen
    mp_rx = {int(o.rsplit(",", 1)[1]) for o in options if o.startswith("--multiplay=in,")}
    found = [p for p in unconnected_udp_ports(tree.others(), host) if p not in mp_rx]
    if len(found) != 1:
        tree.stop()
        _fail(f"cannot tell which port FlightGear bound for --listen {listen}: receiving ports {found} "
              f"on {host}")
    return f"{host}:{found[0]}"


def _serve(probe: socket.socket, tree: _Tree, stop: list[int]) -> int:
    """Drain the probe (so FlightGear's sends never hit a closed port) until stopped or fgfs dies."""
    sel = selectors.DefaultSelector()
    sel.register(probe, selectors.EVENT_READ)
    while not stop:
        for _ in sel.select(0.2):  # a stop is seen within 0.2 s
            with contextlib.suppress(BlockingIOError):
                while True:
                    probe.recv(65536)
        if tree.proc.poll() is not None and not stop:
            print(f"fg_server: error: fgfs exited with code {tree.proc.returncode}: {tree.tail()}",
                  flush=True)
            tree.stop()
            return 1
    tree.stop()
    return 0


def fg_server_argv(callsign: str, model: str, initial: InitialConditions, listen: str,
                   state_to: Sequence[str], state_hz: int, work_dir: Path, viewer: str | None = None,
                   nav_cache: Path | None = None, ready_timeout_s: float = READY_TIMEOUT_S,
                   python: str = sys.executable) -> tuple[str, ...]:
    """``python -m testbed.fg.server ...`` for one aircraft, starting at ``initial``."""
    ic = initial
    out = [python, "-m", "testbed.fg.server", "--aircraft", model, "--callsign", callsign,
           "--lat-deg", f"{ic.lat_deg:.7f}", "--lon-deg", f"{ic.lon_deg:.7f}", "--alt-ft", f"{ic.alt_ft:.1f}",
           "--heading-deg", f"{ic.heading_deg:.2f}", "--speed-kt", f"{ic.speed_kt:.1f}", "--listen", listen,
           "--state-hz", str(state_hz), "--work-dir", str(work_dir),
           "--ready-timeout-s", f"{ready_timeout_s:g}"]
    for dest in state_to:
        out += ["--state-to", dest]
    if viewer:
        out += ["--mp-to", viewer]
    if nav_cache is not None:
        out += ["--nav-cache", str(nav_cache)]
    return tuple(out)


def plan_argv(plan: Plan, spec: AircraftSpec, initial: InitialConditions, work_dir: Path,
              nav_cache: Path | None = None, ready_timeout_s: float = READY_TIMEOUT_S) -> tuple[str, ...]:
    """The FlightGear server of one aircraft of a ``testbed up`` plan, wired like its fdm_server.

    The routes are read off ``wiring.server_argv`` (control port, every ``--state-to``, ``--mp-to``),
    so both kinds of server always serve the same destinations.
    """
    from testbed.run import wiring

    fdm = wiring.server_argv(plan, spec, initial, plan.scenario.course.seed)
    state_to = [fdm[i + 1] for i, arg in enumerate(fdm) if arg == "--state-to"]
    viewer = fdm[fdm.index("--mp-to") + 1] if "--mp-to" in fdm else None
    return fg_server_argv(spec.callsign, spec.model, initial, fdm[fdm.index("--listen") + 1], state_to,
                          plan.scenario.rates.state_hz, work_dir, viewer, nav_cache, ready_timeout_s)


if __name__ == "__main__":
    sys.exit(run())
