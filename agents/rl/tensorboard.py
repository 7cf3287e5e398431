"""TensorBoard scalars: the paper's eight training metrics under Stable-Baselines3's tags, and a reader.

The paper's Figs. 7-8 show actor loss, episode length mean, FPS, cumulative reward, learning rate,
entropy loss, critic loss and entropy (``PAPER_METRICS``, in the figures' order (a)-(h)). Where SB3
logs the same quantity, the tag is SB3's (``train/policy_loss``, ``rollout/ep_len_mean``, ...), so a
testbed run and an SB3 run sit on one TensorBoard page; SB3 logs no entropy, so that one is
``train/entropy``. ``PANELS`` gives each its figure letter, label and unit (``testbed plot``).

Beside them: ``srcw/<Table 1 name>`` for every SRCW hyperparameter, ``train/learning_rate/<group>``
for the rate each parameter group actually ran at, ``icm/*``, ``rollout/intrinsic_reward`` and
``rollout/extrinsic_reward``, ``tracking/*`` (slot distance), ``target/*`` (the A2C target's flight
error). ``LEGACY_TAGS`` maps the tags of earlier run folders onto these, so their curves still plot.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

ACTOR_LOSS = "train/policy_loss"
"""Fig. 7(a): -mean(log pi(a|s) * advantage) (SB3: the same)."""
EPISODE_LENGTH_MEAN = "rollout/ep_len_mean"
"""Fig. 7(b): mean length of the episodes finished since the last log, in agent steps."""
FPS = "time/fps"
"""Fig. 7(c): environment steps per second of wall time (all workers together)."""
CUMULATIVE_REWARD = "rollout/ep_rew_mean"
"""Fig. 7(d): mean extrinsic return of the episodes finished since the last log."""
LEARNING_RATE = "train/learning_rate"
"""Fig. 8(e): the learning rate the actor's parameters were updated with (schedule and per-group
scale applied); every group's own rate is under ``learning_rate_tag``."""
ENTROPY_LOSS = "train/entropy_loss"
"""Fig. 8(f): -mean(policy entropy), the term the entropy coefficient multiplies (SB3: the same)."""
CRITIC_LOSS = "train/value_loss"
"""Fig. 8(g): the critic's regression loss on the returns."""
ENTROPY = "train/entropy"
"""Fig. 8(h): mean policy entropy per action dimension, nats (SB3 logs no such tag)."""
HEADING_ERROR_DEG = "target/heading_error_deg"
ALTITUDE_ERROR_M = "target/altitude_error_m"
EXTRINSIC_REWARD = "rollout/extrinsic_reward"
INTRINSIC_REWARD = "rollout/intrinsic_reward"
FORWARD_LOSS = "icm/forward_loss"
INVERSE_LOSS = "icm/inverse_loss"
SLOT_DISTANCE_M = "tracking/mean_slot_distance_m"
GRAD_NORM = "train/grad_norm"

PAPER_METRICS = (ACTOR_LOSS, EPISODE_LENGTH_MEAN, FPS, CUMULATIVE_REWARD, LEARNING_RATE, ENTROPY_LOSS,
                 CRITIC_LOSS, ENTROPY)
"""Actor loss, episode length mean, FPS, cumulative reward, learning rate, entropy loss, critic loss,
entropy: the training curves of the paper's Figs. 7(a)-(d) and 8(e)-(h), in that order."""

PANELS: dict[str, tuple[str, str, str]] = {
    ACTOR_LOSS: ("(a)", "Actor loss", "policy loss (-)"),
    EPISODE_LENGTH_MEAN: ("(b)", "Episode length mean", "agent steps per episode"),
    FPS: ("(c)", "FPS", "environment steps / s"),
    CUMULATIVE_REWARD: ("(d)", "Cumulative reward", "episode return (-)"),
    LEARNING_RATE: ("(e)", "Learning rate", "actor learning rate (-)"),
    ENTROPY_LOSS: ("(f)", "Entropy loss", "-entropy (nats)"),
    CRITIC_LOSS: ("(g)", "Critic loss", "value loss (return$^2$)"),
    ENTROPY: ("(h)", "Entropy", "entropy per action dim (nats)"),
}
"""Figure letter, title and y-axis label with unit of each paper metric."""

LEGACY_TAGS = {"train/actor_loss": ACTOR_LOSS, "train/critic_loss": CRITIC_LOSS,
               "rollout/episode_length_mean": EPISODE_LENGTH_MEAN,
               "rollout/cumulative_reward": CUMULATIVE_REWARD,
               "srcw/grad_clip_norm": "srcw/gradient_clipping_norm"}
