"""The ``agents.a3c`` learner's side of its spawned worker processes: deaths and shutdown.

A worker that raises reports ``WorkerFailed`` itself; one that dies without a word (a signal, the
OOM killer) is noticed here by its exit code once its queue is empty. ``stop_workers`` ends a run:
signal, drain the queue while the workers close their environments, terminate stragglers.
"""

from __future__ import annotations

import logging
import queue as queue_mod
import time
from collections.abc import Callable
from typing import Any

from agents.worker_messages import WorkerFailed, WorkerMessage

log = logging.getLogger("agents.a3c")


def queue_may_hold(out: Any) -> bool:
    """Whether the message queue may still hold something (a closed queue holds nothing)."""
    try:
        return not out.empty()
    except (OSError, ValueError):
        return False


def died_silently(worker_id: int, exitcode: int) -> WorkerFailed:
    """The report for a worker that exited non-zero without sending ``WorkerFailed``."""
    return WorkerFailed(worker_id, "ProcessDied", f"exit code {exitcode}",
                        "(no traceback: the process died before it could report, "
                        "e.g. killed by a signal; its stderr has any details)")


def stop_workers(procs: list[Any], out: Any, stop: Any, on_message: Callable[[WorkerMessage], None],
                 timeout_s: float = 30.0) -> None:
    """Stop every worker: set ``stop``, hand each message to ``on_message`` while they close (up to
    ``timeout_s``), then terminate stragglers."""
    stop.set()
    deadline = time.monotonic() + timeout_s
    while any(p.is_alive() for p in procs) and time.monotonic() < deadline:
        try:
            on_message(out.get(timeout=0.2))
        except queue_mod.Empty:
            pass
    for p in procs:
        if p.is_alive():
            log.warning("worker %s did not stop in time; terminating it", p.name)
            p.terminate()
        p.join(timeout=5.0)
