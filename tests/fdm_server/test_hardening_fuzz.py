"""Fuzzing the management channel and the controls input (hypothesis), in both modes.

Looked for: any exception out of the server's handlers, and any datagram that changes an aircraft
its sender does not own (a stranger's controls, a disallowed sender's management request). The
examples are bounded so the file runs in well under a minute.
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Callable
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import protocol
import protocol.generic as generic
from agents.link.aircraft_state import Controls
from fdm_server.core import ServerCore
from fdm_server.management import Management
from fdm_server.sim import Sim

OWNER = ("127.0.0.1", 40000)
STRANGER = ("127.0.0.1", 40001)
OUTSIDER = ("192.0.2.50", 40002)  # not on either allow list
MGMT = ("127.0.0.1", 45000)
FUZZ = settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

_CTRLS = generic.load(protocol.xml_path("testbed-ctrls")).input
assert _CTRLS is not None
_SIZE = _CTRLS.record_size or 0
_GOOD = _CTRLS.encode(Controls().to_wire(1, 1))
_FORMAT = ">" + "f" * 12 + "dd"  # the shipped controls record: 12 floats, seq and episode doubles
assert struct.calcsize(_FORMAT) == _SIZE

_float32s = st.one_of(st.floats(width=32), st.sampled_from([0.0, -0.0, 1.0, -1.0, 1.5, 3.4e38, -3.4e38]))
_doubles = st.one_of(
    st.floats(),  # NaN and the infinities included
    st.sampled_from([0.0, -0.0, 1.0, 2.0, 2.0**53, 2.0**53 - 1, 2.0**53 + 2, -1.0, 0.5, 1e300]),
)
_records = st.tuples(*([_float32s] * 12), _doubles, _doubles).map(lambda v: struct.pack(_FORMAT, *v))
_datagrams = st.one_of(
    st.binary(max_size=2 * _SIZE),
    _records,
    st.tuples(st.integers(0, _SIZE - 1), st.binary(min_size=1, max_size=8)).map(
        lambda m: (_GOOD[: m[0]] + m[1] + _GOOD[m[0] + len(m[1]):])[:_SIZE + 4]),
)

_json = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-(2**70), 2**70), st.floats(allow_nan=False),
              st.text(max_size=20)),
    lambda inner: st.one_of(st.lists(inner, max_size=4),
                            st.dictionaries(st.text(max_size=8), inner, max_size=4)),
    max_leaves=12,
)
_ops = st.sampled_from(["ping", "set_ic", "reset", "claim", "seed", "set_control_delay", "pause", "resume",
                        "counters", "subscribe", "unsubscribe", "shutdown", "nonsense"])
_fields = st.sampled_from(["ic", "seed", "frames", "addr", "owner", "id", "reset", "lat_deg"])
_requests = st.one_of(
    st.builds(lambda op, extra: json.dumps({"op": op, **extra}).encode(), _ops,
              st.dictionaries(_fields, _json, max_size=3)),
    st.binary(max_size=200),
    _json.map(lambda v: json.dumps(v).encode()),
    st.sampled_from([b'{"op": "ping", "id": 1e400}', b"[" * 50 + b"]" * 50,
                     b'{"op": "set_ic", "ic": {"alt_ft": -1e999}}']),
)


def _snapshot(core: ServerCore, sim: Sim) -> tuple[Any, ...]:
    status = core.status()
    return (sim.frames, core.counters.resets, status["episode"], status["seq"], core.owner, core.paused,
            core.ic, core.seed, core.subscribers, core.control_delay_frames, core.shutdown_requested,
            sim.get("fcs/aileron-cmd-norm"), sim.get("fcs/throttle-cmd-norm[0]"))


@pytest.fixture
def owned(make_core: Callable[..., ServerCore],
          encode_ctrl: Callable[..., bytes]) -> Callable[[str], ServerCore]:
    """One core per test, owned by OWNER (hypothesis runs every example against it: a reset per
    example would cost more than the examples)."""
    cores: dict[str, ServerCore] = {}

    def make(mode: str) -> ServerCore:
        if mode not in cores:
            core = cores[mode] = make_core(now=0.0, mode=mode)
            core.receive_datagram(encode_ctrl(1, 1, Controls(aileron=0.25, throttle=0.7)), OWNER, 0.0)
            core.datagrams_to_send(0.05)
        return cores[mode]

    return make


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
@FUZZ
@given(data=st.lists(_datagrams, min_size=1, max_size=6))
def test_a_strangers_controls_change_nothing(owned: Callable[[str], ServerCore], shared_sim: Sim, mode: str,
                                              data: list[bytes]) -> None:
    core = owned(mode)
    before = _snapshot(core, shared_sim)
    rejected = (core.counters.rejected["not_owner"], core.counters.rejected["disallowed"])
    for datagram in data:
        core.receive_datagram(datagram, STRANGER, 0.06)
        core.receive_datagram(datagram, OUTSIDER, 0.06)
    core.datagrams_to_send(0.06)
    assert _snapshot(core, shared_sim)[1:] == before[1:]
    if mode == "lockstep":
        assert shared_sim.frames == before[0]
    assert (core.counters.rejected["not_owner"], core.counters.rejected["disallowed"]) == (
        rejected[0] + len(data), rejected[1] + len(data))


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
@FUZZ
@given(data=st.lists(_datagrams, min_size=1, max_size=6))
def test_the_owners_junk_never_raises_and_never_flies_out_of_bounds(
    owned: Callable[[str], ServerCore], shared_sim: Sim, mode: str, data: list[bytes]
) -> None:
    core = owned(mode)
    counters = core.counters
    already = counters.steps + sum(counters.rejected.values()) + counters.duplicates
    for i, datagram in enumerate(data):
        core.receive_datagram(datagram, OWNER, 0.06 + 0.001 * i)
        core.datagrams_to_send(0.06 + 0.001 * i)
    aileron, throttle = shared_sim.get("fcs/aileron-cmd-norm"), shared_sim.get("fcs/throttle-cmd-norm[0]")
    assert -1.0 <= aileron <= 1.0 and 0.0 <= throttle <= 1.0
    status = core.status()
    for number in (status["episode"], status["seq"]):
        assert isinstance(number, float) and 0.0 <= number < 2.0**53 and number % 1.0 == 0.0
    counted = counters.steps + sum(counters.rejected.values()) + counters.duplicates
    if mode == "lockstep":
        assert counted == already + len(data)  # every datagram stepped, was a duplicate, or was counted


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
@FUZZ
@given(requests=st.lists(_requests, min_size=1, max_size=5))
def test_management_requests_always_get_a_json_reply(
    owned: Callable[[str], ServerCore], shared_sim: Sim, mode: str, requests: list[bytes]
) -> None:
    core = owned(mode)
    core.shutdown_requested = False  # an earlier example's shutdown (the adapter would have exited)
    mgmt = Management(core, "c172p")
    outsider_view = _snapshot(core, shared_sim)
    for request in requests:
        assert mgmt.handle(request, OUTSIDER, 0.1) is None
    assert _snapshot(core, shared_sim) == outsider_view
    for request in requests:
        reply = mgmt.handle(request, MGMT, 0.1)
        assert reply is not None
        answer = json.loads(reply)
        assert isinstance(answer, dict) and isinstance(answer["ok"], bool)
        assert answer["ok"] or isinstance(answer["error"], str)
    assert all(math.isfinite(v) for v in core.ic.to_dict().values() if isinstance(v, float))
