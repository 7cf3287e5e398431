"""Ports for FlightGear channels.

* ``unconnected_udp_ports``: the receiving ports a FlightGear process holds. A generic input channel
  given port 0 binds an ephemeral port like any other child of ``testbed up``; this reads it back
  from ``/proc`` so the server can report it.
* ``free_port``: a random port free right now, for the channels that cannot take port 0: a
  multiplayer receive port of 0 makes FlightGear receive on its *transmit* port, and multiplayer
  stores ports in a C ``short``, so anything above 32767 silently breaks it. Every port it picks is
  in [20000, 32767]. Picking and binding are two steps, so another process can take the port in
  between: only the cockpit's and a viewer's multiplayer ports are picked this way.
"""

from __future__ import annotations

import os
import random
import socket

PORT_MIN = 20000
PORT_MAX = 32767  # FlightGear multiplayer keeps ports in a signed short


def _is_free(port: int, kind: int) -> bool:
    with socket.socket(socket.AF_INET, kind) as sock:
        try:
            sock.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_port(udp: bool = True, rng: random.Random | None = None, taken: set[int] | None = None) -> int:
    """A random port in [20000, 32767] free on 127.0.0.1 for UDP (default) or TCP.

    ``taken`` holds ports already handed out in this run (they are added to it), so two channels of
    one FlightGear never get the same port even before either is bound.
    """
    pick = rng or random.SystemRandom()
    kind = socket.SOCK_DGRAM if udp else socket.SOCK_STREAM
    used = taken if taken is not None else set()
    for _ in range(200):
        port = pick.randint(PORT_MIN, PORT_MAX)
        if port not in used and _is_free(port, kind):
            used.add(port)
            return port
    raise OSError(f"no free {'UDP' if udp else 'TCP'} port found in [{PORT_MIN}, {PORT_MAX}]")


def unconnected_udp_ports(pids: list[int], host: str) -> list[int]:
    """The local ports of the UDP sockets that processes ``pids`` hold bound on ``host`` (IPv4) with
    no peer: their receiving sockets, as ``/proc`` shows them (Linux).

    This is how a FlightGear given port 0 for an input channel reports the port it got: it binds
    port 0 like any child of ``testbed up``, and this reads the port back.
    """
    inodes: set[str] = set()
    for pid in pids:
        try:
            fds = os.listdir(f"/proc/{pid}/fd")
        except OSError:
            continue
        for fd in fds:
            try:
                link = os.readlink(f"/proc/{pid}/fd/{fd}")
            except OSError:
                continue
            if link.startswith("socket:["):
                inodes.add(link[8:-1])
    want = socket.inet_aton(socket.gethostbyname(host))
    ports = []
    with open("/proc/net/udp") as table:
        next(table)  # the header
        for row in table:
            fields = row.split()
            local, remote, inode = fields[1], fields[2], fields[9]
            addr_hex, port_hex = local.split(":")
            addr = int(addr_hex, 16).to_bytes(4, "little")  # /proc prints the address in host order
            if inode in inodes and remote == "00000000:0000" and addr == want:
                ports.append(int(port_hex, 16))
    return sorted(ports)
