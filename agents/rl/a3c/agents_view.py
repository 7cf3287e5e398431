"""One A3C worker's environment as N parameter-shared agents (``agents.rl.a3c.learner``).

A worker's environment may be a PettingZoo ``ParallelEnv`` (one target and N trackers) or a
Gymnasium env (the one-agent case). ``AgentsView`` puts both behind one array interface with a
leading agent axis, so every tracker's transitions become rows of the same rollout; ``SwarmsView``
puts several environments of one worker (``Args.envs_per_worker``) behind the same interface, each
keeping its own episodes; ``worker_view`` builds either. ``EpisodeTally`` sums each agent's episode
for the worker's ``EpisodeReport``.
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
    ended: tuple[int, ...]
    """The view's environments (``groups`` indices) whose episode this step ended; a caller of
    ``step`` restarts each with ``reset_group`` (the worker, stepping ``parts`` itself, with the
    part's ``reset``)."""

    @property
    def episode_over(self) -> bool:
        """Some environment's episode ended (the only one's, for ``AgentsView``)."""
        return bool(self.ended)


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
        self.groups: tuple[slice, ...] = (slice(0, self.n),)
        """The rows of each environment: one here, all of them."""
        self.parts: tuple[AgentsView, ...] = (self,)
        """The view of each environment (``groups``' order): this one."""
        self._obs = np.zeros((self.n, self.obs_dim), dtype=np.float32)
        self._active = np.ones(self.n, dtype=bool)
        self._sent: np.ndarray | None = None  # the active mask of a step_async not yet collected
        self._async = self.parallel and hasattr(env, "step_async")
        self._result: Any = None  # a synchronous env's step, stepped in step_async

    def reset(self, seed: int | None = None) -> np.ndarray:
        """Start an episode; returns (N, obs_dim)."""
        self._sent = self._result = None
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

    def reset_group(self, group: int) -> np.ndarray:
        """Start a new episode in environment ``group`` (0: the only one); returns its rows' observations."""
        if group != 0:
            raise IndexError(f"AgentsView has one environment, not group {group}")
        return self.reset()

    def step(self, actions: np.ndarray) -> StepResult:
        """Apply (N, act_dim) actions in [-1, 1] for the active agents."""
        self.step_async(actions)
        return self.step_wait()

    def step_async(self, actions: np.ndarray) -> None:
        """The first half of ``step``: the actions sent (a PettingZoo env with ``step_async``, such as
        ``SwarmEnv``, starts its servers integrating and returns; any other env is stepped here)."""
        if self._sent is not None:
            raise RuntimeError("step_async() twice without step_wait()")
        self._sent = self._active.copy()
        if not self.parallel:
            self._result = self.env.step(self._scale(actions[0]))
            return
        act = {a: self._scale(actions[i]) for i, a in enumerate(self.agents) if self._sent[i]}
        if self._async:
            self.env.step_async(act)
        else:
            self._result = self.env.step(act)

    def step_wait(self) -> StepResult:
        """The second half of ``step``: the step's results."""
        if self._sent is None:
            raise RuntimeError("step_wait() without step_async()")
        active, self._sent = self._sent, None
        n = self.n
        rew, term = np.zeros(n, np.float32), np.zeros(n, bool)
        trunc, dist = np.zeros(n, bool), np.full(n, np.nan)
        if self.parallel:
            obs, r, te, tr, info = self.env.step_wait() if self._async else self._result
            for i, a in enumerate(self.agents):
                if a in obs:
                    self._obs[i] = np.asarray(obs[a], dtype=np.float32).reshape(-1)
                rew[i], term[i], trunc[i] = r.get(a, 0.0), te.get(a, False), tr.get(a, False)
                dist[i] = _slot_distance(info.get(a, {}))
            self._active &= ~(term | trunc)
            over = not self._active.any() or not self.env.agents
        else:
            obs, r, te, tr, info = self._result
            self._obs[0] = np.asarray(obs, dtype=np.float32).reshape(-1)
            rew[0], term[0], trunc[0], dist[0] = r, te, tr, _slot_distance(info)
            over = bool(te or tr)
        self._result = None
        return StepResult(self._obs.copy(), rew, term & active, trunc & active, active, dist,
                          (0,) if over else ())

    def close(self) -> None:
        """Close the environment (stops its fdm_servers)."""
        self.env.close()


class SwarmsView:
    """``K`` environments of one worker as one view: their agents' rows one after another.

    ``parts`` are the environments' own ``AgentsView`` (rows ``groups``): the A3C worker steps them
    one by one in a pipeline, each sent its next actions (``AgentsView.step_async``) as soon as its
    states are in, so one swarm's servers integrate while the worker reads another's states and acts
    for it (``Worker._collect``). ``step`` is the plain form: every environment sent its actions,
    then every one collected. Each environment's episodes are its own: ``StepResult.ended`` names the
    ones that ended, and ``reset_group(k)`` starts environment ``k`` again while the others fly on.
    One step of the view is ``K`` environment steps (``n_envs``). The single-agent counterpart for
    the target's A2C is ``agents.rl.a2c.EnvSet``.
    """

    def __init__(self, views: list[AgentsView]) -> None:
        if not views:
            raise ValueError("SwarmsView needs at least one environment")
        first = views[0]
        for v in views[1:]:
            if (v.obs_dim, v.act_dim) != (first.obs_dim, first.act_dim):
                raise ValueError("SwarmsView: every environment needs the same observation and action sizes, "
                                 f"got {(first.obs_dim, first.act_dim)} and {(v.obs_dim, v.act_dim)}")
        self.parts = tuple(views)
        self.obs_dim, self.act_dim = first.obs_dim, first.act_dim
        self.agents = [f"env{k}/{a}" for k, v in enumerate(views) for a in v.agents]
        self.n = len(self.agents)
        starts = np.cumsum([0] + [v.n for v in views])
        self.groups = tuple(slice(int(a), int(b)) for a, b in zip(starts[:-1], starts[1:], strict=True))

    @property
    def n_envs(self) -> int:
        """Environments stepped by each ``step``."""
        return len(self.parts)

    def reset(self, seed: int | None = None) -> np.ndarray:
        """Start every environment's episode; environment ``k`` takes ``seed + k * SEED_STRIDE``
        (``k = 0`` the seed itself, so one environment reproduces ``AgentsView``)."""
        return np.concatenate([v.reset(seed=None if seed is None else seed + k * SEED_STRIDE)
                               for k, v in enumerate(self.parts)])

    def reset_group(self, group: int) -> np.ndarray:
        """Start a new episode in environment ``group``; returns its rows' observations."""
        return self.parts[group].reset()

    def step(self, actions: np.ndarray) -> StepResult:
        """Apply (N, act_dim) actions: every environment's sent first, then every one collected."""
        for v, rows in zip(self.parts, self.groups, strict=True):
            v.step_async(actions[rows])
        parts = [v.step_wait() for v in self.parts]
        return StepResult(
            np.concatenate([p.obs for p in parts]), np.concatenate([p.rewards for p in parts]),
            np.concatenate([p.terminated for p in parts]), np.concatenate([p.truncated for p in parts]),
            np.concatenate([p.active for p in parts]), np.concatenate([p.slot_distance_m for p in parts]),
            tuple(k for k, p in enumerate(parts) if p.ended))

    def close(self) -> None:
        """Close every environment; the first failure is raised after all were tried."""
        errors = []
        for v in self.parts:
            try:
                v.close()
            except Exception as exc:  # noqa: BLE001 -- the rest still close
                errors.append(exc)
        if errors:
            raise errors[0]


SEED_STRIDE = 1_000_003
"""``SwarmsView``: environment ``k`` of a worker is seeded ``seed + k * SEED_STRIDE`` (the workers'
seeds, ``Args.seed * 1000 + worker_id``, stay below it for seeds under 1000)."""


def worker_view(env_factory: EnvFactory, worker_id: int, seed: int,
                n_envs: int = 1) -> AgentsView | SwarmsView:
    """A worker's view: ``AgentsView`` of one environment, or ``SwarmsView`` of ``n_envs`` built by
    ``env_factory(worker_id, seed + k * SEED_STRIDE)``. Environments built before a failure are closed."""
    if n_envs < 1:
        raise ValueError(f"a worker needs at least one environment, got n_envs={n_envs}")
    if n_envs == 1:
        return AgentsView(env_factory(worker_id, seed))
    views: list[AgentsView] = []
    try:
        for k in range(n_envs):
            views.append(AgentsView(env_factory(worker_id, seed + k * SEED_STRIDE)))
    except BaseException:
        for v in views:
            v.close()
        raise
    return SwarmsView(views)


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
