"""Environments over real fdm_server processes and real UDP: API contracts, seeding, reward modes.

Most tests attach to a module-wide pool of lockstep servers (starting a server costs ~0.5 s);
the ownership tests start their own. Every env and server is closed in a ``finally``.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator
from dataclasses import replace

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test

from agents.envs import (
    LinkConfig,
    SwarmEnv,
    SwarmEnvConfig,
    TargetEnv,
    TargetEnvConfig,
    TrackerEnv,
    TrackerEnvConfig,
)
from agents.envs.curriculum import CurriculumConfig
from agents.envs.rewards import TrackerRewardConfig
from agents.link.fdm_client import Addr
from agents.link.servers import ServerProcess, start_server

POOL_SIZE = 6


@pytest.fixture(scope="module")
def pool() -> Iterator[list[tuple[Addr, Addr]]]:
    servers: list[ServerProcess] = []
    try:
        for _ in range(POOL_SIZE):
            servers.append(start_server(mode="lockstep"))
        yield [(s.ctrl_addr, s.mgmt_addr) for s in servers]
    finally:
        for s in servers:
            s.close()


def link(pool: list[tuple[Addr, Addr]], n: int) -> LinkConfig:
    return LinkConfig(attach=tuple(pool[:n]))


def swarm_config(pool: list[tuple[Addr, Addr]], n: int, **kw: object) -> SwarmEnvConfig:
    return SwarmEnvConfig(link=link(pool, n + 1), n_trackers=n, episode_s=3.0, **kw)  # type: ignore[arg-type]


def test_target_env_passes_check_env_and_truncates(pool: list[tuple[Addr, Addr]]) -> None:
    env = TargetEnv(TargetEnvConfig(link=link(pool, 1), episode_s=2.0))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # check_env's warnings are failures here
            check_env(env, skip_render_check=True)
        obs, info = env.reset(seed=4)
        assert env.observation_space.contains(obs) and info["time_s"] == 0.0
        steps, truncated, terminated = 0, False, False
        rewards = []
        while not (truncated or terminated):
            obs, reward, terminated, truncated, info = env.step(np.zeros(4, np.float32))
            rewards.append(reward)
            steps += 1
        assert truncated and not terminated and steps == 20
        assert all(0.0 < r <= 1.0 for r in rewards)
        assert abs(info["alt_error_m"]) < 30.0
    finally:
        env.close()


def test_target_env_surface_mode_moves_the_surfaces(pool: list[tuple[Addr, Addr]]) -> None:
    env = TargetEnv(TargetEnvConfig(link=link(pool, 1), episode_s=2.0, action_mode="surface"))
    try:
        env.reset(seed=1)
        for _ in range(5):
            env.step(np.array([0.5, 0.0, 0.0, 0.6], np.float32))
        assert env.state.aileron_pos_norm > 0.2  # the raw aileron went through
        assert env.state.p_radps > 0.0  # and rolls the aircraft right
    finally:
        env.close()


def test_tracker_env_passes_check_env(pool: list[tuple[Addr, Addr]]) -> None:
    env = TrackerEnv(TrackerEnvConfig(swarm=swarm_config(pool, 2), learner=1))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            check_env(env, skip_render_check=True)
        obs, info = env.reset(seed=2)
        assert obs.shape == env.observation_space.shape and info["slot_distance_m"] > 150.0
    finally:
        env.close()


@pytest.mark.parametrize("n", [2, 5])
def test_swarm_env_passes_parallel_api_test(pool: list[tuple[Addr, Addr]], n: int) -> None:
    env = SwarmEnv(swarm_config(pool, n))
    try:
        parallel_api_test(env, num_cycles=40)
        obs, _ = env.reset(seed=0)
        assert set(obs) == {f"tracker_{i}" for i in range(n)}
        # Other trackers are present in each observation (flag 1), the padding is zero.
        flags = obs["tracker_0"][23::4]
        assert list(flags) == [1.0] * (n - 1) + [0.0] * (8 - n)
    finally:
        env.close()


def run_swarm(env: SwarmEnv, seed: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(99)
    observations, rewards = [np.stack([obs[a] for a in env.possible_agents])], []
    for _ in range(steps):
        actions = {a: rng.uniform(-0.3, 0.3, 4).astype(np.float32) for a in env.agents}
        obs, rew, _, _, _ = env.step(actions)
        observations.append(np.stack([obs[a] for a in env.possible_agents]))
        rewards.append([rew[a] for a in env.possible_agents])
    return np.asarray(observations), np.asarray(rewards)


def test_seeding_reproduces_episodes_exactly(pool: list[tuple[Addr, Addr]]) -> None:
    env = SwarmEnv(swarm_config(pool, 2))
    try:
        obs_a, rew_a = run_swarm(env, seed=7, steps=25)
        obs_b, rew_b = run_swarm(env, seed=7, steps=25)
        obs_c, _ = run_swarm(env, seed=8, steps=25)
    finally:
        env.close()
    np.testing.assert_array_equal(obs_a, obs_b)
    np.testing.assert_array_equal(rew_a, rew_b)
    assert not np.array_equal(obs_a[0], obs_c[0])


def test_target_env_seeding_reproduces_episodes(pool: list[tuple[Addr, Addr]]) -> None:
    env = TargetEnv(TargetEnvConfig(link=link(pool, 1), episode_s=5.0))
    try:
        runs = []
        for seed in (11, 11, 12):
            obs, _ = env.reset(seed=seed)
            trace = [obs]
            for k in range(15):
                trace.append(env.step(np.array([0.2, 0.05 * (k % 3), 0.0, 0.4], np.float32))[0])
            runs.append((np.asarray(trace), env.course))
    finally:
        env.close()
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert runs[0][1] == runs[1][1] and runs[0][1] != runs[2][1]
    assert not np.array_equal(runs[0][0], runs[2][0])


def rewards_of(env: SwarmEnv, steps: int) -> np.ndarray:
    env.reset(seed=3)
    out = []
    for _ in range(steps):
        _, rew, _, _, _ = env.step({})  # the guidance flies everyone: safe, no penalties
        out.append(rew["tracker_0"])
    return np.asarray(out)


def test_a_spinning_link_flies_the_same_episode(pool: list[tuple[Addr, Addr]]) -> None:
    """``LinkConfig(spin_us=...)``: started servers get ``--spin-us`` and the client busy-polls;
    only the waiting changes, so the same seed and actions give the same observations."""
    def episode(config: TargetEnvConfig) -> tuple[np.ndarray, list[str]]:
        env = TargetEnv(config)
        try:
            obs, _ = env.reset(seed=21)
            fleet = env._fleet
            assert fleet is not None
            trace = [obs] + [env.step(np.array([0.3, -0.1, 0.0, 0.5], np.float32))[0] for _ in range(8)]
            return np.asarray(trace), [" ".join(map(str, s.proc.args)) for s in fleet.servers]
        finally:
            env.close()

    blocking, _ = episode(TargetEnvConfig(link=link(pool, 1), episode_s=2.0))
    spinning, args = episode(TargetEnvConfig(link=LinkConfig(spin_us=200.0), episode_s=2.0))
    np.testing.assert_array_equal(blocking, spinning)
    assert len(args) == 1 and "--spin-us 200.0" in args[0]
    with pytest.raises(ValueError, match="spin_us"):
        LinkConfig(spin_us=-1.0)


def test_one_server_process_for_the_swarm_flies_the_same_episode(pool: list[tuple[Addr, Addr]]) -> None:
    """``LinkConfig(aircraft_per_server=3)``: the swarm's three aircraft on one fdm_server process
    (``--aircraft-count 3``) fly the episode that three server processes fly, bit for bit."""
    def episode(config: SwarmEnvConfig) -> tuple[np.ndarray, list[str]]:
        env = SwarmEnv(config)
        rng = np.random.default_rng(4)
        try:
            obs, _ = env.reset(seed=9)
            trace = [np.concatenate([obs[a] for a in sorted(obs)])]
            for _ in range(12):
                obs, *_ = env.step({a: rng.uniform(-1, 1, 4).astype(np.float32) for a in env.agents})
                trace.append(np.concatenate([obs[a] for a in sorted(obs)]))
            fleet = env._fleet
            assert fleet is not None
            return np.asarray(trace), [" ".join(map(str, s.proc.args)) for s in fleet.servers]
        finally:
            env.close()

    apart, _ = episode(swarm_config(pool, 2))
    hosted = LinkConfig(aircraft_per_server=3)
    together, args = episode(SwarmEnvConfig(link=hosted, n_trackers=2, episode_s=3.0))
    np.testing.assert_array_equal(apart, together)
    assert len(args) == 1 and "--aircraft-count 3" in args[0]
    with pytest.raises(ValueError, match="aircraft_per_server"):
        LinkConfig(aircraft_per_server=0)


def test_reward_modes_dense_delayed_sparse(pool: list[tuple[Addr, Addr]]) -> None:
    base = swarm_config(pool, 2)
    results = {}
    for mode in ("dense", "delayed", "sparse"):
        env = SwarmEnv(replace(base, reward=TrackerRewardConfig(mode=mode, delay_steps=5)))
        try:
            results[mode] = rewards_of(env, 22)
        finally:
            env.close()
    dense, delayed, sparse = results["dense"], results["delayed"], results["sparse"]
    assert np.all(dense > 0.0)
    paid = np.flatnonzero(delayed)
    assert list(paid) == [4, 9, 14, 19]  # every 5th step
    np.testing.assert_allclose(delayed[4], dense[:5].sum(), rtol=1e-9)
    assert np.all(sparse == 0.0)  # starting ~240 m out, never inside the 50 m capture radius


def test_shaping_in_the_env_is_gamma_phi_next_minus_phi_of_the_slot_distances(
    pool: list[tuple[Addr, Addr]],
) -> None:
    runs = {}
    for w in (0.0, 4.0):
        reward = TrackerRewardConfig(shaping_weight=w, shaping_gamma=0.95)
        env = SwarmEnv(swarm_config(pool, 2, reward=reward))
        try:
            _, info = env.reset(seed=8)
            dists, rews = [info["tracker_0"]["slot_distance_m"]], []
            for _ in range(15):  # the guidance flies everyone, the same way for the same seed
                _, rew, _, _, info = env.step({})
                dists.append(info["tracker_0"]["slot_distance_m"])
                rews.append(rew["tracker_0"])
            runs[w] = (np.asarray(dists), np.asarray(rews))
        finally:
            env.close()
    (d0, plain), (d4, shaped) = runs[0.0], runs[4.0]
    np.testing.assert_allclose(d0, d4)
    phi = 4.0 * (1000.0 - d4) / 100.0
    np.testing.assert_allclose(shaped - plain, 0.95 * phi[1:] - phi[:-1], rtol=1e-9, atol=1e-12)
    assert np.all(np.diff(d4) < 0.0)  # the guidance closes in: the potential rises every step


def test_curriculum_widens_the_start_offset_after_a_success(pool: list[tuple[Addr, Addr]]) -> None:
    cur = CurriculumConfig(start_m=30.0, final_m=240.0, step_m=60.0, window=1, promote_rate=1.0,
                           success_radius_m=50.0, success_frac=0.9)
    env = SwarmEnv(swarm_config(pool, 2, curriculum=cur))
    try:
        starts = []
        for _ in range(3):
            _, info = env.reset(seed=2)  # judges the episode before, then places the trackers
            starts.append((env.start_offset_m, info["tracker_0"]["slot_distance_m"]))
            while env.agents:  # the guidance flies: from 30 m it holds 50 m, from 90 m not in 3 s
                _, _, _, _, info = env.step({})
        assert env.curriculum is not None and env.curriculum.promotions == 1
        (o1, d1), (o2, d2), (o3, d3) = starts
        assert (o1, o2, o3) == (30.0, 90.0, 90.0)
        assert abs(d1 - 30.0) < 20.0 and abs(d2 - 90.0) < 20.0 and abs(d3 - 90.0) < 20.0
    finally:
        env.close()
    fixed = SwarmEnv(swarm_config(pool, 2))
    try:
        _, info = fixed.reset(seed=2)
        assert fixed.curriculum is None and fixed.start_offset_m == 240.0
        assert abs(info["tracker_0"]["slot_distance_m"] - 240.0) < 20.0
    finally:
        fixed.close()


def test_missing_action_means_the_guidance_flies_it(pool: list[tuple[Addr, Addr]]) -> None:
    env = SwarmEnv(replace(swarm_config(pool, 2), episode_s=20.0))
    try:
        _, infos = env.reset(seed=5)
        start = infos["tracker_1"]["slot_distance_m"]
        for _ in range(150):
            _, _, _, _, infos = env.step({"tracker_0": np.zeros(4, np.float32)})
        assert infos["tracker_1"]["slot_distance_m"] < start - 100.0
    finally:
        env.close()


def test_target_policy_flies_the_target(pool: list[tuple[Addr, Addr]]) -> None:
    seen: list[np.ndarray] = []

    def policy(obs: np.ndarray) -> np.ndarray:
        seen.append(obs)
        return np.array([0.6, 0.0, 0.0, 0.4], np.float32)  # hold 30 deg of right bank

    env = SwarmEnv(swarm_config(pool, 1, target_policy=policy))
    try:
        env.reset(seed=0)
        for _ in range(20):
            env.step({})
        assert len(seen) == 20 and seen[0].shape == (18,)
        assert env.target_state.roll_rad > np.radians(20.0)
    finally:
        env.close()


def test_env_stops_the_servers_it_started_but_not_attached_ones(pool: list[tuple[Addr, Addr]]) -> None:
    env = TargetEnv(TargetEnvConfig(episode_s=1.0))
    try:
        assert env._fleet is None  # nothing starts before the first reset
        env.reset(seed=0)
        fleet = env._fleet
        assert fleet is not None and len(fleet.servers) == 1
        server = fleet.servers[0]
        assert server.poll() is None
    finally:
        env.close()
    assert server.poll() is not None
    env.close()  # idempotent
    attached = TargetEnv(TargetEnvConfig(link=link(pool, 1), episode_s=1.0))
    attached.close()
    again = TargetEnv(TargetEnvConfig(link=link(pool, 1), episode_s=1.0))
    try:
        again.reset(seed=0)  # the pool's server still answers
        again.step(np.zeros(4, np.float32))
    finally:
        again.close()


def test_lost_trackers_terminate_and_leave_the_agents(pool: list[tuple[Addr, Addr]]) -> None:
    # Trackers start ~240 m from their slots: with a 200 m leash they are lost at once.
    env = SwarmEnv(replace(swarm_config(pool, 2), max_slot_distance_m=200.0))
    try:
        env.reset(seed=0)
        _, rewards, terms, truncs, _ = env.step({})
        assert terms == {"tracker_0": True, "tracker_1": True} and not any(truncs.values())
        assert env.agents == [] and set(rewards) == {"tracker_0", "tracker_1"}
        with pytest.raises(RuntimeError, match="reset"):
            env.step({})
        env.reset(seed=0)
        assert env.agents == ["tracker_0", "tracker_1"]
    finally:
        env.close()


def test_bad_configs_are_refused() -> None:
    with pytest.raises(ValueError, match="n_trackers"):
        SwarmEnvConfig(n_trackers=9)
    with pytest.raises(ValueError, match="slots"):
        SwarmEnvConfig(n_trackers=3, slots=SwarmEnvConfig().tracker_slots())
    with pytest.raises(ValueError, match="action_mode"):
        TargetEnvConfig(action_mode="joystick")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="learner"):
        TrackerEnvConfig(learner=2)


def test_split_step_envset_matches_stepping_each_env_alone(pool: list[tuple[Addr, Addr]]) -> None:
    """EnvSet's split mode (send to every server, then read every reply) flies exactly the episodes
    that stepping each TargetEnv on its own flies, resets at truncation included."""
    from agents.rl.a2c import EnvSet

    actions = np.random.default_rng(5).uniform(-0.4, 0.4, size=(30, 2, 4)).astype(np.float32)
    cfg = [TargetEnvConfig(link=link(pool[i:], 1), episode_s=2.0) for i in range(2)]
    alone = [TargetEnv(c) for c in cfg]
    try:
        expected = []
        for i, env in enumerate(alone):
            obs, _ = env.reset(seed=40 + 1000 * i)
            trace = [obs]
            for t in range(30):
                obs, _, term, trunc, _ = env.step(actions[t, i])
                trace.append(env.reset()[0] if term or trunc else obs)
            expected.append(np.asarray(trace))
    finally:
        for env in alone:
            env.close()
    envs = EnvSet([TargetEnv(c) for c in cfg])
    try:
        assert envs.mode == "split"
        assert envs.groups(pipeline=True) == [slice(0, 1), slice(1, 2)]
        assert envs.groups(pipeline=False) == [slice(0, 2)]
        trace, truncations = [envs.reset(seed=40)], 0
        for t in range(30):
            obs, _, term, trunc, _, _ = envs.step(actions[t])
            truncations += int(trunc.sum())
            trace.append(obs)
    finally:
        envs.close()
    assert truncations == 2 * (30 // 20)  # 2 s episodes at 10 Hz: every env truncated once
    np.testing.assert_array_equal(np.stack(trace, axis=1), np.stack(expected))


def test_target_env_control_delay_is_drawn_per_episode_and_changes_the_flight(
        pool: list[tuple[Addr, Addr]]) -> None:
    actions = [np.array([0.8 * (-1) ** (k // 3), 0.1, 0.0, 0.4], np.float32) for k in range(12)]

    def fly(delay: tuple[int, int], seed: int) -> tuple[np.ndarray, set[int]]:
        env = TargetEnv(TargetEnvConfig(link=link(pool, 1), episode_s=5.0, control_delay_frames=delay))
        try:
            obs, info = env.reset(seed=seed)
            trace, delays = [obs], {info["control_delay_frames"]}
            for a in actions:
                obs, _, _, _, info = env.step(a)
                trace.append(obs)
                delays.add(info["control_delay_frames"])
            return np.asarray(trace), delays
        finally:
            env.close()

    plain, d0 = fly((0, 0), 21)
    late, d6 = fly((6, 6), 21)
    again, _ = fly((0, 0), 21)  # the attached server was told to drop the delay again
    assert d0 == {0} and d6 == {6}
    assert not np.array_equal(plain, late)
    np.testing.assert_array_equal(plain, again)
    drawn = set()
    env = TargetEnv(TargetEnvConfig(link=link(pool, 1), episode_s=5.0, control_delay_frames=(0, 4)))
    try:
        for seed in range(12):
            drawn.add(env.reset(seed=seed)[1]["control_delay_frames"])
    finally:
        env.close()
    assert drawn <= set(range(5)) and len(drawn) >= 3
    with pytest.raises(ValueError, match="control_delay_frames"):
        TargetEnvConfig(control_delay_frames=(3, 13))
