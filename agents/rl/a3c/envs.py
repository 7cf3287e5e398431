"""The trackers' A3C environment: one ``SwarmEnv`` (its own fdm_servers) per worker.

``SwarmSpec`` is a picklable description; each spawned worker builds its env from it with
``functools.partial(make_swarm_env, spec=...)`` (the ``agents.rl.a3c.agents_view.EnvFactory`` shape).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class SwarmSpec:
    """The swarm each worker flies (a picklable description; the env is built inside the worker)."""

    n_trackers: int = 2
    """Trackers per swarm; all of them act with the one global policy."""
    reward_mode: str = "dense"
    """``dense``, ``delayed`` or ``sparse`` (``agents.envs.rewards``)."""
    episode_s: float = 60.0
    """Training episode length, simulated seconds (evaluation uses 120 s)."""
    action_mode: str = "attitude"
    """``attitude`` (setpoints held by the agent-side stabiliser) or ``surface``."""
    target_policy: str | None = None
    """Path of a target policy file (``None``: the scripted autopilot flies the target)."""
    delay_steps: int = 50
    """``delayed`` mode: steps whose reward is paid at once (``TrackerRewardConfig.delay_steps``)."""
    shaping_weight: float = 0.0
    """Potential-based shaping weight (``TrackerRewardConfig.shaping_weight``; 0: off)."""
    shaping_gamma: float = 0.99
    """Shaping discount; the learner's ``Args.gamma``."""
    curriculum: bool = False
    """Start-offset curriculum (``agents.envs.curriculum``, default settings) in training envs."""
    aircraft_per_server: int = 0
    """Aircraft per fdm_server process (``LinkConfig.aircraft_per_server``); 0: the whole swarm in one
    process. The flight is the same bit for bit either way; one process per swarm costs one process
    wake-up per step instead of one per aircraft (``bench/swarm_throughput.py``; docs/results.md)."""


def swarm_config(spec: SwarmSpec) -> Any:
    """The ``SwarmEnvConfig`` a spec stands for (imports the envs lazily: workers pay, not importers)."""
    from agents.envs import SwarmEnvConfig
    from agents.envs.curriculum import CurriculumConfig
    from agents.envs.fleet import MAX_AIRCRAFT_PER_SERVER, LinkConfig
    from agents.envs.rewards import TrackerRewardConfig
    from agents.policies import load_target_policy

    # A target policy takes TargetEnv's observation (``agents.policies.load_target_policy``, the
    # deterministic action); a tracker policy file would not fit it and is refused on the first step.
    target = load_target_policy(spec.target_policy) if spec.target_policy is not None else None
    return SwarmEnvConfig(n_trackers=spec.n_trackers, episode_s=spec.episode_s,
                          action_mode=spec.action_mode,  # type: ignore[arg-type]
                          reward=TrackerRewardConfig(
                              mode=spec.reward_mode,  # type: ignore[arg-type]
                              delay_steps=spec.delay_steps, shaping_weight=spec.shaping_weight,
                              shaping_gamma=spec.shaping_gamma),
                          curriculum=CurriculumConfig() if spec.curriculum else None,
                          target_policy=target,
                          link=LinkConfig(aircraft_per_server=spec.aircraft_per_server
                                          or min(spec.n_trackers + 1, MAX_AIRCRAFT_PER_SERVER)))


def make_swarm_env(worker_id: int, seed: int, spec: SwarmSpec) -> Any:
    """``EnvFactory`` for ``functools.partial(make_swarm_env, spec=...)``: a SwarmEnv with its servers."""
    from agents.envs import SwarmEnv

    return SwarmEnv(swarm_config(spec))
