"""Process state from Linux ``/proc``, for tests that check what outlives what."""

from __future__ import annotations


def _stat_fields(pid: int) -> list[str] | None:
    """The fields of ``/proc/PID/stat`` after the command name (state first); None once it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()
    except (FileNotFoundError, ProcessLookupError):
        return None


def alive(pid: int) -> bool:
    """True while ``pid`` exists and is not a zombie waiting for its reaper."""
    fields = _stat_fields(pid)
    return fields is not None and fields[0] != "Z"


def child_of(pid: int, parent: int) -> bool:
    """True if ``pid`` is a live process whose parent is ``parent``."""
    fields = _stat_fields(pid)
    return fields is not None and int(fields[1]) == parent
