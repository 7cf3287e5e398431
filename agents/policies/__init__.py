"""Shipped policies and the functions that write and load them.

A policy file is a small ``torch.save`` of tensors and primitives only (loaded with
``weights_only=True``): the network config, the actor's state dict (observation normaliser
included) and the observation/action description it expects. Beside it a JSON card
(``target_a2c.json``) records the command, seed, metrics and provenance of the run that made it.

``load_target_policy()`` returns a plain ``obs -> action`` function (deterministic: the clipped
mean of the Gaussian), which is what ``testbed up`` and ``SwarmEnv`` use to fly the target.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

POLICY_DIR = Path(__file__).resolve().parent
TARGET_POLICY_PATH = POLICY_DIR / "target_a2c.pt"
"""The shipped A2C target policy (its card is ``TARGET_POLICY_PATH.with_suffix('.json')``)."""

FORMAT = "swarm-testbed/policy/v1"

Policy = Callable[[np.ndarray], np.ndarray]


class PolicyFileError(Exception):
    """A policy file is missing, damaged, or does not fit the observations it is given."""


def save_policy(path: Path | str, model: Any, *, obs_names: list[str] | None = None,
                card: Mapping[str, Any] | None = None) -> Path:
    """Write the actor of an ``ActorCritic`` (and a JSON card beside it), both atomically.

    Only the actor and the observation normaliser are kept (the critic is not needed to fly), so the
    file stays a few tens of kilobytes.
    """
    import torch

    from agents.rl.checkpoints import atomic_write, atomic_write_json

    path = Path(path)
    keep = {k: v.detach().clone() for k, v in model.state_dict().items()
            if k.startswith(("actor.", "obs_norm.", "log_std"))}
    payload = {"format": FORMAT, "network": model.config.to_dict(), "state_dict": keep,
               "obs_names": list(obs_names or [])}
    atomic_write(path, lambda f: torch.save(payload, f))
    if card is not None:
        atomic_write_json(path.with_suffix(".json"), {"format": FORMAT, "policy": path.name, **card})
    return path


def load_policy_file(path: Path | str) -> dict[str, Any]:
    """The raw payload of a policy file (``weights_only=True``); raises ``PolicyFileError``."""
    from agents.rl.checkpoints import load_tagged

    return load_tagged(Path(path), FORMAT, PolicyFileError, "policy file")


def load_target_policy(path: Path | str = TARGET_POLICY_PATH) -> Policy:
    """Load a policy file as ``f(obs) -> action`` (deterministic mean action, clipped to [-1, 1]).

    ``obs`` is one observation ``(obs_dim,)`` or a batch ``(n, obs_dim)``, in the layout of
    ``TargetEnv``'s observation space; the result has the matching shape, dtype float32.
    """
    from agents.rl.networks import ActorCritic, FastActor, NetworkConfig

    payload = load_policy_file(path)
    model = ActorCritic(NetworkConfig.from_dict(payload["network"]))
    missing, unexpected = model.load_state_dict(payload["state_dict"], strict=False)
    if unexpected or any(not k.startswith("critic.") for k in missing):
        raise PolicyFileError(f"{path} does not fit its network config: missing {missing}, "
                              f"unexpected {unexpected}")
    model.eval()
    obs_dim = model.config.obs_dim

    fast = FastActor(model)  # numpy over the model's weights: no torch dispatch per decision

    def policy(obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32)
        if x.shape[-1:] != (obs_dim,) or x.ndim > 2:
            raise PolicyFileError(f"policy {Path(path).name} expects observations of shape ({obs_dim},) "
                                  f"or (n, {obs_dim}), got {x.shape}")
        return fast.mean_action(x)

    return policy


def policy_card(path: Path | str = TARGET_POLICY_PATH) -> dict[str, Any]:
    """The JSON card beside a policy file."""
    card_path = Path(path).with_suffix(".json")
    try:
        return dict(json.loads(card_path.read_text()))
    except (OSError, ValueError) as exc:
        raise PolicyFileError(f"cannot read policy card {card_path}: {exc}") from exc
