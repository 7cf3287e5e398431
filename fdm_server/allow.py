"""Which sender addresses may talk to a server (``--allow`` for controls, ``--mgmt-allow`` for
management; default: any loopback address).

An IPv4-mapped IPv6 address (``::ffff:127.0.0.1``, what a dual-stack ``[::]`` socket reports for
an IPv4 sender) is judged as the IPv4 address it maps."""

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
            forms = [ip]
            mapped = getattr(ip, "ipv4_mapped", None)
            if mapped is not None:
                forms.append(mapped)
            if self._networks:
                verdict = any(form in n for form in forms for n in self._networks)
            else:
                verdict = any(form.is_loopback for form in forms)
        if len(self._cache) > 4096:  # bounded: a spoofing flood cannot grow it forever
            self._cache.clear()
        self._cache[host] = verdict
        return verdict


def canonical_host(host: str) -> str:
    """``host`` as the server compares senders: an IPv4-mapped IPv6 address as the IPv4 address it
    maps, anything else unchanged."""
    if not host.startswith("::ffff:") and not host.startswith("::FFFF:"):
        return host
    try:
        mapped = ipaddress.IPv6Address(host.split("%", 1)[0]).ipv4_mapped
    except ValueError:
        return host
    return host if mapped is None else str(mapped)
