"""One A3C update: the offline worker and the online tracker compute the same gradients from the same
rollout (bit for bit), and every ``Args`` field is honoured by the online learner or refused with a reason.

The offline side is a real ``Worker`` on real shared networks (``build_shared``); the online side is a
real ``LearningTracker`` that got its parameters and settings over TCP on loopback from a real
``LearnerServer`` around the ``GlobalModel`` (whose weights the worker's shared networks copy).
"""

from __future__ import annotations

import dataclasses
import queue
import threading
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch

from agents.envs.geometry import Slot
from agents.rl.a3c import Args
from agents.rl.a3c.agents_view import AgentsView
from agents.rl.a3c.online import wire
from agents.rl.a3c.online.model import ONLINE_HONOURED, ONLINE_REFUSED, GlobalModel, OnlineConfig
from agents.rl.a3c.online.server import LearnerServer
from agents.rl.a3c.online.tracker import LearningTracker, LearnLink
from agents.rl.a3c.shared import actor_lr_scales, build_shared
from agents.rl.a3c.worker import Rollout, Worker
from agents.rl.srcw import Hyperparams

OBS, ACT, T = 24, 4, 8


class FlatEnv(gym.Env):  # type: ignore[type-arg]
    """Only its spaces matter: the rollout is written into the worker's storage by the test."""

    observation_space = gym.spaces.Box(-10.0, 10.0, (OBS,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (ACT,), np.float32)

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        return np.zeros(OBS, np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        return np.zeros(OBS, np.float32), 0.0, False, False, {}


def _model(tmp_path: Path, **fields: Any) -> GlobalModel:
    args = Args(mode="a3c-icm", hidden=(16,), t_max=T, run_dir=str(tmp_path), tensorboard=False, **fields)
    return GlobalModel(OnlineConfig(learn_dir=tmp_path, obs_dim=OBS, act_dim=ACT), args)


def _tracker_with_params(model: GlobalModel) -> tuple[LearningTracker, LearnLink]:
    """A tracker whose parameters and settings came from ``model`` through a real learner link."""
    stop: list[int] = []
    server = LearnerServer(model, model.cfg, tensorboard=False)
    thread = threading.Thread(target=server.serve, args=(stop,), daemon=True)
    thread.start()
    link = LearnLink(server.address, "TRK1").start()
    tracker = LearningTracker(Slot(60.0, 40.0), link, agent_hz=10.0, callsign="TRK1")
    deadline = time.monotonic() + 60.0
    try:
        while tracker.net is None:
            assert time.monotonic() < deadline, "no PARAMS from the learner in 60 s"
            tracker._poll_params()
            time.sleep(0.02)
    finally:
        link.close()
        stop.append(1)
        thread.join(timeout=10.0)
    return tracker, link


def _rollout(seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {"obs": rng.normal(0, 2, (T + 1, OBS)).astype(np.float32),
            "actions": rng.normal(0, 0.8, (T, ACT)).astype(np.float32),
            "rewards": rng.normal(-1, 1, T).astype(np.float32),
            "values": rng.normal(0, 1, T).astype(np.float32),
            "logp": rng.normal(-3, 1, T).astype(np.float32)}


def _grads(module: torch.nn.Module) -> dict[str, torch.Tensor | None]:
    return {n: None if p.grad is None else p.grad.clone() for n, p in module.named_parameters()}


@pytest.mark.parametrize("warmup", [0, 3])
def test_offline_worker_and_online_tracker_compute_the_same_gradients(tmp_path: Path, warmup: int) -> None:
    torch.manual_seed(0)
    hyper = Hyperparams(icm_beta=0.3, entropy_coefficient=0.02, gradient_clipping_norm=0.5,
                        icm_learning_rate=1e-3)
    model = _model(tmp_path, gamma=0.9, gae_lambda=0.95, value_coef=0.4, reward_scale=0.5, hyper=hyper,
                   critic_warmup_updates=warmup)
    model.policy.obs_norm.update(torch.randn(50, OBS) * 3 + 1)  # a non-trivial normaliser on both sides
    data = _rollout(7)

    tracker, _ = _tracker_with_params(model)
    assert tracker.config is not None and tracker.config["reward_scale"] == 0.5
    assert tracker.config["critic_warmup_updates"] == warmup
    for t in range(T):
        tracker.storage.add(data["obs"][t][None], data["actions"][t][None], [data["logp"][t]],
                            [data["values"][t]], [data["rewards"][t]], [False], [False])
        tracker.next_obs[t] = data["obs"][t + 1]
    on_ac, on_int, on_norm = tracker.gradients(data["obs"][T])

    shared = build_shared(model.args, OBS, ACT, model.hyper)
    shared.policy.load_state_dict(model.policy.state_dict())
    assert shared.icm is not None and model.icm is not None
    shared.icm.load_state_dict(model.icm.state_dict())
    worker = Worker(0, model.args, AgentsView(FlatEnv()), shared, queue.Queue())
    worker._sync()
    st = worker.storage
    st.reset()
    for t in range(T):
        st.add(data["obs"][t][None], data["actions"][t][None], [data["logp"][t]], [data["values"][t]],
               [data["rewards"][t]], [False], [False])
    roll = Rollout(st, data["obs"][1:, None].copy(), np.ones((T, 1), bool), data["obs"][T][None].copy())
    off_ac, off_int, off_norm, _ = worker.gradients(roll, shared.hyper.read())

    assert off_int.loss is not None and on_int.loss is not None
    np.testing.assert_array_equal(off_int.reward, on_int.reward)
    assert float(off_ac.loss.detach()) == float(on_ac.loss.detach())
    assert off_norm == on_norm > 0.5  # and the clip was active
    for off, on in ((worker.local, tracker.net), (worker.local_icm, tracker.icm)):
        g_off, g_on = _grads(off), _grads(on)
        assert g_off.keys() == g_on.keys()
        for name, a in g_off.items():
            b = g_on[name]
            if a is None or b is None:
                assert a is None and b is None, name
                continue
            assert torch.equal(a, b), name
    actor = [n for n in _grads(worker.local) if n.startswith(("actor.", "log_std"))]
    frozen = [n for n in actor if _grads(worker.local)[n] is None]
    assert frozen == (actor if warmup else [])  # the critic warm-up leaves the actor without gradient


# -- every Args field online: honoured or refused ------------------------------------------------------
NON_DEFAULT = {"workers": 4, "envs_per_worker": 2, "total_env_steps": 5, "max_seconds": 5.0,
               "checkpoint_every_s": 5.0, "stop_grace_s": 1.0, "resume": True, "init_policy": "somewhere.pt",
               "return_normalization": True, "progress_every_s": 5.0, "lr_anneal": True}


def test_every_args_field_has_exactly_one_online_rule() -> None:
    names = {f.name for f in dataclasses.fields(Args)}
    assert names == set(ONLINE_HONOURED) | set(ONLINE_REFUSED)
    assert not set(ONLINE_HONOURED) & set(ONLINE_REFUSED)
    assert set(NON_DEFAULT) == set(ONLINE_REFUSED)


@pytest.mark.parametrize("field", sorted(ONLINE_REFUSED))
def test_fields_without_meaning_online_are_refused_with_the_reason(tmp_path: Path, field: str) -> None:
    with pytest.raises(ValueError, match=f"cannot honour {field}=") as info:
        _model(tmp_path, **{field: NON_DEFAULT[field]})
    assert ONLINE_REFUSED[field] in str(info.value)


def test_a_run_dir_other_than_the_learn_dir_is_refused(tmp_path: Path) -> None:
    args = Args(run_dir=str(tmp_path / "elsewhere"), tensorboard=False)
    with pytest.raises(ValueError, match="run_dir=.*LEARN_DIR"):
        GlobalModel(OnlineConfig(learn_dir=tmp_path), args)


def _grads_message(model: GlobalModel, value: float, obs_rows: int = 0,
                   version: int | None = None) -> wire.Message:
    tensors = {f"policy/{n}": np.full(tuple(p.shape), value, np.float32)
               for n, p in model.policy.named_parameters()}
    assert model.icm is not None
    tensors |= {f"icm/{n}": np.zeros(tuple(p.shape), np.float32) for n, p in model.icm.named_parameters()}
    tensors["obs_batch"] = np.ones((obs_rows, OBS), np.float32)
    meta = {"callsign": "T", "version": model.updates if version is None else version, "steps": 5,
            "stats": {}}
    msg = wire.decode(wire.encode(wire.Kind.GRADS, meta, tensors))
    assert model.check_grads(msg) == ""
    return msg


def _moved(model: GlobalModel, msg: wire.Message) -> dict[str, torch.Tensor]:
    before = {n: p.detach().clone() for n, p in model.policy.named_parameters()}
    model.apply(msg)
    return {n: p.detach() - before[n] for n, p in model.policy.named_parameters()}


@pytest.mark.parametrize("kind", ["adam", "rmsprop"])
def test_online_actor_lr_scale_reaches_the_learners_optimiser(tmp_path: Path, kind: str) -> None:
    moves = []
    for scale in (1.0, 0.1):
        torch.manual_seed(0)
        model = _model(tmp_path / str(scale), actor_lr_scale=scale, optimiser=kind)
        assert model.policy_opt.lr_scales == actor_lr_scales(model.policy, scale)
        moves.append(_moved(model, _grads_message(model, 0.01)))
    full, slow = moves
    for name in full:
        ratio = 0.1 if name.startswith(("actor.", "log_std")) else 1.0
        assert torch.allclose(slow[name], ratio * full[name], rtol=1e-4, atol=1e-7), name
        assert full[name].abs().sum() > 0, name


def test_online_critic_warmup_freezes_the_actor_on_the_learner(tmp_path: Path) -> None:
    torch.manual_seed(0)
    model = _model(tmp_path, critic_warmup_updates=2)
    for update in range(3):
        assert model.warming_up == (update < 2)
        moved = _moved(model, _grads_message(model, 0.01))  # a client that sends actor gradients anyway
        for name, delta in moved.items():
            is_actor = name.startswith(("actor.", "log_std"))
            assert bool(delta.abs().sum() > 0) == (not is_actor or update >= 2), (update, name)
    assert model.updates == 3
    # a gradient computed during the warm-up that arrives after it is still critic-only
    late = _moved(model, _grads_message(model, 0.01, version=1))
    assert all((d.abs().sum() > 0) != n.startswith(("actor.", "log_std")) for n, d in late.items())


def test_online_reward_scale_is_sent_and_rescales_a_warm_start_critic(tmp_path: Path) -> None:
    from agents.rl.a3c import save_warm_start
    from agents.rl.networks import ActorCritic, NetworkConfig

    torch.manual_seed(0)
    net = ActorCritic(NetworkConfig(OBS, ACT, (16,)))
    path = save_warm_start(tmp_path / "bc.pt", net, {"what": "test"})
    obs = torch.randn(6, OBS)
    args = Args(mode="a3c-icm", hidden=(16,), run_dir=str(tmp_path / "learn"), tensorboard=False,
                reward_scale=0.05)
    model = GlobalModel(OnlineConfig(learn_dir=tmp_path / "learn", obs_dim=OBS, init=str(path)), args)
    assert model.start.startswith("tracker policy") and model.config_doc()["reward_scale"] == 0.05
    assert torch.allclose(model.policy.value(obs), 0.05 * net.value(obs), atol=1e-6)
    assert torch.equal(model.policy.mean_action(obs), net.mean_action(obs))


@pytest.mark.parametrize("frozen", [False, True])
def test_online_freeze_obs_norm_keeps_the_statistics(tmp_path: Path, frozen: bool) -> None:
    model = _model(tmp_path, freeze_obs_norm=frozen)
    model.apply(_grads_message(model, 0.0, obs_rows=7))
    assert float(model.policy.obs_norm.count) == (0.0 if frozen else 7.0)


def test_online_learner_command_line_builds_the_args(tmp_path: Path) -> None:
    from agents.rl.a3c.online.learner import _parser, online_args

    ns = _parser().parse_args(["--learn-dir", str(tmp_path), "--reward-scale", "0.05", "--actor-lr-scale",
                               "0.1", "--critic-warmup-updates", "30", "--t-max", "7", "--mode", "a3c"])
    args = online_args(ns)
    assert (args.reward_scale, args.actor_lr_scale, args.critic_warmup_updates, args.t_max, args.mode) == (
        0.05, 0.1, 30, 7, "a3c")
    assert args.run_dir == str(tmp_path) and not args.freeze_obs_norm
    GlobalModel(OnlineConfig(learn_dir=tmp_path), args)  # nothing refused
