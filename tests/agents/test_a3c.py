"""A3C: the agents view, two real worker processes updating the global networks, crashes, resume."""

from __future__ import annotations

import functools
import json
import os
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
import torch.multiprocessing as mp

from agents.policies import PolicyFileError
from agents.rl.a3c import (
    AgentsView,
    Args,
    Learner,
    WorkerError,
    load_tracker_policy,
    save_tracker_policy,
)
from agents.rl.networks import ActorCritic, NetworkConfig


class PointEnv(gym.Env):  # type: ignore[type-arg]
    """A 1-D point that should hold position 0: cheap, and reports a 'slot distance'."""

    observation_space = gym.spaces.Box(-10.0, 10.0, (2,), np.float32)
    action_space = gym.spaces.Box(-2.0, 2.0, (1,), np.float32)

    def __init__(self, crash_at: int | None = None, hard_exit_at: int | None = None,
                 hang_at: int | None = None) -> None:
        self.crash_at, self.hard_exit_at, self.hang_at, self.steps = crash_at, hard_exit_at, hang_at, 0
        self.x = self.v = 0.0
        self.last_action = 0.0

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.x, self.v, self.t = float(self.np_random.uniform(-1, 1)), 0.0, 0
        return self._obs(), {}

    def _obs(self) -> np.ndarray:
        return np.array([self.x, self.v], np.float32)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        self.steps += 1
        if self.crash_at is not None and self.steps >= self.crash_at:
            raise RuntimeError(f"boom at step {self.steps}")
        if self.hard_exit_at is not None and self.steps >= self.hard_exit_at:
            os._exit(3)
        if self.hang_at is not None and self.steps >= self.hang_at:
            time.sleep(3600)  # stuck for good (as behind a lock a dead worker held): never finishes
        self.last_action = float(action[0])
        self.v = 0.9 * self.v + 0.1 * self.last_action
        self.x = float(np.clip(self.x + 0.1 * self.v, -10, 10))
        self.t += 1
        return self._obs(), -abs(self.x), False, self.t >= 25, {"slot_distance_m": 100.0 * abs(self.x)}


class TwoPoints:
    """A minimal PettingZoo-style ParallelEnv: two points; agent 'b' terminates after 3 steps."""

    possible_agents = ["a", "b"]

    def __init__(self) -> None:
        self.agents: list[str] = []
        self.envs = {a: PointEnv() for a in self.possible_agents}
        self.received: list[dict[str, np.ndarray]] = []

    def observation_space(self, agent: str) -> gym.spaces.Box:
        return PointEnv.observation_space

    def action_space(self, agent: str) -> gym.spaces.Box:
        return PointEnv.action_space

    def reset(self, seed: int | None = None, options: Any = None) -> tuple[dict, dict]:
        self.agents = list(self.possible_agents)
        return {a: e.reset(seed=seed)[0] for a, e in self.envs.items()}, {a: {} for a in self.agents}

    def step(self, actions: dict[str, np.ndarray]) -> tuple[dict, dict, dict, dict, dict]:
        self.received.append(actions)
        obs, rew, term, trunc, info = {}, {}, {}, {}, {}
        for a, act in actions.items():
            obs[a], rew[a], _, trunc[a], info[a] = self.envs[a].step(act)
            term[a] = a == "b" and self.envs[a].t >= 3
        self.agents = [a for a in self.agents if not (term[a] or trunc[a])]
        return obs, rew, term, trunc, info

    def close(self) -> None:
        pass


def point_env(worker_id: int, seed: int, crash_worker: int | None = None,
              hard_exit: bool = False, hang_worker: int | None = None) -> PointEnv:
    if worker_id == crash_worker:
        return PointEnv(hard_exit_at=7) if hard_exit else PointEnv(crash_at=7)
    if worker_id == hang_worker:
        return PointEnv(hang_at=3)
    return PointEnv()


