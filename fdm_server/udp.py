"""The thin socket adapter: owns the UDP sockets and the wall clock, feeds ``core`` and ``management``.

One thread, one ``epoll`` loop (``serve_together``) over each served aircraft's controls and
management sockets (plus ``--native-ctrls-listen``, FlightGear's FGNetCtrls in) and a wake-up
socket that SIGINT/SIGTERM write to (``signal.set_wakeup_fd``), so a signal ends the loop cleanly
even while it waits. A process usually serves one aircraft (one ``UdpServer``); with
``--aircraft-count`` it serves several, each ``UdpServer`` with its own sockets, core and
management, and one wake-up answers every aircraft whose controls arrived. Every datagram queued
by a socket is read before the core is asked for output (FlightGear drains its socket inputs the
same way); state, FGNetFDM and multiplayer datagrams leave from the
controls socket, management replies from the management socket.

Management work is bounded so that it cannot starve the simulation: each wake-up serves at most
``MGMT_PER_WAKE`` requests and stops once they took ``MGMT_BUDGET_S``; the management socket is then
not read again for as long as that work took (management gets at most about half the wall time,
whatever arrives: a burst of ``reset`` requests, ~20 ms each, is served one every ~40 ms while the
physics frames and the state stream go on between them). Requests that wait stay queued in the
kernel's socket buffer and are served in order; the client's resend covers what the kernel drops.
"""

from __future__ import annotations

import functools
import json
import os
import select
import signal
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import FrameType

from fdm_server.config import Addr, ServerConfig, format_addr
from fdm_server.core import ServerCore
from fdm_server.management import Management
from fdm_server.resolve import Destinations

MAX_DATAGRAM = 65535
DRAIN_LIMIT = 256  # datagrams read from one socket per wake-up, so a flood cannot starve the clock
MGMT_PER_WAKE = 16
"""Management requests served per wake-up at most."""
MGMT_BUDGET_S = 0.001
"""Management work per wake-up: once a wake-up's requests took this long, the rest wait."""

Clock = Callable[[], float]


class StartupError(Exception):
    """The server cannot start (bad aircraft, protocol file, address); the text is the one-line error."""


@dataclass(frozen=True, slots=True)
class Bound:
    """The addresses actually bound (ephemeral ports resolved)."""

    ctrl: Addr
    mgmt: Addr
    native_ctrls: Addr | None = None
    """``--native-ctrls-listen`` (None: not listening)."""


def bind_udp(addr: Addr, what: str) -> socket.socket:
    """A non-blocking UDP socket bound to ``addr``; StartupError naming ``what`` on failure."""
    try:
        infos = socket.getaddrinfo(addr[0], addr[1], type=socket.SOCK_DGRAM)
    except socket.gaierror as exc:
        raise StartupError(f"cannot resolve {what} address {format_addr(addr)}: {exc.strerror}") from None
    family, _, _, _, sockaddr = infos[0]
    sock = socket.socket(family, socket.SOCK_DGRAM)
    try:
        sock.bind(sockaddr)
    except OSError as exc:
        sock.close()
        raise StartupError(f"cannot bind {what} address {format_addr(addr)}: {exc.strerror}") from None
    sock.setblocking(False)
    return sock


