"""The management channel, sans-IO: JSON in, JSON out, against a real core."""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

from fdm_server.core import ServerCore
from fdm_server.management import Management

ME = ("127.0.0.1", 45000)


def ask(mgmt: Management, request: Any, addr: tuple[str, int] = ME) -> dict[str, Any]:
    data = request if isinstance(request, bytes) else json.dumps(request).encode()
    reply = mgmt.handle(data, addr, 100.0)
    assert reply is not None
    result: dict[str, Any] = json.loads(reply)
    return result


def test_ops(make_core: Callable[..., ServerCore]) -> None:
    core = make_core()
    mgmt = Management(core, "c172p")
    assert ask(mgmt, {"op": "ping", "id": "x"}) == {"ok": True, "mode": "lockstep", "aircraft": "c172p",
                                                     "pid": ask(mgmt, {"op": "ping"})["pid"], "id": "x"}
    assert ask(mgmt, {"op": "set_ic", "ic": {"alt_ft": 6000, "trim": False}})["ic"]["alt_ft"] == 6000
    reset = ask(mgmt, {"op": "reset"})
    assert reset["trimmed"] is False and reset["ic"]["alt_ft"] == 6000
    assert "/controls/engines/engine/throttle" in reset["controls"]
    assert ask(mgmt, {"op": "seed", "seed": 3})["seed"] == 3 and core.seed == 3
    assert ask(mgmt, {"op": "set_control_delay", "frames": 4})["frames"] == 4
    assert core.control_delay_frames == 4
    assert ask(mgmt, {"op": "pause"})["paused"] and core.paused
    assert not ask(mgmt, {"op": "resume"})["paused"] and not core.paused
    assert ask(mgmt, {"op": "subscribe"})["addr"] == "127.0.0.1:45000"
    assert core.subscribers == (ME,)
    assert ask(mgmt, {"op": "subscribe", "addr": "127.0.0.1:45001"})["subscribers"] == 2
    assert ask(mgmt, {"op": "unsubscribe"})["subscribers"] == 1
    counters = ask(mgmt, {"op": "counters", "reset": True})
    assert counters["resets"] == 2 and counters["mgmt_in"] >= 10
    assert ask(mgmt, {"op": "counters"})["resets"] == 0
    assert ask(mgmt, {"op": "shutdown"})["shutdown"] and core.shutdown_requested


def test_errors_name_the_problem(make_core: Callable[..., ServerCore]) -> None:
    mgmt = Management(make_core(), "c172p")
    cases = [
        (b"not json", "not JSON"),
        (b"[1, 2]", "JSON object"),
        (b'{"op": "set_ic", "ic": {"alt_ft": NaN}}', "not JSON"),
        ({"op": 5}, "unknown op"),
        ({"op": "set_ic", "ic": {"altitude": 1}}, "unknown initial condition"),
        ({"op": "set_ic", "ic": {"lat_deg": 123}}, "lat_deg"),
        ({"op": "set_ic", "ic": {"trim": 1}}, "trim"),
        ({"op": "seed", "seed": 1.5}, "seed"),
        ({"op": "subscribe", "addr": "nowhere"}, "HOST:PORT"),
        ({"op": "subscribe", "addr": "192.0.2.1:5000"}, "not an allowed"),
        ({"op": "unsubscribe", "addr": "127.0.0.1:1"}, "not subscribed"),
        (b"x" * 9000, "longer than"),
        ({"op": "set_control_delay", "frames": 13}, "0..12"),
        ({"op": "set_control_delay", "frames": 1.5}, "whole number"),
        ({"op": "set_control_delay"}, "whole number"),
    ]
    for request, text in cases:
        reply = ask(mgmt, request)
        assert reply["ok"] is False and text in reply["error"], (request, reply)


def test_disallowed_sender_gets_no_reply(make_core: Callable[..., ServerCore]) -> None:
    core = make_core()
    mgmt = Management(core, "c172p")
    assert mgmt.handle(b'{"op": "shutdown"}', ("192.0.2.9", 1), 0.0) is None
    assert not core.shutdown_requested and core.counters.mgmt_rejected["disallowed"] == 1


def test_control_delay_is_lockstep_only(make_core: Callable[..., ServerCore]) -> None:
    reply = ask(Management(make_core(mode="realtime"), "c172p"), {"op": "set_control_delay", "frames": 2})
    assert reply["ok"] is False and "lockstep mode only" in reply["error"]
