"""Destination host names resolved once and kept, not looked up for every datagram.

``--state-to``, ``--native-fdm-to`` and ``--mp-to`` may name hosts (``viewer:5000`` in
docker-compose, where each service's name is a DNS entry). Handing a name to ``sendto`` makes
the C library resolve it for every datagram: at 30 states a second to several destinations that is
a DNS query each time, and the loop stalls whenever the resolver is slow.

``Destinations`` resolves the configured names once at start (before the server is READY), then
hands out the numeric address. Numeric addresses pass through untouched. A name is looked up again
after ``refresh_s`` (a restarted container may come back at another address), and a name that did
not resolve (a compose service not up yet, the optional viewer absent) after ``retry_s``; those
later lookups run on a short-lived helper thread (one per name at a time), so a slow resolver never
holds up the loop: until a lookup answers, the last known address is used, or the datagram is
dropped (``None``), as UDP to an absent host would be.
"""

from __future__ import annotations

import socket
import threading
from collections.abc import Callable, Iterable

from fdm_server.config import Addr

Lookup = Callable[[Addr, int], Addr | None]


def lookup(addr: Addr, family: int) -> Addr | None:
    """``addr`` with its host resolved to a numeric address of ``family``; None if it does not resolve."""
    try:
        infos = socket.getaddrinfo(addr[0], addr[1], family=family, type=socket.SOCK_DGRAM)
    except (socket.gaierror, UnicodeError):
        return None
    sockaddr = infos[0][4]
    return str(sockaddr[0]), int(sockaddr[1])


def is_numeric(host: str) -> bool:
    """Whether ``host`` is an IPv4 or IPv6 address (nothing to resolve)."""
    for family in (socket.AF_INET, socket.AF_INET6):
        try:
            socket.inet_pton(family, host)
            return True
        except OSError:
            pass
    return False


class Destinations:
    """Resolved destination addresses, by the configured (host, port)."""

    def __init__(self, names: Iterable[Addr] = (), family: int = socket.AF_INET, now: float = 0.0,
                 refresh_s: float = 60.0, retry_s: float = 2.0, resolve: Lookup = lookup) -> None:
        """Resolve every non-numeric address of ``names`` now, synchronously."""
        self.family = family
        self.refresh_s = refresh_s
        self.retry_s = retry_s
        self._resolve = resolve
        self._cache: dict[Addr, tuple[Addr | None, float]] = {}
        self._pending: set[Addr] = set()
        self._lock = threading.Lock()
        for addr in names:
            if not is_numeric(addr[0]):
                self._store(addr, self._resolve(addr, family), now)

    def _store(self, addr: Addr, resolved: Addr | None, asked_at: float) -> None:
        with self._lock:
            previous = self._cache.get(addr, (None, 0.0))[0]
            # A failed refresh keeps the last address: the name may only be flapping.
            keep = resolved if resolved is not None else previous
            self._cache[addr] = (keep, asked_at + (self.refresh_s if resolved is not None else self.retry_s))
            self._pending.discard(addr)

    def get(self, addr: Addr, now: float) -> Addr | None:
        """Where to send a datagram for ``addr`` at monotonic time ``now``; None: drop it for now."""
        entry = self._cache.get(addr)
        if entry is not None and now < entry[1]:
            return entry[0]
        if entry is None and is_numeric(addr[0]):
            return addr
        with self._lock:
            if addr not in self._pending:
                self._pending.add(addr)
                threading.Thread(target=self._background, args=(addr, now), name="fdm-resolve",
                                 daemon=True).start()
        return entry[0] if entry is not None else None

    def _background(self, addr: Addr, asked_at: float) -> None:
        self._store(addr, self._resolve(addr, self.family), asked_at)

    def wait_idle(self, timeout_s: float = 10.0) -> bool:
        """Whether every background lookup has finished within ``timeout_s`` (for tests)."""
        for thread in [t for t in threading.enumerate() if t.name == "fdm-resolve"]:
            thread.join(timeout_s)
        return not self._pending