"""Tags earlier run folders used -> the tag of the same quantity now."""


def srcw_tag(name: str) -> str:
    """The tag of SRCW hyperparameter ``name`` (a Table 1 name)."""
    return f"srcw/{name}"


def learning_rate_tag(group: str) -> str:
    """The tag of the learning rate parameter group ``group`` ran at (``actor``, ``critic``, ...)."""
    return f"{LEARNING_RATE}/{group}"

TARGET_METRICS = (HEADING_ERROR_DEG, ALTITUDE_ERROR_M)
"""Mean absolute heading (deg) and altitude (m) error of the target against its course."""


class EpisodeWindow:
    """Rolling means of the last ``size`` finished episodes: ``rollout/ep_len_mean`` and
    ``rollout/ep_rew_mean`` as SB3 computes them (its ``stats_window_size``, 100 by default)."""

    def __init__(self, size: int = 100) -> None:
        if size < 1:
            raise ValueError(f"EpisodeWindow: size must be >= 1, got {size}")
        self.lengths: deque[float] = deque(maxlen=size)
        self.returns: deque[float] = deque(maxlen=size)

    def add(self, length: float, episode_return: float) -> dict[str, float]:
        """Fold in one finished episode; returns both tags' current values."""
        self.lengths.append(float(length))
        self.returns.append(float(episode_return))
        return {EPISODE_LENGTH_MEAN: sum(self.lengths) / len(self.lengths),
                CUMULATIVE_REWARD: sum(self.returns) / len(self.returns)}


class FpsMeter:
    """``time/fps`` as SB3 computes it: environment steps since the first reading over the wall time since
    then. Steps are the highest seen so far (asynchronous workers report out of order); the first
    reading starts the clock and gives NaN, which ``TensorBoardLogger.scalars`` skips."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self.clock = clock
        self._start: tuple[float, int] | None = None
        self._steps = 0

    def __call__(self, env_steps: int) -> float:
        """Steps per second since the first call."""
        now = self.clock()
        self._steps = max(self._steps, env_steps)
        if self._start is None:
            self._start = (now, self._steps)
            return math.nan
        t0, s0 = self._start
        return (self._steps - s0) / (now - t0) if now > t0 else math.nan


def srcw_scalars(hyper: Mapping[str, float]) -> dict[str, float]:
    """``srcw/<Table 1 name>`` for every hyperparameter (booleans as 0/1)."""
    return {srcw_tag(k): float(v) for k, v in hyper.items()}


class TensorBoardLogger:
    """A thin ``SummaryWriter`` wrapper that writes a mapping of scalars at one step.

    On ``--resume`` pass ``purge_step`` = the checkpoint's step + 1: TensorBoard then drops the events a
    killed run wrote after its last checkpoint, so curves do not fold back on themselves.
    """

    def __init__(self, log_dir: Path | str, purge_step: int | None = None) -> None:
        from torch.utils.tensorboard import SummaryWriter  # lazy: pulls in tensorboard (~1 s)

        self.log_dir = Path(log_dir)
        self._writer = SummaryWriter(log_dir=str(self.log_dir), purge_step=purge_step)

    def scalars(self, values: Mapping[str, float], step: int) -> None:
        """Write every ``tag: value`` at ``step``; NaN values (nothing measured yet) are skipped."""
        for tag, value in values.items():
            if value == value:  # NaN != NaN
                self._writer.add_scalar(tag, float(value), global_step=step)

    def text(self, tag: str, text: str) -> None:
        """Write a text note (the run's config, say)."""
        self._writer.add_text(tag, text)

    def flush(self) -> None:
        """Push buffered events to disk."""
        self._writer.flush()

    def close(self) -> None:
        """Flush and close the event file."""
        self._writer.close()

    def __enter__(self) -> TensorBoardLogger:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def read_scalars(log_dir: Path | str, current_names: bool = False) -> dict[str, list[tuple[int, float]]]:
    """Every scalar in the event files of ``log_dir``, as ``{tag: [(step, value), ...]}`` sorted by step.

    ``current_names``: file a ``LEGACY_TAGS`` tag under its current name (unless the current one is
    also there)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(log_dir), size_guidance={"scalars": 0})
    acc.Reload()
    out = {tag: sorted((e.step, e.value) for e in acc.Scalars(tag)) for tag in acc.Tags()["scalars"]}
    if current_names:
        for old, new in LEGACY_TAGS.items():
            if old in out and new not in out:
                out[new] = out.pop(old)
    return out
