"""CPU time of other processes, from Linux /proc (the benchmarks that split a step's CPU by process)."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid``."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def children(pid: int) -> list[int]:
    """The process ids of ``pid``'s child processes."""
    return [int(c) for task in Path(f"/proc/{pid}/task").iterdir()
            for c in (task / "children").read_text().split()]


def children_cpu_s(pid: int) -> float:
    """User + system CPU seconds of ``pid``'s child processes (e.g. the fdm_servers it started)."""
    return sum(cpu_s(child) for child in children(pid))


def tree_cpu_s(pid: int) -> dict[str, float]:
    """CPU seconds of ``pid`` itself (``parent``), of its child processes (``children``) and of their
    children (``grandchildren``); a process that exits while being read counts 0."""

    def alive_cpu_s(p: int) -> float:
        try:
            return cpu_s(p)
        except (FileNotFoundError, ProcessLookupError):  # exited since it was listed
            return 0.0

    kids = children(pid)
    grandchildren = []
    for kid in kids:
        with contextlib.suppress(FileNotFoundError, ProcessLookupError):
            grandchildren += children(kid)
    return {"parent": cpu_s(pid), "children": sum(map(alive_cpu_s, kids)),
            "grandchildren": sum(map(alive_cpu_s, grandchildren))}