class MeetingPoint(PointEnv):
    """A PointEnv whose step ``at_step`` waits until every worker's env has reached it (files in
    ``root``, a 120 s deadline): each worker has then done whatever comes before that step, however
    late the scheduler ran it, before any goes on and spends the shared budget."""

    def __init__(self, worker_id: int, workers: int, root: str, at_step: int) -> None:
        super().__init__()
        self.worker_id, self.workers, self.root, self.at_step = worker_id, workers, Path(root), at_step

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        if self.steps + 1 == self.at_step:
            (self.root / f"w{self.worker_id}").touch()
            deadline = time.monotonic() + 120.0
            while len(list(self.root.glob("w*"))) < self.workers:
                if time.monotonic() > deadline:
                    raise RuntimeError(f"worker {self.worker_id}: the rest never reached step {self.at_step}")
                time.sleep(0.01)
        return super().step(action)


def meeting_env(worker_id: int, seed: int, workers: int, root: str, at_step: int) -> PointEnv:
    return MeetingPoint(worker_id, workers, root, at_step)


class NotingClose(PointEnv):
    """Writes its process and the time when it is closed (a worker closes its env as it shuts down)."""

    def __init__(self, log: str) -> None:
        super().__init__()
        self.log = log

    def close(self) -> None:
        with open(self.log, "a") as f:
            f.write(f"{os.getpid()} {time.monotonic()}\n")


def noting_close_env(worker_id: int, seed: int, log: str) -> PointEnv:
    return NotingClose(log)


def test_the_throughput_counts_to_the_budget_not_through_the_shutdown(tmp_path: Path) -> None:
    log = tmp_path / "closed.txt"
    args = Args(mode="a3c", workers=2, t_max=5, total_env_steps=400, run_dir=str(tmp_path),
                tensorboard=False, hidden=(16,))
    learner = Learner(args, functools.partial(noting_close_env, log=str(log)))
    result = learner.run()
    closes = [line.split() for line in log.read_text().splitlines()]
    by_workers = [float(t) for pid, t in closes if int(pid) != os.getpid()]  # not the parent's probe
    assert len(by_workers) == 2
    # collecting ended (budget reached) before either worker began to shut down, and the rate is
    # the steps to that moment over the time from every worker ready to it
    end, steps = learner.collection_end()
    assert learner._t_go < end <= min(by_workers)
    assert 400 <= steps <= result.env_steps
    assert result.env_steps_per_s == steps / (end - learner._t_go)


def test_agents_view_shares_one_policy_across_a_parallel_env_and_masks_finished_agents() -> None:
    env = TwoPoints()
    view = AgentsView(env)
    assert (view.n, view.obs_dim, view.act_dim) == (2, 2, 1)
    obs = view.reset(seed=0)
    assert obs.shape == (2, 2)
    actives, overs = [], []
    for _ in range(25):
        res = view.step(np.array([[1.0], [-1.0]], np.float32))
        actives.append(res.active.copy())
        overs.append(res.episode_over)
        if res.episode_over:
            break
    # [-1, 1] is mapped onto the Box bounds [-2, 2]
    np.testing.assert_allclose(env.received[0]["a"], [2.0])
    np.testing.assert_allclose(env.received[0]["b"], [-2.0])
    assert "b" not in env.received[3]  # b terminated at its 3rd step and is not asked again
    assert [bool(a[1]) for a in actives[:4]] == [True, True, True, False]
    assert overs[-1] and len(overs) == 25 and not any(overs[:-1])


def _params(module: torch.nn.Module) -> list[torch.Tensor]:
    return [p.detach().clone() for p in module.parameters()]


def test_two_workers_update_the_global_networks_then_resume(tmp_path: Path) -> None:
    args = Args(mode="a3c-icm-srcw", workers=2, t_max=5, total_env_steps=300, run_dir=str(tmp_path / "run"),
                tensorboard=False, hidden=(16,), seed=3)
    meet = tmp_path / "meet"
    meet.mkdir()
    # each worker ends its first 25-step episode before either flies on: both report one
    learner = Learner(args, functools.partial(meeting_env, workers=2, root=str(meet), at_step=26))
    before, before_icm = _params(learner.g.policy), _params(learner.g.icm)  # type: ignore[arg-type]
    result = learner.run()
    assert result.env_steps >= 300
    # SRCW's draw of Table 1's rollout_length (5..20) replaces t_max
    assert result.updates == learner.g.policy_opt.steps >= 300 // result.hyper.rollout_length
    assert learner.g.icm_opt.steps == learner.g.curiosity_opt.steps == result.updates  # ICM: every update
    assert {e.worker_id for e in result.episodes} == {0, 1}
    assert all(np.isfinite(e.mean_slot_distance_m) for e in result.episodes)
    moved = [not torch.equal(a, b) for a, b in zip(before, learner.g.policy.parameters(), strict=True)]
    assert all(moved)
    assert any(not torch.equal(a, b) for a, b in zip(before_icm, learner.g.icm.parameters(), strict=True))  # type: ignore[union-attr]
    assert float(learner.g.policy.obs_norm.count) > 0  # the shared observation statistics were updated
    assert (tmp_path / "run" / "checkpoint.pt").is_file() and (tmp_path / "run" / "checkpoint.json").is_file()
    assert mp.active_children() == []

    resumed = Learner(Args(**{**args.__dict__, "resume": True, "total_env_steps": 450}), point_env)
    assert resumed.g.env_steps.value == result.env_steps
    assert resumed.g.policy_opt.steps == result.updates
    for a, b in zip(resumed.g.policy.parameters(), learner.g.policy.parameters(), strict=True):
        assert torch.equal(a, b)
    again = resumed.run()
    assert again.env_steps >= 450 and again.updates > result.updates


