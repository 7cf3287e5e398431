"""The FGNetCtrls controls input (``--native-ctrls-listen``): mapping, bad input, ownership against
the generic input (sans-IO against real JSBSim), and a whole server over real loopback UDP."""

from __future__ import annotations

import socket
import struct
from collections.abc import Callable

import pytest

from agents.link.aircraft_state import Controls
from agents.link.fdm_client import RealtimeClient
from agents.link.servers import ServerStartError, start_server
from fdm_server import native_ctrls
from fdm_server.config import ServerConfig
from fdm_server.core import ServerCore
from protocol import net_ctrls

Core = Callable[..., ServerCore]
Enc = Callable[..., bytes]
FG = ("127.0.0.1", 5505)
AGENT = ("127.0.0.1", 40000)
AILERON = "/controls/flight/aileron"


def rt_core(make_core: Core, **changes: object) -> ServerCore:
    return make_core(now=0.0, mode="realtime", **changes)


def run_until(core: ServerCore, t: float, until: float) -> float:
    while t < until:
        core.datagrams_to_send(t)
        t = core.next_deadline() or until
    return t


def test_every_catalogued_control_maps_from_its_fgnetctrls_field() -> None:
    msg = net_ctrls.NetCtrls(
        aileron_norm=0.11, elevator_norm=-0.12, rudder_norm=0.13, aileron_trim_norm=0.14,
        elevator_trim_norm=-0.15, rudder_trim_norm=0.16, flaps_norm=0.5,
        throttle_norm=(0.7, 0.1, 0.0, 0.0), mixture_norm=(0.9, 0.2, 0.0, 0.0),
        brake_left_norm=0.3, brake_right_norm=0.4, brake_parking_norm=1.0,
    )
    values = native_ctrls.decode(net_ctrls.encode(msg))
    assert values == {
        "/controls/flight/aileron": 0.11, "/controls/flight/elevator": -0.12,
        "/controls/flight/rudder": 0.13, "/controls/flight/aileron-trim": 0.14,
        "/controls/flight/elevator-trim": -0.15, "/controls/flight/rudder-trim": 0.16,
        "/controls/flight/flaps": 0.5, "/controls/engines/engine/throttle": 0.7,
        "/controls/engines/engine/mixture": 0.9, "/controls/gear/brake-left": 0.3,
        "/controls/gear/brake-right": 0.4, "/controls/gear/brake-parking": 1.0,
    }
    assert native_ctrls.decode(native_ctrls.encode(values)) == values


def test_fgnetctrls_drives_jsbsim_through_flightgears_rules(make_core: Core) -> None:
    core = rt_core(make_core)
    core.receive_native_ctrls(native_ctrls.encode({
        AILERON: 0.5, "/controls/flight/rudder": 0.25, "/controls/engines/engine/throttle": 0.6,
        "/controls/engines/engine/mixture": 1.0}), FG, 0.0)
    run_until(core, 0.0, 0.05)
    sim = core._sim
    assert sim.get("fcs/aileron-cmd-norm") == pytest.approx(0.5)  # type: ignore[attr-defined]
    assert sim.get("fcs/rudder-cmd-norm") == pytest.approx(-0.25)  # type: ignore[attr-defined]
    assert sim.get("fcs/steer-cmd-norm") == pytest.approx(0.25)  # type: ignore[attr-defined]
    assert sim.get("fcs/throttle-cmd-norm") == pytest.approx(0.6)  # type: ignore[attr-defined]
    assert core.owner == FG and core.counters.native_ctrls_in == 1


def _with_version(data: bytes, version: int) -> bytes:
    return struct.pack(">I", version) + data[4:]


def test_bad_fgnetctrls_is_rejected_counted_and_changes_nothing(make_core: Core) -> None:
    core = rt_core(make_core)
    good = native_ctrls.encode({AILERON: 0.3, "/controls/engines/engine/mixture": 1.0})
    offset = net_ctrls.TABLE.offsets["aileron_norm"]
    nan = good[:offset] + struct.pack(">d", float("nan")) + good[offset + 8:]
    assert struct.unpack_from(">d", good, offset)[0] == 0.3  # the aileron's place on the wire
    cases = {"short": good[:-1], "long": good + b"\0", "malformed": _with_version(good, 26), "nan": nan}
    before = dict(core._controls)
    for reason, data in cases.items():
        core.receive_native_ctrls(data, FG, 0.0)
        assert core.counters.rejected[reason] == 1, reason
    core.receive_native_ctrls(good, ("10.1.2.3", 5505), 0.0)
    assert core.counters.rejected["disallowed"] == 1
    run_until(core, 0.0, 0.05)
    assert core._controls == before and core.owner is None
    # out of range: clamped and counted, then applied
    core.receive_native_ctrls(native_ctrls.encode({AILERON: 3.0, "/controls/flight/flaps": -1.0}), FG, 0.05)
    run_until(core, 0.05, 0.1)
    assert core.counters.controls_clamped == 2
    assert core._controls[AILERON] == 1.0 and core._controls["/controls/flight/flaps"] == 0.0


