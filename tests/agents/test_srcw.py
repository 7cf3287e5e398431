"""SRCW against the paper's pseudocode: each rule driven by a synthetic metric stream and checked
against values computed by hand; both directions of every clamp; 1000 seeded draws inside Table 1."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
import torch.multiprocessing as mp

from agents.rl.srcw import (
    ENTROPY_TO_ZERO_RANGES,
    NAMES,
    PRESET_CHOICES,
    SRCW,
    TABLE_1,
    WARM_START_RANGES,
    WIDE_RANGES,
    EpisodeMetrics,
    Hyperparams,
    SharedHyperparams,
    SRCWThresholds,
    TotalRewardNormaliser,
    make_srcw,
    random_init,
)

# Table 1 of the paper, typed in from the paper (not read from the code under test).
PAPER_TABLE_1 = {
    "icm_beta": (0.1, 0.6), "icm_learning_rate": (1e-4, 5e-4), "entropy_coefficient": (0.005, 0.02),
    "gradient_clipping_norm": (20, 40), "rollout_length": (5, 20), "inverse_loss_weight": (0.6, 0.9),
    "forward_loss_weight": (0.1, 0.4), "feature_dim": (64, 256), "curiosity_learning_rate": (3e-5, 5e-4),
}

MID = Hyperparams(icm_beta=0.3, icm_learning_rate=2e-4, entropy_coefficient=0.01, gradient_clipping_norm=30.0,
                  rollout_length=10, inverse_loss_weight=0.8, forward_loss_weight=0.2, feature_dim=128,
                  curiosity_learning_rate=2e-4, reward_normalization=False)


def _m(ret: float, entropy: float = 0.5, grad: float = 1.0, vloss: float = 1.0,
       int_ret: float = 1.0) -> EpisodeMetrics:
    return EpisodeMetrics(ext_return=ret, int_return=int_ret, entropy_per_dim=entropy,
                          grad_norm=grad, value_loss=vloss)


def _tuner(**kw: float) -> SRCW:
    from dataclasses import replace
    return SRCW(initial=replace(MID, **kw))  # type: ignore[arg-type]


def _feed(tuner: SRCW, stream: list[EpisodeMetrics]) -> None:
    for m in stream:
        tuner.observe(m)


# -- Input and initialisation ---------------------------------------------------------------------
def test_table_1_is_the_papers() -> None:
    assert NAMES == ("icm_beta", "icm_learning_rate", "entropy_coefficient", "gradient_clipping_norm",
                     "rollout_length", "inverse_loss_weight", "forward_loss_weight", "feature_dim",
                     "curiosity_learning_rate", "reward_normalization")
    for name, rng in PAPER_TABLE_1.items():
        assert getattr(TABLE_1, name) == rng, name
    assert set(TABLE_1.reward_normalization) == {True, False}
    assert set(Hyperparams().as_dict()) == set(NAMES)
    assert TABLE_1.contains(Hyperparams())  # the fixed baseline values lie inside Table 1 too


def test_1000_seeded_draws_all_inside_table_1() -> None:
    draws = [random_init(TABLE_1, seed) for seed in range(1000)]
    for hp in draws:
        for name, (lo, hi) in PAPER_TABLE_1.items():
            assert lo <= getattr(hp, name) <= hi, (name, getattr(hp, name))
        assert isinstance(hp.rollout_length, int) and isinstance(hp.feature_dim, int)
        assert isinstance(hp.reward_normalization, bool)
    assert random_init(TABLE_1, 3) == random_init(TABLE_1, 3)
    assert random_init(TABLE_1, 3) != random_init(TABLE_1, 4)
    # the distributions the docstring names: integer ends both drawn, both booleans, log-uniform rates
    assert {d.rollout_length for d in draws} == set(range(5, 21))
    assert {min(d.feature_dim for d in draws), max(d.feature_dim for d in draws)} == {64, 256}
    assert 400 < sum(d.reward_normalization for d in draws) < 600
    below_geo_mid = sum(d.curiosity_learning_rate < math.sqrt(3e-5 * 5e-4) for d in draws)
    assert 440 < below_geo_mid < 560  # log-uniform: half below the geometric midpoint (uniform: 16 %)
    below_mid = sum(d.icm_beta < 0.35 for d in draws)
    assert 440 < below_mid < 560  # uniform: half below the arithmetic midpoint


def test_start_values_outside_the_ranges_are_clamped_both_ways() -> None:
    low = SRCW(initial=Hyperparams(icm_beta=0.01, icm_learning_rate=1e-6, entropy_coefficient=1e-4,
                                   gradient_clipping_norm=1.0, rollout_length=1, inverse_loss_weight=0.1,
                                   forward_loss_weight=0.01, feature_dim=8, curiosity_learning_rate=1e-6))
    high = SRCW(initial=Hyperparams(icm_beta=5.0, icm_learning_rate=1.0, entropy_coefficient=1.0,
                                    gradient_clipping_norm=100.0, rollout_length=99, inverse_loss_weight=2.0,
                                    forward_loss_weight=2.0, feature_dim=999, curiosity_learning_rate=1.0))
    for name, (lo, hi) in PAPER_TABLE_1.items():
        assert getattr(low.current, name) == lo, name
        assert getattr(high.current, name) == hi, name


# -- Evaluate ------------------------------------------------------------------------------------
def test_evaluation_reward_change_and_curiosity_ratio() -> None:
    t = _tuner()
    t.observe(_m(-10.0, int_ret=4.0))
    assert t.last is not None and math.isnan(t.last.reward_change)
    t.observe(_m(-7.5, int_ret=5.0))
    assert t.last.reward_change == pytest.approx(2.5)  # reward(t) - reward(t-1)
    assert t.last.curiosity_ratio == pytest.approx(0.3 * 5.0 / 7.5)
    assert t.changes == []  # the ratio is evaluated; no rule of the paper acts on it


# -- Rule 1 ----------------------------------------------------------------------------------------
def test_rule_1_reward_fell_and_entropy_too_high() -> None:
    t = _tuner()
    t.observe(_m(-10.0, entropy=2.0))  # first episode: no reward change yet, no rule
    made = t.observe(_m(-12.0, entropy=2.0))
    assert {c.name: c.new for c in made} == pytest.approx({"icm_beta": 0.25, "entropy_coefficient": 0.008})
    assert all(c.reason.startswith("rule 1") for c in made)
    made = t.observe(_m(-11.0, entropy=2.0))  # reward rose: no rule 1
    assert made == []


def test_rule_1_floors_are_0_1_and_0_005() -> None:
    t = _tuner(icm_beta=0.12, entropy_coefficient=0.006)
    _feed(t, [_m(-10.0, entropy=2.0), _m(-11.0, entropy=2.0)])
    assert t.current.icm_beta == 0.1 and t.current.entropy_coefficient == 0.005  # max(0.1, 0.07) ...
    n = len(t.changes)
    t.observe(_m(-12.0, entropy=2.0))
    assert len(t.changes) == n  # at the floor: nothing changes, nothing logged


# -- Rule 2 ----------------------------------------------------------------------------------------
def test_rule_2_reward_fell_and_entropy_too_low() -> None:
    t = _tuner()
    _feed(t, [_m(-10.0, entropy=-1.0), _m(-12.0, entropy=-1.0)])
    assert t.current.icm_beta == pytest.approx(0.35)
    assert t.current.entropy_coefficient == pytest.approx(0.012)
    assert t.current.gradient_clipping_norm == 30.0
    assert all(c.reason.startswith("rule 2") for c in t.changes)


def test_rule_2_caps_are_0_6_and_0_02() -> None:
    t = _tuner(icm_beta=0.58, entropy_coefficient=0.019)
    _feed(t, [_m(-10.0, entropy=-1.0), _m(-11.0, entropy=-1.0)])
    assert t.current.icm_beta == 0.6 and t.current.entropy_coefficient == 0.02
    n = len(t.changes)
    t.observe(_m(-12.0, entropy=-1.0))
    assert len(t.changes) == n


def test_no_rule_1_or_2_with_moderate_entropy_or_a_rising_reward() -> None:
    t = _tuner()
    _feed(t, [_m(r, entropy=0.5) for r in (-10.0, -12.0, -15.0, -20.0)])
    _feed(t, [_m(r, entropy=2.0) for r in (-19.0, -18.0, -17.0)])
    assert t.changes == []


# -- Rule 3 ----------------------------------------------------------------------------------------
def test_rule_3_unstable_halves_curiosity_lr_and_adds_2_to_the_clip() -> None:
    t = _tuner()
    made = t.observe(_m(-10.0, vloss=float("nan")))
    assert {c.name: c.new for c in made} == pytest.approx({"curiosity_learning_rate": 1e-4,
                                                          "gradient_clipping_norm": 32.0})
    assert all("rule 3" in c.reason and "non-finite" in c.reason for c in made)
    assert t.current.icm_learning_rate == MID.icm_learning_rate  # the pseudocode never tunes it


def test_rule_3_clamps_clip_at_40_and_curiosity_lr_at_3e_5() -> None:
    t = _tuner(gradient_clipping_norm=39.0, curiosity_learning_rate=5e-5)
    t.observe(_m(-10.0, grad=float("inf")))
    assert t.current.gradient_clipping_norm == 40.0  # min(40, 41)
    assert t.current.curiosity_learning_rate == 3e-5  # 2.5e-5 clamped to Table 1's floor
    assert t.observe(_m(-10.0, grad=float("inf"))) == []


def test_rule_3_gradient_spike_and_rising_value_loss_are_unstable() -> None:
    t = _tuner()
    _feed(t, [_m(-10.0, grad=1.0) for _ in range(5)])
    assert t.changes == []
    made = t.observe(_m(-10.0, grad=3.5))  # 3.5 > 3 x median 1.0
    assert "gradient norm 3.5" in made[0].reason
    t2 = _tuner()
    _feed(t2, [_m(-10.0, vloss=1.0) for _ in range(5)] + [_m(-10.0, vloss=2.5) for _ in range(4)])
    assert t2.changes == []
    made = t2.observe(_m(-10.0, vloss=2.5))  # mean 2.5 > 2 x 1.0 over two full windows
    assert any("value loss rising" in c.reason for c in made)


# -- Rule 4 ----------------------------------------------------------------------------------------
def test_rule_4_steady_improvement_decays_curiosity_lr_and_entropy_by_0_95() -> None:
    t = SRCW(initial=MID, thresholds=SRCWThresholds(window=5, improve_patience=3))
    _feed(t, [_m(float(r)) for r in range(-100, -80)])  # +1 per episode, no noise: z is huge
    fired = sorted({c.episode for c in t.changes})
    # two full windows at episode 10; the 3rd consecutive improving evaluation is episode 12
    assert fired == list(range(12, 21))
    assert t.current.curiosity_learning_rate == pytest.approx(2e-4 * 0.95**9)
    assert t.current.entropy_coefficient == pytest.approx(0.01 * 0.95**9)
    assert {c.name for c in t.changes} == {"curiosity_learning_rate", "entropy_coefficient"}
    assert all(c.reason.startswith("rule 4") for c in t.changes)


def test_rule_4_floors_curiosity_lr_at_3e_5_and_entropy_at_table_1() -> None:
    t = SRCW(initial=Hyperparams(curiosity_learning_rate=3.1e-5, entropy_coefficient=0.0051))
    _feed(t, [_m(float(r)) for r in range(-100, -80)])
    assert t.current.curiosity_learning_rate == 3e-5  # max(3e-5, 3.1e-5 * 0.95)
    assert t.current.entropy_coefficient == 0.005  # Table 1's floor; the pseudocode writes no max here


def test_rules_are_separate_ifs_3_and_4_in_one_episode() -> None:
    t = _tuner()
    _feed(t, [_m(float(r)) for r in range(-100, -89)])  # episodes 1..11: improving, streak 2
    assert t.changes == []
    made = t.observe(_m(-89.0, vloss=float("nan")))  # episode 12: unstable and improving steadily
    assert [c.reason[:6] for c in made] == ["rule 3", "rule 3", "rule 4", "rule 4"]
    assert t.current.curiosity_learning_rate == pytest.approx(2e-4 * 0.5 * 0.95)
    assert t.current.gradient_clipping_norm == 32.0


# -- Optional adjustment -------------------------------------------------------------------------------
def test_rollout_length_and_feature_dim_held_unless_the_option_is_on() -> None:
    t = _tuner()
    _feed(t, [_m(-10.0 - i, entropy=-1.0, vloss=float("nan")) for i in range(30)])
    assert t.current.rollout_length == 10 and t.current.feature_dim == 128
    assert t.current.inverse_loss_weight == 0.8 and t.current.forward_loss_weight == 0.2
    r = SRCW(initial=MID, thresholds=SRCWThresholds(adjust="rollout_length"))
    _feed(r, [_m(-10.0, vloss=float("nan")) for _ in range(15)])
    assert r.current.rollout_length == 20  # + 1 per unstable episode, capped at Table 1's 20
    f = SRCW(initial=MID, thresholds=SRCWThresholds(adjust="feature_dim"))
    _feed(f, [_m(-10.0 - i, entropy=-1.0) for i in range(3)])
    assert f.current.feature_dim == 128 + 2 * 32
    _feed(f, [_m(-20.0 - i, entropy=-1.0) for i in range(10)])
    assert f.current.feature_dim == 256


# -- Presets ---------------------------------------------------------------------------------------
def test_presets() -> None:
    assert PRESET_CHOICES == ("paper", "multiplicative", "warm-start", "paper-entropy-0", "off")
    paper = make_srcw("paper", seed=2)
    assert paper is not None and paper.ranges == TABLE_1 and paper.rules == "paper"
    assert make_srcw("off", seed=2) is None
    with pytest.raises(ValueError, match="--srcw"):
        make_srcw("table-1", seed=0)
    assert not (WIDE_RANGES.icm_beta[0] >= 0.1 and WIDE_RANGES.icm_beta[1] <= 0.6)  # not Table 1


def test_warm_start_ranges_lie_below_table_1_for_beta_and_entropy() -> None:
    """What the warm-start preset is: exploration and curiosity below everything Table 1 allows."""
    assert WARM_START_RANGES.icm_beta[1] < TABLE_1.icm_beta[0]
    assert WARM_START_RANGES.entropy_coefficient[1] < TABLE_1.entropy_coefficient[0]
    for seed in range(100):
        hp = random_init(WARM_START_RANGES, seed)
        assert WARM_START_RANGES.contains(hp) and not TABLE_1.contains(hp)


def test_entropy_to_zero_preset_is_table_1_but_the_entropy_floor() -> None:
    """paper-entropy-0: the paper's rules; Table 1 everywhere but the entropy range, which reaches 0."""
    from dataclasses import replace

    t = make_srcw("paper-entropy-0", seed=0)
    assert t is not None and t.rules == "paper" and t.ranges == ENTROPY_TO_ZERO_RANGES
    assert ENTROPY_TO_ZERO_RANGES.entropy_coefficient == (0.0, 0.02)
    assert replace(ENTROPY_TO_ZERO_RANGES, entropy_coefficient=TABLE_1.entropy_coefficient) == TABLE_1
    draws = [random_init(ENTROPY_TO_ZERO_RANGES, seed).entropy_coefficient for seed in range(400)]
    assert all(0.0 <= e <= 0.02 for e in draws) and min(draws) < 0.005  # below Table 1's floor
    # rule 1 steps the bonus down by 0.002 to 0 (Table 1 would stop it at 0.005) and stays there
    r = SRCW(ENTROPY_TO_ZERO_RANGES, initial=replace(MID, entropy_coefficient=0.003))
    _feed(r, [_m(-10.0 - i, entropy=2.0) for i in range(4)])
    assert r.current.entropy_coefficient == 0.0
    assert [c.new for c in r.changes if c.name == "entropy_coefficient"] == pytest.approx([0.001, 0.0])
    # rule 4's decay goes on below 0.005 too
    d = SRCW(ENTROPY_TO_ZERO_RANGES, initial=replace(MID, entropy_coefficient=0.0051))
    _feed(d, [_m(float(x)) for x in range(-100, -80)])
    assert d.current.entropy_coefficient == pytest.approx(0.0051 * 0.95**9)
    # only the entropy coefficient may start at 0
    from agents.rl.srcw import SRCWRanges
    with pytest.raises(ValueError, match="icm_beta"):
        SRCWRanges(icm_beta=(0.0, 0.6))
    with pytest.raises(ValueError, match="entropy_coefficient"):
        SRCWRanges(entropy_coefficient=(-0.01, 0.02))


