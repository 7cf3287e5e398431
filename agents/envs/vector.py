"""``TargetVectorEnv``: N ``TargetEnv`` as one Gymnasium ``VectorEnv`` with the split step.

``step_async(actions)`` sends every env's controls, so all servers integrate at once;
``step_wait()`` then gathers every reply (Gymnasium's and SB3's names for the two halves, on top of
``TargetEnv.step_async`` / ``step_wait``). One process, no threads: the parallelism is the servers'.
An env whose episode ended is reset on the next step (Gymnasium's ``NEXT_STEP`` autoreset, as its
``SyncVectorEnv`` does): that step ignores its action and reports the first observation of the
new episode with reward 0.

``gymnasium.make_vec("testbed/Target-v0", num_envs=4)`` builds one (the id's vector entry
point). Each env starts its own server on the first ``reset``; ``close()`` stops them.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from agents.envs.target_env import TargetEnv, TargetEnvConfig

StepResult = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]
"""Batched observations, rewards, terminations, truncations, and Gymnasium's masked info dict."""


class TargetVectorEnv(gym.vector.VectorEnv[np.ndarray, np.ndarray, np.ndarray]):
    """``num_envs`` target envs stepped together: every server integrates before any reply is read."""

    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.NEXT_STEP,
                                "render_modes": list(TargetEnv.metadata["render_modes"])}

    def __init__(self, num_envs: int = 1, config: TargetEnvConfig | None = None,
                 render_mode: str | None = None, configs: Sequence[TargetEnvConfig] = ()) -> None:
        """``num_envs`` envs of ``config``, or one per entry of ``configs`` (then ``num_envs`` must
        match: each env attached to servers of its own, for one)."""
        if configs and num_envs != len(configs):
            raise ValueError(f"num_envs {num_envs} does not match the {len(configs)} configs given")
        if num_envs < 1:
            raise ValueError(f"num_envs must be at least 1, got {num_envs}")
        chosen = list(configs) or [config or TargetEnvConfig()] * num_envs
        self.envs = [TargetEnv(c, render_mode=render_mode) for c in chosen]
        self.num_envs = len(self.envs)
        self.render_mode = render_mode
        self.single_observation_space = self.envs[0].observation_space
        self.single_action_space = self.envs[0].action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._autoreset = np.zeros(self.num_envs, dtype=np.bool_)
        self._waiting = False

    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every env; an int ``seed`` seeds env ``i`` with ``seed + i``."""
        if seed is None or isinstance(seed, list):
            seeds = seed or [None] * self.num_envs
        else:
            seeds = [seed + i for i in range(self.num_envs)]
        if len(seeds) != self.num_envs:
            raise ValueError(f"{self.num_envs} envs need {self.num_envs} seeds, got {len(seeds)}")
        obs: list[np.ndarray] = []
        infos: dict[str, Any] = {}
        for i, (env, s) in enumerate(zip(self.envs, seeds, strict=True)):
            o, info = env.reset(seed=s, options=options)
            obs.append(o)
            infos = self._add_info(infos, info, i)
        self._autoreset[:] = False
        self._waiting = False
        return np.stack(obs), infos

    def step_async(self, actions: np.ndarray) -> None:
        """Send every running env its action (envs due an autoreset send nothing)."""
        actions = np.asarray(actions, dtype=np.float32)
        if actions.shape != self.action_space.shape:
            raise ValueError(f"actions of shape {actions.shape}, expected {self.action_space.shape}")
        for i, env in enumerate(self.envs):
            if not self._autoreset[i]:
                env.step_async(actions[i])
        self._waiting = True

    def step_wait(self) -> StepResult:
        """Gather every reply (and reset the envs due one); batched step results."""
        if not self._waiting:
            raise RuntimeError("step_wait() without step_async()")
        self._waiting = False
        n = self.num_envs
        obs = []
        rewards = np.zeros(n, np.float64)
        terms = np.zeros(n, np.bool_)
        truncs = np.zeros(n, np.bool_)
        infos: dict[str, Any] = {}
        for i, env in enumerate(self.envs):
            if self._autoreset[i]:
                o, info = env.reset()
            else:
                o, rewards[i], terms[i], truncs[i], info = env.step_wait()
            obs.append(o)
            infos = self._add_info(infos, info, i)
        self._autoreset = terms | truncs
        return np.stack(obs), rewards, terms, truncs, infos

    def step(self, actions: np.ndarray) -> StepResult:
        """``step_async`` then ``step_wait``."""
        self.step_async(actions)
        return self.step_wait()

    def render(self) -> tuple[np.ndarray, ...] | None:
        """``"rgb_array"``: every env's picture; otherwise None (``"human"`` sends on every step)."""
        if self.render_mode != "rgb_array":
            return None
        pictures = [env.render() for env in self.envs]
        return tuple(p for p in pictures if p is not None)

    def close_extras(self, **kwargs: Any) -> None:
        """Stop every env's server."""
        for env in self.envs:
            env.close()
