"""``python -m fdm_server`` (also ``testbed fdm``): one JSBSim aircraft served over UDP.

Contract other tools rely on:

* When bound and ready the server prints exactly one line on stdout,
  ``READY {"ctrl": "host:port", "mgmt": "host:port", "pid": N, "mode": ..., "aircraft": ...}``
  (plus ``"native_ctrls": "host:port"`` with ``--native-ctrls-listen``; the actual addresses,
  ephemeral ports resolved), and flushes it. Nothing else is ever written to stdout: JSBSim's own
  console output is sent to /dev/null.
* ``--aircraft-count K`` (lockstep, ephemeral ports): one process serves K aircraft, each with its
  own JSBSim, control and management sockets, counters and owner, exactly as K servers would (the
  seed of aircraft k is ``--seed`` + k). READY's ``ctrl``/``mgmt`` are the first aircraft's and
  ``"hosted": [{"ctrl": ..., "mgmt": ...}, ...]`` lists all K. One wake-up of the process answers
  every aircraft whose controls arrived: a swarm stepped together costs one process wake-up, not
  K (``bench/swarm_throughput.py``). A management ``shutdown`` of any aircraft stops the process.
* A start-up error (unknown aircraft, bad protocol file, taken port, bad option) prints one line
  ``fdm_server: error: ...`` on stderr and exits with code 2.
* SIGINT / SIGTERM (or the management ``shutdown`` op) stop it cleanly with exit code 0.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from pathlib import Path
from typing import NoReturn

from fdm_server.config import InitialConditions, ServerConfig, parse_addr

EXIT_STARTUP = 2


class _Parser(argparse.ArgumentParser):
    """argparse with the server's one-line error format."""

    def error(self, message: str) -> NoReturn:
        _fail(message)


