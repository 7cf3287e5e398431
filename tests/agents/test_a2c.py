"""A2C: it learns a cheap task, logs the paper's metrics, checkpoints, resumes; policy files load."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch

from agents.policies import PolicyFileError, load_target_policy, save_policy
from agents.rl import tensorboard as tb
from agents.rl.a2c import Args, EnvSet, _Tally, collect, train
from agents.rl.checkpoints import load_checkpoint
from agents.rl.networks import ActorCritic, FastActor, NetworkConfig
from agents.rl.rollout import RolloutStorage


class Reach(gym.Env[np.ndarray, np.ndarray]):
    """Drive a point from 0 to a random goal in [-1, 1]: x += 0.25 * a, reward -|x - goal|.

    25 steps then truncation (a time limit: the critic must bootstrap it); leaving |x| > 1.5
    terminates with -5. A zero policy scores about -12.5, a good one about -1.5.
    """

    observation_space = gym.spaces.Box(-2.0, 2.0, (2,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.x, self.t = 0.0, 0
        self.goal = float(self.np_random.uniform(-1.0, 1.0))
        return self._obs(), {}

    def _obs(self) -> np.ndarray:
        return np.array([self.x, self.goal - self.x], dtype=np.float32)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self.x += 0.25 * float(np.clip(action[0], -1.0, 1.0))
        self.t += 1
        out = abs(self.x) > 1.5
        reward = -5.0 if out else -abs(self.x - self.goal)
        return self._obs(), reward, out, self.t >= 25 and not out, {}


def evaluate(model: ActorCritic, seeds: range) -> float:
    env, total = Reach(), 0.0
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        done = False
        while not done:
            action = model.mean_action(torch.as_tensor(obs)).numpy()
            obs, reward, term, trunc, _ = env.step(action)
            total += reward
            done = term or trunc
    return total / len(seeds)


FAST = Args(num_envs=4, num_steps=8, total_timesteps=12_000, learning_rate=1e-3, gamma=0.95, seed=3,
            log_every=25, hidden=(32, 32), checkpoint_every_s=1e9, env_threads=False)


def test_a2c_learns_reach_far_beyond_its_untrained_self(tmp_path: Path) -> None:
    torch.manual_seed(FAST.seed)
    untrained = evaluate(ActorCritic(NetworkConfig(obs_dim=2, act_dim=1, hidden=(32, 32))), range(100, 120))
    result = train(replace(FAST, run_dir=str(tmp_path)), [Reach] * 4, log=lambda _: None)
    trained = evaluate(result.model, range(100, 120))  # goals never used in training
    assert untrained < -9.0
    assert trained > -3.5, f"trained policy scores {trained:.2f} (untrained {untrained:.2f})"
    assert result.global_step >= FAST.total_timesteps


def test_run_writes_paper_metrics_checkpoint_and_resumes(tmp_path: Path) -> None:
    args = replace(FAST, run_dir=str(tmp_path), total_timesteps=1_600, log_every=5)
    first = train(args, [Reach] * 4, log=lambda _: None)
    ckpt = load_checkpoint(tmp_path / "checkpoint.pt")
    assert ckpt.step == first.global_step == 1_600 and ckpt.extra["update"] == 50
    assert ckpt.config["args"]["num_steps"] == 8 and (tmp_path / "checkpoint.json").is_file()

    lines: list[str] = []
    second = train(replace(args, total_timesteps=3_200, resume=True), [Reach] * 4, log=lines.append)
    assert lines[0].startswith("resumed from") and "step 1600" in lines[0]
    assert second.global_step == 3_200 and second.updates == 100
    assert load_checkpoint(tmp_path / "checkpoint.pt").step == 3_200

    scalars = tb.read_scalars(tmp_path / "tb")
    assert set(tb.PAPER_METRICS) <= set(scalars)
    steps = [s for s, _ in scalars[tb.FPS]]
    assert steps == sorted(set(steps)) and steps[-1] == 3_200  # resumed curve continues, no fold-back
    assert all(v > 0 for _, v in scalars[tb.FPS])
    assert all(0 < v <= 25.0 for _, v in scalars[tb.EPISODE_LENGTH_MEAN])
    assert scalars[tb.LEARNING_RATE][-1][1] < scalars[tb.LEARNING_RATE][0][1]  # linear decay


def test_spaces_are_checked_and_env_counts_must_match(tmp_path: Path) -> None:
    class Discrete(Reach):
        action_space = gym.spaces.Discrete(3)  # type: ignore[assignment]

    with pytest.raises(ValueError, match=r"Box\(-1, 1\)"):
        train(replace(FAST, run_dir=str(tmp_path), num_envs=1), [Discrete], log=lambda _: None)
    with pytest.raises(ValueError, match="num_envs"):
        train(replace(FAST, run_dir=str(tmp_path)), [Reach] * 2, log=lambda _: None)


@pytest.mark.parametrize("threads", [False, True])
def test_envset_resets_finished_episodes_and_keeps_the_final_observation(threads: bool) -> None:
    envs = EnvSet([Reach(), Reach()], threads=threads)
    envs.reset(seed=0)
    for _ in range(24):
        obs, _, term, trunc, final, _ = envs.step(np.zeros((2, 1), dtype=np.float32))
        assert not (term.any() or trunc.any())
    obs, _, term, trunc, final, _ = envs.step(np.ones((2, 1), dtype=np.float32))
    assert trunc.all() and not term.any()
    np.testing.assert_allclose(final[:, 0], 0.25)  # where the step left the point
    np.testing.assert_allclose(obs[:, 0], 0.0)  # the next episode's start
    envs.close()


def test_policy_file_round_trip_and_shape_errors(tmp_path: Path) -> None:
    model = ActorCritic(NetworkConfig(obs_dim=3, act_dim=2, hidden=(16,)))
    model.obs_norm.update(torch.randn(50, 3) * 5)
    with torch.no_grad():
        model.actor[-1].weight.normal_()
    path = save_policy(tmp_path / "p.pt", model, obs_names=["a", "b", "c"], card={"seed": 1})
    policy = load_target_policy(path)
    obs = np.random.default_rng(0).normal(size=(7, 3)).astype(np.float32)
    with torch.no_grad():  # the file's policy runs the same network in numpy (FastActor)
        expected = model.mean_action(torch.from_numpy(obs)).numpy()
    np.testing.assert_allclose(policy(obs), expected, rtol=1e-5, atol=1e-6)
    assert policy(obs[0]).shape == (2,) and policy(obs[0]).dtype == np.float32
    with pytest.raises(PolicyFileError, match=r"\(3,\)"):
        policy(np.zeros(4))
    with pytest.raises(PolicyFileError, match="no policy file"):
        load_target_policy(tmp_path / "missing.pt")


def test_smoke_on_real_target_env_checkpoints_logs_and_resumes(tmp_path: Path) -> None:
    """Two TargetEnvs (two real fdm_server processes over UDP), short episodes so truncation happens."""
    from agents.envs import TargetEnv, TargetEnvConfig

    def make() -> TargetEnv:
        return TargetEnv(TargetEnvConfig(episode_s=2.0))  # 20 decisions, then a time limit

    args = Args(num_envs=2, num_steps=8, total_timesteps=80, log_every=1, run_dir=str(tmp_path),
                checkpoint_every_s=1e9, hidden=(16,))
    first = train(args, [make, make], log=lambda _: None)
    assert first.global_step == 80 and first.updates == 5
    assert len(first.episode_returns) == 4  # 2 envs x 40 steps / 20-step episodes
    assert all(0.0 < r <= 20.0 for r in first.episode_returns)  # reward lies in (0, 1] per step
    second = train(replace(args, total_timesteps=160, resume=True), [make, make], log=lambda _: None)
    assert (second.global_step, second.updates) == (160, 10)
    assert load_checkpoint(tmp_path / "checkpoint.pt").step == 160
    scalars = tb.read_scalars(tmp_path / "tb")
    assert set(tb.PAPER_METRICS + tb.TARGET_METRICS) <= set(scalars)
    assert [s for s, _ in scalars[tb.ACTOR_LOSS]] == list(range(16, 161, 16))
    assert all(0.0 <= v <= 180.0 for _, v in scalars[tb.HEADING_ERROR_DEG])


def test_shipped_target_policy_loads_is_small_and_flies_target_env() -> None:
    from agents.envs import TargetEnv, TargetEnvConfig
    from agents.policies import TARGET_POLICY_PATH, policy_card

    assert TARGET_POLICY_PATH.stat().st_size < 1_000_000
    card = policy_card()
    assert {"command", "seed", "metrics", "provenance"} <= set(card)
    assert {"a2c", "pid"} <= set(card["metrics"])
    policy = load_target_policy()
    env = TargetEnv(TargetEnvConfig(episode_s=5.0))
    try:
        obs, _ = env.reset(seed=123)
        for _ in range(50):
            action = policy(obs)
            assert action.shape == env.action_space.shape and np.all(np.abs(action) <= 1.0)
            obs, _, term, trunc, info = env.step(action)
            assert not term, f"the shipped policy lost the aircraft in 5 s: {info}"
            if trunc:
                break
    finally:
        env.close()


class SplitCounter(gym.Env[np.ndarray, np.ndarray]):
    """A split-step toy env that records what it was sent: obs = (env id, steps so far this episode),
    reward = the action it received; episodes of 3 steps, then truncation."""

    observation_space = gym.spaces.Box(-100.0, 100.0, (2,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self, env_id: int, log: list[tuple[str, int]]) -> None:
        self.id, self.log, self.t, self.pending = env_id, log, 0, None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        self.t = 0
        return np.array([self.id, 0], np.float32), {}

    def step_send(self, action: np.ndarray) -> None:
        assert self.pending is None, "sent twice without a receive"
        self.pending = float(action[0])
        self.log.append(("send", self.id))

    def step_receive(self) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        assert self.pending is not None, "receive without a send"
        reward, self.pending = self.pending, None
        self.t += 1
        self.log.append(("receive", self.id))
        return np.array([self.id, self.t], np.float32), reward, False, self.t >= 3, {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self.step_send(action)
        return self.step_receive()


@pytest.mark.parametrize("pipeline", [True, False])
def test_pipelined_collection_stores_every_env_step_in_its_row(pipeline: bool) -> None:
    log: list[tuple[str, int]] = []
    envs = EnvSet([SplitCounter(i, log) for i in range(4)])
    args = replace(Args(), num_envs=4, num_steps=5, pipeline=pipeline)
    model = ActorCritic(NetworkConfig(obs_dim=2, act_dim=1))
    storage = RolloutStorage(5, 4, (2,), (1,))
    obs = collect(args, envs, FastActor(model, seed=0), storage, envs.reset(seed=0), _Tally(4))
    # row t holds what each env saw before its step t: its id and its step count (episodes of 3)
    np.testing.assert_array_equal(storage.obs[:, :, 0], np.tile(np.arange(4), (5, 1)))
    np.testing.assert_array_equal(storage.obs[:, :, 1], np.tile([[0], [1], [2], [0], [1]], (1, 4)))
    np.testing.assert_array_equal(obs[:, 1], 2)  # after 5 steps: 2 into the second episode
    # the reward of row t is the (clipped) action stored in row t: actions and results line up
    np.testing.assert_allclose(storage.rewards, np.clip(storage.actions[..., 0], -1, 1), rtol=1e-6)
    np.testing.assert_array_equal(storage.truncated, np.tile([[0], [0], [1], [0], [0]], (1, 4)).astype(bool))
    assert sorted(log) == sorted([("send", i) for i in range(4)] * 5 + [("receive", i) for i in range(4)] * 5)
    if pipeline:  # the second half is sent to before the first half's replies are read
        assert log[:6] == [("send", 0), ("send", 1), ("send", 2), ("send", 3), ("receive", 0), ("receive", 1)]
    else:
        assert log[:8] == [("send", i) for i in range(4)] + [("receive", i) for i in range(4)]
