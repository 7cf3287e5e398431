"""The spawned worker processes of ``agents.rl.a3c.learner``: their entry point, deaths and shutdown.

``worker_main`` runs in each spawned interpreter (one thread, seeded, set to get SIGTERM when the
learner's process dies, however it dies, so no worker outlives it): it builds the worker's env,
reports ``WorkerStarted``, waits until every worker is ready, runs the ``Worker`` loop and
always closes the env and reports ``WorkerFinished``; anything raised is sent as ``WorkerFailed``
with its traceback. A worker that dies without a word (a signal, the OOM killer) is noticed by the
learner by its exit code once its queue is empty (``died_silently``). ``stop_workers`` ends a run:
signal, drain the queue while the workers close their environments, terminate stragglers.
"""

from __future__ import annotations

import logging
import os
import queue as queue_mod
import time
import traceback
from collections.abc import Callable
from typing import Any

import torch

from agents.link.process_lifetime import die_with_parent
from agents.rl.a3c.agents_view import AgentsView, EnvFactory, SwarmsView, worker_view
from agents.rl.a3c.args import Args
from agents.rl.a3c.messages import WorkerFailed, WorkerFinished, WorkerMessage, WorkerStarted
from agents.rl.a3c.shared import Shared
from agents.rl.a3c.worker import Worker

log = logging.getLogger("agents.rl.a3c.learner")


def worker_main(worker_id: int, args: Args, env_factory: EnvFactory, shared: Shared, out: Any) -> None:
    """Entry point of a spawned worker process: build the env, report, wait for ``go``, run, close."""
    parent = os.getppid()
    die_with_parent()
    if os.getppid() != parent:  # the learner died before the kernel was told to tell us
        os._exit(1)
    os.environ["OMP_NUM_THREADS"] = "1"
    torch.set_num_threads(1)
    torch.manual_seed(args.seed * 1000 + worker_id)
    view: AgentsView | SwarmsView | None = None
    worker: Worker | None = None
    try:
        view = worker_view(env_factory, worker_id, args.seed * 1000 + worker_id, args.envs_per_worker)
        worker = Worker(worker_id, args, view, shared, out)
        out.put(WorkerStarted(worker_id, os.getpid(), view.n))
        while not (shared.go.wait(timeout=0.5) or shared.stop.is_set()):
            pass
        worker.run()
    except KeyboardInterrupt:
        pass  # Ctrl-C reaches every process of the group; the learner is stopping the run anyway
    except BaseException as exc:  # noqa: BLE001 -- everything is reported, with its traceback
        out.put(WorkerFailed(worker_id, type(exc).__name__, str(exc), traceback.format_exc()))
    finally:
        if view is not None:
            try:
                view.close()
            except Exception as exc:  # noqa: BLE001 -- closing must not mask the report above
                log.warning("worker %d: closing its environment failed: %s", worker_id, exc)
        out.put(WorkerFinished(worker_id, worker.local_steps if worker is not None else 0))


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
