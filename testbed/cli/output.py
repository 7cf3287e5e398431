"""What the long commands show and where: a rich progress bar on stderr, and stdout kept for
exactly one JSON document under ``--json``."""

from __future__ import annotations

import contextlib
import os
import sys
import threading
import time
from collections.abc import Callable, Iterator


@contextlib.contextmanager
def stdout_to_stderr() -> Iterator[None]:
    """Send everything written to stdout (Python or file descriptor 1, child processes included)
    to stderr meanwhile, so that stdout carries only the JSON document printed afterwards."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        with contextlib.redirect_stdout(sys.stderr):
            yield
    finally:
        sys.stderr.flush()
        os.dup2(saved, 1)
        os.close(saved)


@contextlib.contextmanager
def progress(description: str, total: float | None) -> Iterator[Callable[..., None]]:
    """A rich progress bar on stderr; yields ``update(advance=1, description=None)``."""
    from rich import progress as rp
    from rich.console import Console

    console = Console(stderr=True)
    columns = [rp.SpinnerColumn(), rp.TextColumn("{task.description}"), rp.BarColumn(),
               rp.TaskProgressColumn(), rp.TimeElapsedColumn(), rp.TimeRemainingColumn()]
    # Lines printed meanwhile go above the bar when stdout is the same terminal; else leave them be.
    with rp.Progress(*columns, console=console, redirect_stdout=sys.stdout.isatty()) as bar:
        task = bar.add_task(description, total=total)

        def update(advance: float = 1.0, description: str | None = None) -> None:
            bar.update(task, advance=advance, description=description or bar.tasks[0].description)

        yield update


@contextlib.contextmanager
def time_progress(description: str, budget_s: float) -> Iterator[None]:
    """A bar that fills with wall-clock time over ``budget_s`` (for trainers that print their own log)."""
    with progress(description, budget_s) as update:
        stop = threading.Event()
        start = time.monotonic()

        def tick() -> None:
            done = 0.0
            while not stop.wait(0.5):
                now = min(time.monotonic() - start, budget_s)
                update(now - done)
                done = now

        thread = threading.Thread(target=tick, name="train-progress", daemon=True)
        thread.start()
        try:
            yield
        finally:
            stop.set()
            thread.join()