class UdpServer:
    """Sockets + loop around one ``ServerCore``."""

    def __init__(self, config: ServerConfig, core: ServerCore, management: Management,
                 clock: Clock = time.monotonic) -> None:
        self._config = config
        self._core = core
        self._mgmt = management
        self._clock = clock
        self._ctrl = bind_udp(config.listen, "--listen")
        try:
            self._mgmt_sock = bind_udp(config.mgmt_addr, "--mgmt")
        except StartupError:
            self._ctrl.close()
            raise
        self._native: socket.socket | None = None
        if config.native_ctrls_listen is not None:
            try:
                self._native = bind_udp(config.native_ctrls_listen, "--native-ctrls-listen")
            except StartupError:
                self._ctrl.close()
                self._mgmt_sock.close()
                raise
        # state / viewer host names: resolved here, once, not by every sendto
        self._dests = Destinations([*config.state_to, *config.native_fdm_to, *config.mp_to],
                                   self._ctrl.family, clock())
        self._mgmt_muted_until: float | None = None  # management is not read before this time
        self._poller: select.epoll | None = None  # set by serve_together

    @property
    def bound(self) -> Bound:
        """The addresses actually bound."""
        native = None if self._native is None else self._native.getsockname()[:2]
        return Bound(self._ctrl.getsockname()[:2], self._mgmt_sock.getsockname()[:2], native)

    @property
    def stop_requested(self) -> bool:
        """A management ``shutdown`` arrived."""
        return self._core.shutdown_requested

    def register(self, poller: select.epoll) -> dict[int, Callable[[], None]]:
        """Watch this server's sockets on ``poller``; file descriptor -> what to do when readable."""
        self._poller = poller
        handlers: dict[int, Callable[[], None]] = {
            self._ctrl.fileno(): self._answer_ctrl if self._config.mode == "lockstep" else self._drain_ctrl,
            self._mgmt_sock.fileno(): self._serve_mgmt,
        }
        if self._native is not None:
            handlers[self._native.fileno()] = self._drain_native
        for fd in handlers:
            poller.register(fd, select.EPOLLIN)
        return handlers

    def next_deadline(self) -> float | None:
        """When this server next has work without a datagram (a frame, a state, the end of a mute)."""
        deadline = self._core.next_deadline()
        muted = self._mgmt_muted_until
        if muted is not None:
            if self._clock() >= muted:
                assert self._poller is not None
                self._poller.modify(self._mgmt_sock.fileno(), select.EPOLLIN)
                self._mgmt_muted_until = None
            else:
                deadline = muted if deadline is None else min(deadline, muted)
        return deadline

    def flush(self) -> None:
        """Send whatever the core has queued."""
        self._flush(self._clock())

    def _serve_mgmt(self) -> None:
        # Run what is due first: a server woken late by a busy machine then answers (counters, state)
        # as of now, with the frames it flew or skipped meanwhile counted, not as of its last wake-up.
        self.flush()
        if self._mgmt_muted_until is None and self._drain_mgmt():
            assert self._poller is not None
            self._poller.modify(self._mgmt_sock.fileno(), 0)  # not watched until the mute ends

    def _drain_ctrl(self) -> None:
        recv, core, clock = self._ctrl.recvfrom, self._core, self._clock
        for _ in range(DRAIN_LIMIT):
            try:
                data, addr = recv(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # e.g. ECONNREFUSED echoed from an earlier send; nothing to read
                continue
            core.receive_datagram(data, addr, clock())

    def _drain_native(self) -> None:
        assert self._native is not None
        recv, core, clock = self._native.recvfrom, self._core, self._clock
        for _ in range(DRAIN_LIMIT):
            try:
                data, addr = recv(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                continue
            core.receive_native_ctrls(data, addr, clock())

    def _answer_ctrl(self) -> None:
        # Lockstep reads one datagram per wake-up and answers at once: the client waits for exactly
        # that reply, and a second recvfrom would only fail with EAGAIN (epoll is level-triggered,
        # so anything else queued wakes the loop again straight away). The reply to the sender goes
        # out before any bookkeeping (the loop's flush sends whatever else the step queued).
        try:
            data, addr = self._ctrl.recvfrom(MAX_DATAGRAM)
        except OSError:  # EAGAIN, EINTR, or an ECONNREFUSED echoed from an earlier send
            return
        reply = self._core.lockstep_reply(data, addr, self._clock())
        if reply is not None:
            self._sendto(self._ctrl, reply, addr)

    def _drain_mgmt(self) -> bool:
        """Serve queued requests within the per-wake-up bounds; True when the socket is muted."""
        clock = self._clock
        start = clock()
        for _ in range(MGMT_PER_WAKE):
            try:
                data, addr = self._mgmt_sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return False
            except OSError:
                continue
            reply = self._mgmt.handle(data, addr, clock())
            if reply is not None:
                self._sendto(self._mgmt_sock, reply, addr)
            spent = clock() - start
            if spent >= MGMT_BUDGET_S:
                break
        else:
            spent = clock() - start
        self._mgmt_muted_until = clock() + spent
        self._core.counters.mgmt_deferred += 1
        return True

    def _flush(self, now: float) -> None:
        for data, addr in self._core.datagrams_to_send(now):
            dest = self._dests.get(addr, now)
            if dest is None:  # a host name that does not resolve (yet): dropped, as UDP would
                self._core.counters.send_errors += 1
                continue
            self._sendto(self._ctrl, data, dest)

    def _sendto(self, sock: socket.socket, data: bytes, addr: Addr) -> None:
        try:
            sock.sendto(data, addr)
        except OSError:  # full buffer, unreachable host: UDP may drop, the server keeps serving
            self._core.counters.send_errors += 1

    def close(self) -> None:
        """Close every socket."""
        for sock in (self._ctrl, self._mgmt_sock):
            sock.close()
        if self._native is not None:
            self._native.close()


def serve_together(servers: list[UdpServer], on_ready: Callable[[], None] | None = None) -> int:
    """Serve every server of this process in one ``epoll`` loop until SIGINT/SIGTERM or a management
    ``shutdown`` of any of them; returns the exit code (0).

    Each wake-up serves what is readable, then every server sends what it queued. With several
    servers (``--aircraft-count``) one wake-up answers every aircraft whose controls have arrived.
    """
    stop: list[int] = []
    wake_r, wake_w = socket.socketpair()
    wake_r.setblocking(False)
    wake_w.setblocking(False)

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.append(signum)

    old = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    old_fd = signal.set_wakeup_fd(wake_w.fileno(), warn_on_full_buffer=False)
    poller = select.epoll()
    try:
        handlers: dict[int, Callable[[], None]] = {}
        for server in servers:
            handlers |= server.register(poller)
        handlers[wake_r.fileno()] = functools.partial(_drain_wake, wake_r)
        poller.register(wake_r.fileno(), select.EPOLLIN)
        if on_ready is not None:
            on_ready()
        _loop(servers, poller, handlers, stop)
    finally:
        poller.close()
        signal.set_wakeup_fd(old_fd)
        for sig, handler in old.items():
            signal.signal(sig, handler)
        wake_r.close()
        wake_w.close()
    return 0


def _loop(servers: list[UdpServer], poller: select.epoll, handlers: dict[int, Callable[[], None]],
          stop: list[int]) -> None:
    first = servers[0]
    clock = first._clock
    spin_s = first._config.spin_s if first._config.mode == "lockstep" else 0.0
    ready: list[tuple[int, int]] = []  # what the last spin found readable (lockstep --spin-us)
    while not stop and not any(s.stop_requested for s in servers):
        deadlines = [d for d in (s.next_deadline() for s in servers) if d is not None]
        events = ready or poller.poll(_poll_timeout(min(deadlines) if deadlines else None, clock))
        for fd, _ in events:
            handlers[fd]()
        for server in servers:
            server.flush()
        ready = _spin_until_ready(poller, clock, clock() + spin_s) if spin_s > 0.0 and events else []


def _poll_timeout(deadline: float | None, clock: Clock) -> float:
    # epoll rounds up to whole milliseconds: a frame runs up to 1 ms after its due time, with
    # one wake-up per frame (waking early and sleeping the rest would double the wake-ups,
    # which costs more capacity on a busy machine than the lateness it saves).
    if deadline is None:
        return -1.0
    return max(0.0, deadline - clock())


def _drain_wake(sock: socket.socket) -> None:
    try:
        while sock.recv(512):
            pass
    except (BlockingIOError, InterruptedError):
        pass


def ready_line(bound: Bound, config: ServerConfig) -> str:
    """The one READY line (without newline) the server prints when it serves."""
    info: dict[str, object] = {
        "ctrl": format_addr(bound.ctrl),
        "mgmt": format_addr(bound.mgmt),
        "pid": os.getpid(),
        "mode": config.mode,
        "aircraft": config.aircraft,
    }
    if bound.native_ctrls is not None:
        info["native_ctrls"] = format_addr(bound.native_ctrls)
    return "READY " + json.dumps(info, separators=(",", ":"))


def _spin_until_ready(
    poller: select.epoll, clock: Callable[[], float], until: float
) -> list[tuple[int, int]]:
    """Lockstep ``--spin-us``: busy-poll every socket (no sleep) until one is readable or ``until``;
    returns the readable ones (empty: the time ran out).

    The main loop then serves them as usual (management and signals included), so spinning
    changes when the server wakes up, never what it does.
    """
    while clock() < until:
        events = poller.poll(0)
        if events:
            return events
    return []
