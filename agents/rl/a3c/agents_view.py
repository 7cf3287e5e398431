"""One A3C worker's environment as N parameter-shared agents (``agents.rl.a3c.learner``).

A worker's environment may be a PettingZoo ``ParallelEnv`` (one target and N trackers) or a
Gymnasium env (the one-agent case). ``AgentsView`` puts both behind one array interface with a
leading agent axis, so every tracker's transitions become rows of the same rollout; ``EpisodeTally``
sums each agent's episode for the worker's ``EpisodeReport``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

EnvFactory = Callable[[int, int], Any]
"""``(worker_id, seed) -> env``: a Gymnasium Env or a PettingZoo ParallelEnv. Must pickle (a module
level function or a ``functools.partial`` of one), because spawned workers build their own env."""

SLOT_DISTANCE_KEYS = ("slot_distance_m", "distance_to_slot_m")
"""Per-agent ``info`` keys read as the tracking error (distance to the formation slot, metres)."""


@dataclass
class StepResult:
    """One environment step for every agent slot, as arrays with a leading agent axis."""

    obs: np.ndarray  # (N, obs_dim): the observation after the step, before any reset
    rewards: np.ndarray  # (N,)
    terminated: np.ndarray  # (N,) bool
    truncated: np.ndarray  # (N,) bool
    active: np.ndarray  # (N,) bool: the agent acted in this step
    slot_distance_m: np.ndarray  # (N,), nan where not reported
    episode_over: bool


class AgentsView:
    """A Gymnasium env (one agent) or a PettingZoo ParallelEnv (N agents) behind one array interface.

    Actions arrive in [-1, 1] per component and are mapped linearly onto each action space's bounds.
    An agent that terminates before the others keeps its slot: inactive until the episode resets.
    """

    def __init__(self, env: Any) -> None:
        self.env = env
        self.parallel = hasattr(env, "possible_agents")
        self.agents: list[str] = list(env.possible_agents) if self.parallel else ["agent_0"]
        obs_space = env.observation_space(self.agents[0]) if self.parallel else env.observation_space
        act_space = env.action_space(self.agents[0]) if self.parallel else env.action_space
        self.obs_dim = int(np.prod(obs_space.shape))
        self.act_dim = int(np.prod(act_space.shape))
        self._low = np.asarray(act_space.low, dtype=np.float32).reshape(-1)
        self._high = np.asarray(act_space.high, dtype=np.float32).reshape(-1)
        self.n = len(self.agents)
        self._obs = np.zeros((self.n, self.obs_dim), dtype=np.float32)
        self._active = np.ones(self.n, dtype=bool)

    def reset(self, seed: int | None = None) -> np.ndarray:
        """Start an episode; returns (N, obs_dim)."""
        if self.parallel:
            obs, _ = self.env.reset(seed=seed)
            for i, a in enumerate(self.agents):
                self._obs[i] = np.asarray(obs[a], dtype=np.float32).reshape(-1)
        else:
            obs, _ = self.env.reset(seed=seed)
            self._obs[0] = np.asarray(obs, dtype=np.float32).reshape(-1)
        self._active[:] = True
        return self._obs.copy()

    def _scale(self, action: np.ndarray) -> np.ndarray:
        a = np.clip(action, -1.0, 1.0)
        scaled: np.ndarray = (self._low + (a + 1.0) * 0.5 * (self._high - self._low)).astype(np.float32)
        return scaled

    def step(self, actions: np.ndarray) -> StepResult:
        """Apply (N, act_dim) actions in [-1, 1] for the active agents."""
        n = self.n
        rew, term = np.zeros(n, np.float32), np.zeros(n, bool)
        trunc, dist = np.zeros(n, bool), np.full(n, np.nan)
        active = self._active.copy()
        if self.parallel:
            act = {a: self._scale(actions[i]) for i, a in enumerate(self.agents) if active[i]}
            obs, r, te, tr, info = self.env.step(act)
            for i, a in enumerate(self.agents):
                if a in obs:
                    self._obs[i] = np.asarray(obs[a], dtype=np.float32).reshape(-1)
                rew[i], term[i], trunc[i] = r.get(a, 0.0), te.get(a, False), tr.get(a, False)
                dist[i] = _slot_distance(info.get(a, {}))
            self._active &= ~(term | trunc)
            over = not self._active.any() or not self.env.agents
        else:
            obs, r, te, tr, info = self.env.step(self._scale(actions[0]))
            self._obs[0] = np.asarray(obs, dtype=np.float32).reshape(-1)
            rew[0], term[0], trunc[0], dist[0] = r, te, tr, _slot_distance(info)
            over = bool(te or tr)
        return StepResult(self._obs.copy(), rew, term & active, trunc & active, active, dist, over)

    def close(self) -> None:
        """Close the environment (stops its fdm_servers)."""
        self.env.close()


def _slot_distance(info: Any) -> float:
    for key in SLOT_DISTANCE_KEYS:
        if isinstance(info, dict) and key in info:
            return float(info[key])
    return math.nan


class EpisodeTally:
    """Per-agent sums over the worker's current episode."""

    def __init__(self, n: int) -> None:
        self.ext, self.int_, self.length = np.zeros(n), np.zeros(n), 0
        self.dist: list[np.ndarray] = []

    def add(self, res: StepResult) -> None:
        """Count one step: extrinsic reward and slot distance of the agents that acted."""
        self.ext += np.where(res.active, res.rewards, 0.0)
        self.length += 1
        self.dist.append(np.where(res.active, res.slot_distance_m, np.nan))

    def slot_stats(self) -> tuple[float, float]:
        """(mean slot distance in metres, fraction of agent-steps within 150 m); nan if none reported."""
        d = np.concatenate(self.dist) if self.dist else np.array([np.nan])
        d = d[np.isfinite(d)]
        if d.size == 0:
            return math.nan, math.nan
        return float(d.mean()), float((d <= 150.0).mean())
