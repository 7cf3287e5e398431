"""The swarm under PettingZoo's module convention: ``from agents.envs import swarm_v0``.

``parallel_env(...)`` is the native ``ParallelEnv`` (``SwarmEnv``); ``env(...)`` and ``raw_env(...)``
are its AEC view (PettingZoo's ``parallel_to_aec``, order-enforced), for tools that take AEC envs.
Every function takes the whole ``SwarmEnvConfig`` or, for the common cases, ``n_trackers`` and
``episode_s`` on their own (with ``config`` too, they replace its fields).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from pettingzoo.utils.conversions import parallel_to_aec  # type: ignore[import-untyped]

from agents.envs.swarm_env import SwarmEnv, SwarmEnvConfig


def _config(config: SwarmEnvConfig | None, n_trackers: int | None, episode_s: float | None) -> SwarmEnvConfig:
    cfg = config or SwarmEnvConfig()
    if n_trackers is not None:
        cfg = replace(cfg, n_trackers=n_trackers, slots=() if n_trackers != cfg.n_trackers else cfg.slots)
    if episode_s is not None:
        cfg = replace(cfg, episode_s=episode_s)
    return cfg


def parallel_env(config: SwarmEnvConfig | None = None, *, n_trackers: int | None = None,
                 episode_s: float | None = None, render_mode: str | None = None,
                 viewer: tuple[str, int] = ("127.0.0.1", 5000)) -> SwarmEnv:
    """The swarm as a PettingZoo ``ParallelEnv`` (servers start on its first ``reset``)."""
    return SwarmEnv(_config(config, n_trackers, episode_s), render_mode=render_mode, viewer=viewer)


def raw_env(config: SwarmEnvConfig | None = None, *, n_trackers: int | None = None,
            episode_s: float | None = None, render_mode: str | None = None,
            viewer: tuple[str, int] = ("127.0.0.1", 5000)) -> Any:
    """The swarm as a PettingZoo ``AECEnv`` (agents act in turn; the step happens after the last)."""
    return parallel_to_aec(parallel_env(config, n_trackers=n_trackers, episode_s=episode_s,
                                        render_mode=render_mode, viewer=viewer))


env = raw_env
"""PettingZoo's ``env()``: the AEC view (``parallel_to_aec`` already enforces the call order)."""
