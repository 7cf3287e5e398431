"""Mid-ranks and Spearman's rank correlation (``agents.rl.rank_stats``), ties included."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.rl.rank_stats import midranks, spearman


def test_spearman_with_ties() -> None:
    a = np.array([1.0, 2.0, 2.0, 3.0, 5.0])
    assert midranks(a).tolist() == [1.0, 2.5, 2.5, 4.0, 5.0]
    assert spearman(a, a**3) == pytest.approx(1.0)
    assert spearman(a, -a) == pytest.approx(-1.0)
    assert math.isnan(spearman(a, np.ones(5)))
