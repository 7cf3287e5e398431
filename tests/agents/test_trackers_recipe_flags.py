"""The trackers recipe's task options (shaping, curriculum, delay): command line and env config."""

from __future__ import annotations

import pytest

from agents.rl.a3c import SwarmSpec
from agents.rl.a3c.envs import swarm_config
from agents.rl.recipes import trackers


def test_task_flags_round_trip_through_the_command_line() -> None:
    opts = trackers.parse(["--minutes", "3", "--reward-mode", "delayed", "--delay-steps", "80",
                           "--shaping", "3", "--curriculum"])
    assert (opts.delay_steps, opts.shaping, opts.curriculum) == (80, 3.0, True)
    assert trackers.parse(trackers.command(opts).split()[3:]) == opts
    assert trackers.TrackerOptions() == trackers.parse([])  # off by default; delay 50 steps
    assert (trackers.TrackerOptions().shaping, trackers.TrackerOptions().curriculum) == (0.0, False)


def test_a_delay_that_does_not_delay_is_refused() -> None:
    with pytest.raises(ValueError, match="longer than the rollout"):
        trackers.TrackerOptions(reward_mode="delayed", delay_steps=20)
    with pytest.raises(ValueError, match="5 s of flight"):
        trackers.TrackerOptions(reward_mode="delayed", delay_steps=30)
    trackers.TrackerOptions(reward_mode="dense", delay_steps=10)  # not delayed: not checked
    with pytest.raises(ValueError, match="shaping"):
        trackers.TrackerOptions(shaping=-1.0)


def test_the_spec_carries_the_options_into_the_env_config() -> None:
    cfg = swarm_config(SwarmSpec(reward_mode="delayed", delay_steps=70, shaping_weight=2.0,
                                 shaping_gamma=0.9, curriculum=True))
    assert (cfg.reward.mode, cfg.reward.delay_steps, cfg.reward.shaping_weight, cfg.reward.shaping_gamma) == (
        "delayed", 70, 2.0, 0.9)
    assert cfg.curriculum is not None and cfg.curriculum.start_m < cfg.start_aft_m
    plain = swarm_config(SwarmSpec())
    assert plain.curriculum is None and plain.reward.shaping_weight == 0.0


def test_every_srcw_preset_reaches_the_learner_and_an_unknown_one_is_refused() -> None:
    from agents.rl.a3c import Args
    from agents.rl.srcw import PRESETS, make_srcw

    for name in PRESETS:
        opts = trackers.parse(["--mode", "a3c-icm-srcw", "--from-scratch", "--srcw", name])
        args = trackers.a3c_args(opts, Args(mode="a3c-icm-srcw"), None)
        tuner = make_srcw(args.srcw, seed=1)
        assert args.srcw == name and tuner is not None and tuner.ranges == PRESETS[name].ranges
    with pytest.raises(ValueError, match="paper-entropy-0"):
        trackers.TrackerOptions(srcw="table-1")


def test_no_obs_norm_holds_the_normaliser_from_scratch_and_round_trips() -> None:
    from agents.rl.a3c import Args

    opts = trackers.parse(["--mode", "a3c", "--from-scratch", "--no-obs-norm"])
    assert opts.no_obs_norm and trackers.parse(trackers.command(opts).split()[3:]) == opts
    assert trackers.a3c_args(opts, Args(mode="a3c"), None).freeze_obs_norm
    running = trackers.parse(["--mode", "a3c", "--from-scratch"])
    assert not running.no_obs_norm and not trackers.a3c_args(running, Args(mode="a3c"), None).freeze_obs_norm
    # a warm start holds the clone's statistics either way
    assert trackers.a3c_args(running, Args(mode="a3c"), "bc.pt").freeze_obs_norm


def test_envs_per_worker_round_trips_and_a_zero_is_refused() -> None:
    opts = trackers.parse(["--minutes", "3", "--envs-per-worker", "2"])
    assert opts.envs_per_worker == 2 and "--envs-per-worker 2" in trackers.command(opts)
    assert trackers.parse(trackers.command(opts).split()[3:]) == opts
    assert trackers.TrackerOptions().envs_per_worker == 1
    with pytest.raises(ValueError, match="envs_per_worker must be >= 1"):
        trackers.TrackerOptions(envs_per_worker=0)
