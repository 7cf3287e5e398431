"""Hardening against whole servers over real loopback UDP: hostile management datagrams, allow lists."""

from __future__ import annotations

import json
import socket

import pytest

from agents.link.fdm_client import LockstepClient
from agents.link.servers import start_server

pytestmark = pytest.mark.process


def ask_raw(sock: socket.socket, addr: tuple[str, int], data: bytes) -> dict[str, object]:
    """Send one management request; the next JSON datagram (state datagrams are skipped)."""
    sock.sendto(data, addr)
    while True:
        reply, _ = sock.recvfrom(65535)
        if reply.startswith(b"{"):
            answer: dict[str, object] = json.loads(reply)
            return answer


def test_hostile_management_datagrams_do_not_end_the_server() -> None:
    with start_server([]) as srv, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.settimeout(10.0)
        for data in (b'{"op": "ping", "id": 1e400}', b"[" * 5000 + b"]" * 5000,
                     b'{"op": "set_ic", "ic": {"heading_deg": 1e300}}'):
            answer = ask_raw(sock, srv.mgmt_addr, data)
            assert answer["ok"] is False and answer["error"]
        assert ask_raw(sock, srv.mgmt_addr, b'{"op": "ping", "id": 3}')["id"] == 3
        assert srv.poll() is None


def test_dual_stack_listen_accepts_ipv4_loopback_clients() -> None:
    with start_server(["--listen", "[::]:0"]) as srv, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.settimeout(10.0)
        mgmt = ("127.0.0.1", srv.mgmt_addr[1])
        assert ask_raw(sock, mgmt, b'{"op": "ping"}')["ok"] is True
        client = LockstepClient(("127.0.0.1", srv.ctrl_addr[1]), mgmt, timeout_s=2.0)
        with client:
            state = client.reset()
            assert state.seq == 1 and client.resends == 0
        counters = ask_raw(sock, mgmt, b'{"op": "counters"}')
        assert counters["rejected"] == {**counters["rejected"], "disallowed": 0}  # type: ignore[dict-item]


def test_a_burst_of_resets_does_not_stop_the_state_stream() -> None:
    """Management replies and state datagrams reach one socket: state must interleave the replies."""
    with start_server(["--mode", "realtime"]) as srv, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(10.0)
        assert ask_raw(sock, srv.mgmt_addr, b'{"op": "subscribe"}')["ok"] is True  # state to this socket
        bursts = 40
        for i in range(bursts):
            sock.sendto(b'{"op": "reset", "id": %d}' % i, srv.mgmt_addr)
        arrivals: list[str] = []
        while arrivals.count("reply") < bursts:
            data = sock.recv(65535)
            arrivals.append("reply" if data.startswith(b"{") else "state")
        first, last = arrivals.index("reply"), len(arrivals) - 1
        assert arrivals[first:last].count("state") >= 2, arrivals
        assert ask_raw(sock, srv.mgmt_addr, b'{"op": "counters"}')["resets"] == bursts + 1


def test_subscriptions_are_limited_per_sender() -> None:
    with start_server([]) as srv, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.settimeout(10.0)
        answers = [ask_raw(sock, srv.mgmt_addr, b'{"op": "subscribe", "addr": "127.0.0.1:%d"}' % (50000 + i))
                   for i in range(6)]
        assert [a["ok"] for a in answers] == [True] * 4 + [False] * 2
        assert "4 subscriptions" in str(answers[4]["error"])
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as other:
            other.settimeout(10.0)
            assert ask_raw(other, srv.mgmt_addr, b'{"op": "subscribe"}')["subscribers"] == 5
