"""Which sender addresses may talk to a server (``--allow``; default: any loopback address)."""

from __future__ import annotations

import ipaddress


class AllowList:
    """Which sender addresses may talk to the server (default: any loopback address)."""

    def __init__(self, networks: tuple[str, ...]) -> None:
        self._networks = tuple(ipaddress.ip_network(n, strict=False) for n in networks)
        self._cache: dict[str, bool] = {}

    def __call__(self, host: str) -> bool:
        known = self._cache.get(host)
        if known is not None:
            return known
        try:
            ip = ipaddress.ip_address(host.split("%", 1)[0])
        except ValueError:
            verdict = False
        else:
            verdict = any(ip in n for n in self._networks) if self._networks else ip.is_loopback
        if len(self._cache) > 4096:  # bounded: a spoofing flood cannot grow it forever
            self._cache.clear()
        self._cache[host] = verdict
        return verdict
