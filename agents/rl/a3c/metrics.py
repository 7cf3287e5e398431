"""What the A3C learners log, and the per-episode metrics SRCW judges.

One ``A3CMetrics`` per run, used by the offline learner (``agents.rl.a3c.learner``) and the online one
(``agents.rl.a3c.online.server``). TensorBoard tags (``agents.rl.tensorboard``):

* per update: the paper's Fig. 7-8 metrics under SB3's tags -- ``train/policy_loss``,
  ``train/value_loss``, ``train/entropy_loss``, ``train/entropy``, ``train/learning_rate`` (the rate
  the actor was actually updated with; 0 during the critic warm-up) and
  ``train/learning_rate/<group>`` for actor, critic, ``icm`` (forward and inverse models) and
  ``curiosity`` (the ICM's encoder), ``time/fps``; and ``train/grad_norm``, ``icm/forward_loss``,
  ``icm/inverse_loss``, ``rollout/extrinsic_reward``, ``rollout/intrinsic_reward``;
* per episode: ``rollout/ep_len_mean`` and ``rollout/ep_rew_mean`` (SB3's rolling means over the last
  100 episodes), ``rollout/intrinsic_return``, ``tracking/mean_slot_distance_m``,
  ``tracking/time_within_150m_frac``, ``srcw/<Table 1 name>`` for all ten hyperparameters and what
  SRCW evaluated (``srcw/reward_change``, ``srcw/curiosity_ratio``);
* every SRCW change, with its reason, as text under ``srcw/changes`` and on the console (logger
  ``agents.rl.a3c.metrics``).
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np

from agents.rl import tensorboard as tags
from agents.rl.a3c.messages import EpisodeReport, UpdateReport
from agents.rl.srcw import Change, EpisodeMetrics, Evaluation, Hyperparams

log = logging.getLogger(__name__)


class A3CMetrics:
    """Turns update and episode reports into TensorBoard scalars (``tb`` may be None: console only)."""

    def __init__(self, tb: Any) -> None:
        self.tb = tb
        self.episodes = tags.EpisodeWindow()
        self.fps = tags.FpsMeter()

    def update(self, u: UpdateReport) -> None:
        """One update's losses, rewards and applied learning rates, at its environment step."""
        if self.tb is None:
            return
        rates = dict(u.learning_rates)
        values = {tags.ACTOR_LOSS: u.policy_loss, tags.CRITIC_LOSS: u.value_loss,
                  tags.ENTROPY_LOSS: u.entropy_loss, tags.ENTROPY: u.entropy, tags.GRAD_NORM: u.grad_norm,
                  tags.INVERSE_LOSS: u.inverse_loss, tags.FORWARD_LOSS: u.forward_loss,
                  tags.EXTRINSIC_REWARD: u.ext_reward_mean, tags.INTRINSIC_REWARD: u.int_reward_mean,
                  tags.FPS: self.fps(u.env_steps),
                  **{tags.learning_rate_tag(g): lr for g, lr in rates.items()}}
        if "actor" in rates:
            values[tags.LEARNING_RATE] = rates["actor"]
        self.tb.scalars(values, u.env_steps)

    def episode(self, e: EpisodeReport, hp: Hyperparams, evaluation: Evaluation | None) -> None:
        """One finished episode: returns and tracking error, the hyperparameters it ends with."""
        if self.tb is None:
            return
        values = {**self.episodes.add(e.length, e.ext_return), "rollout/intrinsic_return": e.int_return,
                  tags.SLOT_DISTANCE_M: e.mean_slot_distance_m,
                  "tracking/time_within_150m_frac": e.time_within_150m_frac,
                  **tags.srcw_scalars(hp.as_floats())}
        if evaluation is not None:
            values["srcw/reward_change"] = evaluation.reward_change
            values["srcw/curiosity_ratio"] = evaluation.curiosity_ratio
        self.tb.scalars(values, e.env_steps)

    def change(self, c: Change, env_steps: int, where: str = "") -> None:
        """One SRCW change with its reason: console and TensorBoard text."""
        line = f"step {env_steps}: {c.name} {c.old:.4g} -> {c.new:.4g} ({c.reason})"
        log.info("SRCW%s %s", f" ({where})" if where else "", line)
        if self.tb is not None:
            self.tb.text("srcw/changes", line)


def episode_metrics(window: list[UpdateReport], e: EpisodeReport) -> EpisodeMetrics:
    """SRCW's view of an episode: its returns and the mean of the updates since the last episode."""
    w = window

    def mean(xs: list[float]) -> float:
        return float(np.mean(xs)) if xs else math.nan

    return EpisodeMetrics(ext_return=e.ext_return, int_return=e.int_return,
                          entropy_per_dim=mean([u.entropy for u in w]),
                          grad_norm=mean([u.grad_norm for u in w]) if w else 0.0,
                          value_loss=mean([u.value_loss for u in w]) if w else 0.0,
                          policy_loss=mean([u.policy_loss for u in w]) if w else 0.0,
                          forward_loss=mean([u.forward_loss for u in w]),
                          inverse_loss=mean([u.inverse_loss for u in w]))
