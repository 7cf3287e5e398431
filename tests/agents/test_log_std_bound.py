"""``Args.log_std_max``: the policy's log-std stays at or under its bound in every learner that applies
updates (embedded workers, the Ray backend's learner half, the online learner), and only where it
is set; the tracker recipe carries it through."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from agents.rl.a3c import Args, Learner
from agents.rl.a3c.gradient_worker import GradientWorker, apply_packet, make_task
from agents.rl.a3c.online import wire
from agents.rl.a3c.online.model import GlobalModel, OnlineConfig
from agents.rl.a3c.shared import build_shared
from agents.rl.networks import ActorCritic, FastActor, NetworkConfig, bound_log_std_
from agents.rl.recipes import trackers
from agents.rl.srcw import Hyperparams
from tests.agents.test_a3c import TwoPoints, point_env

# An entropy bonus this large outweighs the policy gradient on the log-std, so every update widens the
# noise; with a learning rate of 1e-2 a few dozen updates carry it well past a bound 0.1 above its start.
WIDENING = Hyperparams(entropy_coefficient=5.0, gradient_clipping_norm=40.0, rollout_length=5)
START, BOUND = -0.6, -0.5


def test_the_projection_works_in_place_and_none_leaves_the_log_std_alone() -> None:
    net = ActorCritic(NetworkConfig(3, 2, (8,), log_std_init=0.0))
    fast = FastActor(net, seed=0)  # reads the log-std through a numpy view
    with torch.no_grad():
        net.log_std.copy_(torch.tensor([0.3, -2.0]))
    bound_log_std_(net, None)
    assert net.log_std.tolist() == pytest.approx([0.3, -2.0])
    bound_log_std_(net, -0.5)
    assert net.log_std.tolist() == pytest.approx([-0.5, -2.0])  # only the component above moved
    assert fast._log_std.tolist() == pytest.approx([-0.5, -2.0])  # the same storage, still shared
    with pytest.raises(ValueError, match="log_std_max"):
        Args(log_std_max=math.nan)


def _run(tmp_path: Path, log_std_max: float | None) -> np.ndarray:
    args = Args(mode="a3c", workers=2, t_max=5, total_env_steps=600, run_dir=str(tmp_path), tensorboard=False,
                hidden=(16,), seed=3, learning_rate=1e-2, log_std_init=START, hyper=WIDENING,
                log_std_max=log_std_max, progress_every_s=0.0)
    learner = Learner(args, point_env)
    learner.run()
    return learner.g.policy.log_std.detach().numpy().copy()


def test_embedded_workers_keep_the_log_std_under_the_bound_that_an_unbounded_run_passes(
        tmp_path: Path) -> None:
    free = _run(tmp_path / "free", None)
    bounded = _run(tmp_path / "bounded", BOUND)
    assert free.max() > BOUND + 0.1  # the entropy bonus alone widens the noise past the bound
    assert bounded.max() <= BOUND + 1e-6
    assert bounded.max() == pytest.approx(BOUND, abs=1e-6)  # pressed against it, not merely under


def test_the_ray_learner_half_projects_after_applying_a_packet() -> None:
    args = Args(mode="a3c", workers=1, t_max=5, hidden=(16,), seed=5, tensorboard=False, learning_rate=1e-2,
                log_std_init=BOUND, hyper=WIDENING, log_std_max=BOUND)
    torch.manual_seed(args.seed)
    free, bounded = build_shared(args, 2, 1, args.hyper), build_shared(args, 2, 1, args.hyper)
    bounded.policy.load_state_dict(free.policy.state_dict())
    worker = GradientWorker(0, args, lambda worker_id, seed: TwoPoints())
    packet = worker.compute(make_task(free))
    apply_packet(free, packet, args.freeze_obs_norm)
    apply_packet(bounded, packet, args.freeze_obs_norm, args.log_std_max)
    assert float(free.policy.log_std.detach().max()) > BOUND  # the same packet moved the unbounded one up
    assert float(bounded.policy.log_std.detach().max()) == pytest.approx(BOUND, abs=1e-7)


def _online(tmp_path: Path, log_std_max: float | None) -> GlobalModel:
    args = Args(mode="a3c", hidden=(8,), t_max=5, run_dir=str(tmp_path), tensorboard=False,
                log_std_init=BOUND, learning_rate=1e-2, log_std_max=log_std_max)
    return GlobalModel(OnlineConfig(learn_dir=tmp_path, obs_dim=3, act_dim=2), args)


def test_the_online_learner_projects_after_every_update(tmp_path: Path) -> None:
    tops = []
    for name, bound in (("free", None), ("bounded", BOUND)):
        model = _online(tmp_path / name, bound)
        # a gradient of -1 on every parameter: descent raises the log-std
        tensors = {f"policy/{n}": np.full(tuple(p.shape), -1.0, np.float32)
                   for n, p in model.policy.named_parameters()}
        for _ in range(5):
            meta = {"callsign": "T", "version": model.updates, "steps": 5, "stats": {}}
            msg = wire.decode(wire.encode(wire.Kind.GRADS, meta, tensors))
            assert model.check_grads(msg) == ""
            model.apply(msg)
        tops.append(float(model.policy.log_std.detach().max()))
    assert tops[0] > BOUND + 0.01
    assert tops[1] == pytest.approx(BOUND, abs=1e-7)


def test_the_recipe_passes_the_bound_to_args() -> None:
    opts = trackers.parse(["--from-scratch", "--mode", "a3c-icm-srcw", "--log-std-max", "-0.5"])
    assert trackers.parse(trackers.command(opts).split()[3:]) == opts
    assert trackers.a3c_args(opts, Args(), None).log_std_max == -0.5
    assert trackers.a3c_args(trackers.parse(["--from-scratch"]), Args(), None).log_std_max is None
