"""Shipping and loading a trained tracker policy (re-exported by ``agents.rl.a3c``).

Two files: a *warm start* (the whole actor-critic, critic included, in ``agents.rl.checkpoints``
format, for ``agents.rl.a3c.args.Args.init_policy``) and a *tracker policy* (the actor, in the shared
policy format of ``agents.policies`` with a JSON card beside it, for ``testbed up`` and evaluation).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from agents.rl import checkpoints

if TYPE_CHECKING:
    from agents.rl.networks import ActorCritic


def json_safe(obj: Any) -> Any:
    """Tuples -> lists, recursively (JSON has no tuples)."""
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    return obj


def save_warm_start(path: Path | str, policy: ActorCritic, card: dict[str, Any]) -> Path:
    """Write a whole actor-critic (critic included) for ``Args.init_policy`` (``agents.rl.checkpoints``)."""
    return checkpoints.save_checkpoint(path, model=policy, optimizer=None, step=int(card.get("env_steps", 0)),
                                       config={"network": policy.config.to_dict(), **json_safe(card)})


def save_tracker_policy(path: Path | str, policy: ActorCritic, card: dict[str, Any]) -> Path:
    """Ship a tracker policy in the shared policy format (``agents.policies``), JSON card beside it."""
    from agents.policies import save_policy

    return save_policy(path, policy, card=json_safe(card))


def load_tracker_policy(path: Path | str) -> Callable[[np.ndarray], np.ndarray]:
    """A deterministic tracker policy: observation(s) -> action(s) in [-1, 1], for ``testbed up``.

    Accepts one observation ``(obs_dim,)`` or a batch ``(N, obs_dim)`` and answers in the same
    rank. The file format and loader are the shared ones of ``agents.policies`` (loaded with
    ``torch.load(weights_only=True)``); bad files and shapes raise ``PolicyFileError``.
    """
    from agents.policies import load_target_policy

    return load_target_policy(path)
