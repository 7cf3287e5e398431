"""Clients for one fdm_server: lockstep (request/reply with resend) and realtime (subscribe, latest).

Both speak the testbed's generic-protocol files through ``protocol.generic`` and hand back
``AircraftState`` (SI units) built by ``AircraftState.from_wire``.

Lockstep (``LockstepClient``)::

    client = LockstepClient(server.ctrl_addr, server.mgmt_addr)
    state = client.reset({"alt_ft": 4000})       # new episode; trimmed controls in client.trim_controls
    state = client.step(Controls(aileron=0.1))   # one decision: N physics frames on the server

Management requests (``mgmt``, and the first half of ``reset``) wait ``mgmt_timeout_s`` per try
(default: ``timeout_s``, at least 1 s, since a reset reloads and trims JSBSim).

``send`` + ``receive`` split ``step`` so a caller can send to several servers first and then gather
the replies (the servers step in parallel). A reply is matched by its echoed (episode, seq); a
timeout resends the *same* datagram (same seq, so the server re-sends its last state instead of
stepping twice) up to ``retries`` times, then ``FdmTimeout`` is raised.

The wait before a resend adapts to the measured round trip as TCP's retransmission timer does
(RFC 6298): a smoothed round trip ``srtt`` and its variation ``rttvar`` from every reply to a datagram
sent once (Karn's rule: a reply to a resent datagram is ambiguous and not measured), a timeout of
``srtt + 4 * rttvar`` kept within ``min_timeout_s`` .. ``timeout_s``, doubled for each resend of the
same datagram (up to ``timeout_s``). Before the first measurement it is ``timeout_s``. The default
budget, ``DEFAULT_RETRIES`` resends, survives a link that drops 20 % of the datagrams each way: a
try then fails with probability 1 - 0.8^2 = 0.36, all 21 tries of a step with 0.36^21 < 1e-9.

``reset(ic)`` sets the initial conditions on the management channel (when given), asks the server
to reset now and hand the aircraft to whoever starts the next episode (``"owner": "next"``; the
reply carries the trim result), then starts a new episode with the trimmed controls: the returned
state is one step (``frames_per_step`` frames) into the episode, and this client owns the aircraft
(datagrams from other senders are dropped by the server). The episode number is chosen above the
server's current one, so a client that restarts never collides with the previous client's numbers;
it stays below 2^53 (the server's limit), starting again from 1 at the top.

Realtime (``RealtimeClient``): ``subscribe()`` binds a local UDP port and asks the server to stream
state to it; ``latest()`` drains what has arrived without blocking (newest wins); ``wait_state``
blocks for the next one; ``send`` sends controls (latest wins on the server). ``subscribe_to``
listens to another server's stream (a tracker watching its target).
"""

from __future__ import annotations

import itertools
import json
import random
import select
import socket
import struct
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import protocol
import protocol.generic as generic
from agents.link.aircraft_state import EPISODE, SEQ, AircraftState, Controls, compile_state_from_values
from protocol.errors import RemoteProtocolError

Addr = tuple[str, int]
MGMT_TIMEOUT_FLOOR_S = 1.0
DEFAULT_RETRIES = 20
"""Resends per step before ``FdmTimeout`` (survives 20 % loss each way; see the module docstring)."""
MIN_TIMEOUT_S = 0.01
"""Floor of the adaptive resend timeout: a busy machine's scheduling jitter, not the wire, sets it."""
MGMT_RETRIES = 8
"""Resends of one management request at most (each waits ``mgmt_timeout_s``; see ``_mgmt_timeout``)."""
MAX_EPISODE = 2**53 - 1
"""The largest episode number the server takes (every whole number up to here is exact in a double)."""


class FdmError(RuntimeError):
    """The server answered a management request with ``{"ok": false}``."""


class FdmTimeout(TimeoutError):
    """No reply after every retry; the message says what was asked of whom."""


def _udp_socket(peer: Addr, *, timeout_s: float | None) -> socket.socket:
    family = socket.AF_INET6 if ":" in peer[0] else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_DGRAM)
    sock.bind(("::1" if family == socket.AF_INET6 else "127.0.0.1", 0) if _is_loopback(peer[0]) else ("", 0))
    if timeout_s is not None:
        # A kernel receive timeout instead of Python's settimeout: one syscall per recv, not two.
        secs = int(timeout_s)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO,
                        struct.pack("ll", secs, int((timeout_s - secs) * 1e6)))
    return sock


