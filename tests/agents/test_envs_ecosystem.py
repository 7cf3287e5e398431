"""The environments as third-party RL tools take them: registered ids, PettingZoo's module
convention, pickling, ``render_mode``, ``state()`` and the split step under Gymnasium's names.

Real fdm_server processes over real UDP, started by the envs themselves where a test is about
starting (pickling) and attached to a module-wide pool elsewhere.
"""

from __future__ import annotations

import pickle
import socket
import subprocess
import sys
import warnings
from collections.abc import Iterator

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import api_test, parallel_api_test

import agents.envs
import agents.envs.vector
from agents.envs import (
    LinkConfig,
    SwarmEnv,
    SwarmEnvConfig,
    TargetEnv,
    TargetEnvConfig,
    TrackerEnv,
    TrackerEnvConfig,
    swarm_v0,
)
from agents.envs.render import TARGET_RGB, TRACKER_RGB
from agents.link.fdm_client import Addr
from agents.link.servers import ServerProcess, start_server
from protocol import multiplayer

pytestmark = pytest.mark.process


@pytest.fixture(scope="module")
def pool() -> Iterator[list[tuple[Addr, Addr]]]:
    servers: list[ServerProcess] = []
    try:
        for _ in range(4):
            servers.append(start_server(mode="lockstep"))
        yield [(s.ctrl_addr, s.mgmt_addr) for s in servers]
    finally:
        for s in servers:
            s.close()


def swarm_config(pool: list[tuple[Addr, Addr]], n: int, episode_s: float = 3.0) -> SwarmEnvConfig:
    return SwarmEnvConfig(link=LinkConfig(attach=tuple(pool[: n + 1])), n_trackers=n, episode_s=episode_s)


