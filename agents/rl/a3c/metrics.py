"""What the ``agents.rl.a3c.learner`` learner logs, and the per-episode metrics SRCW judges.

TensorBoard tags (``agents.rl.tensorboard``): ``train/*`` (losses, entropy, gradient norm, learning
rate), ``icm/*``, ``rollout/*`` (rewards and returns), ``tracking/*`` (slot distance), ``srcw/*``
(the live hyperparameters, and ``srcw/changes`` as text).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from agents.rl.a3c.messages import EpisodeReport, UpdateReport
from agents.rl.srcw import EpisodeMetrics, Hyperparams


def log_update(tb: Any, u: UpdateReport, learning_rate: float) -> None:
    """One worker update's losses and rewards, at its environment step."""
    tb.scalars({"train/actor_loss": u.policy_loss, "train/critic_loss": u.value_loss,
                "train/entropy": u.entropy, "train/grad_norm": u.grad_norm,
                "icm/inverse_loss": u.inverse_loss, "icm/forward_loss": u.forward_loss,
                "rollout/extrinsic_reward": u.ext_reward_mean,
                "rollout/intrinsic_reward": u.int_reward_mean,
                "train/learning_rate": learning_rate}, u.env_steps)


def log_srcw_change(tb: Any, c: Any, env_steps: int) -> None:
    """One SRCW change (an ``agents.rl.srcw`` change record), as text."""
    tb.text("srcw/changes", f"step {env_steps}: {c.name} {c.old:.4g} -> {c.new:.4g} ({c.reason})")


def log_episode(tb: Any, e: EpisodeReport, hp: Hyperparams) -> None:
    """One finished episode: the hyperparameters it ends with, its returns and tracking error."""
    tb.scalars({f"srcw/{k}": v for k, v in hp.as_dict().items()}, e.env_steps)
    tb.scalars({"rollout/cumulative_reward": e.ext_return,
                "rollout/intrinsic_return": e.int_return,
                "rollout/episode_length_mean": e.length,
                "tracking/mean_slot_distance_m": e.mean_slot_distance_m,
                "tracking/time_within_150m_frac": e.time_within_150m_frac}, e.env_steps)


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
