"""A flightgear-python client steers a server through ``--native-ctrls-listen``.

flightgear-python's ``CtrlsConnection`` is a controls proxy: every FGNetCtrls packet it receives
(FlightGear's ``--native-ctrls=socket,out``) goes through the user's callback and out again to its
TX address. Here its TX address is our server's FGNetCtrls input and its RX is fed packets in
FlightGear's format (our codec standing in for FlightGear's output); the callback holds the stick
right and the throttle open, as a flightgear-python user's autopilot would.
"""

from __future__ import annotations

import socket
from typing import Any

import pytest
from flightgear_python import fg_if  # type: ignore[import-untyped]

from agents.link.fdm_client import RealtimeClient
from agents.link.servers import start_server
from fdm_server import native_ctrls

pytestmark = pytest.mark.process


def _stick_right(ctrls_data: Any, event_pipe: Any) -> Any:
    ctrls_data["aileron"] = 0.5
    ctrls_data["rudder"] = 0.2
    ctrls_data["throttle"][0] = 0.9
    ctrls_data["mixture"][0] = 1.0
    return ctrls_data


def test_a_flightgear_python_ctrls_connection_steers_the_server() -> None:
    feed = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        rx_port = probe.getsockname()[1]
    with start_server(["--native-ctrls-listen", "127.0.0.1:0"], mode="realtime") as srv, \
            RealtimeClient(srv.ctrl_addr, srv.mgmt_addr) as watcher:
        host, port = srv.ready["native_ctrls"].rsplit(":", 1)
        conn = fg_if.CtrlsConnection(ctrls_version=27, rx_timeout_s=30.0)
        conn.connect_rx("127.0.0.1", rx_port, _stick_right)
        conn.connect_tx(host, int(port))
        conn.start()
        try:
            watcher.subscribe()
            first = watcher.wait_state(5.0)
            neutral = native_ctrls.encode({"/controls/engines/engine/mixture": 1.0})  # what FG would send
            state = first
            for _ in range(300):
                feed.sendto(neutral, ("127.0.0.1", rx_port))
                state = watcher.wait_state(5.0)
                if state.aileron_pos_norm > 0.4 and state.roll_rad > first.roll_rad + 0.1:
                    break
            counters = watcher.mgmt("counters")
        finally:
            conn.stop()
            feed.close()
    assert state.aileron_pos_norm > 0.4  # flightgear-python's aileron, not the fed packet's 0
    assert state.rudder_pos_norm > 0.1  # FlightGear's rudder sign kept: right pedal positive
    assert state.roll_rad > first.roll_rad + 0.1
    assert counters["native_ctrls_in"] > 0 and counters["rejected_total"] == 0