def test_ownership_decides_between_the_generic_and_the_native_input(make_core: Core,
                                                                    encode_ctrl: Enc) -> None:
    core = rt_core(make_core, owner_timeout_s=0.25)
    core.receive_datagram(encode_ctrl(1, controls=Controls(aileron=-0.4)), AGENT, 0.0)
    core.receive_native_ctrls(native_ctrls.encode({AILERON: 0.6}), FG, 0.1)  # the agent is live
    assert core.counters.rejected["not_owner"] == 1
    t = run_until(core, 0.0, 0.2)
    assert core._controls[AILERON] == pytest.approx(-0.4, abs=1e-6) and core.owner == AGENT
    t = run_until(core, t, 0.5)  # the agent has been silent for longer than the owner timeout
    core.receive_native_ctrls(native_ctrls.encode({AILERON: 0.6}), FG, t)
    run_until(core, t, t + 0.05)
    assert core.owner == FG and core.counters.takeovers == 1
    assert core._controls[AILERON] == pytest.approx(0.6)
    core.receive_datagram(encode_ctrl(2, controls=Controls(aileron=-0.4)), AGENT, t + 0.06)
    assert core.counters.rejected["not_owner"] == 2  # now the cockpit holds it
    core.claim(AGENT, t + 0.07)  # management hands it back
    core.receive_datagram(encode_ctrl(3, controls=Controls(aileron=-0.2)), AGENT, t + 0.08)
    run_until(core, t + 0.08, t + 0.12)
    assert core._controls[AILERON] == pytest.approx(-0.2, abs=1e-6)


def test_native_ctrls_listen_needs_realtime() -> None:
    with pytest.raises(ValueError, match="--native-ctrls-listen needs --mode realtime"):
        ServerConfig(mode="lockstep", native_ctrls_listen=("127.0.0.1", 0))


@pytest.mark.process
def test_a_server_takes_fgnetctrls_over_udp_and_its_state_shows_them() -> None:
    with pytest.raises(ServerStartError, match="native-ctrls-listen needs --mode realtime"):
        start_server(["--native-ctrls-listen", "127.0.0.1:0"]).stop()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    with start_server(["--native-ctrls-listen", "127.0.0.1:0"], mode="realtime") as srv, \
            RealtimeClient(srv.ctrl_addr, srv.mgmt_addr) as watcher:
        host, port = srv.ready["native_ctrls"].rsplit(":", 1)
        watcher.subscribe()
        first = watcher.wait_state(5.0)
        data = native_ctrls.encode({AILERON: 0.5, "/controls/engines/engine/throttle": 0.8,
                                    "/controls/engines/engine/mixture": 1.0})
        state = first
        for _ in range(300):  # a cockpit's stream, until the state shows the stick (or ~10 s)
            sock.sendto(data, (host, int(port)))
            state = watcher.wait_state(5.0)
            if state.aileron_pos_norm > 0.4 and state.roll_rad > first.roll_rad + 0.1:
                break
        sock.sendto(b"\0" * 10, (host, int(port)))
        sock.sendto(_with_version(data, 26), (host, int(port)))
        counters = watcher.mgmt("counters")
        while counters["rejected"]["malformed"] < 1:  # the last two datagrams may still be queued
            counters = watcher.mgmt("counters")
    assert state.aileron_pos_norm > 0.4  # the surface followed the cockpit's stick
    assert state.roll_rad > first.roll_rad + 0.1  # and the aircraft rolled right
    assert counters["owner"] == f"127.0.0.1:{sock.getsockname()[1]}"
    assert counters["rejected"]["short"] == 1 and counters["rejected"]["malformed"] == 1
    assert counters["native_ctrls_in"] >= 3
    sock.close()
