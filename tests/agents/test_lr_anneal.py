"""``Args.lr_anneal``: the actor-critic's learning rate decays linearly to 0 over whichever budget ends
the run; the embedded workers apply (and report) the decayed rate; the Ray backend's workers anneal
on the learner's clock; the online learner, which has no budget, refuses it by name; the tracker
recipe and ``testbed train trackers`` carry it through."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
import torch

from agents.rl.a3c import Args, Learner
from agents.rl.a3c.gradient_worker import GradientWorker, apply_packet, make_task
from agents.rl.a3c.messages import UpdateReport
from agents.rl.a3c.online.model import GlobalModel, OnlineConfig
from agents.rl.a3c.shared import build_shared
from agents.rl.recipes import trackers
from tests.agents.test_a3c import point_env
from tests.agents.test_a3c_gradient_worker import two_points


def test_the_rate_is_constant_unless_annealed_and_follows_the_budget_that_binds() -> None:
    const = Args(learning_rate=1e-3, total_env_steps=1000, max_seconds=100.0)
    assert const.policy_learning_rate(900, 90.0) == 1e-3
    a = Args(learning_rate=1e-3, total_env_steps=1000, max_seconds=100.0, lr_anneal=True)
    assert a.policy_learning_rate(0, 0.0) == pytest.approx(1e-3)
    assert a.policy_learning_rate(250, 10.0) == pytest.approx(0.75e-3)  # the step budget binds
    assert a.policy_learning_rate(100, 60.0) == pytest.approx(0.40e-3)  # the time budget binds
    assert a.policy_learning_rate(1200, 0.0) == 0.0  # past the budget: 0, never negative
    assert a.policy_learning_rate(-5, -1.0) == pytest.approx(1e-3)  # never above the configured rate
    with pytest.raises(ValueError, match="lr_anneal needs"):
        Args(lr_anneal=True, max_seconds=0.0)


class _Recording(Learner):
    """A learner that keeps every update report it receives."""

    def __init__(self, *a: object, **kw: object) -> None:
        super().__init__(*a, **kw)  # type: ignore[arg-type]
        self.reports: list[UpdateReport] = []

    def _count(self, u: UpdateReport) -> None:
        self.reports.append(u)
        super()._count(u)


def _rates(tmp_path: Path, anneal: bool) -> list[tuple[int, float, float]]:
    """(env steps, actor rate, critic rate) of every update a short embedded run applied. One worker:
    no other worker's steps fall between the step count its rate is read at and its report's."""
    args = Args(mode="a3c", workers=1, t_max=5, total_env_steps=400, run_dir=str(tmp_path), tensorboard=False,
                hidden=(16,), seed=4, learning_rate=1e-2, actor_lr_scale=0.5, lr_anneal=anneal,
                progress_every_s=0.0)
    learner = _Recording(args, point_env)
    learner.run()
    return [(u.env_steps, dict(u.learning_rates)["actor"], dict(u.learning_rates)["critic"])
            for u in learner.reports]


def test_embedded_workers_apply_the_decayed_rate_and_a_constant_one_without_it(tmp_path: Path) -> None:
    flat = _rates(tmp_path / "flat", anneal=False)
    assert len(flat) == 80 and {(actor, critic) for _, actor, critic in flat} == {(5e-3, 1e-2)}
    annealed = _rates(tmp_path / "annealed", anneal=True)
    assert [steps for steps, _, _ in annealed] == list(range(5, 401, 5))
    for steps, actor, critic in annealed:
        # the step budget binds (400 steps take far less than the default 1800 s): 1 - steps / 400
        assert critic == pytest.approx(1e-2 * (1 - steps / 400), abs=1e-12)
        assert actor == pytest.approx(0.5 * critic, abs=1e-12)  # the actor's scale on the decayed rate


def test_the_applied_rate_moves_the_weights_less_late_in_an_annealed_run(tmp_path: Path) -> None:
    """The optimiser really uses the rate it reports: with lr 0 an Adam update leaves the weights alone."""
    args = Args(mode="a3c", workers=1, t_max=5, total_env_steps=100, run_dir=str(tmp_path), tensorboard=False,
                hidden=(16,), seed=4, learning_rate=1e-2, lr_anneal=True, progress_every_s=0.0)
    learner = Learner(args, point_env)
    opt = learner.g.policy_opt
    before = [p.detach().clone() for p in opt.params]
    grads = [torch.ones_like(p) for p in opt.params]
    opt.apply(grads, lr=args.policy_learning_rate(args.total_env_steps, 0.0))
    assert all(torch.equal(b, p.detach()) for b, p in zip(before, opt.params, strict=True))
    opt.apply(grads, lr=args.policy_learning_rate(0, 0.0))
    assert any(not torch.equal(b, p.detach()) for b, p in zip(before, opt.params, strict=True))


def test_the_online_learner_refuses_it_by_name(tmp_path: Path) -> None:
    args = Args(mode="a3c", hidden=(8,), t_max=5, run_dir=str(tmp_path), tensorboard=False, lr_anneal=True)
    with pytest.raises(ValueError, match="lr_anneal=True: the online learner has no budget"):
        GlobalModel(OnlineConfig(learn_dir=tmp_path, obs_dim=3, act_dim=2), args)


@pytest.mark.parametrize("elapsed_s", [0.0, 60.0])
def test_the_ray_workers_anneal_on_the_learners_clock_and_the_learner_applies_their_rate(
        elapsed_s: float) -> None:
    """The Ray backend's worker half computes the rate from the task's step count and the learner's
    clock (a worker restarted late in the run starts at the run's rate, not the configured one); the
    learner applies the rate the worker reported."""
    args = Args(mode="a3c", workers=1, t_max=6, hidden=(16,), seed=5, tensorboard=False, learning_rate=1e-2,
                lr_anneal=True, total_env_steps=10**6, max_seconds=100.0)
    g = build_shared(args, 2, 1, args.hyper)
    start = [p.detach().clone() for p in g.policy_opt.params]
    for attempt in range(2):  # a fresh worker each time: the restart case
        worker, task = GradientWorker(0, args, two_points), make_task(g, elapsed_s)
        t0 = time.monotonic()
        packet = worker.compute(task)
        took_s = time.monotonic() - t0
        assert packet.policy_lr is not None
        # the time budget binds (6 steps of 10**6): the rate is the learner's clock's, read during compute
        latest, earliest = 1e-2 * (1 - (elapsed_s + took_s) / 100.0), 1e-2 * (1 - elapsed_s / 100.0)
        assert latest <= packet.policy_lr <= earliest, (attempt, took_s)
        (report,) = [m for m in apply_packet(g, packet, args.freeze_obs_norm) if isinstance(m, UpdateReport)]
        assert dict(report.learning_rates)["critic"] == packet.policy_lr
    moved = max(float((p.detach() - b).abs().max()) for p, b in zip(g.policy_opt.params, start, strict=True))
    # each of Adam's first steps moves a weight by about the rate (by exactly it, the first): two steps
    # at the reported rate, not at the configured 1e-2 (at 60 s that would be 5x the rate)
    rate = 1e-2 * (1 - elapsed_s / 100.0)
    assert 0.99 * rate <= moved <= 2.5 * rate


def test_the_recipe_anneals_from_scratch_unless_told_not_to_and_its_commands_round_trip() -> None:
    def anneals(argv: list[str]) -> bool:
        opts = trackers.parse(argv)
        assert trackers.parse(trackers.command(opts).split()[3:]) == opts
        return trackers.a3c_args(opts, Args(mode="a3c"), None).lr_anneal

    assert anneals(["--mode", "a3c", "--from-scratch"])  # part of FROM_SCRATCH
    assert not anneals(["--mode", "a3c", "--from-scratch", "--no-lr-anneal"])
    assert "--no-lr-anneal" in trackers.command(trackers.parse(["--from-scratch", "--no-lr-anneal"]))
    assert not anneals(["--mode", "a3c"])  # CLASSIC: constant
    assert anneals(["--mode", "a3c", "--lr-anneal"])
    assert anneals(["--mode", "a3c", "--from-scratch", "--lr-anneal"])  # the shipped card's command