def _format(addr: Addr) -> str:
    return f"[{addr[0]}]:{addr[1]}" if ":" in addr[0] else f"{addr[0]}:{addr[1]}"


def _is_loopback(host: str) -> bool:
    return host in ("localhost", "::1") or host.startswith("127.")


class _Management:
    """JSON request/reply on the management channel, with resend on timeout."""

    def __init__(self, mgmt_addr: Addr, timeout_s: float, retries: int) -> None:
        self.addr = mgmt_addr
        self._timeout_s = timeout_s
        self._retries = retries
        self._sock = _udp_socket(mgmt_addr, timeout_s=None)
        self._sock.connect(mgmt_addr)
        self.local_addr: Addr = self._sock.getsockname()[:2]
        # Ids start at a random point: the server answers a repeated (sender, id) from memory, and a
        # later client may get the same ephemeral port; its requests must not look like repeats.
        self._ids = itertools.count(random.getrandbits(40) + 1)

    def request(self, op: str, fields: Mapping[str, Any]) -> dict[str, Any]:
        request_id = next(self._ids)
        data = json.dumps({"op": op, "id": request_id, **fields}).encode()
        for _ in range(self._retries + 1):
            try:
                self._sock.send(data)
            except ConnectionRefusedError:
                pass  # an ICMP error from an earlier try; resend after the wait
            reply = self._wait(request_id, time.monotonic() + self._timeout_s)
            if reply is not None:
                if not reply.get("ok"):
                    raise FdmError(f"fdm_server {self.addr[0]}:{self.addr[1]} {op}: {reply.get('error')}")
                return reply
        raise FdmTimeout(f"no reply to management {op!r} from {self.addr[0]}:{self.addr[1]} "
                         f"after {self._retries + 1} tries of {self._timeout_s} s")

    def _wait(self, request_id: int, deadline: float) -> dict[str, Any] | None:
        while (left := deadline - time.monotonic()) > 0:
            ready, _, _ = select.select([self._sock], [], [], left)
            if not ready:
                return None
            try:
                reply = json.loads(self._sock.recv(65535))
            except (ConnectionRefusedError, ValueError):
                continue
            if isinstance(reply, dict) and reply.get("id") == request_id:
                return reply
        return None

    def close(self) -> None:
        self._sock.close()


_FastPath = tuple[
    Callable[[bytes], tuple[Any, ...] | None], Callable[[tuple[Any, ...]], AircraftState], int, int
]


def _reply_fast_path(state: generic.Direction) -> _FastPath | None:
    """(tuple decoder, AircraftState builder, index of seq, index of episode) for a state protocol
    the C codec takes whole; None otherwise (replies then go through ``decode`` and ``from_wire``,
    which give the same states)."""
    decoder = state.tuple_decoder()
    nodes = [c.node for c in state.chunks]
    build = compile_state_from_values(
        nodes, {i for i, c in enumerate(state.chunks) if c.type is generic.ChunkType.BOOL})
    if decoder is None or build is None:
        return None
    where = {node: i for i, node in enumerate(nodes)}  # the last chunk of a node wins, as in a dict
    return decoder, build, where[SEQ], where[EPISODE]


def _mgmt_timeout(timeout_s: float, mgmt_timeout_s: float | None) -> float:
    # A reset reloads and trims JSBSim (tens of ms, more on a busy machine): management requests
    # get at least a second unless told otherwise, however short the per-step timeout is.
    return mgmt_timeout_s if mgmt_timeout_s is not None else max(timeout_s, MGMT_TIMEOUT_FLOOR_S)


def _load(path: str | Path | None, default: str) -> generic.Protocol:
    return generic.load(path if path is not None else protocol.xml_path(default))


class ResendTimer:
    """TCP's retransmission timer (RFC 6298) for request/reply over UDP: ``timeout_s`` after
    ``attempt`` resends of one request; ``sample`` feeds a measured round trip."""

    ALPHA = 1 / 8
    BETA = 1 / 4

    def __init__(self, initial_s: float, floor_s: float, ceiling_s: float) -> None:
        if not 0.0 < floor_s <= ceiling_s:
            raise ValueError(f"resend timeout floor {floor_s} s must be positive and at most the ceiling "
                             f"{ceiling_s} s")
        self.floor_s, self.ceiling_s = floor_s, ceiling_s
        self.srtt_s: float | None = None
        self.rttvar_s = 0.0
        self.rto_s = min(max(initial_s, floor_s), ceiling_s)

    def sample(self, rtt_s: float) -> None:
        """One round trip of a request sent once."""
        if self.srtt_s is None:
            self.srtt_s, self.rttvar_s = rtt_s, rtt_s / 2
        else:
            self.rttvar_s += self.BETA * (abs(self.srtt_s - rtt_s) - self.rttvar_s)
            self.srtt_s += self.ALPHA * (rtt_s - self.srtt_s)
        self.rto_s = min(max(self.srtt_s + 4.0 * self.rttvar_s, self.floor_s), self.ceiling_s)

    def timeout_s(self, attempt: int) -> float:
        """How long to wait for the reply to try ``attempt`` (0: the first send)."""
        return min(self.rto_s * (2.0 ** min(attempt, 30)), self.ceiling_s)