@pytest.mark.parametrize("hard_exit", [False, True])
def test_a_worker_crash_stops_the_run_with_its_id_and_traceback(tmp_path: Path, hard_exit: bool) -> None:
    factory = functools.partial(point_env, crash_worker=1, hard_exit=hard_exit)
    args = Args(mode="a3c-icm", workers=2, t_max=5, total_env_steps=10**9, max_seconds=10**6,
                run_dir=str(tmp_path), tensorboard=False, hidden=(16,))  # only the crash ends it
    with pytest.raises(WorkerError) as info:
        Learner(args, factory).run()
    failures = info.value.failures
    assert [f.worker_id for f in failures] == [1]
    if hard_exit:
        assert failures[0].exc_type == "ProcessDied" and "exit code 3" in failures[0].message
    else:
        assert failures[0].exc_type == "RuntimeError" and "boom at step 7" in failures[0].message
        assert "in step" in failures[0].traceback and "Traceback" in failures[0].traceback
    assert "worker 1 failed" in str(info.value)
    assert mp.active_children() == []
    assert (tmp_path / "checkpoint.pt").is_file()  # the clean stop still checkpoints


def test_a_worker_stuck_after_a_crash_is_terminated_after_the_grace(tmp_path: Path) -> None:
    """Worker 1 dies, worker 0 is stuck in its env and never reports: the run still ends, after
    ``stop_grace_s``, with worker 1's failure, no process left and the checkpoint written."""
    factory = functools.partial(point_env, crash_worker=1, hard_exit=True, hang_worker=0)
    # no time limit and no step budget that could end the run: only the grace can (a run that
    # waited for the stuck worker would meet pytest's timeout instead)
    args = Args(mode="a3c-icm", workers=2, t_max=5, total_env_steps=10**9, max_seconds=10**6,
                stop_grace_s=2.0, run_dir=str(tmp_path), tensorboard=False, hidden=(16,))
    with pytest.raises(WorkerError) as info:
        Learner(args, factory).run()
    assert [f.worker_id for f in info.value.failures] == [1]
    assert mp.active_children() == []
    assert (tmp_path / "checkpoint.pt").is_file()


def test_plain_a3c_has_no_icm(tmp_path: Path) -> None:
    args = Args(mode="a3c", workers=1, t_max=5, total_env_steps=60, run_dir=str(tmp_path),
                tensorboard=False, hidden=(16,))
    learner = Learner(args, point_env)
    result = learner.run()
    assert learner.g.icm is None and result.updates >= 12
    assert all(e.int_return == 0.0 for e in result.episodes)


def test_tracker_policy_round_trip(tmp_path: Path) -> None:
    torch.manual_seed(0)
    net = ActorCritic(NetworkConfig(obs_dim=4, act_dim=2, hidden=(8,)))
    path = save_tracker_policy(tmp_path / "tracker.pt", net, {"command": "x", "seed": 1, "metrics": {}})
    act = load_tracker_policy(path)
    obs = np.random.default_rng(0).normal(size=(3, 4)).astype(np.float32)
    out = act(obs)
    assert out.shape == (3, 2) and act(obs[0]).shape == (2,)
    with torch.no_grad():  # the file's policy runs the same network in numpy (FastActor)
        expected = net.mean_action(torch.from_numpy(obs)).numpy()
    np.testing.assert_allclose(out, expected, rtol=1e-5, atol=1e-6)
    with pytest.raises(PolicyFileError, match="expects observations"):
        act(np.zeros(5, np.float32))
    assert json.loads((tmp_path / "tracker.json").read_text())["command"] == "x"


