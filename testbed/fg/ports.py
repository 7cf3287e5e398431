"""Free loopback ports for FlightGear channels.

FlightGear binds its own input ports, so we cannot hand it port 0; we pick a random port that is
free right now. Multiplayer stores ports in a C ``short``: anything above 32767 silently breaks it,
so every port here is below 32768 (and above the usual service range).
"""

from __future__ import annotations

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
