"""A curriculum over the trackers' initial offset from their slots (pure).

Training starts the trackers close behind their slots (``start_m``), where a random policy already
earns reward and the credit for holding the slot is short; each time the trackers succeed in
``promote_rate`` of the last ``window`` episodes the offset widens by ``step_m``, up to ``final_m``
(the offset the evaluation starts from, ``SwarmEnvConfig.start_aft_m``). An episode succeeds when
its trackers spent at least ``success_frac`` of their steps within ``success_radius_m`` of their
slots -- the same 150 m figure the evaluation reports. The offset never shrinks: a policy that
forgets shows up in the success rate, which the learner logs, rather than in an easier task.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class CurriculumConfig:
    """Bounds and pace of ``OffsetCurriculum``."""

    start_m: float = 30.0
    """First offset aft of the slot, m (three wingspans: inside the slot's basin, not on it)."""
    final_m: float = 240.0
    """Widest offset, m (the evaluation's start offset)."""
    step_m: float = 30.0
    """Widening per promotion, m."""
    window: int = 4
    """Episodes judged per promotion (2 trackers x 4 episodes: 8 tracker-episodes of evidence)."""
    promote_rate: float = 0.75
    """Fraction of the window's episodes that must succeed to widen."""
    success_radius_m: float = 150.0
    """Slot distance that counts as holding the slot."""
    success_frac: float = 0.8
    """Fraction of an episode's tracker-steps within ``success_radius_m`` for it to succeed."""

    def __post_init__(self) -> None:
        if not 0.0 < self.start_m <= self.final_m:
            raise ValueError(f"curriculum needs 0 < start_m <= final_m, got {self.start_m}, {self.final_m}")
        if self.step_m <= 0.0 or self.success_radius_m <= 0.0 or self.window < 1:
            raise ValueError("curriculum step_m and success_radius_m must be positive, window >= 1")
        for name in ("promote_rate", "success_frac"):
            if not 0.0 < getattr(self, name) <= 1.0:
                raise ValueError(f"curriculum {name} must be in (0, 1], got {getattr(self, name)}")


class OffsetCurriculum:
    """The current start offset and the episodes it is judged on; see the module docstring."""

    def __init__(self, config: CurriculumConfig | None = None) -> None:
        """Start at ``config.start_m`` with an empty window."""
        self.config = config or CurriculumConfig()
        self._offset_m = self.config.start_m
        self._recent: deque[bool] = deque(maxlen=self.config.window)
        self.promotions = 0
        """How many times the offset widened."""

    @property
    def offset_m(self) -> float:
        """Offset aft of the slot the next episode starts at, m."""
        return self._offset_m

    def episode_succeeded(self, within: int, steps: int) -> bool:
        """Whether an episode with ``within`` of its ``steps`` tracker-steps inside the radius succeeded."""
        return steps > 0 and within >= self.config.success_frac * steps

    def record(self, success: bool) -> bool:
        """Judge one finished episode; True if the offset widened (the window starts afresh then)."""
        cfg = self.config
        self._recent.append(success)
        full = len(self._recent) == cfg.window
        if not full or self._offset_m >= cfg.final_m or sum(self._recent) < cfg.promote_rate * cfg.window:
            return False
        self._offset_m = min(cfg.final_m, self._offset_m + cfg.step_m)
        self._recent.clear()
        self.promotions += 1
        return True