def test_preset_lists_outside_the_srcw_module_match_it() -> None:
    """The CLI and the scenario schema spell the presets out (so as not to import torch)."""
    from agents.rl.srcw import PRESETS
    from testbed.cli.train import SRCW_CHOICES
    from testbed.run.scenario import ONLINE_SRCW_PRESETS

    assert tuple(SRCW_CHOICES) == PRESET_CHOICES
    assert ONLINE_SRCW_PRESETS == tuple(PRESETS)


def test_multiplicative_rules_scale_instead_of_stepping() -> None:
    t = SRCW(WIDE_RANGES, initial=Hyperparams(icm_beta=0.05, entropy_coefficient=0.005),
             rules="multiplicative")
    made = t.observe(_m(-2.0, int_ret=100.0))  # 0.05 * 100 > 1 * |-2|: curiosity dominates
    assert [c.name for c in made] == ["icm_beta"] and made[0].new == pytest.approx(0.04)
    made = t.observe(_m(-2.0, vloss=float("nan"), int_ret=0.0))
    assert {c.name: c.new for c in made} == pytest.approx(
        {"gradient_clipping_norm": 50.0, "icm_learning_rate": 8e-5, "curiosity_learning_rate": 8e-5})


# -- Reward normalisation, sharing, checkpoints, names ------------------------------------------------
def test_total_reward_normalisation() -> None:
    norm = TotalRewardNormaliser()
    ext = np.array([1.0, -3.0, 2.0, 0.0])
    beta, r_int = 0.5, np.array([2.0, 2.0, 0.0, 4.0])
    total = ext + beta * r_int  # eq. 4 with icm_beta: [2, -2, 2, 2]
    out = norm(total, enabled=True)
    np.testing.assert_allclose(out, total / math.sqrt(np.var(total)), rtol=1e-6)  # std 1.732
    off = TotalRewardNormaliser()
    assert np.array_equal(off(total, enabled=False), total)