def test_gymnasium_make_builds_both_registered_envs(pool: list[tuple[Addr, Addr]]) -> None:
    assert set(agents.envs.ENV_IDS) <= set(gymnasium.registry)
    target = gymnasium.make("testbed/Target-v0",
                            config=TargetEnvConfig(link=LinkConfig(attach=(pool[0],)), episode_s=1.0))
    tracker = gymnasium.make("testbed/Tracker-v0",
                             config=TrackerEnvConfig(swarm=swarm_config(pool[1:], 2), learner=1))
    try:
        assert isinstance(target.unwrapped, TargetEnv) and isinstance(tracker.unwrapped, TrackerEnv)
        obs, _ = target.reset(seed=3)
        assert obs.shape == target.observation_space.shape
        steps, done = 0, False
        while not done:
            _, _, term, trunc, _ = target.step(target.action_space.sample())
            done, steps = term or trunc, steps + 1
        assert steps == 10  # 1 s at 10 Hz: the env's own truncation, no TimeLimit wrapper needed
        obs, info = tracker.reset(seed=3)
        assert obs.shape == tracker.observation_space.shape and info["slot_distance_m"] > 150.0
    finally:
        target.close()
        tracker.close()
    # the module-prefixed id works in a fresh interpreter that never imported agents.envs
    code = ("import sys, gymnasium; e = gymnasium.make('agents.envs:testbed/Target-v0'); "
            "print(type(e.unwrapped).__name__, 'agents.envs' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         timeout=120)
    assert out.stdout.split() == ["TargetEnv", "True"]


def test_swarm_v0_module_gives_parallel_and_aec_envs(pool: list[tuple[Addr, Addr]]) -> None:
    cfg = swarm_config(pool, 2)
    par = swarm_v0.parallel_env(cfg)
    try:
        assert isinstance(par, SwarmEnv) and par.render_mode is None
        parallel_api_test(par, num_cycles=15)
    finally:
        par.close()
    aec = swarm_v0.env(cfg)
    try:
        api_test(aec, num_cycles=15)
        aec.reset(seed=1)
        assert aec.agent_selection == "tracker_0"
    finally:
        aec.close()
    assert swarm_v0.parallel_env(cfg, n_trackers=1).possible_agents == ["tracker_0"]
    assert swarm_v0.parallel_env(cfg, episode_s=9.0).config.episode_s == 9.0


def test_envs_pickle_before_and_after_reset_and_start_their_own_servers() -> None:
    """Nothing runs before the first reset; a pickled running env leaves its servers with the
    original, and the copy starts its own on reset, flying the same seeded episode."""
    env = TargetEnv(TargetEnvConfig(episode_s=2.0))
    copy: TargetEnv | None = None
    try:
        assert env._fleet is None
        fresh = pickle.loads(pickle.dumps(env))
        assert fresh._fleet is None
        env.reset(seed=8)
        fleet = env._fleet
        assert fleet is not None
        original_server = fleet.servers[0]
        copy = pickle.loads(pickle.dumps(env))
        assert copy._fleet is None
        with pytest.raises(RuntimeError, match="reset"):
            copy.step(np.zeros(4, np.float32))  # no servers yet: refused, not sent anywhere
        actions = [np.array([0.2, -0.1, 0.0, 0.5], np.float32)] * 6
        obs_a, _ = env.reset(seed=8)
        trace_a = [obs_a] + [env.step(a)[0] for a in actions]
        obs_b, _ = copy.reset(seed=8)
        copy_fleet = copy._fleet
        assert copy_fleet is not None and copy_fleet.servers[0].proc.pid != original_server.proc.pid
        trace_b = [obs_b] + [copy.step(a)[0] for a in actions]
        np.testing.assert_array_equal(np.asarray(trace_a), np.asarray(trace_b))
    finally:
        env.close()
        if copy is not None:
            copy.close()
    assert original_server.poll() is not None


def test_swarm_pickles_with_its_episode_counters_and_restarts(pool: list[tuple[Addr, Addr]]) -> None:
    env = SwarmEnv(swarm_config(pool, 2))
    try:
        env.reset(seed=4)
        copy = pickle.loads(pickle.dumps(env))
        assert copy._fleet is None and copy.possible_agents == env.possible_agents
        obs, _ = copy.reset(seed=4)  # attached: the copy reaches the same pool servers again
        assert set(obs) == {"tracker_0", "tracker_1"}
        copy.close()
    finally:
        env.close()
    tracker = TrackerEnv(TrackerEnvConfig(swarm=swarm_config(pool, 2), learner=0))
    try:
        first, _ = tracker.reset(seed=9)
        tracker_copy = pickle.loads(pickle.dumps(tracker))
        assert tracker_copy.swarm._fleet is None
        again, _ = tracker_copy.reset(seed=9)
        tracker_copy.close()
        np.testing.assert_array_equal(first, again)
    finally:
        tracker.close()


def test_rgb_array_draws_the_formation_and_passes_check_env(pool: list[tuple[Addr, Addr]]) -> None:
    env = SwarmEnv(swarm_config(pool, 3), render_mode="rgb_array")
    try:
        assert env.render() is None  # nothing to draw before a reset
        env.reset(seed=0)
        img = env.render()
        assert img is not None and img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
        n = img.shape[0]
        assert tuple(img[n // 2, n // 2]) == TARGET_RGB  # the picture is centred on the target
        blue = np.all(img == TRACKER_RGB, axis=2)
        rows = np.flatnonzero(blue.any(axis=1))
        assert rows.size and rows.mean() != n // 2  # trackers drawn, away from the centre
    finally:
        env.close()
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # check_env tries "human" too: send here
    sink.bind(("127.0.0.1", 0))
    made = gymnasium.make("testbed/Target-v0", render_mode="rgb_array", viewer=sink.getsockname(),
                          config=TargetEnvConfig(link=LinkConfig(attach=(pool[0],)), episode_s=2.0))
    target = made.unwrapped
    assert isinstance(target, TargetEnv)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            check_env(target)  # the render check included, every render mode
        sink.settimeout(5.0)
        assert multiplayer.decode(sink.recv(2048)).callsign == "TARGET"
        target.reset(seed=1)
        first = target.render()
        for _ in range(10):
            target.step(np.array([0.5, 0.0, 0.0, 0.5], np.float32))
        later = target.render()
        assert first is not None and later is not None and not np.array_equal(first, later)
    finally:
        target.close()
        sink.close()
    with pytest.raises(ValueError, match="render_mode"):
        TargetEnv(render_mode="ansi")


def test_human_mode_sends_every_aircraft_to_a_flightgear_viewer(
        pool: list[tuple[Addr, Addr]], capsys: pytest.CaptureFixture[str]) -> None:
    viewer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    viewer.bind(("127.0.0.1", 0))
    viewer.settimeout(5.0)
    env = SwarmEnv(swarm_config(pool, 2), render_mode="human", viewer=viewer.getsockname())
    try:
        env.reset(seed=2)  # human mode sends on reset and step by itself
        env.step({})
        assert env.render() is None
        messages = [multiplayer.decode(viewer.recv(2048)) for _ in range(9)]
    finally:
        env.close()
        viewer.close()
    assert [m.callsign for m in messages] == ["TARGET", "TRK0", "TRK1"] * 3
    times = [m.time_s for m in messages[::3]]
    assert times == sorted(times) and len(set(times)) == 3
    assert "testbed fg command --mp-in-port" in capsys.readouterr().err


def test_state_is_the_global_state(pool: list[tuple[Addr, Addr]]) -> None:
    env = SwarmEnv(swarm_config(pool, 2))
    try:
        with pytest.raises(RuntimeError, match="reset"):
            env.state()
        env.reset(seed=6)
        state = env.state()
        assert env.state_space.contains(state) and state.shape == (30,)
        np.testing.assert_allclose(state[:3], 0.0, atol=1e-6)  # the target is the origin
        for i, tracker in enumerate(env.tracker_states, start=1):
            row = state[10 * i: 10 * i + 10]
            assert 150.0 < np.hypot(row[0], row[1]) < 500.0  # ~240 m behind a slot 60-120 m aft
            assert row[9] == pytest.approx(tracker.airspeed_mps, rel=1e-6)
    finally:
        env.close()


def test_step_async_step_wait_is_step(pool: list[tuple[Addr, Addr]]) -> None:
    env = TargetEnv(TargetEnvConfig(link=LinkConfig(attach=(pool[0],)), episode_s=2.0))
    action = np.array([0.3, 0.1, 0.0, 0.5], np.float32)
    try:
        runs = []
        for split in (False, True):
            trace = [env.reset(seed=12)[0]]
            for _ in range(8):
                if split:
                    env.step_async(action)
                    trace.append(env.step_wait()[0])
                else:
                    trace.append(env.step(action)[0])
            runs.append(np.asarray(trace))
    finally:
        env.close()
    np.testing.assert_array_equal(runs[0], runs[1])


def test_make_vec_gives_the_split_step_vector_env_with_next_step_autoreset(
        pool: list[tuple[Addr, Addr]]) -> None:
    """Two target envs stepped together fly exactly the episodes each flies alone; a finished env
    is reset on the next step (reward 0, the new episode's first observation)."""
    configs = [TargetEnvConfig(link=LinkConfig(attach=(pool[i],)), episode_s=1.0) for i in range(2)]
    actions = np.random.default_rng(3).uniform(-0.4, 0.4, size=(13, 2, 4)).astype(np.float32)
    expected = []
    for i, cfg in enumerate(configs):
        env = TargetEnv(cfg)
        try:
            trace = [env.reset(seed=70 + i)[0]]
            trace += [env.step(actions[t, i])[0] for t in range(10)]  # 1 s: truncated at step 10
            trace.append(env.reset()[0])  # what the autoreset step returns
            trace += [env.step(actions[t, i])[0] for t in range(11, 13)]
            expected.append(np.asarray(trace))
        finally:
            env.close()
    vec = gymnasium.make_vec("testbed/Target-v0", num_envs=2, configs=configs)
    try:
        assert isinstance(vec, agents.envs.vector.TargetVectorEnv)
        assert vec.observation_space.shape == (2, 18) and vec.action_space.shape == (2, 4)
        obs, infos = vec.reset(seed=70)
        trace, rewards, truncs = [obs], [], []
        for t in range(13):
            vec.step_async(actions[t])
            obs, rew, term, trunc, infos = vec.step_wait()
            trace.append(obs)
            rewards.append(rew)
            truncs.append(trunc)
        assert "time_s" in infos and infos["_time_s"].all()
        copy = pickle.loads(pickle.dumps(vec))
        assert all(env._fleet is None for env in copy.envs)
    finally:
        vec.close()
    np.testing.assert_array_equal(np.stack(trace, axis=1), np.stack(expected))
    assert [bool(t.all()) for t in truncs] == [False] * 9 + [True] + [False] * 3
    assert np.all(rewards[10] == 0.0) and np.all(np.asarray(rewards[:10]) > 0.0)
    with pytest.raises(ValueError, match="configs"):
        agents.envs.vector.TargetVectorEnv(num_envs=3, configs=configs)
