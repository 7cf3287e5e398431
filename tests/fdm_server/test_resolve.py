"""Destination host names are resolved once, not per datagram; an unresolvable one never stops a server.

``Destinations`` runs on the real resolver (``localhost`` from /etc/hosts, ``.invalid`` names that
never resolve), counted by a wrapper; a whole realtime server is then given host names on the
command line.
"""

from __future__ import annotations

import json
import socket
from collections import Counter

import pytest

from agents.link.servers import start_server
from fdm_server.config import Addr
from fdm_server.resolve import Destinations, is_numeric, lookup

NOWHERE = ("no-such-host.invalid", 5000)


class CountingLookup:
    """The real ``lookup``, counting its calls per address."""

    def __init__(self) -> None:
        self.calls: Counter[Addr] = Counter()

    def __call__(self, addr: Addr, family: int) -> Addr | None:
        self.calls[addr] += 1
        return lookup(addr, family)


def test_a_name_is_resolved_at_start_and_reused() -> None:
    counting = CountingLookup()
    dests = Destinations([("localhost", 5502), ("127.0.0.1", 5503)], now=0.0, refresh_s=60.0,
                         resolve=counting)
    assert counting.calls == Counter({("localhost", 5502): 1})  # numeric addresses need no lookup
    for i in range(1000):
        assert dests.get(("localhost", 5502), now=i * 0.01) == ("127.0.0.1", 5502)
        assert dests.get(("127.0.0.1", 5503), now=i * 0.01) == ("127.0.0.1", 5503)
    assert counting.calls[("localhost", 5502)] == 1
    # past refresh_s a background lookup refreshes it; the known address serves meanwhile
    assert dests.get(("localhost", 5502), now=61.0) == ("127.0.0.1", 5502)
    assert dests.wait_idle()
    assert counting.calls[("localhost", 5502)] == 2
    dests.get(("localhost", 5502), now=62.0)
    assert counting.calls[("localhost", 5502)] == 2


def test_an_unresolvable_name_is_retried_every_retry_s_and_dropped_meanwhile() -> None:
    counting = CountingLookup()
    dests = Destinations([NOWHERE], now=0.0, retry_s=2.0, resolve=counting)
    assert counting.calls[NOWHERE] == 1
    assert all(dests.get(NOWHERE, now=t / 100) is None for t in range(199))  # 0 .. 1.98 s
    assert counting.calls[NOWHERE] == 1
    assert dests.get(NOWHERE, now=2.5) is None
    assert dests.wait_idle()
    assert counting.calls[NOWHERE] == 2
    # a name first seen while serving (a subscriber-like destination) is looked up off the loop
    assert dests.get(("localhost", 7000), now=3.0) is None
    assert dests.wait_idle()
    assert dests.get(("localhost", 7000), now=3.1) == ("127.0.0.1", 7000)


def test_is_numeric() -> None:
    assert is_numeric("10.55.0.3") and is_numeric("::1")
    assert not is_numeric("viewer") and not is_numeric("localhost")


@pytest.mark.process
def test_a_realtime_server_sends_to_host_names_and_survives_an_absent_viewer() -> None:
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.settimeout(10.0)
    port = sink.getsockname()[1]
    with start_server(["--state-to", f"localhost:{port}", "--mp-to", f"{NOWHERE[0]}:{NOWHERE[1]}",
                       "--state-hz", "30"], mode="realtime") as server:
        for _ in range(10):
            data, src = sink.recvfrom(65535)
            assert data and src[1] == server.ctrl_addr[1]  # the state stream, from the ctrl socket
        mgmt = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        mgmt.settimeout(5.0)
        mgmt.sendto(json.dumps({"op": "counters", "id": 1}).encode(), server.mgmt_addr)
        reply = json.loads(mgmt.recv(65535))
        mgmt.close()
        assert server.poll() is None
    sink.close()
    assert reply["ok"] and reply["send_errors"] >= 10  # the viewer's datagrams, dropped
