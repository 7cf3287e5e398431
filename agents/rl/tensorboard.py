"""TensorBoard scalars under the paper's metric names, and a reader for tests and plots.

The tags group the way SB3's logger does (``rollout/``, ``train/``, ``time/``) so a TensorBoard
page of this testbed sits next to an SB3 run's without renaming. The paper's eight training
metrics are ``PAPER_METRICS``; the target's flight-quality metrics follow.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

ACTOR_LOSS = "train/actor_loss"
CRITIC_LOSS = "train/critic_loss"
ENTROPY_LOSS = "train/entropy_loss"
ENTROPY = "train/entropy"
LEARNING_RATE = "train/learning_rate"
EPISODE_LENGTH_MEAN = "rollout/episode_length_mean"
CUMULATIVE_REWARD = "rollout/cumulative_reward"
FPS = "time/fps"
HEADING_ERROR_DEG = "target/heading_error_deg"
ALTITUDE_ERROR_M = "target/altitude_error_m"

PAPER_METRICS = (ACTOR_LOSS, EPISODE_LENGTH_MEAN, FPS, CUMULATIVE_REWARD, LEARNING_RATE, ENTROPY_LOSS,
                 CRITIC_LOSS, ENTROPY)
"""Actor loss, episode length mean, FPS, cumulative reward, learning rate, entropy loss, critic loss,
entropy: the training curves the paper reports, in its order."""

TARGET_METRICS = (HEADING_ERROR_DEG, ALTITUDE_ERROR_M)
"""Mean absolute heading (deg) and altitude (m) error of the target against its course."""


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


def read_scalars(log_dir: Path | str) -> dict[str, list[tuple[int, float]]]:
    """Every scalar in the event files of ``log_dir``, as ``{tag: [(step, value), ...]}`` sorted by step."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(log_dir), size_guidance={"scalars": 0})
    acc.Reload()
    return {tag: sorted((e.step, e.value) for e in acc.Scalars(tag)) for tag in acc.Tags()["scalars"]}
