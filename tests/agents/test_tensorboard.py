"""TensorBoard tags: the paper's eight metrics under SB3's names, rolling episode means, FPS, legacy tags."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from agents.rl import tensorboard as tb


def test_paper_metrics_are_sb3_tags_in_the_figures_order() -> None:
    assert tb.PAPER_METRICS == ("train/policy_loss", "rollout/ep_len_mean", "time/fps",
                                "rollout/ep_rew_mean", "train/learning_rate", "train/entropy_loss",
                                "train/value_loss", "train/entropy")
    assert [tb.PANELS[t][0] for t in tb.PAPER_METRICS] == [f"({c})" for c in "abcdefgh"]
    assert tb.srcw_tag("gradient_clipping_norm") == "srcw/gradient_clipping_norm"
    assert tb.learning_rate_tag("critic") == "train/learning_rate/critic"
    assert tb.srcw_scalars({"reward_normalization": True, "icm_beta": 0.2}) == {
        "srcw/reward_normalization": 1.0, "srcw/icm_beta": 0.2}


def test_episode_window_is_a_rolling_mean() -> None:
    w = tb.EpisodeWindow(size=2)
    assert w.add(10, -1.0) == {tb.EPISODE_LENGTH_MEAN: 10.0, tb.CUMULATIVE_REWARD: -1.0}
    assert w.add(20, -3.0) == {tb.EPISODE_LENGTH_MEAN: 15.0, tb.CUMULATIVE_REWARD: -2.0}
    assert w.add(40, 5.0) == {tb.EPISODE_LENGTH_MEAN: 30.0, tb.CUMULATIVE_REWARD: 1.0}  # the first left
    with pytest.raises(ValueError, match="size"):
        tb.EpisodeWindow(size=0)


def test_fps_meter_on_a_fake_clock() -> None:
    now = [100.0]
    fps = tb.FpsMeter(clock=lambda: now[0])
    assert math.isnan(fps(100))
    now[0] = 102.0
    assert fps(600) == 250.0
    now[0] = 104.0
    assert fps(500) == 125.0  # a late report of an earlier step: the highest step seen counts


def test_legacy_tags_read_under_the_current_names(tmp_path: Path) -> None:
    with tb.TensorBoardLogger(tmp_path) as w:
        w.scalars({"train/actor_loss": 1.5, "rollout/cumulative_reward": -7.0, tb.ENTROPY: 0.3,
                   "skipped": math.nan}, step=3)
    raw = tb.read_scalars(tmp_path)
    assert set(raw) == {"train/actor_loss", "rollout/cumulative_reward", tb.ENTROPY}
    current = tb.read_scalars(tmp_path, current_names=True)
    assert current[tb.ACTOR_LOSS] == [(3, 1.5)] and current[tb.CUMULATIVE_REWARD] == [(3, -7.0)]
    assert "train/actor_loss" not in current
