"""Assemble one server from its config: simulator, protocol files, core, management, sockets.

Every start-up failure becomes ``StartupError`` with a one-line message naming what is wrong, which
``__main__`` prints as ``fdm_server: error: ...`` before exiting with code 2.
"""

from __future__ import annotations

import time

from fdm_server.collaborators import VisualWire
from fdm_server.config import ServerConfig
from fdm_server.core import ServerCore
from fdm_server.management import Management
from fdm_server.protocol_files import WireError, load_wires
from fdm_server.sim import Sim, SimError
from fdm_server.udp import StartupError, UdpServer, ready_line

__all__ = ["StartupError", "build_server"]


def build_visual(config: ServerConfig) -> VisualWire | None:
    """FGNetFDM / multiplayer outputs for a realtime server with viewer destinations, else None."""
    if config.mode != "realtime" or not (config.native_fdm_to or config.mp_to):
        return None
    from fdm_server.visual import VisualOutputs

    return VisualOutputs(config)


def build_server(config: ServerConfig) -> tuple[UdpServer, str]:
    """A bound server and its READY line; raises StartupError."""
    try:
        ctrls, state = load_wires(config.ctrls_protocol, config.state_protocol,
                                  lockstep=config.mode == "lockstep")
    except WireError as exc:
        raise StartupError(str(exc)) from None
    try:
        sim = Sim(config.aircraft, config.dt_s, config.jsbsim_root)
        core = ServerCore(config, sim, ctrls, state, time.monotonic(), visual=build_visual(config))
    except SimError as exc:
        raise StartupError(str(exc)) from None
    server = UdpServer(config, core, Management(core, config.aircraft))
    return server, ready_line(server.bound, config)
