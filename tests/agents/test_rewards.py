"""Tracker and target rewards against hand-computed values; mode behaviour (dense, delayed, sparse)."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from helpers import at_ned

from agents.envs.geometry import Slot
from agents.envs.rewards import (
    TargetRewardConfig,
    TrackerReward,
    TrackerRewardConfig,
    TrackerRewardInputs,
    check_delay,
    formation_reward,
    measure,
    potential,
    safety_penalty,
    target_reward,
)
from agents.link.aircraft_state import AircraftState


def inputs(**kw: object) -> TrackerRewardInputs:
    base = TrackerRewardInputs(
        slot_distance_m=0.0,
        closing_mps=0.0,
        heading_error_rad=0.0,
        separations_m=(),
        agl_m=900.0,
        airspeed_mps=50.0,
    )
    return replace(base, **kw)  # type: ignore[arg-type]


def state(n: float = 0.0, e: float = 0.0, d: float = 0.0, **kw: float) -> AircraftState:
    """``at_ned`` with the ground at sea level (agl_m = alt_m)."""
    s = at_ned(n, e, d)
    return replace(s, **{"agl_m": s.alt_m, **kw})


def test_dense_formation_reward_hand_computed() -> None:
    cfg = TrackerRewardConfig()
    # On the slot, not closing, aligned: 1 + 0 + 0.2.
    assert formation_reward(cfg, inputs()) == pytest.approx(1.2)
    # 100 m away, closing at 5 m/s, 90 deg off: e^-1 + 0.3 * 0.5 + 0.2 * 0.5.
    x = inputs(slot_distance_m=100.0, closing_mps=5.0, heading_error_rad=math.pi / 2)
    assert formation_reward(cfg, x) == pytest.approx(math.exp(-1.0) + 0.15 + 0.1)
    # Opening at 50 m/s saturates at -0.3; opposite heading earns nothing.
    x = inputs(slot_distance_m=200.0, closing_mps=-50.0, heading_error_rad=math.pi)
    assert formation_reward(cfg, x) == pytest.approx(math.exp(-2.0) - 0.3)


def test_safety_penalties_hand_computed() -> None:
    cfg = TrackerRewardConfig()
    assert safety_penalty(cfg, inputs(separations_m=(100.0,))) == 0.0
    # 15 m from one tracker (half of 30 m): 2 * 0.5; 30 m from another: nothing.
    assert safety_penalty(cfg, inputs(separations_m=(15.0, 30.0))) == pytest.approx(1.0)
    # 75 m above ground (half of 150 m): 1.0; 22 m/s (2/3 of 33): 2 * (1/3).
    assert safety_penalty(cfg, inputs(agl_m=75.0)) == pytest.approx(1.0)
    assert safety_penalty(cfg, inputs(airspeed_mps=22.0)) == pytest.approx(2.0 / 3.0)
    assert safety_penalty(cfg, inputs(agl_m=-5.0)) == pytest.approx(2.0)


def test_dense_pays_every_step() -> None:
    reward = TrackerReward(TrackerRewardConfig(mode="dense"))
    x = inputs(slot_distance_m=100.0, airspeed_mps=22.0)
    expected = math.exp(-1.0) + 0.2 - 2.0 / 3.0
    assert [reward.step(x) for _ in range(3)] == pytest.approx([expected] * 3)


def test_delayed_pays_the_sum_every_k_steps_and_at_the_end() -> None:
    reward = TrackerReward(TrackerRewardConfig(mode="delayed", delay_steps=3))
    x = inputs()  # 1.2 per step, no penalty
    got = [reward.step(x) for _ in range(7)]
    assert got == pytest.approx([0.0, 0.0, 3.6, 0.0, 0.0, 3.6, 0.0])
    assert reward.pending == pytest.approx(1.2)
    assert reward.step(x, episode_over=True) == pytest.approx(2.4)
    assert reward.pending == 0.0
    # Penalties are not delayed; reset forgets what was accumulated.
    reward.reset()
    assert reward.step(inputs(agl_m=75.0)) == pytest.approx(-1.0)
    assert reward.pending == pytest.approx(1.2)
    reward.reset()
    assert reward.pending == 0.0


def test_delayed_total_equals_dense_total() -> None:
    dense = TrackerReward(TrackerRewardConfig(mode="dense"))
    delayed = TrackerReward(TrackerRewardConfig(mode="delayed", delay_steps=4))
    xs = [inputs(slot_distance_m=10.0 * i, closing_mps=i - 3.0, agl_m=200.0 - 20.0 * i) for i in range(10)]
    total_dense = sum(dense.step(x) for x in xs)
    total_delayed = sum(delayed.step(x, episode_over=i == len(xs) - 1) for i, x in enumerate(xs))
    assert total_delayed == pytest.approx(total_dense)


def test_sparse_pays_only_inside_the_capture_radius() -> None:
    reward = TrackerReward(TrackerRewardConfig(mode="sparse", capture_radius_m=50.0))
    assert reward.step(inputs(slot_distance_m=49.0, closing_mps=-5.0)) == 1.0
    assert reward.step(inputs(slot_distance_m=51.0, closing_mps=10.0)) == 0.0
    assert reward.step(inputs(slot_distance_m=51.0, separations_m=(15.0,))) == pytest.approx(-1.0)


def test_measure_from_states() -> None:
    target = state()
    slot = Slot(aft_m=50.0, right_m=0.0)
    # 150 m behind the target (100 m behind its slot), 5 m/s faster, 20 m from another tracker.
    own = state(-150.0, 0.0, 0.0, v_north_mps=55.0, heading_rad=0.1)
    other = state(-150.0, 20.0, 0.0)
    x = measure(target, own, slot, [other])
    assert x.slot_distance_m == pytest.approx(100.0, abs=1e-6)
    assert x.closing_mps == pytest.approx(5.0, abs=1e-6)
    assert x.heading_error_rad == pytest.approx(0.1)
    assert x.separations_m == pytest.approx((20.0,), abs=1e-6)


def test_bad_config_is_refused() -> None:
    with pytest.raises(ValueError, match="reward mode"):
        TrackerRewardConfig(mode="often")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="delay_steps"):
        TrackerRewardConfig(mode="delayed", delay_steps=0)


def test_target_reward_hand_computed() -> None:
    cfg = TargetRewardConfig()
    assert target_reward(cfg, 0.0, 0.0, 0.0, 0.0) == 1.0
    # One-sigma heading error alone: exp(-0.5 * 1 / 4).
    assert target_reward(cfg, math.radians(5.0), 0.0, 0.0, 0.0) == pytest.approx(math.exp(-0.125))
    # One sigma on each: exp(-0.5).
    assert target_reward(cfg, math.radians(5.0), 15.24, 24.0, 0.35) == pytest.approx(math.exp(-0.5))
    # Heading error wraps: 355 deg off is 5 deg off.
    assert target_reward(cfg, math.radians(355.0), 0.0, 0.0, 0.0) == pytest.approx(math.exp(-0.125))


def test_default_delay_pays_fifty_steps_at_once() -> None:
    cfg = TrackerRewardConfig(mode="delayed")
    assert cfg.delay_steps == 50
    reward = TrackerReward(cfg)
    xs = [inputs(slot_distance_m=2.0 * i) for i in range(120)]
    got = [reward.step(x, episode_over=i == len(xs) - 1) for i, x in enumerate(xs)]
    assert [i for i, r in enumerate(got) if r != 0.0] == [49, 99, 119]
    dense = TrackerRewardConfig(mode="dense")
    assert got[49] == pytest.approx(sum(formation_reward(dense, x) for x in xs[:50]))
    assert got[99] == pytest.approx(sum(formation_reward(dense, x) for x in xs[50:100]))
    assert got[119] == pytest.approx(sum(formation_reward(dense, x) for x in xs[100:]))


def test_check_delay_refuses_a_delay_that_does_not_delay() -> None:
    check_delay(TrackerRewardConfig(mode="delayed", delay_steps=50), rollout_length=20, dt_s=0.1)
    # dense and sparse do not delay: nothing to check
    check_delay(TrackerRewardConfig(mode="dense", delay_steps=1), rollout_length=20, dt_s=0.1)
    with pytest.raises(ValueError, match="longer than the rollout"):
        check_delay(TrackerRewardConfig(mode="delayed", delay_steps=20), rollout_length=20, dt_s=0.5)
    with pytest.raises(ValueError, match="shorter than 5 s of flight .at least 50 steps"):
        check_delay(TrackerRewardConfig(mode="delayed", delay_steps=49), rollout_length=20, dt_s=0.1)
    # at 20 Hz decisions, 5 s is 100 steps
    with pytest.raises(ValueError, match="at least 100 steps"):
        check_delay(TrackerRewardConfig(mode="delayed", delay_steps=60), rollout_length=20, dt_s=0.05)


def test_potential_is_minus_scaled_distance_offset_to_zero_at_the_cap() -> None:
    cfg = TrackerRewardConfig(shaping_weight=2.0, shaping_scale_m=100.0, shaping_cap_m=1000.0)
    assert potential(cfg, 0.0) == pytest.approx(20.0)
    assert potential(cfg, 250.0) == pytest.approx(15.0)
    assert potential(cfg, 250.0) - potential(cfg, 350.0) == pytest.approx(2.0)  # -w d / scale + const
    assert potential(cfg, 1000.0) == 0.0 and potential(cfg, 5000.0) == 0.0
    assert potential(TrackerRewardConfig(), 250.0) == 0.0  # off by default


def test_shaping_is_gamma_phi_next_minus_phi_and_zero_at_a_terminal() -> None:
    cfg = TrackerRewardConfig(mode="sparse", shaping_weight=1.0, shaping_gamma=0.9)
    reward = TrackerReward(cfg)
    reward.reset(inputs(slot_distance_m=300.0))  # Phi = 7
    # 300 -> 200 m, outside the capture radius: F = 0.9 * 8 - 7 = 0.2
    assert reward.step(inputs(slot_distance_m=200.0)) == pytest.approx(0.2)
    # 200 -> 40 m, inside: bonus 1 + 0.9 * 9.6 - 8
    assert reward.step(inputs(slot_distance_m=40.0)) == pytest.approx(1.0 + 8.64 - 8.0)
    # a terminal step has Phi(s') = 0: F = -Phi(s) = -9.6; bonus 1 since still inside
    assert reward.step(inputs(slot_distance_m=40.0), episode_over=True, terminal=True) == pytest.approx(-8.6)


def test_getting_lost_pays_no_shaping() -> None:
    reward = TrackerReward(TrackerRewardConfig(mode="sparse", shaping_weight=5.0))
    reward.reset(inputs(slot_distance_m=2900.0))
    assert reward.step(inputs(slot_distance_m=3100.0), episode_over=True, terminal=True) == 0.0


def test_shaping_telescopes_and_keeps_the_dense_reward() -> None:
    gamma = 0.99
    cfg = TrackerRewardConfig(shaping_weight=3.0, shaping_gamma=gamma)
    shaped = TrackerReward(cfg)
    plain = TrackerReward(TrackerRewardConfig())
    ds = [400.0, 350.0, 380.0, 200.0, 90.0, 120.0, 30.0]
    shaped.reset(inputs(slot_distance_m=ds[0]))
    plain.reset(inputs(slot_distance_m=ds[0]))
    disc_f = 0.0
    for t, d in enumerate(ds[1:]):
        x = inputs(slot_distance_m=d)
        disc_f += gamma**t * (shaped.step(x) - plain.step(x))
    # sum_t gamma^t F_t = gamma^T Phi(s_T) - Phi(s_0): the shaped return differs by a constant of s_0
    # and the last state only, which is why the optimum is kept
    T = len(ds) - 1
    phi = [3.0 * (1000.0 - d) / 100.0 for d in (ds[0], ds[-1])]
    assert disc_f == pytest.approx(gamma**T * phi[1] - phi[0])


def test_shaping_without_a_start_state_pays_nothing_on_the_first_step() -> None:
    reward = TrackerReward(TrackerRewardConfig(shaping_weight=1.0))
    x = inputs(slot_distance_m=100.0)
    first = reward.step(x)
    assert first == pytest.approx(formation_reward(reward.config, x))
    assert reward.step(x) == pytest.approx(first + 0.99 * 9.0 - 9.0)


def test_bad_shaping_is_refused() -> None:
    with pytest.raises(ValueError, match="shaping_weight"):
        TrackerRewardConfig(shaping_weight=-1.0)
    with pytest.raises(ValueError, match="shaping_gamma"):
        TrackerRewardConfig(shaping_gamma=0.0)
    with pytest.raises(ValueError, match="shaping_cap_m"):
        TrackerRewardConfig(shaping_cap_m=0.0)
