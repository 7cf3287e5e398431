"""SRCW driven by synthetic metric streams: one test per rule, plus clamping and live sharing."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch.multiprocessing as mp

from agents.rl.srcw import (
    NAMES,
    SRCW,
    EpisodeMetrics,
    Hyperparams,
    SharedHyperparams,
    SRCWRanges,
    SRCWThresholds,
    random_init,
)

MID = Hyperparams(icm_beta=0.05, entropy_coefficient=0.005, grad_clip_norm=5.0, icm_learning_rate=1e-4)


def _m(ret: float, entropy: float = 0.5, grad: float = 1.0, vloss: float = 1.0,
       int_ret: float = 1.0) -> EpisodeMetrics:
    return EpisodeMetrics(ext_return=ret, int_return=int_ret, entropy_per_dim=entropy,
                          grad_norm=grad, value_loss=vloss)


def _noisy(n: int, mean: float, seed: int = 0, sd: float = 1.0) -> list[float]:
    return list(np.random.default_rng(seed).normal(mean, sd, n))


def _feed(tuner: SRCW, stream: list[EpisodeMetrics]) -> None:
    for m in stream:
        tuner.observe(m)


def test_random_initialisation_within_ranges_and_seeded() -> None:
    ranges = SRCWRanges()
    draws = [random_init(ranges, seed) for seed in range(50)]
    for hp in draws:
        for name, value in hp.as_dict().items():
            lo, hi = getattr(ranges, name)
            assert lo <= value <= hi
    assert random_init(ranges, 3) == random_init(ranges, 3)
    assert len({d.icm_beta for d in draws}) == 50
    # log-uniform: about half the draws of icm_beta below the geometric midpoint
    below = sum(d.icm_beta < math.sqrt(1e-3 * 0.5) for d in draws)
    assert 15 <= below <= 35


def test_stall_with_high_entropy_lowers_beta_and_entropy_coefficient() -> None:
    t = SRCW(initial=MID)
    _feed(t, [_m(r, entropy=2.0, int_ret=0.1) for r in _noisy(10, -50.0)])
    assert t.current.icm_beta < MID.icm_beta
    assert t.current.entropy_coefficient < MID.entropy_coefficient
    assert t.current.grad_clip_norm == MID.grad_clip_norm
    reasons = {c.reason for c in t.changes}
    assert all("stalled" in r and "entropy" in r and ">" in r for r in reasons)


def test_stall_with_low_entropy_raises_beta_and_entropy_coefficient() -> None:
    t = SRCW(initial=MID)
    _feed(t, [_m(r, entropy=-1.0, int_ret=0.1) for r in _noisy(10, -50.0)])
    assert t.current.icm_beta > MID.icm_beta
    assert t.current.entropy_coefficient > MID.entropy_coefficient
    assert {c.name for c in t.changes} == {"icm_beta", "entropy_coefficient"}


def test_no_reward_rule_before_two_windows_or_with_moderate_entropy() -> None:
    t = SRCW(initial=MID)
    _feed(t, [_m(r, entropy=2.0, int_ret=0.1) for r in _noisy(9, -50.0)])
    assert t.changes == [] and t.reward_z() is None
    t2 = SRCW(initial=MID)
    _feed(t2, [_m(r, entropy=0.5, int_ret=0.1) for r in _noisy(30, -50.0)])
    assert t2.changes == []


def test_gradient_spike_raises_clip_and_cuts_curiosity_lr() -> None:
    t = SRCW(initial=MID)
    _feed(t, [_m(-50.0 + i, grad=1.0, int_ret=0.1) for i in range(6)])
    assert t.changes == []
    made = t.observe(_m(-40.0, grad=10.0, int_ret=0.1))
    assert {c.name: c.new > c.old for c in made} == {"grad_clip_norm": True, "icm_learning_rate": False}
    assert all("gradient norm" in c.reason for c in made)


def test_non_finite_loss_counts_as_unstable() -> None:
    t = SRCW(initial=MID)
    made = t.observe(_m(-50.0, vloss=float("nan"), int_ret=0.1))
    assert {c.name for c in made} == {"grad_clip_norm", "icm_learning_rate"}
    assert "non-finite" in made[0].reason


def test_rising_value_loss_counts_as_unstable() -> None:
    t = SRCW(initial=MID)
    _feed(t, [_m(r, vloss=1.0, int_ret=0.1) for r in _noisy(5, -50.0, sd=1.0)])
    _feed(t, [_m(r, vloss=5.0, int_ret=0.1) for r in _noisy(5, -50.0, seed=1)])
    assert any("value loss rising" in c.reason and c.name == "grad_clip_norm" for c in t.changes)
    assert t.current.icm_learning_rate < MID.icm_learning_rate


def test_steady_improvement_decays_beta_and_entropy_coefficient() -> None:
    t = SRCW(initial=MID, thresholds=SRCWThresholds(improve_patience=3))
    _feed(t, [_m(float(r), int_ret=0.1) for r in range(-100, -70)])  # +1 per episode, no noise
    decayed = [c for c in t.changes if "improving steadily" in c.reason]
    assert {c.name for c in decayed} == {"icm_beta", "entropy_coefficient"}
    # fires from the 3rd evaluation with a full window on: episodes 12..30 -> 19 times each
    assert len(decayed) == 2 * 19
    assert t.current.icm_beta == pytest.approx(MID.icm_beta * 0.95**19)
    assert t.current.grad_clip_norm == MID.grad_clip_norm


def test_dominant_curiosity_lowers_beta_unless_the_task_paid_nothing() -> None:
    t = SRCW(initial=MID)
    made = t.observe(_m(-2.0, int_ret=100.0))  # 0.05 * 100 = 5 > 1 * |-2|
    assert [c.name for c in made] == ["icm_beta"]
    assert "curiosity dominates" in made[0].reason
    # a sparse reward that has paid nothing yet: curiosity is meant to dominate, beta left alone
    t2 = SRCW(initial=MID)
    _feed(t2, [_m(0.0, int_ret=50.0) for _ in range(30)])
    assert t2.changes == []
    # a stalled low-entropy run does not raise beta while curiosity dominates
    t3 = SRCW(initial=MID)
    _feed(t3, [_m(r, entropy=-1.0, int_ret=10000.0) for r in _noisy(10, -50.0)])
    assert t3.current.icm_beta < MID.icm_beta
    assert t3.current.entropy_coefficient > MID.entropy_coefficient


def test_values_clamped_to_range_and_nothing_logged_at_the_bound() -> None:
    ranges = SRCWRanges()
    t = SRCW(initial=MID)
    _feed(t, [_m(r, entropy=2.0, int_ret=0.0) for r in _noisy(200, -50.0)])
    assert t.current.icm_beta == ranges.icm_beta[0]
    assert t.current.entropy_coefficient == ranges.entropy_coefficient[0]
    n = len(t.changes)
    _feed(t, [_m(r, entropy=2.0, int_ret=0.0) for r in _noisy(20, -50.0, seed=5)])
    assert len(t.changes) == n
    t2 = SRCW(initial=MID)
    _feed(t2, [_m(-50.0, vloss=float("inf"), int_ret=0.0) for _ in range(100)])
    assert t2.current.grad_clip_norm == ranges.grad_clip_norm[1]
    assert t2.current.icm_learning_rate == ranges.icm_learning_rate[0]


def test_state_round_trip() -> None:
    t = SRCW(seed=4)
    _feed(t, [_m(r, entropy=2.0) for r in _noisy(12, -50.0)])
    t2 = SRCW(seed=99)
    t2.load_state_dict(t.state_dict())
    m = _m(-49.0, entropy=2.0)
    assert t.observe(m) == t2.observe(m)
    assert t.current == t2.current


def _reader(shared: SharedHyperparams, q: mp.Queue) -> None:  # type: ignore[type-arg]
    q.put("ready")
    for _ in range(2000):
        hp = shared.read()
        if hp.icm_beta == 0.123:
            q.put(hp)
            return
        mp.get_context("spawn").Event().wait(0.005)
    q.put(None)


def test_shared_hyperparams_reach_a_live_worker() -> None:
    ctx = mp.get_context("spawn")
    shared = SharedHyperparams(MID)
    q = ctx.Queue()
    p = ctx.Process(target=_reader, args=(shared, q))
    p.start()
    assert q.get(timeout=60) == "ready"
    new = Hyperparams(icm_beta=0.123, entropy_coefficient=0.002, grad_clip_norm=7.0, icm_learning_rate=2e-4)
    shared.write(new)
    assert q.get(timeout=30) == new
    p.join(timeout=30)
    assert p.exitcode == 0


def test_fine_tune_ranges_are_inside_the_paper_ranges_and_cap_entropy() -> None:
    from agents.rl.srcw import FINE_TUNE_RANGES

    paper = SRCWRanges()
    for name in NAMES:
        lo, hi = getattr(FINE_TUNE_RANGES, name)
        p_lo, p_hi = getattr(paper, name)
        assert hi <= p_hi and lo > 0
    assert FINE_TUNE_RANGES.grad_clip_norm == paper.grad_clip_norm  # the instability rule keeps its range
    for seed in range(20):
        hp = random_init(FINE_TUNE_RANGES, seed)
        assert 1e-5 <= hp.entropy_coefficient <= 1e-3 and hp.icm_beta <= 0.05
