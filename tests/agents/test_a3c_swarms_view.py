"""Several environments per A3C worker (``SwarmsView``, ``Args.envs_per_worker``): rows, seeds, each
environment's own episodes, real swarms flying what they fly alone, and a run's step count."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agents.envs import SwarmEnv, SwarmEnvConfig
from agents.envs.fleet import LinkConfig
from agents.rl.a3c import AgentsView, Args, Learner
from agents.rl.a3c.agents_view import SEED_STRIDE, SwarmsView, worker_view
from tests.agents.test_a3c import PointEnv, TwoPoints


class ShortPoints(TwoPoints):
    """``TwoPoints`` whose agents all truncate after ``length`` steps (no early termination)."""

    def __init__(self, length: int) -> None:
        super().__init__()
        self.length, self.t, self.resets = length, 0, 0

    def reset(self, seed: int | None = None, options: Any = None) -> tuple[dict, dict]:
        self.t, self.resets = 0, self.resets + 1
        return super().reset(seed=seed, options=options)

    def step(self, actions: dict[str, np.ndarray]) -> tuple[dict, dict, dict, dict, dict]:
        obs, rew, term, trunc, info = super().step(actions)
        self.t += 1
        term = {a: False for a in term}
        trunc = {a: self.t >= self.length for a in trunc}
        self.agents = [] if self.t >= self.length else list(self.possible_agents)
        return obs, rew, term, trunc, info


def test_rows_follow_the_environments_and_each_is_seeded_apart() -> None:
    envs = [ShortPoints(4), ShortPoints(6)]
    view = SwarmsView([AgentsView(e) for e in envs])
    assert (view.n, view.n_envs, view.obs_dim, view.act_dim) == (4, 2, 2, 1)
    assert view.groups == (slice(0, 2), slice(2, 4))
    assert view.agents == ["env0/a", "env0/b", "env1/a", "env1/b"]
    obs = view.reset(seed=11)
    alone = [AgentsView(ShortPoints(4)).reset(seed=11),
             AgentsView(ShortPoints(6)).reset(seed=11 + SEED_STRIDE)]
    np.testing.assert_array_equal(obs, np.concatenate(alone))
    assert not np.array_equal(obs[0:2], obs[2:4])  # a different seed each


def test_each_environment_ends_and_restarts_on_its_own() -> None:
    envs = [ShortPoints(4), ShortPoints(6)]
    view = SwarmsView([AgentsView(e) for e in envs])
    view.reset(seed=0)
    ended = []
    for _ in range(12):
        res = view.step(np.full((4, 1), 0.5, np.float32))
        assert res.active.all()  # a restarted environment's agents act again at once
        ended.append(res.ended)
        for group in res.ended:
            view.reset_group(group)
    assert ended[3] == (0,) and ended[5] == (1,) and ended[7] == (0,) and ended[11] == (0, 1)
    assert [t for t, e in enumerate(ended) if e] == [3, 5, 7, 11]
    assert [e.resets for e in envs] == [1 + 3, 1 + 2]
    # actions reach each environment's own agents: [-1, 1] onto the Box's [-2, 2]
    np.testing.assert_allclose(envs[1].received[0]["b"], [1.0])


def test_mismatched_environments_and_bad_counts_are_refused() -> None:
    class Wide(TwoPoints):
        def observation_space(self, agent: str) -> Any:
            import gymnasium as gym

            return gym.spaces.Box(-1.0, 1.0, (3,), np.float32)

    with pytest.raises(ValueError, match="same observation and action sizes"):
        SwarmsView([AgentsView(TwoPoints()), AgentsView(Wide())])
    with pytest.raises(ValueError, match="at least one environment"):
        SwarmsView([])
    with pytest.raises(ValueError, match="n_envs=0"):
        worker_view(lambda w, s: TwoPoints(), 0, 0, 0)
    with pytest.raises(ValueError, match="envs_per_worker"):
        Args(envs_per_worker=0)


def test_a_failing_factory_closes_the_environments_it_built() -> None:
    closed: list[int] = []

    class Closing(TwoPoints):
        def __init__(self, k: int) -> None:
            super().__init__()
            self.k = k

        def close(self) -> None:
            closed.append(self.k)

    made: list[int] = []

    def factory(worker_id: int, seed: int) -> TwoPoints:
        if len(made) == 2:
            raise RuntimeError("no third server")
        made.append(seed)
        return Closing(len(made))

    with pytest.raises(RuntimeError, match="no third server"):
        worker_view(factory, 0, 5, 3)
    assert closed == [1, 2] and made == [5, 5 + SEED_STRIDE]


def _trace(view: AgentsView | SwarmsView, actions: np.ndarray) -> np.ndarray:
    rows = []
    for a in actions:
        res = view.step(a)
        rows.append(np.concatenate([res.obs.ravel(), res.rewards, res.slot_distance_m]))
        for group in res.ended:
            view.reset_group(group)
    return np.asarray(rows)


def test_two_real_swarms_stepped_together_fly_what_each_flies_alone() -> None:
    """SwarmsView sends both swarms' controls before reading either's states (SwarmEnv.step_async /
    step_wait); every observation, reward and distance matches stepping each swarm on its own."""
    cfg = SwarmEnvConfig(n_trackers=2, episode_s=2.0, link=LinkConfig(aircraft_per_server=3))
    actions = np.random.default_rng(3).uniform(-0.4, 0.4, size=(25, 4, 4)).astype(np.float32)
    alone = []
    for k in range(2):
        view = AgentsView(SwarmEnv(cfg))
        try:
            view.reset(seed=70 + k * SEED_STRIDE)
            alone.append(_trace(view, actions[:, 2 * k:2 * k + 2]))
        finally:
            view.close()
    together = SwarmsView([AgentsView(SwarmEnv(cfg)) for _ in range(2)])
    try:
        together.reset(seed=70)
        trace = _trace(together, actions)
    finally:
        together.close()
    n_obs = 2 * together.obs_dim
    obs, rewards, dist = trace[:, :2 * n_obs], trace[:, 2 * n_obs:2 * n_obs + 4], trace[:, 2 * n_obs + 4:]
    for k in range(2):
        np.testing.assert_array_equal(obs[:, k * n_obs:(k + 1) * n_obs], alone[k][:, :n_obs])
        np.testing.assert_array_equal(rewards[:, 2 * k:2 * k + 2], alone[k][:, n_obs:n_obs + 2])
        np.testing.assert_array_equal(dist[:, 2 * k:2 * k + 2], alone[k][:, n_obs + 2:])
    assert np.isfinite(dist).all() and len(trace) == 25  # 2 s episodes: both swarms restarted at 20


def test_swarm_env_step_halves_refuse_the_wrong_order() -> None:
    env = SwarmEnv(SwarmEnvConfig(n_trackers=1, episode_s=2.0))
    try:
        env.reset(seed=1)
        with pytest.raises(RuntimeError, match="without step_async"):
            env.step_wait()
        act = {"tracker_0": np.zeros(4, np.float32)}
        env.step_async(act)
        with pytest.raises(RuntimeError, match="twice"):
            env.step_async(act)
        obs, *_ = env.step_wait()
        assert set(obs) == {"tracker_0"}
        env.step_async(act)
        first, _ = env.reset(seed=1)  # a step sent and never collected is drained by reset
        again, *_ = env.step(act)
        assert np.isfinite(first["tracker_0"]).all() and np.isfinite(again["tracker_0"]).all()
    finally:
        env.close()


def test_a_run_with_two_environments_per_worker_counts_every_environment(tmp_path: Path) -> None:
    """One worker, two environments with episodes of 25 and 10 steps: every view step is two
    environment steps, and each environment's episodes are reported with their own lengths."""
    args = Args(mode="a3c", workers=1, envs_per_worker=2, t_max=5, total_env_steps=200, run_dir=str(tmp_path),
                tensorboard=False, hidden=(16,), seed=2)
    result = Learner(args, _short_points).run()
    assert result.env_steps % 2 == 0 and 200 <= result.env_steps <= 200 + 2 * 5
    lengths = [e.length for e in result.episodes]
    view_steps = result.env_steps // 2
    assert sorted(set(lengths)) == [10, 25]
    assert lengths.count(25) == view_steps // 25 and lengths.count(10) == view_steps // 10


def _short_points(worker_id: int, seed: int) -> ShortPoints:
    """Environment 0 of a worker (its own seed) runs 25-step episodes, environment 1 10-step ones."""
    return ShortPoints(25 if seed < SEED_STRIDE else 10)


def test_point_env_is_still_one_environment() -> None:
    view = worker_view(lambda w, s: PointEnv(), 0, 0, 1)
    assert isinstance(view, AgentsView) and view.groups == (slice(0, 1),)
