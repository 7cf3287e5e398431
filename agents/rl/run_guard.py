"""What a training run owes its user however it ends: a clean stop, one-line errors, a JSON last line.

* ``stop_requested()`` / ``stop_signal()``: SIGINT and SIGTERM, once ``watch_stop_signals`` has
  installed its handlers, do not kill the process mid-update: they are noted, the learner's loop
  sees them at its next check, writes a final checkpoint and returns.
* ``guarded(prog)``: wraps a recipe's entry point (``run(opts) -> int``): installs those handlers, turns a
  ``CheckpointError`` (a bad or missing checkpoint) into ``prog: error: ...`` on stderr and exit
  code 2, and a stop into a JSON line ``{"stopped": "SIGTERM", ...}`` and exit code 128 + signal.
* ``json_line(obj)``: one line of strict JSON (RFC 8259 has no Infinity or NaN): non-finite floats
  become null.
"""

from __future__ import annotations

import functools
import json
import math
import signal
import sys
import threading
from collections.abc import Callable
from types import FrameType
from typing import Any, TypeVar, cast

_received: list[int] = []


def _note(signum: int, frame: FrameType | None) -> None:
    _received.append(signum)


def watch_stop_signals() -> bool:
    """Route SIGINT/SIGTERM to ``stop_requested`` (main thread only; False elsewhere, nothing changes)."""
    if threading.current_thread() is not threading.main_thread():
        return False
    signal.signal(signal.SIGINT, _note)
    signal.signal(signal.SIGTERM, _note)
    return True


def stop_requested() -> bool:
    """Whether SIGINT or SIGTERM arrived since ``watch_stop_signals``."""
    return bool(_received)


def stop_signal() -> str | None:
    """Name of the first stop signal received, or None."""
    return signal.Signals(_received[0]).name if _received else None


class Stopped(Exception):
    """A training loop ended early because a stop signal arrived (after its final checkpoint)."""

    def __init__(self, step: int, checkpoint: str) -> None:
        super().__init__(f"stopped by {stop_signal()} at step {step}; checkpoint {checkpoint}")
        self.step, self.checkpoint = step, checkpoint


def finite(obj: Any) -> Any:
    """``obj`` with every non-finite float (inf, -inf, nan) replaced by None, containers copied."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite(v) for v in obj]
    return obj


def json_line(obj: Any) -> str:
    """Strict one-line JSON of ``obj`` (non-finite floats as null)."""
    return json.dumps(finite(obj), allow_nan=False, default=str)


Main = TypeVar("Main", bound=Callable[..., int])


def guarded(prog: str) -> Callable[[Main], Main]:
    """Decorate a recipe's entry point (``-> int``): stop signals noted, one-line checkpoint errors."""

    def wrap(main: Main) -> Main:
        @functools.wraps(main)
        def run(*args: Any, **kwargs: Any) -> int:
            from agents.rl.checkpoints import CheckpointError, one_line

            watch_stop_signals()
            try:
                return int(main(*args, **kwargs))
            except CheckpointError as exc:
                print(f"{prog}: error: {one_line(str(exc), 400)}", file=sys.stderr, flush=True)
                return 2
            except Stopped as exc:
                print(json_line({"stopped": stop_signal(), "step": exc.step, "checkpoint": exc.checkpoint}),
                      flush=True)
                return 128 + int(_received[0]) if _received else 1

        return cast(Main, run)

    return wrap
