"""``summary.json`` of an A3C run: which backend, where every worker ran and what it did.

Both backends write the same shape into the run folder (atomically, ``agents.rl.checkpoints``)::

    {"backend": "ray", "workers": [{"id": 0, "node_id": "...", "env_steps": 400, "updates": 20,
     "restarts": 1}, ...], "env_steps": 800, "updates": 40, "restarts": 1, "nodes": [...],
     "wall_s": 12.3, "env_steps_per_s": 71.0}

``node_id`` is Ray's node id on the Ray backend and the host name on the embedded one. The
per-worker counts are this run's; the totals are the run's global counters, which for a resumed
run include the steps and updates before the resume.
"""

from __future__ import annotations

import math
import socket
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from agents.rl import checkpoints

SUMMARY_FILE = "summary.json"


@dataclass
class WorkerTally:
    """One worker's counts over the run (``restarts``: times it was started again after dying)."""

    id: int
    node_id: str
    env_steps: int = 0
    updates: int = 0
    restarts: int = 0


def summary(backend: str, workers: list[WorkerTally], env_steps: int, updates: int, wall_s: float,
            env_steps_per_s: float) -> dict[str, Any]:
    """The ``summary.json`` document (non-finite rates become ``None``: JSON has no NaN)."""
    rate = round(env_steps_per_s, 2) if math.isfinite(env_steps_per_s) else None
    return {"backend": backend, "workers": [asdict(w) for w in sorted(workers, key=lambda w: w.id)],
            "env_steps": int(env_steps), "updates": int(updates),
            "restarts": sum(w.restarts for w in workers),
            "nodes": sorted({w.node_id for w in workers}),
            "wall_s": round(wall_s, 3) if math.isfinite(wall_s) else None, "env_steps_per_s": rate}


def write_summary(run_dir: Path | str, doc: dict[str, Any]) -> Path:
    """Atomically write ``doc`` to ``run_dir/summary.json``."""
    path = Path(run_dir) / SUMMARY_FILE
    checkpoints.atomic_write_json(path, doc)
    return path


def local_node_id() -> str:
    """The embedded backend's ``node_id``: this machine's host name."""
    return socket.gethostname() or "local"
