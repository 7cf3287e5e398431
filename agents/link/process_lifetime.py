"""How the testbed's processes end: with their parent, or on SIGTERM/SIGINT. One copy for every
process kind (fdm_server children, agents, the FlightGear wrapper, the supervisor's children).

* ``die_with_parent(sig)``: Linux ``PR_SET_PDEATHSIG``; the kernel sends ``sig`` to this process
  when its parent dies, so nothing is orphaned. Safe as a ``preexec_fn`` (one libc call between
  fork and exec); a no-op where prctl does not exist.
* ``die_with_parent_unless_set(sig)``: the same, but a parent-death signal the parent already asked
  for (it survives ``exec``) is kept: a supervisor's SIGKILL must not become a catchable SIGTERM.
* ``stop_flag()``: a list that becomes truthy when SIGTERM or SIGINT arrives, for loops that check
  it once per iteration instead of being interrupted.
"""

from __future__ import annotations

import signal
import sys
from types import FrameType

PR_SET_PDEATHSIG = 1
PR_GET_PDEATHSIG = 2


def die_with_parent(sig: int = signal.SIGTERM) -> None:
    """Have the kernel send ``sig`` to this process when its parent dies (Linux; else nothing)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, sig)
    except (OSError, AttributeError):  # no usable libc: normal exits are still covered elsewhere
        pass


def parent_death_signal() -> int:
    """The parent-death signal set for this process (0: none, or not Linux)."""
    if not sys.platform.startswith("linux"):
        return 0
    try:
        import ctypes

        value = ctypes.c_int(0)
        if ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_GET_PDEATHSIG, ctypes.byref(value)) != 0:
            return 0
        return value.value
    except (OSError, AttributeError):
        return 0


def die_with_parent_unless_set(sig: int = signal.SIGTERM) -> None:
    """``die_with_parent(sig)`` unless a parent-death signal is already set (then it stays).

    A supervisor sets SIGKILL before ``exec``: a process that swapped it for SIGTERM would outlive
    a killed supervisor by as long as its own shutdown takes, or for ever while it is stopped.
    """
    if parent_death_signal() == 0:
        die_with_parent(sig)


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
