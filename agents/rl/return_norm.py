"""Reward scaling by the running standard deviation of the discounted return (as SB3's ``VecNormalize``).

Each agent keeps its discounted return so far, ``G <- gamma * G + r`` (reset to 0 when its episode
ends); the variance of those ``G`` values over everything seen is tracked, and every reward the
learner trains on is divided by their standard deviation (then clipped). The mean is not subtracted:
a constant shift of every reward would change what ending an episode early is worth.

Why the return and not the reward: the critic regresses discounted returns, so dividing by their
spread puts the value targets near unit scale whatever the reward's units, horizon or ``gamma`` --
the scale the networks' initialisation and a fixed learning rate and clip norm are chosen for.

``ReturnStats`` holds the statistics as module buffers, so a learner can place it in shared memory
(every worker folds into one estimate) and checkpoint it with the networks; ``ReturnTracker`` is the
per-agent running return a worker keeps beside its environment.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

__all__ = ["ReturnStats", "ReturnTracker"]


class ReturnStats(nn.Module):
    """Running variance of discounted returns (Chan et al.'s parallel update) in float64 buffers."""

    mean: torch.Tensor
    var: torch.Tensor
    count: torch.Tensor

    def __init__(self, clip: float = 10.0, eps: float = 1e-8) -> None:
        super().__init__()
        if not clip > 0.0:
            raise ValueError(f"ReturnStats: clip must be > 0, got {clip}")
        self.clip, self.eps = clip, eps
        self.register_buffer("mean", torch.zeros((), dtype=torch.float64))
        self.register_buffer("var", torch.ones((), dtype=torch.float64))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))

    @torch.no_grad()
    def fold(self, returns: np.ndarray) -> None:
        """Fold a batch of return values (any shape) into the statistics, in place."""
        x = np.asarray(returns, dtype=np.float64).reshape(-1)
        n = float(x.size)
        if n == 0.0:
            return
        if not np.isfinite(x).all():
            raise ValueError("ReturnStats.fold: non-finite return")
        b_mean, b_var = float(x.mean()), float(x.var())
        c = float(self.count)
        total = c + n
        delta = b_mean - float(self.mean)
        m2 = float(self.var) * c + b_var * n + delta * delta * c * n / total
        self.mean.fill_(float(self.mean) + delta * n / total)
        self.var.fill_(m2 / total)
        self.count.fill_(total)

    @property
    def std(self) -> float:
        """Standard deviation of the returns seen; 1 before any (nothing to scale by yet)."""
        if float(self.count) == 0.0:
            return 1.0
        return math.sqrt(float(self.var) + self.eps)

    def scale(self, rewards: np.ndarray) -> np.ndarray:
        """``clip(rewards / std, -clip, clip)`` as float32."""
        out: np.ndarray = np.clip(np.asarray(rewards, np.float64) / self.std, -self.clip, self.clip)
        return out.astype(np.float32)


class ReturnTracker:
    """The discounted return so far of each of ``n`` agents (a worker's, beside its environment)."""

    def __init__(self, n: int, gamma: float) -> None:
        if n < 1 or not 0.0 < gamma <= 1.0:
            raise ValueError(f"ReturnTracker: need n >= 1 and gamma in (0, 1], got {n}, {gamma}")
        self.gamma = gamma
        self.returns = np.zeros(n, np.float64)

    def step(self, rewards: np.ndarray, active: np.ndarray, done: np.ndarray,
             rows: slice = slice(None)) -> np.ndarray:
        """Fold one step's rewards in; returns the returns of the ``active`` agents (to feed
        ``ReturnStats.fold``) and then restarts the agents whose episode ended (``done``). ``rows``:
        the agents the arguments are of (default: all)."""
        mine = self.returns[rows]  # a view: writes land in self.returns
        act = np.asarray(active, bool)
        mine[act] = self.gamma * mine[act] + np.asarray(rewards, np.float64)[act]
        seen: np.ndarray = mine[act].copy()
        mine[np.asarray(done, bool)] = 0.0
        return seen

    def reset(self, rows: slice = slice(None)) -> None:
        """The agents of ``rows`` (default: every agent) start a new episode."""
        self.returns[rows] = 0.0
