"""Management datagrams that once ended the server: each gets an error reply or is counted."""

from __future__ import annotations

import json
from collections.abc import Callable

import pytest

from fdm_server.core import ServerCore
from fdm_server.management import Management

ME = ("127.0.0.1", 45000)

HOSTILE = [
    b'{"op": "ping", "id": 1e400}',  # JSON numbers too big for a double parse as infinity
    b'{"op": "set_ic", "ic": {"alt_ft": 1e400}}',
    b'{"op": "seed", "seed": -1e400}',
    b"[" * 4000 + b"]" * 4000,  # nesting deeper than the recursion limit
    b'{"op": "ping", "id": ' + b"[" * 4000 + b"]" * 4000 + b"}",
    b'{"op": "subscribe", "addr": ' + b"{" * 3000 + b"}",
    b"\xff\xfe{}",
]


@pytest.mark.parametrize("data", HOSTILE, ids=range(len(HOSTILE)))
def test_hostile_requests_get_an_error_reply_and_the_server_serves_on(
    make_core: Callable[..., ServerCore], data: bytes
) -> None:
    core = make_core()
    mgmt = Management(core, "c172p")
    reply = mgmt.handle(data, ME, 100.0)
    assert reply is not None
    answer = json.loads(reply)
    assert answer["ok"] is False and answer["error"], answer
    assert core.counters.mgmt_rejected["bad_request"] == 1
    assert json.loads(mgmt.handle(b'{"op": "ping", "id": 7}', ME, 100.0) or b"{}")["id"] == 7
    assert core.ic.alt_ft == 3000.0 and core.seed == 0


@pytest.mark.parametrize("key", ["lat_deg", "lon_deg", "alt_ft", "heading_deg", "speed_kt"])
@pytest.mark.parametrize("value", [1e300, -1e300])
def test_every_ic_field_is_range_checked(make_core: Callable[..., ServerCore], key: str,
                                         value: float) -> None:
    core = make_core()
    mgmt = Management(core, "c172p")
    before = core.ic
    answer = json.loads(mgmt.handle(json.dumps({"op": "set_ic", "ic": {key: value}}).encode(), ME, 100.0)
                        or b"{}")
    assert answer["ok"] is False and key in answer["error"] and "outside" in answer["error"]
    assert core.ic == before


def test_management_has_its_own_allow_list(make_core: Callable[..., ServerCore]) -> None:
    core = make_core(allow=("192.0.2.0/24",))  # remote controls allowed: management stays loopback
    mgmt = Management(core, "c172p")
    assert mgmt.handle(b'{"op": "shutdown"}', ("192.0.2.9", 1), 0.0) is None
    assert not core.shutdown_requested and core.counters.mgmt_rejected["disallowed"] == 1
    assert json.loads(mgmt.handle(b'{"op": "ping"}', ME, 0.0) or b"{}")["ok"] is True
    remote = Management(make_core(mgmt_allow=("198.51.100.0/24",)), "c172p")
    assert json.loads(remote.handle(b'{"op": "ping"}', ("198.51.100.3", 9), 0.0) or b"{}")["ok"] is True
    assert remote.handle(b'{"op": "ping"}', ("192.0.2.9", 1), 0.0) is None


@pytest.mark.parametrize("host", ["::ffff:127.0.0.1", "::ffff:127.8.9.10", "127.0.0.1", "::1"])
def test_ipv4_mapped_loopback_is_loopback(make_core: Callable[..., ServerCore], host: str) -> None:
    core = make_core()
    assert core.allowed(host) and Management(core, "c172p").allowed(host)


def test_ipv4_mapped_addresses_are_judged_by_the_address_they_map(
    make_core: Callable[..., ServerCore],
) -> None:
    core = make_core(allow=("192.0.2.0/24",))
    assert core.allowed("::ffff:192.0.2.5") and not core.allowed("::ffff:198.51.100.1")
    assert not make_core().allowed("::ffff:192.0.2.5")