class LockstepClient:
    """Drive one lockstep fdm_server (see the module docstring).

    ``timeout_s`` is the resend timeout's ceiling (and its value before the first measured round
    trip), ``min_timeout_s`` its floor; ``retries`` resends per step before ``FdmTimeout``."""

    def __init__(self, ctrl_addr: Addr, mgmt_addr: Addr, *, ctrls_protocol: str | Path | None = None,
                 state_protocol: str | Path | None = None, timeout_s: float = 0.5,
                 retries: int = DEFAULT_RETRIES, mgmt_timeout_s: float | None = None, spin_s: float = 0.0,
                 min_timeout_s: float = MIN_TIMEOUT_S) -> None:
        ctrls = _load(ctrls_protocol, "testbed-ctrls").input
        state = _load(state_protocol, "testbed-state").output
        if ctrls is None or state is None:
            raise ValueError("the controls protocol needs an <input> and the state protocol an <output>")
        self._ctrls, self._state = ctrls, state
        self._reply_fast_path = _reply_fast_path(state)
        self.ctrl_addr, self.mgmt_addr = ctrl_addr, mgmt_addr
        self.timeout_s, self.retries = timeout_s, retries
        self.timer = ResendTimer(timeout_s, min(min_timeout_s, timeout_s), timeout_s)
        """The adaptive resend timeout (``timer.srtt_s``: the smoothed round trip measured so far)."""
        self.spin_s = spin_s
        """Busy-poll this long for each reply before blocking (pairs with the server's --spin-us)."""
        self._sock = _udp_socket(ctrl_addr, timeout_s=min(min_timeout_s, timeout_s))
        self._sock.connect(ctrl_addr)  # the kernel drops datagrams from anyone but the server
        poller = select.poll()
        poller.register(self._sock, select.POLLIN)
        self._spin_poll = poller.poll
        self._mgmt = _Management(mgmt_addr, _mgmt_timeout(timeout_s, mgmt_timeout_s),
                                 min(retries, MGMT_RETRIES))
        self.episode = 0
        self.seq = 0
        self._pending: bytes | None = None
        self._sent_at = 0.0
        self.trim_controls = Controls()
        """The controls the last reset's trim found (FlightGear conventions)."""
        self.last_reset: dict[str, Any] = {}
        """The last management ``reset`` reply (``trimmed``, ``trim_error``, ``controls``, ``ic``)."""
        self.resends = 0
        self.stale = 0
        """Replies ignored because they answered an older request (late duplicates)."""

    def mgmt(self, op: str, **fields: Any) -> dict[str, Any]:
        """One management request; returns the reply; FdmError when it says ok false."""
        return self._mgmt.request(op, fields)

    @property
    def local_addr(self) -> Addr:
        """This client's controls socket (host, port), as a loopback or connected server sees it."""
        host, port = self._sock.getsockname()[:2]
        return host, port

    def claim(self) -> dict[str, Any]:
        """Take the aircraft for this client's controls socket at once (management ``claim``), to
        carry on its current episode; ``reset`` takes it for a new episode without this."""
        return self.mgmt("claim", owner=_format(self.local_addr))

    def reset(self, ic: Mapping[str, Any] | None = None) -> AircraftState:
        """Start a new episode (at ``ic`` when given, else the server's current initial conditions)."""
        if ic is not None:
            self.mgmt("set_ic", ic=dict(ic))
        self.last_reset = self.mgmt("reset", owner="next")
        self.trim_controls = Controls.from_wire(self.last_reset["controls"])
        server_episode = int(self.last_reset.get("episode", 0))
        self.episode = max(self.episode, server_episode) + 1
        if self.episode > MAX_EPISODE:  # the top of the exact doubles: count again from the bottom
            self.episode = 1 if server_episode != 1 else 2
        self.seq = 0
        return self.step(self.trim_controls)

    def send(self, controls: Controls) -> None:
        """Send the next step's controls (seq + 1); collect the reply with ``receive``."""
        self.seq += 1
        self._pending = self._ctrls.encode(controls.to_wire(self.seq, self.episode))
        self._sent_at = time.monotonic()
        self._transmit()

    def _transmit(self) -> None:
        assert self._pending is not None
        try:
            self._sock.send(self._pending)
        except ConnectionRefusedError:
            pass  # ICMP from an earlier datagram; the resend logic covers a server that is gone

    def receive(self) -> AircraftState:
        """The reply to the last ``send``; resends on timeout; FdmTimeout after ``retries``."""
        if self._pending is None:
            raise RuntimeError("receive() without a pending send()")
        timer = self.timer
        waited = 0.0
        for attempt in range(self.retries + 1):
            if attempt:
                self.resends += 1
                self._transmit()
            wait = timer.timeout_s(attempt)
            waited += wait
            state = self._wait_reply(time.monotonic() + wait)
            if state is not None:
                if attempt == 0:  # Karn: only a datagram sent once gives an unambiguous round trip
                    timer.sample(time.monotonic() - self._sent_at)
                self._pending = None
                return state
        host, port = self.ctrl_addr
        raise FdmTimeout(f"no state from fdm_server {host}:{port} for episode {self.episode} seq {self.seq} "
                         f"after {self.retries + 1} tries ({waited:.2f} s in all)")

    def _recv_spinning(self, size: int) -> bytes:
        # poll(0) until readable: a quarter of a failed non-blocking recv's cost (no exception),
        # so the reply is seen sooner after it lands.
        poll, clock = self._spin_poll, time.monotonic
        until = clock() + self.spin_s
        while clock() < until:
            if poll(0):
                break
        return self._sock.recv(size)

    def _wait_reply(self, deadline: float) -> AircraftState | None:
        recv = self._recv_spinning if self.spin_s > 0.0 else self._sock.recv
        decode = self._state.decode
        fast = self._reply_fast_path
        while True:
            try:
                data = recv(65535)
            except (BlockingIOError, TimeoutError, ConnectionRefusedError):
                if time.monotonic() >= deadline:
                    return None
                continue
            if fast is not None:  # a well-formed datagram straight into AircraftState, no dict
                values_in_order = fast[0](data)
                if values_in_order is not None:
                    if values_in_order[fast[2]] == self.seq and values_in_order[fast[3]] == self.episode:
                        return fast[1](values_in_order)
                    self.stale += 1
                    if time.monotonic() >= deadline:
                        return None
                    continue
            try:
                values = decode(data)
            except RemoteProtocolError:
                self.stale += 1
                continue
            if values.get(SEQ) == self.seq and values.get(EPISODE) == self.episode:
                return AircraftState.from_wire(values)
            self.stale += 1
            if time.monotonic() >= deadline:
                return None

    def step(self, controls: Controls) -> AircraftState:
        """``send`` then ``receive``."""
        self.send(controls)
        return self.receive()

    def close(self) -> None:
        """Close both sockets."""
        self._sock.close()
        self._mgmt.close()

    def __enter__(self) -> LockstepClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class StateSubscription:
    """A local UDP port that one server streams state to (``subscribe`` on its management channel)."""

    def __init__(self, mgmt_addr: Addr, *, state_protocol: str | Path | None = None,
                 timeout_s: float = 0.5, retries: int = 5) -> None:
        state = _load(state_protocol, "testbed-state").output
        if state is None:
            raise ValueError("the state protocol needs an <output> section")
        self._decode = state.decode
        self._mgmt = _Management(mgmt_addr, _mgmt_timeout(timeout_s, None), retries)
        # Bind to the local address the server sees us from (the connected management socket's),
        # so the subscription names a reachable address on another host too.
        local_host = self._mgmt.local_addr[0]
        family = socket.AF_INET6 if ":" in local_host else socket.AF_INET
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        self._sock.bind((local_host, 0))
        self._sock.setblocking(False)
        self.addr: Addr = self._sock.getsockname()[:2]
        self._mgmt.request("subscribe", {"addr": _format(self.addr)})
        self._latest: AircraftState | None = None
        self.received = 0
        self.bad = 0

    def _drain(self) -> bool:
        got = False
        while True:
            try:
                data = self._sock.recv(65535)
            except (BlockingIOError, ConnectionRefusedError):
                return got
            try:
                self._latest = AircraftState.from_wire(self._decode(data))
            except (RemoteProtocolError, KeyError, ValueError, TypeError):
                self.bad += 1
                continue
            self.received += 1
            got = True

    def latest(self) -> AircraftState | None:
        """Newest state received so far (draining the socket without blocking); None before any."""
        self._drain()
        return self._latest

    def wait_state(self, timeout_s: float) -> AircraftState:
        """Block until a new state arrives (newest of a burst wins); FdmTimeout after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while not self._drain():
            left = deadline - time.monotonic()
            if left <= 0:
                raise FdmTimeout(f"no state on {self.addr[0]}:{self.addr[1]} within {timeout_s} s")
            select.select([self._sock], [], [], left)
        assert self._latest is not None
        return self._latest

    def close(self) -> None:
        """Unsubscribe (best effort) and close."""
        try:
            self._mgmt.request("unsubscribe", {"addr": _format(self.addr)})
        except (FdmError, FdmTimeout, OSError):
            pass
        self._sock.close()
        self._mgmt.close()


def subscribe_to(mgmt_addr: Addr, *, state_protocol: str | Path | None = None,
                 timeout_s: float = 0.5, retries: int = 5) -> StateSubscription:
    """Listen to the state stream of the server whose management channel is ``mgmt_addr``."""
    return StateSubscription(mgmt_addr, state_protocol=state_protocol, timeout_s=timeout_s, retries=retries)


class RealtimeClient:
    """Fly one realtime fdm_server (see the module docstring)."""

    def __init__(self, ctrl_addr: Addr, mgmt_addr: Addr, *, ctrls_protocol: str | Path | None = None,
                 state_protocol: str | Path | None = None, timeout_s: float = 0.5, retries: int = 5,
                 mgmt_timeout_s: float | None = None) -> None:
        ctrls = _load(ctrls_protocol, "testbed-ctrls").input
        if ctrls is None:
            raise ValueError("the controls protocol needs an <input> section")
        self._encode = ctrls.encode
        self._state_protocol = state_protocol
        self.ctrl_addr, self.mgmt_addr = ctrl_addr, mgmt_addr
        self.timeout_s, self.retries = timeout_s, retries
        self._sock = _udp_socket(ctrl_addr, timeout_s=None)
        self._sock.connect(ctrl_addr)
        self._mgmt = _Management(mgmt_addr, _mgmt_timeout(timeout_s, mgmt_timeout_s), retries)
        self._subscriptions: list[StateSubscription] = []
        self._own: StateSubscription | None = None
        self.seq = 0
        self.episode = 0

    def mgmt(self, op: str, **fields: Any) -> dict[str, Any]:
        """One management request; returns the reply; FdmError when it says ok false."""
        return self._mgmt.request(op, fields)

    def subscribe(self) -> Addr:
        """Bind a local port and have this server stream state to it; returns the local address."""
        if self._own is None:
            self._own = self.subscribe_to(self.mgmt_addr)
        return self._own.addr

    def subscribe_to(self, mgmt_addr: Addr) -> StateSubscription:
        """Also listen to another server's state (closed with this client)."""
        sub = subscribe_to(mgmt_addr, state_protocol=self._state_protocol, timeout_s=self.timeout_s,
                           retries=self.retries)
        self._subscriptions.append(sub)
        return sub

    def _own_subscription(self) -> StateSubscription:
        if self._own is None:
            raise RuntimeError("call subscribe() first")
        return self._own

    def latest(self) -> AircraftState | None:
        """Newest state from this server so far (non-blocking); None before any."""
        return self._own_subscription().latest()

    def wait_state(self, timeout_s: float) -> AircraftState:
        """Block until this server's next state; FdmTimeout after ``timeout_s``."""
        return self._own_subscription().wait_state(timeout_s)

    def send(self, controls: Controls) -> None:
        """Send controls (the server applies the latest at its next frame and echoes this seq)."""
        self.seq += 1
        try:
            self._sock.send(self._encode(controls.to_wire(self.seq, self.episode)))
        except ConnectionRefusedError:
            pass

    def close(self) -> None:
        """Unsubscribe everything and close every socket."""
        for sub in self._subscriptions:
            sub.close()
        self._subscriptions.clear()
        self._own = None
        self._sock.close()
        self._mgmt.close()

    def __enter__(self) -> RealtimeClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