def _fail(message: str) -> NoReturn:
    sys.stderr.write(f"fdm_server: error: {' '.join(message.split())}\n")
    sys.stderr.flush()
    raise SystemExit(EXIT_STARTUP)


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface (documented in the README's fdm_server section)."""
    ic = InitialConditions()
    p = _Parser(prog="python -m fdm_server", description=__doc__.splitlines()[0] if __doc__ else None)
    add = p.add_argument
    add("--aircraft", default="c172p", help="JSBSim aircraft model (default c172p)")
    add("--lat-deg", type=float, default=ic.lat_deg, help="initial geodetic latitude, deg")
    add("--lon-deg", type=float, default=ic.lon_deg, help="initial longitude, deg")
    add("--alt-ft", type=float, default=ic.alt_ft, help="initial altitude above sea level, ft")
    add("--heading-deg", type=float, default=ic.heading_deg, help="initial true heading, deg")
    add("--speed-kt", type=float, default=ic.speed_kt, help="initial calibrated airspeed, kt")
    add("--trim", action=argparse.BooleanOptionalAction, default=ic.trim, help="trim at every reset")
    add("--listen", type=parse_addr, default=("127.0.0.1", 5600), metavar="HOST:PORT",
        help="controls in (default 127.0.0.1:5600; port 0 = ephemeral)")
    add("--mgmt", type=parse_addr, default=None, metavar="HOST:PORT",
        help="management channel (default: listen host, listen port + 100; 0 = ephemeral)")
    add("--state-to", type=parse_addr, action="append", default=[], metavar="HOST:PORT",
        help="state destination (repeatable)")
    add("--ctrls-protocol", type=Path, default=None, metavar="PATH", help="controls protocol XML")
    add("--state-protocol", type=Path, default=None, metavar="PATH", help="state protocol XML")
    add("--mode", choices=("lockstep", "realtime"), default="lockstep")
    add("--physics-hz", type=float, default=120.0)
    add("--frames-per-step", type=int, default=12, help="lockstep: frames per control datagram")
    add("--state-hz", type=float, default=30.0, help="realtime: state datagrams per second")
    add("--native-fdm-to", type=parse_addr, action="append", default=[], metavar="HOST:PORT",
        help="realtime: FGNetFDM to a FlightGear --native-fdm port (repeatable)")
    add("--mp-to", type=parse_addr, action="append", default=[], metavar="HOST:PORT",
        help="realtime: multiplayer position messages to a FlightGear --multiplay=in port (repeatable)")
    add("--native-ctrls-listen", type=parse_addr, default=None, metavar="HOST:PORT",
        help="realtime: FGNetCtrls controls in, from a FlightGear --native-ctrls=socket,out port "
             "(one more controls sender to the ownership rule; port 0 = ephemeral)")
    add("--callsign", default="SWARM1", help="multiplayer callsign (at most 7 characters)")
    add("--model-path", default="Aircraft/c172p/Models/c172p.xml", help="multiplayer model path")
    add("--on-silence", choices=("hold", "neutral"), default="hold",
        help="realtime: controls after --silence-timeout-s without a control datagram")
    add("--silence-timeout-s", type=float, default=1.0)
    add("--owner-timeout-s", type=float, default=None,
        help="after this long without a datagram from the aircraft's owner, another sender may take it "
             "over (default: 5 in lockstep; 0.25, or --silence-timeout-s if shorter, in realtime)")
    add("--allow", action="append", default=[], metavar="ADDR",
        help="allowed controls sender address or network (repeatable; default: any loopback sender)")
    add("--mgmt-allow", action="append", default=[], metavar="ADDR",
        help="allowed management sender address or network, independent of --allow "
             "(repeatable; default: any loopback sender)")
    add("--seed", type=int, default=0, help="JSBSim random seed")
    add("--spin-us", type=float, default=0.0,
        help="lockstep: busy-poll this long after each reply before blocking (0: never spin)")
    add("--jsbsim-root", type=Path, default=None, help="JSBSim root with aircraft/ (default: the package's)")
    add("--aircraft-count", type=int, default=1, metavar="K",
        help=f"lockstep: serve K aircraft from this one process, each on its own ephemeral ports "
             f"(1..{MAX_HOSTED})")
    return p


MAX_HOSTED = 32
"""Most aircraft one process serves (``--aircraft-count``)."""


def hosted_configs(config: ServerConfig, count: int) -> list[ServerConfig]:
    """The configs of the ``count`` aircraft one process serves; ValueError names a bad option."""
    if not 1 <= count <= MAX_HOSTED:
        raise ValueError(f"--aircraft-count {count}: must be 1..{MAX_HOSTED}")
    if count == 1:
        return [config]
    if config.mode != "lockstep":
        raise ValueError("--aircraft-count above 1 needs --mode lockstep")
    if config.listen[1] != 0 or config.mgmt_addr[1] != 0:
        raise ValueError("--aircraft-count above 1 needs ephemeral ports "
                         "(--listen HOST:0, --mgmt unset or HOST:0)")
    if config.native_ctrls_listen is not None:
        raise ValueError("--aircraft-count above 1 cannot take --native-ctrls-listen")
    return [dataclasses.replace(config, seed=config.seed + k) for k in range(count)]


def config_from_args(args: argparse.Namespace) -> ServerConfig:
    """Build the frozen config; ValueError names the bad option."""
    ic = InitialConditions(
        lat_deg=args.lat_deg, lon_deg=args.lon_deg, alt_ft=args.alt_ft,
        heading_deg=args.heading_deg, speed_kt=args.speed_kt, trim=args.trim,
    )
    extra: dict[str, Path] = {}
    if args.ctrls_protocol is not None:
        extra["ctrls_protocol"] = args.ctrls_protocol
    if args.state_protocol is not None:
        extra["state_protocol"] = args.state_protocol
    config = ServerConfig(
        aircraft=args.aircraft, ic=ic, listen=args.listen, mgmt=args.mgmt,
        state_to=tuple(args.state_to), mode=args.mode, physics_hz=args.physics_hz,
        frames_per_step=args.frames_per_step, state_hz=args.state_hz,
        native_fdm_to=tuple(args.native_fdm_to), mp_to=tuple(args.mp_to),
        native_ctrls_listen=args.native_ctrls_listen, callsign=args.callsign,
        model_path=args.model_path, on_silence=args.on_silence,
        silence_timeout_s=args.silence_timeout_s, owner_timeout_s=args.owner_timeout_s,
        allow=tuple(args.allow), mgmt_allow=tuple(args.mgmt_allow), seed=args.seed,
        jsbsim_root=args.jsbsim_root, spin_s=args.spin_us * 1e-6, **extra,  # type: ignore[arg-type]
    )
    return config


def _park_stdout() -> int:
    """Point fd 1 at /dev/null (JSBSim's banners) and return a private copy of the real stdout."""
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.close(devnull)
    return saved


def _write_line(fd: int, line: str) -> None:
    os.write(fd, (line + "\n").encode())


def _restore_stdout(saved: int) -> None:
    os.dup2(saved, 1)
    os.close(saved)


def main(argv: list[str] | None = None) -> int:
    """Run one server; returns the exit code (0 clean stop, 2 start-up error)."""
    from fdm_server.app import StartupError, build_server
    from fdm_server.udp import UdpServer, serve_together

    try:
        args = build_parser().parse_args(argv)
        configs = hosted_configs(config_from_args(args), args.aircraft_count)
    except SystemExit as exc:
        return int(exc.code or 0)
    except ValueError as exc:
        try:
            _fail(str(exc))
        except SystemExit as stop:
            return int(stop.code or EXIT_STARTUP)
    saved_stdout = _park_stdout()
    servers: list[UdpServer] = []
    try:
        try:
            lines = []
            for config in configs:
                server, line = build_server(config)
                servers.append(server)
                lines.append(line)
        except KeyboardInterrupt:  # SIGINT while JSBSim loads: stop quietly, nothing was served
            return 0
        except StartupError as exc:
            sys.stderr.write(f"fdm_server: error: {' '.join(str(exc).split())}\n")
            sys.stderr.flush()
            return EXIT_STARTUP
        ready = lines[0] if len(lines) == 1 else _hosted_ready_line(lines)
        return serve_together(servers, on_ready=lambda: _write_line(saved_stdout, ready))
    finally:
        for server in servers:
            server.close()
        _restore_stdout(saved_stdout)


def _hosted_ready_line(lines: list[str]) -> str:
    """The first aircraft's READY line with ``"hosted"``: every aircraft's ctrl and mgmt."""
    infos = [json.loads(line.split(" ", 1)[1]) for line in lines]
    info = {**infos[0], "hosted": [{"ctrl": i["ctrl"], "mgmt": i["mgmt"]} for i in infos]}
    return "READY " + json.dumps(info, separators=(",", ":"))


if __name__ == "__main__":
    sys.exit(main())
