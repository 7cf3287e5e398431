"""A3C for the trackers (Mnih et al. 2016), with the ICM and SRCW, over torch.multiprocessing.

Read top to bottom: ``Args`` (every hyperparameter, documented), the worker loop (collect ``t_max``
steps, n-step returns, gradients applied asynchronously to the global networks, re-synchronise),
and the learner ``train`` that starts the workers, logs, tunes with SRCW, checkpoints and stops.
Supporting parts live beside it: ``a3c_swarm_view`` (one worker's environment as N
parameter-shared agents), ``a3c_global`` (the shared global state and its checkpoints),
``a3c_procs`` (the worker process's entry point and shutdown), ``a3c_logging`` (TensorBoard
scalars, SRCW's episode metrics), ``a3c_env`` (the trackers' ``SwarmEnv`` per worker) and
``policy_io`` (shipping and loading tracker policies); their public names are re-exported here.

Process model. Workers are started with the **spawn** method: each is a fresh interpreter, which is
what a process that goes on to start JSBSim servers and open sockets needs (forking a parent that
holds torch's thread pool can deadlock) and what works the same on every OS. The global actor-critic
and ICM live in shared memory; each worker keeps a local copy, computes gradients on it and hands
them to a shared optimiser (``agents.rl.shared_optim``: Adam with shared moments *and* shared step
count, or RMSprop). A worker that raises sends ``WorkerFailed`` (its id and traceback); one that
dies without a word is noticed by its exit code. Either way the learner **stops the run cleanly**
(signals the others, waits for them to close their environments, writes a final checkpoint) and
``train`` raises ``WorkerError`` with the report. We stop rather than restart: a restarted worker
would hide a bug in the environment or the maths, and the checkpoint makes ``--resume`` one command.

Swarm parameter sharing: a worker's environment may be a PettingZoo ``ParallelEnv`` (one target and
N trackers); every tracker acts with the same global policy, and every tracker's transitions are
rows of the same rollout. A Gymnasium env is the one-agent case.
"""

from __future__ import annotations

import functools
import logging
import math
import os
import queue as queue_mod
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
import torch.multiprocessing as mp
from torch import nn

from agents.rl.a3c.agents_view import SLOT_DISTANCE_KEYS, AgentsView, EnvFactory, EpisodeTally, StepResult
from agents.rl.a3c.envs import SwarmSpec, make_swarm_env, swarm_config
from agents.rl.a3c.messages import (
    EpisodeReport,
    UpdateReport,
    WorkerError,
    WorkerFailed,
    WorkerFinished,
    WorkerMessage,
    WorkerStarted,
)
from agents.rl.a3c.metrics import episode_metrics, log_episode, log_srcw_change, log_update
from agents.rl.a3c.policy_files import json_safe, load_tracker_policy, save_tracker_policy, save_warm_start
from agents.rl.a3c.procs import died_silently, queue_may_hold, stop_workers, worker_main
from agents.rl.a3c.shared import (
    Shared,
    TrainResult,
    build_shared,
    probe_spaces,
    resume_run,
    save_run,
    scale_value_head,
    warm_start,
)
from agents.rl.icm import ICM, CuriosityReward, ICMConfig
from agents.rl.networks import ActorCritic, FastActor, clip_action
from agents.rl.rollout import RolloutStorage
from agents.rl.srcw import SRCW, Hyperparams, SRCWRanges, SRCWThresholds

__all__ = [
    "SLOT_DISTANCE_KEYS", "AgentsView", "Args", "EnvFactory", "Learner", "Mode", "Shared", "StepResult",
    "SwarmSpec", "TrainResult", "Worker", "WorkerError", "build_shared", "json_safe", "load_tracker_policy",
    "make_swarm_env", "probe_spaces", "save_tracker_policy", "save_warm_start", "swarm_config", "train",
    "train_with_spec", "update_loss",
]

log = logging.getLogger(__name__)

Mode = Literal["a3c", "a3c-icm", "a3c-icm-srcw"]


