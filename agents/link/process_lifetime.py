"""How the testbed's processes end: with their parent, or on SIGTERM/SIGINT. One copy for every
process kind (fdm_server children, agents, the FlightGear wrapper, the supervisor's children).

* ``die_with_parent(sig)``: Linux ``PR_SET_PDEATHSIG``; the kernel sends ``sig`` to this process
  when its parent dies, so nothing is orphaned. Safe as a ``preexec_fn`` (one libc call between
  fork and exec); a no-op where prctl does not exist.
* ``stop_flag()``: a list that becomes truthy when SIGTERM or SIGINT arrives, for loops that check
  it once per iteration instead of being interrupted.
"""

from __future__ import annotations

import signal
import sys
from types import FrameType

PR_SET_PDEATHSIG = 1


def die_with_parent(sig: int = signal.SIGTERM) -> None:
    """Have the kernel send ``sig`` to this process when its parent dies (Linux; else nothing)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, sig)
    except (OSError, AttributeError):  # no usable libc: normal exits are still covered elsewhere
        pass


def die_with_parent_killed() -> None:
    """``die_with_parent(SIGKILL)``, as a ``preexec_fn`` (no arguments)."""
    die_with_parent(signal.SIGKILL)


def stop_flag() -> list[int]:
    """Install SIGTERM/SIGINT handlers that append the signal number to the returned list."""
    flag: list[int] = []

    def handler(signum: int, frame: FrameType | None) -> None:
        flag.append(signum)

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
    return flag