def test_state_round_trip() -> None:
    t = SRCW(seed=4)
    _feed(t, [_m(r, entropy=2.0) for r in np.random.default_rng(0).normal(-50, 1, 12)])
    t2 = SRCW(seed=99)
    t2.load_state_dict(t.state_dict())
    m = _m(-51.0, entropy=2.0)
    assert t.observe(m) == t2.observe(m)
    assert t.current == t2.current


def test_names_aliases_and_mappings() -> None:
    hp = Hyperparams(gradient_clipping_norm=33.0)
    assert hp.grad_clip_norm == 33.0
    assert Hyperparams.from_mapping({"grad_clip_norm": 25.0}).gradient_clipping_norm == 25.0
    assert Hyperparams.from_mapping(hp.as_floats()) == hp
    with pytest.raises(ValueError, match="unknown names"):
        Hyperparams.from_mapping({"clip": 1.0})


def _reader(shared: SharedHyperparams, written: Any, q: mp.Queue) -> None:  # type: ignore[type-arg]
    q.put(("ready", shared.read()))
    q.put(("read", shared.read() if written.wait(600) else None))


@pytest.mark.process
def test_shared_hyperparams_reach_a_live_worker() -> None:
    """A worker that read the old values sees the new ones once the learner has written them (events
    only: how long the spawned worker takes to start does not matter)."""
    ctx = mp.get_context("spawn")
    shared = SharedHyperparams(MID)
    written = ctx.Event()
    q = ctx.Queue()
    p = ctx.Process(target=_reader, args=(shared, written, q))
    p.start()
    try:
        assert q.get(timeout=600) == ("ready", MID)
        new = Hyperparams(icm_beta=0.123, entropy_coefficient=0.02, gradient_clipping_norm=21.0,
                          rollout_length=7, feature_dim=200, curiosity_learning_rate=4e-5,
                          reward_normalization=True)
        shared.write(new)
        written.set()
        assert q.get(timeout=600) == ("read", new)
        p.join(timeout=600)
        assert p.exitcode == 0
    finally:
        if p.is_alive():
            p.kill()
