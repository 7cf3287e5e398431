"""What the from-scratch A3C settings add: return-based reward scaling, progress lines, the recipe's
configuration, and a final checkpoint when an A3C run is stopped by a signal."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from agents.rl.a3c import Args, Learner
from agents.rl.a3c.losses import ActorCriticLoss, action_bound_loss, actor_critic_loss
from agents.rl.checkpoints import load_checkpoint
from agents.rl.networks import ActorCritic, NetworkConfig
from agents.rl.recipes import trackers
from agents.rl.return_norm import ReturnStats, ReturnTracker
from agents.rl.rollout import RolloutStorage
from tests.agents.test_a3c import point_env  # the cheap env of the A3C tests
from tests.procfs import alive, child_of


def test_return_stats_fold_batches_to_the_variance_of_all_values() -> None:
    rng = np.random.default_rng(0)
    parts = [rng.normal(3.0, 5.0, n) for n in (7, 1, 40)]
    stats = ReturnStats()
    assert stats.std == 1.0  # nothing seen: rewards pass unscaled
    for p in parts:
        stats.fold(p)
    allv = np.concatenate(parts)
    assert float(stats.count) == len(allv)
    assert float(stats.mean) == pytest.approx(allv.mean())
    assert stats.std == pytest.approx(allv.std(), rel=1e-9)
    np.testing.assert_allclose(stats.scale(np.array([allv.std(), -1e6])), [1.0, -10.0], rtol=1e-6)
    with pytest.raises(ValueError, match="non-finite"):
        stats.fold(np.array([1.0, np.nan]))
    assert float(stats.count) == len(allv)  # the bad batch changed nothing


def test_return_tracker_discounts_per_agent_and_restarts_finished_ones() -> None:
    tr = ReturnTracker(2, gamma=0.5)
    seen = tr.step(np.array([1.0, 2.0]), np.array([True, True]), np.array([False, False]))
    np.testing.assert_allclose(seen, [1.0, 2.0])
    seen = tr.step(np.array([1.0, 2.0]), np.array([True, True]), np.array([False, True]))
    np.testing.assert_allclose(seen, [1.5, 3.0])  # both returned, then agent 1 restarts
    seen = tr.step(np.array([4.0, 1.0]), np.array([False, True]), np.array([False, False]))
    np.testing.assert_allclose(seen, [1.0])  # agent 0 not flying: unchanged and not reported
    np.testing.assert_allclose(tr.returns, [1.5, 1.0])
    with pytest.raises(ValueError, match="gamma"):
        ReturnTracker(1, gamma=0.0)


def test_dividing_by_the_return_std_is_a_reward_scale_of_its_inverse() -> None:
    torch.manual_seed(0)
    net = ActorCritic(NetworkConfig(3, 2, (8,)))
    rng = np.random.default_rng(1)
    st = RolloutStorage(6, 2, (3,), (2,))
    for _ in range(6):
        st.add(rng.normal(size=(2, 3)).astype(np.float32), rng.normal(size=(2, 2)).astype(np.float32),
               np.zeros(2, np.float32), rng.normal(size=2).astype(np.float32),
               rng.normal(size=2).astype(np.float32), np.zeros(2, bool), np.zeros(2, bool))
    active = np.ones((6, 2), bool)
    r_int = np.zeros((6, 2), np.float32)
    last = rng.normal(size=(2, 3)).astype(np.float32)

    def loss(reward_scale: float, return_std: float = 1.0) -> ActorCriticLoss:
        return actor_critic_loss(net, st, active, r_int, last, gamma=0.9, gae_lambda=0.95, value_coef=0.5,
                                 entropy_coef=0.0, icm_beta=0.0, reward_scale=reward_scale, critic_only=False,
                                 return_std=return_std)

    by_std, by_scale, plain = loss(1.0, return_std=4.0), loss(0.25), loss(1.0)
    assert float(by_std.loss.detach()) == pytest.approx(float(by_scale.loss.detach()), rel=1e-6)
    assert float(by_std.value_loss.detach()) != pytest.approx(float(plain.value_loss.detach()), rel=1e-3)


def test_the_action_bound_loss_is_zero_inside_the_box_and_pulls_a_mean_outside_it_back() -> None:
    mean = torch.tensor([[0.5, -0.99], [1.5, -3.0], [2.0, 0.0]], requires_grad=True)
    mask = torch.tensor([1.0, 1.0, 0.0])  # the third row is not flying: it costs nothing
    loss = action_bound_loss(mean, mask)
    assert float(loss) == pytest.approx((0.5**2 + 2.0**2) / 2)
    loss.backward()
    assert mean.grad is not None
    grad = mean.grad.tolist()
    assert grad[0] == [0.0, 0.0] and grad[2] == [0.0, 0.0]
    # gradient descent moves 1.5 down and -3.0 up: both back towards the box
    assert grad[1][0] > 0.0 and grad[1][1] < 0.0


def test_the_bound_coefficient_adds_the_bound_loss_of_the_actor_means_to_the_a3c_loss() -> None:
    torch.manual_seed(0)
    net = ActorCritic(NetworkConfig(3, 2, (8,)))
    with torch.no_grad():  # an actor whose means sit far outside the box
        net.actor[-1].bias.fill_(4.0)
    rng = np.random.default_rng(1)
    st = RolloutStorage(4, 2, (3,), (2,))
    for _ in range(4):
        st.add(rng.normal(size=(2, 3)).astype(np.float32), rng.normal(size=(2, 2)).astype(np.float32),
               np.zeros(2, np.float32), rng.normal(size=2).astype(np.float32),
               rng.normal(size=2).astype(np.float32), np.zeros(2, bool), np.zeros(2, bool))
    active = np.ones((4, 2), bool)
    last = rng.normal(size=(2, 3)).astype(np.float32)

    def loss(bound_coef: float, critic_only: bool = False) -> float:
        return float(actor_critic_loss(net, st, active, np.zeros((4, 2), np.float32),
                                       last, gamma=0.9, gae_lambda=0.95,
                                       value_coef=0.5, entropy_coef=0.0, icm_beta=0.0, reward_scale=1.0,
                                       critic_only=critic_only, bound_coef=bound_coef).loss.detach())

    with torch.no_grad():
        means = net.actor(net.obs_norm(torch.from_numpy(st.obs.reshape(-1, 3))))
    expected = float(action_bound_loss(means, torch.ones(8)))
    assert expected > 2.0  # every mean is about 3 outside the box
    assert loss(2.0) - loss(0.0) == pytest.approx(2.0 * expected, rel=1e-5)
    assert loss(2.0, critic_only=True) == loss(0.0, critic_only=True)  # the warm-up leaves the actor alone
    with pytest.raises(ValueError, match="action_bound_coef"):
        Args(action_bound_coef=-1.0)


def test_a3c_run_with_return_normalisation_shares_checkpoints_and_resumes_the_statistics(
        tmp_path: Path) -> None:
    args = Args(mode="a3c", workers=2, t_max=5, total_env_steps=200, run_dir=str(tmp_path),
                tensorboard=False, hidden=(16,), seed=2, return_normalization=True, progress_every_s=0.0)
    learner = Learner(args, point_env)
    result = learner.run()
    stats = learner.g.return_stats
    assert stats is not None
    # one agent per PointEnv: every step of every completed rollout was folded, by both workers
    assert 0 < float(stats.count) <= result.env_steps
    assert float(stats.count) % args.t_max == 0
    assert stats.std != 1.0
    line = learner.progress_line(12.0)
    assert f"env steps {result.env_steps}" in line and "slot distance" in line and "return std" in line
    saved = load_checkpoint(tmp_path / "checkpoint.pt").model_state
    assert float(saved["return_stats.count"]) == float(stats.count)
    resumed = Learner(Args(**{**args.__dict__, "resume": True}), point_env)
    assert resumed.g.return_stats is not None
    assert float(resumed.g.return_stats.var) == float(stats.var)


def test_the_recipe_from_scratch_settings_reach_args_and_each_flag_overrides_them() -> None:
    opts = trackers.parse(["--from-scratch", "--mode", "a3c", "--t-max", "48"])
    assert trackers.parse(trackers.command(opts).split()[3:]) == opts
    args = trackers.a3c_args(opts, Args(mode="a3c"), None)
    assert (args.gae_lambda, args.t_max, args.return_normalization, args.reward_scale) == (
        0.95, 48, True, 1.0)
    assert (args.hyper.entropy_coefficient, args.hyper.gradient_clipping_norm) == (0.0, 0.5)
    assert (args.learning_rate, args.log_std_init, args.action_bound_coef, args.lr_anneal) == (
        7e-4, -1.0, 1.0, True)
    own = trackers.a3c_args(trackers.parse(["--from-scratch", "--learning-rate", "1e-3",
                                            "--action-bound-coef", "0"]), Args(mode="a3c"), None)
    assert (own.learning_rate, own.action_bound_coef) == (1e-3, 0.0)
    classic = trackers.a3c_args(trackers.parse([]), Args(), None)
    assert (classic.gae_lambda, classic.t_max, classic.return_normalization, classic.reward_scale) == (
        1.0, 20, False, 0.05)
    assert (classic.learning_rate, classic.action_bound_coef, classic.lr_anneal) == (Args.learning_rate, 0.0,
                                                                                      False)
    assert classic.hyper == Args().hyper
    with pytest.raises(ValueError, match="longer than the rollout"):
        trackers.TrackerOptions(reward_mode="delayed", delay_steps=60, t_max=64)


A3C_TRAINER = textwrap.dedent("""
    import sys
    sys.path.insert(0, {root!r})
    from tests.agents.test_a3c import point_env
    from agents.rl.a3c import Args, Learner
    from agents.rl.run_guard import guarded

    @guarded("a3c trainer")
    def main():
        args = Args(mode="a3c", workers=2, t_max=5, total_env_steps=10**9, max_seconds=600.0,
                    run_dir={run_dir!r}, hidden=(16,), checkpoint_every_s=10**6, progress_every_s=0.5,
                    return_normalization=True)
        Learner(args, point_env).run()
        return 0

    if __name__ == "__main__":  # spawned workers import this file again
        sys.exit(main())