# -- fine-tuning a warm start: critic warm-up, slow actor, reward scale, the target's loader ----------
def test_critic_warmup_loss_leaves_the_actor_without_gradient() -> None:
    from agents.rl.a3c import update_loss

    torch.manual_seed(0)
    net = ActorCritic(NetworkConfig(3, 2))
    obs, act = torch.randn(8, 3), torch.randn(8, 2)
    logp, ent, v = net.evaluate(obs, act)
    pl, vl, e = -(logp * torch.randn(8)).mean(), (v - torch.randn(8)).pow(2).mean(), ent.mean()
    update_loss(pl, vl, e, 0.5, 0.01, critic_only=True).backward()
    assert all(p.grad is None for n, p in net.named_parameters() if n.startswith(("actor.", "log_std")))
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for n, p in net.named_parameters()
               if n.startswith("critic."))
    full = update_loss(pl, vl, e, 0.5, 0.01, critic_only=False)
    assert torch.isclose(full, pl + 0.5 * vl - 0.01 * e)


@pytest.mark.parametrize("kind", ["adam", "rmsprop"])
def test_actor_learning_rate_scale_moves_the_actor_that_much_less(kind: str) -> None:
    from agents.rl.a3c.shared import actor_lr_scales
    from agents.rl.shared_optim import make_shared_optimiser

    nets = []
    for scale in (1.0, 0.1):
        torch.manual_seed(0)
        net = ActorCritic(NetworkConfig(3, 2))
        net.share_memory()
        before = {n: p.detach().clone() for n, p in net.named_parameters()}
        scales = actor_lr_scales(net, scale)
        assert scales == [scale if n.startswith(("actor.", "log_std")) else 1.0
                          for n, _ in net.named_parameters()]
        opt = make_shared_optimiser(kind, net.parameters(), 1e-2, scales)
        opt.apply([torch.ones_like(p) for p in net.parameters()])
        nets.append({n: p.detach() - before[n] for n, p in net.named_parameters()})
    full, slow = nets
    for name in full:
        ratio = 0.1 if name.startswith(("actor.", "log_std")) else 1.0
        assert torch.allclose(slow[name], ratio * full[name], rtol=1e-4, atol=1e-6), name
    with pytest.raises(ValueError, match="lr_scales"):
        make_shared_optimiser(kind, ActorCritic(NetworkConfig(3, 2)).share_memory().parameters(), 1e-2, [1.0])


def test_scale_value_head_scales_the_critic_exactly_and_args_check_the_new_fields() -> None:
    from agents.rl.a3c.shared import scale_value_head

    torch.manual_seed(0)
    net = ActorCritic(NetworkConfig(3, 2))
    obs = torch.randn(5, 3)
    v0, m0 = net.value(obs).detach(), net.mean_action(obs).detach()
    scale_value_head(net, 0.05)
    assert torch.allclose(net.value(obs), 0.05 * v0, atol=1e-6)
    assert torch.equal(net.mean_action(obs), m0)  # the actor is untouched
    for bad in ({"reward_scale": 0.0}, {"actor_lr_scale": -1.0}, {"critic_warmup_updates": -1}):
        with pytest.raises(ValueError, match="reward_scale"):
            Args(**bad)  # type: ignore[arg-type]


def test_swarm_spec_target_policy_is_loaded_as_a_target_policy() -> None:
    from agents.policies import TARGET_POLICY_PATH
    from agents.rl.a3c import SwarmSpec, swarm_config

    cfg = swarm_config(SwarmSpec(target_policy=str(TARGET_POLICY_PATH)))
    action = cfg.target_policy(np.zeros(18, np.float32))  # TargetEnv's 18-number observation
    assert action.shape == (4,) and np.all(np.abs(action) <= 1.0)
    with pytest.raises(PolicyFileError, match="expects observations"):
        cfg.target_policy(np.zeros(48, np.float32))  # a tracker's observation does not fit