@dataclass(frozen=True)
class Args:
    """Every A3C-ICM-SRCW setting. Defaults: ``shared/reference`` section 5 unless said otherwise."""

    mode: Mode = "a3c-icm-srcw"
    """Plain A3C, A3C with a fixed-hyperparameter ICM, or A3C-ICM tuned online by SRCW."""
    seed: int = 1
    """Seeds torch in the learner and ``seed * 1000 + worker_id`` in each worker and its env."""
    workers: int = 2
    """Asynchronous worker processes (this machine has 2 cores; more only interleave)."""
    t_max: int = 20
    """Rollout length per update, steps of the worker's environment (A3C and noreward-rl: 20)."""
    gamma: float = 0.99
    """Discount factor."""
    gae_lambda: float = 1.0
    """1.0 gives A3C's bootstrapped n-step return A = R - V(s); below 1 is GAE."""
    value_coef: float = 0.5
    """Weight of the critic loss 0.5 * (R - V)^2."""
    learning_rate: float = 3e-4
    """Actor-critic learning rate. The references use 1e-4 with 16-20 workers; with 2 we take 3e-4."""
    optimiser: Literal["adam", "rmsprop"] = "adam"
    """Shared optimiser for the actor-critic (the ICM always uses shared Adam)."""
    hidden: tuple[int, ...] = (64, 64)
    """Actor and critic MLP widths (``agents.rl.networks``)."""
    log_std_init: float = -0.5
    """Initial Gaussian log-std of the policy."""
    icm: ICMConfig = field(default_factory=ICMConfig)
    """Shape and loss weights of the curiosity module (unused in plain A3C)."""
    hyper: Hyperparams = field(default_factory=Hyperparams)
    """icm_beta, entropy coefficient, clip norm, ICM lr: fixed values (modes a3c, a3c-icm); with SRCW
    the tuner's random start in ``srcw_ranges`` replaces them. Plain A3C ignores icm_beta."""
    srcw_ranges: SRCWRanges = field(default_factory=SRCWRanges)
    """SRCW search ranges (our reading of the paper's Table 1)."""
    srcw_thresholds: SRCWThresholds = field(default_factory=SRCWThresholds)
    """SRCW rule thresholds."""
    total_env_steps: int = 20_000
    """Stop when the workers together have taken this many environment steps."""
    max_seconds: float = 1800.0
    """...or after this much wall-clock time (issue 5: at most 30 minutes of training)."""
    run_dir: str = "runs/trackers"
    """TensorBoard events, checkpoint.pt and checkpoint.json go here."""
    checkpoint_every_s: float = 60.0
    """Seconds between checkpoints (one more is always written at the end)."""
    stop_grace_s: float = 15.0
    """Once the run is stopping (budget, time limit, a failed worker), seconds the learner waits for
    every worker to finish before it ends the run and terminates the rest. A worker that died while
    holding the message queue's lock can leave another unable to report or exit."""
    resume: bool = False
    """Continue from ``run_dir/checkpoint.pt``: networks, optimiser state, SRCW state, step count."""
    init_policy: str | None = None
    """Start the global actor-critic from this tracker policy file (a warm start; ignored on resume)."""
    reward_scale: float = 1.0
    """Multiplies every reward (extrinsic + icm_beta * intrinsic) before the returns are formed. The
    dense tracker reward gives discounted returns of ~100; a critic regressing those has gradient
    norms of 15-740 (measured), which dominate the global clip norm the actor shares and which SRCW
    reads as instability. 0.05 brings returns to ~5. A warm-start critic's output is rescaled by
    the same factor (``a3c_global.scale_value_head``), so it stays exact."""
    critic_warmup_updates: int = 0
    """For this many global updates only the critic (and the ICM) learn; the actor is frozen. After a
    warm start the policy is good and the critic only roughly fitted (R^2 ~0.7 on demonstrations):
    policy gradients through its errors are noise that pulls the actor off the cloned law."""
    actor_lr_scale: float = 1.0
    """The actor's (and log-std's) learning rate is ``learning_rate * actor_lr_scale``; the critic
    keeps ``learning_rate``. Below 1 when fine-tuning: the critic has to move, the actor little."""
    freeze_obs_norm: bool = False
    """Keep the observation statistics fixed (fine-tuning a warm start: moving statistics would shift
    every input of a policy that was fitted to the old ones)."""
    tensorboard: bool = True
    """Write TensorBoard events (off in the unit tests to save a second)."""

    def __post_init__(self) -> None:
        if self.workers < 1 or self.t_max < 1:
            raise ValueError("Args: workers and t_max must be >= 1")
        if not (self.reward_scale > 0.0 and self.actor_lr_scale > 0.0) or self.critic_warmup_updates < 0:
            raise ValueError("Args: reward_scale and actor_lr_scale must be > 0, critic_warmup_updates >= 0")
        if self.mode not in ("a3c", "a3c-icm", "a3c-icm-srcw"):
            raise ValueError(f"Args.mode must be a3c, a3c-icm or a3c-icm-srcw, got {self.mode!r}")

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON form for checkpoints and policy cards."""
        out: dict[str, Any] = json_safe(asdict(self))
        return out


# ---------------------------------------------------------------------------------------------------
# The worker loop
# ---------------------------------------------------------------------------------------------------
@dataclass
class _Rollout:
    storage: RolloutStorage
    next_obs: np.ndarray  # (T, N, obs_dim)
    active: np.ndarray  # (T, N) bool
    last_obs: np.ndarray  # (N, obs_dim)


def update_loss(policy_loss: torch.Tensor, value_loss: torch.Tensor, entropy: torch.Tensor,
                value_coef: float, entropy_coef: float, critic_only: bool) -> torch.Tensor:
    """The actor-critic loss of one update; ``critic_only`` (the critic warm-up) drops the actor terms,
    so the actor gets no gradient at all and the shared optimiser leaves it untouched."""
    if critic_only:
        return value_coef * value_loss
    return policy_loss + value_coef * value_loss - entropy_coef * entropy


class Worker:
    """One asynchronous actor-learner. ``run`` loops until the stop event or the step budget."""

    def __init__(self, worker_id: int, args: Args, view: AgentsView, shared: Shared,
                 out: Any) -> None:
        self.id, self.args, self.view, self.g, self.out = worker_id, args, view, shared, out
        self.local = ActorCritic(shared.policy.config)
        self.local_icm = ICM(view.obs_dim, view.act_dim, args.icm) if shared.icm is not None else None
        self.curiosity = CuriosityReward(args.icm)
        self.storage = RolloutStorage(args.t_max, view.n, (view.obs_dim,), (view.act_dim,))
        self.episode = 0
        self.local_steps = 0
        self.obs = view.reset(seed=args.seed * 1000 + worker_id)
        self.tally = EpisodeTally(view.n)
        self.actor = FastActor(self.local, seed=args.seed * 1000 + worker_id)  # numpy views of local
        self._policy_params = [p for p in self.local.parameters() if p.requires_grad]
        self._icm_params = [p for p in self.local_icm.parameters() if p.requires_grad] \
            if self.local_icm is not None else []
        self._sync_pairs = self._pairs(self.local, shared.policy)
        if self.local_icm is not None and shared.icm is not None:
            self._sync_pairs += self._pairs(self.local_icm, shared.icm)

    @staticmethod
    def _pairs(local: nn.Module, shared: nn.Module) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """(local tensor, shared tensor) for every parameter and buffer, in state-dict order."""
        mine, theirs = local.state_dict(keep_vars=True), shared.state_dict(keep_vars=True)
        if mine.keys() != theirs.keys():
            raise ValueError("worker: local and shared networks differ in shape")
        return [(mine[k].data, theirs[k].data) for k in mine]

    def run(self) -> None:
        """Collect, learn, repeat."""
        while not self.g.stop.is_set() and self.g.env_steps.value < self.args.total_env_steps:
            self._sync()
            hp = self.g.hyper.read()
            roll = self._collect()
            self._learn(roll, hp)

    def _sync(self) -> None:
        """Copy the shared weights (and normaliser statistics) into the local networks, in place, so
        ``self.actor``'s numpy views see them."""
        with torch.no_grad():
            for mine, theirs in self._sync_pairs:
                mine.copy_(theirs)

    def _collect(self) -> _Rollout:
        st, v = self.storage, self.view
        st.reset()
        next_obs = np.zeros((self.args.t_max, v.n, v.obs_dim), np.float32)
        active = np.zeros((self.args.t_max, v.n), bool)
        for t in range(self.args.t_max):
            action, logp, value = self.actor.act(self.obs)
            res = v.step(np.clip(action, -1.0, 1.0))
            final = None
            if res.truncated.any():  # bootstrap a time-limit cut from the pre-reset observation
                final = self.actor.value(res.obs)
            rewards = np.where(res.active, res.rewards, 0.0)
            dead = ~res.active  # inactive slots: a terminal no-op row, masked out of every loss
            st.add(self.obs, action, logp, value, rewards, res.terminated | dead, res.truncated, final)
            next_obs[t], active[t] = res.obs, res.active
            self._count_step(res)
            self.obs = res.obs
            if res.episode_over:
                self._end_episode()
        return _Rollout(st, next_obs, active, self.obs.copy())

    def _count_step(self, res: StepResult) -> None:
        self.local_steps += 1
        with self.g.env_steps.get_lock():
            self.g.env_steps.value += 1
        self.tally.add(res)

    def _end_episode(self) -> None:
        mean_d, within = self.tally.slot_stats()
        t = self.tally
        self.out.put(EpisodeReport(self.id, self.episode, int(self.g.env_steps.value), t.length,
                                   float(t.ext.mean()), float(t.int_.mean()), mean_d, within))
        self.episode += 1
        self.tally = EpisodeTally(self.view.n)
        self.obs = self.view.reset()

    def _intrinsic(self, roll: _Rollout) -> tuple[np.ndarray, torch.Tensor | None, float, float]:
        """r_int per row (T, N), the ICM loss to apply, and its inverse/forward parts."""
        t, n = roll.active.shape
        r_int = np.zeros((t, n), np.float32)
        if self.local_icm is None or not roll.active.any():
            return r_int, None, math.nan, math.nan
        mask = torch.from_numpy(roll.active.reshape(-1))
        d = self.view.obs_dim
        norm = self.local.obs_norm
        obs = norm(torch.from_numpy(roll.storage.obs.reshape(-1, d))[mask])
        nxt = norm(torch.from_numpy(roll.next_obs.reshape(-1, d))[mask])
        act = clip_action(torch.from_numpy(roll.storage.actions.reshape(-1, self.view.act_dim))[mask])
        out = self.local_icm(obs, act, nxt)
        flat = np.zeros(t * n, np.float32)
        flat[mask.numpy()] = self.curiosity(out.intrinsic_reward).numpy()
        r_int = flat.reshape(t, n)
        self.tally.int_ += r_int.sum(0)
        return r_int, out.loss, float(out.inverse_loss.detach()), float(out.forward_loss.detach())

    def _learn(self, roll: _Rollout, hp: Hyperparams) -> None:
        a, st = self.args, roll.storage
        r_int, icm_loss, inv_l, fwd_l = self._intrinsic(roll)
        ext_mean = float(st.rewards[roll.active].mean()) if roll.active.any() else 0.0
        st.rewards += hp.icm_beta * r_int
        st.rewards *= a.reward_scale
        last_v = self.actor.value(roll.last_obs)
        adv, ret = st.advantages_and_returns(last_v, gamma=a.gamma, gae_lambda=a.gae_lambda)
        m = torch.from_numpy(roll.active.reshape(-1)).float()
        denom = m.sum().clamp(min=1.0)
        obs = torch.from_numpy(st.obs.reshape(-1, self.view.obs_dim))
        logp, ent, v = self.local.evaluate(obs, torch.from_numpy(st.actions.reshape(-1, self.view.act_dim)))
        adv_t, ret_t = torch.from_numpy(adv.reshape(-1)), torch.from_numpy(ret.reshape(-1))
        policy_loss = -(logp * adv_t * m).sum() / denom
        value_loss = 0.5 * ((ret_t - v).pow(2) * m).sum() / denom
        entropy = (ent * m).sum() / denom
        warming = self.g.policy_opt.steps < a.critic_warmup_updates
        loss = update_loss(policy_loss, value_loss, entropy, a.value_coef, hp.entropy_coefficient, warming)
        # One backward pass for both losses: the ICM and the actor-critic share no parameter (the ICM
        # reads the policy's observation normaliser, buffers without gradients), so each network's
        # gradients are exactly those of its own loss; each is then clipped and applied on its own.
        with_icm = icm_loss is not None and self.local_icm is not None
        self.local.zero_grad(set_to_none=True)
        if with_icm:
            self.local_icm.zero_grad(set_to_none=True)  # type: ignore[union-attr]
            (loss + icm_loss).backward()  # type: ignore[operator]
        else:
            loss.backward()
        grad_norm = self._clip_and_apply(self._policy_params, self.g.policy_opt, hp.grad_clip_norm, None)
        if with_icm:
            self._clip_and_apply(self._icm_params, self.g.icm_opt, hp.grad_clip_norm, hp.icm_learning_rate)
        if not a.freeze_obs_norm:
            with self.g.policy_opt.lock:  # the normaliser's buffers are shared too; one writer at a time
                self.g.policy.obs_norm.update(obs[m.bool()])
        self.out.put(UpdateReport(
            self.id, self.g.policy_opt.steps, int(self.g.env_steps.value), float(policy_loss.detach()),
            float(value_loss.detach()), float(entropy.detach()) / self.view.act_dim, grad_norm, inv_l, fwd_l,
            ext_mean, float(r_int[roll.active].mean()) if roll.active.any() else 0.0))

    @staticmethod
    def _clip_and_apply(params: list[nn.Parameter], opt: Any, clip: float, lr: float | None) -> float:
        """Clip the local gradients (one global norm), hand them to the shared optimiser."""
        norm = float(nn.utils.clip_grad_norm_(params, clip, foreach=True))
        if math.isfinite(norm):  # a non-finite gradient is reported (SRCW reacts), never applied
            opt.apply([p.grad for p in params], lr=lr)
        return norm


