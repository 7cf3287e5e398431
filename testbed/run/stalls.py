"""Stall detection: a process that is alive but silent (stopped, frozen, starved) is noticed.

A dead process is the supervisor's business (it reaps and restarts). A live one that goes quiet is
not seen by ``poll()``: a server whose state stream stops, an agent the kernel holds stopped. The
owner of a run feeds ``observe(name, silent_s, now)`` once per tick with how long each process has
been silent; the watch emits ``stalled`` once when the silence reaches ``stall_s`` and ``resumed``
(with how long it lasted) when it ends, and counts the stalls per process.
"""

from __future__ import annotations

from collections.abc import Callable

STALL_S = 1.0
"""Silence that counts as a stall (the state stream runs at tens of Hz; an agent decides at 10 Hz)."""


def process_stopped(pid: int) -> bool:
    """Whether the kernel holds ``pid`` stopped (SIGSTOP, SIGTSTP, a tracer); False if it is gone."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii", errors="replace") as f:
            return f.read().rsplit(")", 1)[1].split()[0] in ("T", "t")
    except (OSError, IndexError):
        return False


class StallWatch:
    """Stalls per process name, reported through ``emit(name, kind, detail)``."""

    def __init__(self, emit: Callable[[str, str, str], None]) -> None:
        self._emit = emit
        self._since: dict[str, float] = {}
        self.counts: dict[str, int] = {}

    def observe(self, name: str, silent_s: float, now: float, stall_s: float = STALL_S) -> None:
        """``name`` has been silent for ``silent_s`` at ``now``."""
        if silent_s >= stall_s:
            if name not in self._since:
                self._since[name] = now - silent_s
                self.counts[name] = self.counts.get(name, 0) + 1
                self._emit(name, "stalled", f"silent for {silent_s:.1f} s")
        elif name in self._since:
            lasted = now - self._since.pop(name)
            self._emit(name, "resumed", f"after a stall of {lasted:.1f} s")

    def forget(self, name: str) -> None:
        """``name`` is no longer running (it exited): an open stall ends without a ``resumed``."""
        self._since.pop(name, None)

    def stalled(self, name: str) -> bool:
        """Whether ``name`` is in a stall now."""
        return name in self._since
