"""``TrackerEnv``: a Gymnasium view of one tracker of a ``SwarmEnv``; the others fly ``FormationGuidance``.

Observation, action and reward are the swarm's for agent ``tracker_{learner}``. The episode ends
when that agent's does (its termination or the swarm's truncation). Registered as
``gymnasium.make("testbed/Tracker-v0")``; pickles and renders as ``SwarmEnv`` does.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from agents.envs.render import RENDER_MODES
from agents.envs.swarm_env import SwarmEnv, SwarmEnvConfig


@dataclass(frozen=True, slots=True)
class TrackerEnvConfig:
    """The swarm to sit in and which of its trackers learns."""

    swarm: SwarmEnvConfig = field(default_factory=SwarmEnvConfig)
    learner: int = 0
    """Index of the learning tracker; every other tracker is flown by ``FormationGuidance``."""

    def __post_init__(self) -> None:
        if not 0 <= self.learner < self.swarm.n_trackers:
            raise ValueError(
                f"learner {self.learner} is not a tracker index (0..{self.swarm.n_trackers - 1})"
            )


class TrackerEnv(gym.Env[np.ndarray, np.ndarray]):
    """One learning tracker in a swarm of scripted ones."""

    metadata: dict[str, Any] = {"render_modes": list(RENDER_MODES), "render_fps": 10}

    def __init__(self, config: TrackerEnvConfig | None = None, render_mode: str | None = None,
                 viewer: tuple[str, int] = ("127.0.0.1", 5000)) -> None:
        """``config`` (defaults otherwise); ``render_mode`` and ``viewer`` as ``SwarmEnv``'s."""
        self.config = config or TrackerEnvConfig()
        self.swarm = SwarmEnv(self.config.swarm, render_mode=render_mode, viewer=viewer)
        self.render_mode = self.swarm.render_mode
        self.metadata = {**self.metadata, "render_fps": self.swarm.metadata["render_fps"]}
        self.agent = self.swarm.possible_agents[self.config.learner]
        self.observation_space = self.swarm.observation_space(self.agent)
        self.action_space = self.swarm.action_space(self.agent)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """New swarm episode; ``seed`` reproduces it exactly."""
        super().reset(seed=seed)
        # The swarm draws from its own generator: seed it from ours so gymnasium seeding governs it.
        swarm_seed = int(self.np_random.integers(0, 2**31 - 1))
        obs, infos = self.swarm.reset(seed=swarm_seed, options=options)
        return obs[self.agent], infos[self.agent]

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One decision for the learner; the other trackers fly the guidance law."""
        obs, rewards, terms, truncs, infos = self.swarm.step({self.agent: action})
        a = self.agent
        return obs[a], rewards[a], terms[a], truncs[a], infos[a]

    def render(self) -> np.ndarray | None:
        """The swarm's ``render``: the whole formation, the learner among the trackers."""
        return self.swarm.render()

    def close(self) -> None:
        """Stop the swarm's servers."""
        self.swarm.close()