# ---------------------------------------------------------------------------------------------------
# The learner: start, watch, log, tune, checkpoint, stop
# ---------------------------------------------------------------------------------------------------
class Learner:
    """The parent process: owns the workers, reads their messages, runs SRCW, logs and checkpoints."""

    def __init__(self, args: Args, env_factory: EnvFactory) -> None:
        torch.set_num_threads(1)
        torch.manual_seed(args.seed)
        self.args, self.env_factory = args, env_factory
        obs_dim, act_dim = probe_spaces(env_factory, args.seed)
        self.srcw = SRCW(args.srcw_ranges, args.srcw_thresholds, seed=args.seed) \
            if args.mode == "a3c-icm-srcw" else None
        initial = self.srcw.current if self.srcw is not None else args.hyper
        self.g = build_shared(args, obs_dim, act_dim, initial)
        self.run_dir = Path(args.run_dir)
        self.ckpt_path = self.run_dir / "checkpoint.pt"
        self.result = TrainResult(0, 0, 0.0, initial)
        self._window: list[UpdateReport] = []
        self._failures: list[WorkerFailed] = []
        self._started: set[int] = set()
        self._t_go = math.nan  # when every worker was ready: throughput is measured from here
        self._tb: Any = None
        self._start_steps = 0
        if args.resume:
            self._start_steps = resume_run(self.ckpt_path, self.g, self.srcw)
        elif args.init_policy is not None:
            warm_start(args.init_policy, self.g.policy)
            if args.reward_scale != 1.0:
                scale_value_head(self.g.policy, args.reward_scale)

    def checkpoint(self) -> None:
        """Atomically write networks, optimiser statistics, SRCW state and counters."""
        save_run(self.ckpt_path, self.g, self.srcw, self.args.to_dict())

    # -- the run -------------------------------------------------------------------------------------
    def run(self) -> TrainResult:
        """Train until the step budget or the time limit; raise ``WorkerError`` if a worker failed."""
        ctx = mp.get_context("spawn")
        out = ctx.Queue()
        if self.args.tensorboard:
            from agents.rl.tensorboard import TensorBoardLogger
            self._tb = TensorBoardLogger(self.run_dir / "tb", purge_step=self._start_steps or None)
        os.environ["OMP_NUM_THREADS"] = "1"  # inherited by the spawned interpreters before torch loads
        # each process runs Worker(...).run() inside worker_main, which reports start, failure and finish
        procs = [ctx.Process(target=worker_main, args=(Worker, i, self.args, self.env_factory, self.g, out),
                             name=f"a3c-worker-{i}", daemon=True) for i in range(self.args.workers)]
        t0 = time.monotonic()
        for p in procs:
            p.start()
        gave_up = False
        try:
            gave_up = self._watch(procs, out, t0)
        finally:
            self._shutdown(procs, out, gave_up)
            self.result.wall_s = time.monotonic() - t0
            self.result.env_steps = int(self.g.env_steps.value)
            self.result.updates = self.g.policy_opt.steps
            self.result.hyper = self.g.hyper.read()
            done = self.result.env_steps - self._start_steps
            collecting_s = time.monotonic() - self._t_go  # nan if the workers never all started
            self.result.env_steps_per_s = done / collecting_s if collecting_s > 0 else math.nan
            self.checkpoint()
            if self._tb is not None:
                self._tb.close()
        if self._failures:
            raise WorkerError(self._failures)
        return self.result

    def _watch(self, procs: list[Any], out: Any, t0: float) -> bool:
        """Serve the workers' messages until all have finished (False) or, once the run is stopping,
        until ``stop_grace_s`` has passed with some still running (True: they are stuck)."""
        finished: set[int] = set()
        last_ckpt = time.monotonic()
        stopping_since: float | None = None
        while len(finished) < len(procs):
            if self.g.stop.is_set():
                stopping_since = stopping_since or time.monotonic()
                if time.monotonic() - stopping_since > self.args.stop_grace_s:
                    waiting = [p.name for i, p in enumerate(procs) if i not in finished]
                    log.warning("workers %s did not finish within %.0f s of the stop; ending the run",
                                waiting, self.args.stop_grace_s)
                    return True
            try:
                self._handle(out.get(timeout=0.5), finished)
            except queue_mod.Empty:
                pass
            for i, p in enumerate(procs):
                if i not in finished and p.exitcode is not None and not queue_may_hold(out):
                    finished.add(i)
                    if p.exitcode != 0:
                        self._fail(died_silently(i, p.exitcode))
            if time.monotonic() - t0 > self.args.max_seconds:
                self.g.stop.set()
            if time.monotonic() - last_ckpt > self.args.checkpoint_every_s:
                self.checkpoint()
                last_ckpt = time.monotonic()
        return False

    def _fail(self, msg: WorkerFailed) -> None:
        log.error("worker %d failed: %s: %s\n%s", msg.worker_id, msg.exc_type, msg.message, msg.traceback)
        self._failures.append(msg)
        self.g.stop.set()

    def _handle(self, msg: WorkerMessage, finished: set[int]) -> None:
        if isinstance(msg, UpdateReport):
            self._window.append(msg)
            if self._tb is not None:
                log_update(self._tb, msg, self.args.learning_rate)
        elif isinstance(msg, EpisodeReport):
            self._on_episode(msg)
        elif isinstance(msg, WorkerFailed):
            self._fail(msg)
        elif isinstance(msg, WorkerFinished):
            finished.add(msg.worker_id)
        elif isinstance(msg, WorkerStarted):
            log.info("worker %d started (pid %d, %d agents)", msg.worker_id, msg.pid, msg.n_agents)
            self._started.add(msg.worker_id)
            if len(self._started) == self.args.workers:
                self.g.go.set()
                self._t_go = time.monotonic()

    def _on_episode(self, e: EpisodeReport) -> None:
        self.result.episodes.append(e)
        hp = self.g.hyper.read()
        if self.srcw is not None:
            changes = self.srcw.observe(episode_metrics(self._window, e))
            if changes:
                self.g.hyper.write(self.srcw.current)
                hp = self.srcw.current
                for c in changes:
                    self.result.srcw_changes.append({**asdict(c), "env_steps": e.env_steps})
                    if self._tb is not None:
                        log_srcw_change(self._tb, c, e.env_steps)
        self._window.clear()
        self.result.hyper_history.append((e.env_steps, hp.as_dict()))
        if self._tb is not None:
            log_episode(self._tb, e, hp)

    def _shutdown(self, procs: list[Any], out: Any, gave_up: bool) -> None:
        """Stop every worker; failures and episodes they report while closing still count."""

        def late(msg: WorkerMessage) -> None:
            if isinstance(msg, WorkerFailed):
                self._fail(msg)
            elif isinstance(msg, EpisodeReport):
                self.result.episodes.append(msg)

        # After the grace the stragglers are stuck: terminate them at once rather than wait again.
        stop_workers(procs, out, self.g.stop, late, timeout_s=1.0 if gave_up else 30.0)


def train(args: Args, env_factory: EnvFactory) -> TrainResult:
    """Run A3C (plain, with ICM, or with ICM and SRCW) as ``args`` says; see the module docstring."""
    return Learner(args, env_factory).run()


def train_with_spec(args: Args, spec: SwarmSpec, factory: Callable[..., Any] = make_swarm_env) -> TrainResult:
    """``train`` on the swarm ``spec`` describes."""
    return train(args, functools.partial(factory, spec=spec))

