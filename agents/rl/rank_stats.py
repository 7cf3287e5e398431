"""Rank statistics for the experiment reports: mid-ranks and Spearman's rank correlation.

The delayed-reward experiment's Mann-Whitney test (``scripts/delayed_reward_experiment.py``), the
ICM diagnosis (``scripts/icm_diagnosis.py``) and ``bench/icm_reward_space.py`` rank with these.
"""

from __future__ import annotations

import numpy as np

__all__ = ["midranks", "spearman"]


def midranks(x: np.ndarray) -> np.ndarray:
    """Ranks from 1, ties sharing their mean rank (inf ranks last, like any other value)."""
    x = np.asarray(x)
    order = np.argsort(x, kind="stable")
    r = np.empty(len(x))
    r[order] = np.arange(1, len(x) + 1)
    _, inverse = np.unique(x, return_inverse=True)
    inverse = inverse.reshape(-1)
    mean_rank: np.ndarray = (np.bincount(inverse, weights=r) / np.bincount(inverse))[inverse]
    return mean_rank


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    """Spearman's rank correlation (Pearson's of the mid-ranks); nan when either is constant."""
    ra, rb = midranks(a), midranks(b)
    if ra.std() == 0 or rb.std() == 0:
        return float("nan")
    return float(np.corrcoef(ra, rb)[0, 1])