""")


def _start_trainer(tmp_path: Path, run_dir: Path, stderr: int) -> subprocess.Popen[str]:
    """``A3C_TRAINER`` in its own interpreter, its progress lines on a pipe."""
    script = tmp_path / "trainer.py"
    script.write_text(A3C_TRAINER.format(root=str(Path(__file__).parents[2]), run_dir=str(run_dir)))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).parents[2]), *sys.path])}
    return subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, stderr=stderr, text=True,
                            env=env)


def _wait_until_stepping(proc: subprocess.Popen[str]) -> None:
    """Read progress lines until one shows the workers stepping."""
    assert proc.stdout is not None
    deadline = time.monotonic() + 120
    while True:
        line = proc.stdout.readline()
        assert line and time.monotonic() < deadline, line
        if "env steps" in line and not line.split("env steps ")[1].startswith("0 "):
            return


def _workers_of(pid: int) -> list[int]:
    """The A3C worker processes (spawned interpreters) that are children of ``pid``."""
    return [int(p) for p in os.listdir("/proc") if p.isdigit() and child_of(int(p), pid)
            and "spawn_main" in Path(f"/proc/{p}/cmdline").read_text(errors="replace")]


@pytest.mark.process
def test_sigterm_stops_an_a3c_run_with_a_final_checkpoint(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    proc = _start_trainer(tmp_path, run_dir, stderr=subprocess.PIPE)
    ckpt = run_dir / "checkpoint.pt"
    try:
        _wait_until_stepping(proc)
        assert not ckpt.exists()  # checkpoints only at the end (checkpoint_every_s is huge)
        workers = _workers_of(proc.pid)  # before the stop: once the learner is reaped they are orphans
        assert len(workers) == 2
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=90)
    finally:
        proc.kill()
    assert proc.returncode == 128 + signal.SIGTERM, err
    last = json.loads(out.strip().splitlines()[-1])
    assert last["stopped"] == "SIGTERM" and last["checkpoint"] == str(ckpt)
    ck = load_checkpoint(ckpt)
    assert ck.step == last["step"] > 0
    assert float(ck.model_state["return_stats.count"]) > 0
    assert "Traceback" not in err
    deadline = time.monotonic() + 30  # a deadline for a busy machine
    while survivors := [w for w in workers if alive(w)]:
        assert time.monotonic() < deadline, f"workers {survivors} outlived their stopped learner"
        time.sleep(0.1)


@pytest.mark.process
def test_workers_die_with_a_learner_killed_without_warning(tmp_path: Path) -> None:
    proc = _start_trainer(tmp_path, tmp_path / "run", stderr=subprocess.DEVNULL)
    try:
        _wait_until_stepping(proc)
        workers = _workers_of(proc.pid)
        assert len(workers) == 2
        proc.kill()  # SIGKILL: the learner runs no shutdown code at all
        proc.wait(timeout=10)
    finally:
        proc.kill()
    deadline = time.monotonic() + 20
    while survivors := [w for w in workers if alive(w)]:
        assert time.monotonic() < deadline, f"workers {survivors} outlived their killed learner"
        time.sleep(0.1)
