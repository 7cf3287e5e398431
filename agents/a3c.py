"""A3C for the trackers (Mnih et al. 2016), with the ICM and SRCW, over torch.multiprocessing.

Read top to bottom: ``Args`` (every hyperparameter, documented), the view of one worker's
environment as N parameter-shared agents, the worker loop (collect ``t_max`` steps, n-step returns,
gradients applied asynchronously to the global networks, re-synchronise), and the learner ``train``
that starts the workers, logs, tunes with SRCW, checkpoints and stops.

Process model. Workers are started with the **spawn** method: each is a fresh interpreter, which is
what a process that goes on to start JSBSim servers and open sockets needs (forking a parent that
holds torch's thread pool can deadlock) and what works the same on every OS. The global actor-critic
and ICM live in shared memory; each worker keeps a local copy, computes gradients on it and hands
them to a shared optimiser (``agents.shared_optim``: Adam with shared moments *and* shared step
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
import traceback
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
import torch.multiprocessing as mp
from torch import nn

from agents import checkpoints
from agents.icm import ICM, CuriosityReward, ICMConfig
from agents.networks import ActorCritic, NetworkConfig, clip_action
from agents.rollout import RolloutStorage
from agents.shared_optim import load_state_tensors, make_shared_optimiser, state_tensors
from agents.srcw import SRCW, EpisodeMetrics, Hyperparams, SharedHyperparams, SRCWRanges, SRCWThresholds
from agents.worker_messages import (
    EpisodeReport,
    UpdateReport,
    WorkerFailed,
    WorkerFinished,
    WorkerMessage,
    WorkerStarted,
)

log = logging.getLogger(__name__)

Mode = Literal["a3c", "a3c-icm", "a3c-icm-srcw"]
EnvFactory = Callable[[int, int], Any]
"""``(worker_id, seed) -> env``: a Gymnasium Env or a PettingZoo ParallelEnv. Must pickle (a module
level function or a ``functools.partial`` of one), because spawned workers build their own env."""

SLOT_DISTANCE_KEYS = ("slot_distance_m", "distance_to_slot_m")
"""Per-agent ``info`` keys read as the tracking error (distance to the formation slot, metres)."""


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
    """Actor and critic MLP widths (``agents.networks``)."""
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
    resume: bool = False
    """Continue from ``run_dir/checkpoint.pt``: networks, optimiser state, SRCW state, step count."""
    init_policy: str | None = None
    """Start the global actor-critic from this tracker policy file (a warm start; ignored on resume)."""
    freeze_obs_norm: bool = False
    """Keep the observation statistics fixed (fine-tuning a warm start: moving statistics would shift
    every input of a policy that was fitted to the old ones)."""
    tensorboard: bool = True
    """Write TensorBoard events (off in the unit tests to save a second)."""

    def __post_init__(self) -> None:
        if self.workers < 1 or self.t_max < 1:
            raise ValueError("Args: workers and t_max must be >= 1")
        if self.mode not in ("a3c", "a3c-icm", "a3c-icm-srcw"):
            raise ValueError(f"Args.mode must be a3c, a3c-icm or a3c-icm-srcw, got {self.mode!r}")

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON form for checkpoints and policy cards."""
        out: dict[str, Any] = json_safe(asdict(self))
        return out


def json_safe(obj: Any) -> Any:
    """Tuples -> lists, recursively (JSON has no tuples)."""
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    return obj


class WorkerError(RuntimeError):
    """One or more workers failed; the run was stopped cleanly. ``failures`` holds their reports."""

    def __init__(self, failures: list[WorkerFailed]) -> None:
        self.failures = failures
        lines = [f"worker {f.worker_id} failed: {f.exc_type}: {f.message}\n{f.traceback}" for f in failures]
        super().__init__("A3C run stopped:\n" + "\n".join(lines))


# ---------------------------------------------------------------------------------------------------
# One worker's environment as N parameter-shared agents
# ---------------------------------------------------------------------------------------------------
@dataclass
class StepResult:
    """One environment step for every agent slot, as arrays with a leading agent axis."""

    obs: np.ndarray  # (N, obs_dim): the observation after the step, before any reset
    rewards: np.ndarray  # (N,)
    terminated: np.ndarray  # (N,) bool
    truncated: np.ndarray  # (N,) bool
    active: np.ndarray  # (N,) bool: the agent acted in this step
    slot_distance_m: np.ndarray  # (N,), nan where not reported
    episode_over: bool


class AgentsView:
    """A Gymnasium env (one agent) or a PettingZoo ParallelEnv (N agents) behind one array interface.

    Actions arrive in [-1, 1] per component and are mapped linearly onto each action space's bounds.
    An agent that terminates before the others keeps its slot: inactive until the episode resets.
    """

    def __init__(self, env: Any) -> None:
        self.env = env
        self.parallel = hasattr(env, "possible_agents")
        self.agents: list[str] = list(env.possible_agents) if self.parallel else ["agent_0"]
        obs_space = env.observation_space(self.agents[0]) if self.parallel else env.observation_space
        act_space = env.action_space(self.agents[0]) if self.parallel else env.action_space
        self.obs_dim = int(np.prod(obs_space.shape))
        self.act_dim = int(np.prod(act_space.shape))
        self._low = np.asarray(act_space.low, dtype=np.float32).reshape(-1)
        self._high = np.asarray(act_space.high, dtype=np.float32).reshape(-1)
        self.n = len(self.agents)
        self._obs = np.zeros((self.n, self.obs_dim), dtype=np.float32)
        self._active = np.ones(self.n, dtype=bool)

    def reset(self, seed: int | None = None) -> np.ndarray:
        """Start an episode; returns (N, obs_dim)."""
        if self.parallel:
            obs, _ = self.env.reset(seed=seed)
            for i, a in enumerate(self.agents):
                self._obs[i] = np.asarray(obs[a], dtype=np.float32).reshape(-1)
        else:
            obs, _ = self.env.reset(seed=seed)
            self._obs[0] = np.asarray(obs, dtype=np.float32).reshape(-1)
        self._active[:] = True
        return self._obs.copy()

    def _scale(self, action: np.ndarray) -> np.ndarray:
        a = np.clip(action, -1.0, 1.0)
        scaled: np.ndarray = (self._low + (a + 1.0) * 0.5 * (self._high - self._low)).astype(np.float32)
        return scaled

    def step(self, actions: np.ndarray) -> StepResult:
        """Apply (N, act_dim) actions in [-1, 1] for the active agents."""
        n = self.n
        rew, term = np.zeros(n, np.float32), np.zeros(n, bool)
        trunc, dist = np.zeros(n, bool), np.full(n, np.nan)
        active = self._active.copy()
        if self.parallel:
            act = {a: self._scale(actions[i]) for i, a in enumerate(self.agents) if active[i]}
            obs, r, te, tr, info = self.env.step(act)
            for i, a in enumerate(self.agents):
                if a in obs:
                    self._obs[i] = np.asarray(obs[a], dtype=np.float32).reshape(-1)
                rew[i], term[i], trunc[i] = r.get(a, 0.0), te.get(a, False), tr.get(a, False)
                dist[i] = _slot_distance(info.get(a, {}))
            self._active &= ~(term | trunc)
            over = not self._active.any() or not self.env.agents
        else:
            obs, r, te, tr, info = self.env.step(self._scale(actions[0]))
            self._obs[0] = np.asarray(obs, dtype=np.float32).reshape(-1)
            rew[0], term[0], trunc[0], dist[0] = r, te, tr, _slot_distance(info)
            over = bool(te or tr)
        return StepResult(self._obs.copy(), rew, term & active, trunc & active, active, dist, over)

    def close(self) -> None:
        """Close the environment (stops its fdm_servers)."""
        self.env.close()


def _slot_distance(info: Any) -> float:
    for key in SLOT_DISTANCE_KEYS:
        if isinstance(info, dict) and key in info:
            return float(info[key])
    return math.nan


# ---------------------------------------------------------------------------------------------------
# Shared state and the worker loop
# ---------------------------------------------------------------------------------------------------
@dataclass
class Shared:
    """What every worker receives: global networks, shared optimisers, live hyperparameters, counters."""

    policy: ActorCritic
    icm: ICM | None
    policy_opt: Any
    icm_opt: Any
    hyper: SharedHyperparams
    env_steps: Any  # mp.Value('q')
    stop: Any  # mp.Event: the learner ends the run
    go: Any  # mp.Event: every worker is ready; nobody spends the step budget before the others start


@dataclass
class _Rollout:
    storage: RolloutStorage
    next_obs: np.ndarray  # (T, N, obs_dim)
    active: np.ndarray  # (T, N) bool
    last_obs: np.ndarray  # (N, obs_dim)


class _EpisodeTally:
    """Per-agent sums over the worker's current episode."""

    def __init__(self, n: int) -> None:
        self.ext, self.int_, self.length = np.zeros(n), np.zeros(n), 0
        self.dist: list[np.ndarray] = []

    def add(self, res: StepResult) -> None:
        self.ext += np.where(res.active, res.rewards, 0.0)
        self.length += 1
        self.dist.append(np.where(res.active, res.slot_distance_m, np.nan))

    def slot_stats(self) -> tuple[float, float]:
        d = np.concatenate(self.dist) if self.dist else np.array([np.nan])
        d = d[np.isfinite(d)]
        if d.size == 0:
            return math.nan, math.nan
        return float(d.mean()), float((d <= 150.0).mean())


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
        self.tally = _EpisodeTally(view.n)

    def run(self) -> None:
        """Collect, learn, repeat."""
        while not self.g.stop.is_set() and self.g.env_steps.value < self.args.total_env_steps:
            self._sync()
            hp = self.g.hyper.read()
            roll = self._collect()
            self._learn(roll, hp)

    def _sync(self) -> None:
        self.local.load_state_dict(self.g.policy.state_dict())
        if self.local_icm is not None and self.g.icm is not None:
            self.local_icm.load_state_dict(self.g.icm.state_dict())

    def _collect(self) -> _Rollout:
        st, v = self.storage, self.view
        st.reset()
        next_obs = np.zeros((self.args.t_max, v.n, v.obs_dim), np.float32)
        active = np.zeros((self.args.t_max, v.n), bool)
        for t in range(self.args.t_max):
            obs_t = torch.from_numpy(self.obs)
            action, logp, value = self.local.act(obs_t)
            res = v.step(clip_action(action).numpy())
            final = None
            if res.truncated.any():  # bootstrap a time-limit cut from the pre-reset observation
                final = self.local.value(torch.from_numpy(res.obs)).detach().numpy()
            rewards = np.where(res.active, res.rewards, 0.0)
            dead = ~res.active  # inactive slots: a terminal no-op row, masked out of every loss
            st.add(self.obs, action.numpy(), logp.numpy(), value.numpy(), rewards,
                   res.terminated | dead, res.truncated, final)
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
        self.tally = _EpisodeTally(self.view.n)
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
        with torch.no_grad():
            last_v = self.local.value(torch.from_numpy(roll.last_obs)).numpy()
        adv, ret = st.advantages_and_returns(last_v, gamma=a.gamma, gae_lambda=a.gae_lambda)
        m = torch.from_numpy(roll.active.reshape(-1)).float()
        denom = m.sum().clamp(min=1.0)
        obs = torch.from_numpy(st.obs.reshape(-1, self.view.obs_dim))
        logp, ent, v = self.local.evaluate(obs, torch.from_numpy(st.actions.reshape(-1, self.view.act_dim)))
        adv_t, ret_t = torch.from_numpy(adv.reshape(-1)), torch.from_numpy(ret.reshape(-1))
        policy_loss = -(logp * adv_t * m).sum() / denom
        value_loss = 0.5 * ((ret_t - v).pow(2) * m).sum() / denom
        entropy = (ent * m).sum() / denom
        loss = policy_loss + a.value_coef * value_loss - hp.entropy_coefficient * entropy
        grad_norm = self._apply(self.local, loss, self.g.policy_opt, hp.grad_clip_norm, None)
        if icm_loss is not None and self.local_icm is not None:
            self._apply(self.local_icm, icm_loss, self.g.icm_opt, hp.grad_clip_norm, hp.icm_learning_rate)
        if not a.freeze_obs_norm:
            with self.g.policy_opt.lock:  # the normaliser's buffers are shared too; one writer at a time
                self.g.policy.obs_norm.update(obs[m.bool()])
        self.out.put(UpdateReport(
            self.id, self.g.policy_opt.steps, int(self.g.env_steps.value), float(policy_loss.detach()),
            float(value_loss.detach()), float(entropy.detach()) / self.view.act_dim, grad_norm, inv_l, fwd_l,
            ext_mean, float(r_int[roll.active].mean()) if roll.active.any() else 0.0))

    @staticmethod
    def _apply(local: nn.Module, loss: torch.Tensor, opt: Any, clip: float, lr: float | None) -> float:
        """Backward on the local copy, clip, hand the gradients to the shared optimiser."""
        local.zero_grad(set_to_none=True)
        loss.backward()
        params = [p for p in local.parameters() if p.requires_grad]
        norm = float(nn.utils.clip_grad_norm_(params, clip))
        if math.isfinite(norm):  # a non-finite gradient is reported (SRCW reacts), never applied
            opt.apply([p.grad for p in params], lr=lr)
        return norm


def _worker_main(worker_id: int, args: Args, env_factory: EnvFactory, shared: Shared, out: Any) -> None:
    """Entry point of a spawned worker process."""
    os.environ["OMP_NUM_THREADS"] = "1"
    torch.set_num_threads(1)
    torch.manual_seed(args.seed * 1000 + worker_id)
    view: AgentsView | None = None
    worker: Worker | None = None
    try:
        view = AgentsView(env_factory(worker_id, args.seed * 1000 + worker_id))
        worker = Worker(worker_id, args, view, shared, out)
        out.put(WorkerStarted(worker_id, os.getpid(), view.n))
        while not (shared.go.wait(timeout=0.5) or shared.stop.is_set()):
            pass
        worker.run()
    except KeyboardInterrupt:
        pass  # Ctrl-C reaches every process of the group; the learner is stopping the run anyway
    except BaseException as exc:  # noqa: BLE001 -- everything is reported, with its traceback
        out.put(WorkerFailed(worker_id, type(exc).__name__, str(exc), traceback.format_exc()))
    finally:
        if view is not None:
            try:
                view.close()
            except Exception as exc:  # noqa: BLE001 -- closing must not mask the report above
                log.warning("worker %d: closing its environment failed: %s", worker_id, exc)
        out.put(WorkerFinished(worker_id, worker.local_steps if worker is not None else 0))


# ---------------------------------------------------------------------------------------------------
# The learner: start, watch, log, tune, checkpoint, stop
# ---------------------------------------------------------------------------------------------------
@dataclass
class TrainResult:
    """What a finished run reports (also the learning curve for plots)."""

    env_steps: int
    updates: int
    wall_s: float
    hyper: Hyperparams
    episodes: list[EpisodeReport] = field(default_factory=list)
    srcw_changes: list[dict[str, Any]] = field(default_factory=list)
    hyper_history: list[tuple[int, dict[str, float]]] = field(default_factory=list)
    env_steps_per_s: float = 0.0
    """Environment steps per second from the moment every worker was ready (start-up excluded)."""


def probe_spaces(env_factory: EnvFactory, seed: int) -> tuple[int, int]:
    """(obs_dim, act_dim) of the env the factory builds (built once in the learner, then closed)."""
    view = AgentsView(env_factory(-1, seed))
    try:
        return view.obs_dim, view.act_dim
    finally:
        view.close()


def build_shared(args: Args, obs_dim: int, act_dim: int, initial: Hyperparams) -> Shared:
    """Global networks in shared memory, their shared optimisers, live hyperparameters, counters."""
    ctx = mp.get_context("spawn")
    policy = ActorCritic(NetworkConfig(obs_dim, act_dim, tuple(args.hidden), args.log_std_init))
    policy.share_memory()
    icm = None if args.mode == "a3c" else ICM(obs_dim, act_dim, args.icm)
    icm_opt = None
    if icm is not None:
        icm.share_memory()
        icm_opt = make_shared_optimiser("adam", icm.parameters(), initial.icm_learning_rate)
    policy_opt = make_shared_optimiser(args.optimiser, policy.parameters(), args.learning_rate)
    return Shared(policy, icm, policy_opt, icm_opt, SharedHyperparams(initial), ctx.Value("q", 0),
                  ctx.Event(), ctx.Event())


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
            self._resume()
        elif args.init_policy is not None:
            self._warm_start(args.init_policy)

    # -- checkpoints ---------------------------------------------------------------------------------
    def _model(self) -> nn.Module:
        parts: dict[str, nn.Module] = {"policy": self.g.policy}
        if self.g.icm is not None:
            parts["icm"] = self.g.icm
        return nn.ModuleDict(parts)

    def checkpoint(self) -> None:
        """Atomically write networks, optimiser statistics, SRCW state and counters."""
        extra: dict[str, Any] = {"policy_opt": state_tensors(self.g.policy_opt),
                                 "hyper": self.g.hyper.read().as_dict(),
                                 "network": self.g.policy.config.to_dict()}
        if self.g.icm_opt is not None:
            extra["icm_opt"] = state_tensors(self.g.icm_opt)
        if self.srcw is not None:
            extra["srcw"] = self.srcw.state_dict()
        checkpoints.save_checkpoint(self.ckpt_path, model=self._model(), optimizer=None,
                                    step=int(self.g.env_steps.value), config=self.args.to_dict(), extra=extra)

    def _resume(self) -> None:
        ck = checkpoints.load_checkpoint(self.ckpt_path)
        self._model().load_state_dict(ck.model_state)
        load_state_tensors(self.g.policy_opt, ck.extra["policy_opt"])
        if self.g.icm_opt is not None:
            load_state_tensors(self.g.icm_opt, ck.extra["icm_opt"])
        if self.srcw is not None and "srcw" in ck.extra:
            self.srcw.load_state_dict(ck.extra["srcw"])
        self.g.hyper.write(Hyperparams(**ck.extra["hyper"]))
        self.g.env_steps.value = ck.step
        self._start_steps = ck.step
        log.info("resumed from %s at %d environment steps", self.ckpt_path, ck.step)

    def _warm_start(self, path: str) -> None:
        ck = checkpoints.load_checkpoint(path)
        mine = self.g.policy.config.to_dict()
        if ck.config.get("network") != mine:
            raise checkpoints.CheckpointError(f"{path}: network {ck.config.get('network')} does not match "
                                              f"this run's {mine}")
        self.g.policy.load_state_dict(ck.model_state)
        log.info("warm start: global policy loaded from %s", path)

    # -- the run -------------------------------------------------------------------------------------
    def run(self) -> TrainResult:
        """Train until the step budget or the time limit; raise ``WorkerError`` if a worker failed."""
        ctx = mp.get_context("spawn")
        out = ctx.Queue()
        if self.args.tensorboard:
            from agents.logging_tb import TensorBoardLogger
            self._tb = TensorBoardLogger(self.run_dir / "tb", purge_step=self._start_steps or None)
        os.environ["OMP_NUM_THREADS"] = "1"  # inherited by the spawned interpreters before torch loads
        procs = [ctx.Process(target=_worker_main, args=(i, self.args, self.env_factory, self.g, out),
                             name=f"a3c-worker-{i}", daemon=True) for i in range(self.args.workers)]
        t0 = time.monotonic()
        for p in procs:
            p.start()
        try:
            self._watch(procs, out, t0)
        finally:
            self._shutdown(procs, out)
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

    def _watch(self, procs: list[Any], out: Any, t0: float) -> None:
        finished: set[int] = set()
        last_ckpt = time.monotonic()
        while len(finished) < len(procs):
            try:
                self._handle(out.get(timeout=0.5), finished)
            except queue_mod.Empty:
                pass
            for i, p in enumerate(procs):
                if i not in finished and p.exitcode is not None and not self._queue_may_hold(out):
                    finished.add(i)
                    if p.exitcode != 0:
                        self._fail(WorkerFailed(i, "ProcessDied", f"exit code {p.exitcode}",
                                                "(no traceback: the process died before it could report, "
                                                "e.g. killed by a signal; its stderr has any details)"))
            if time.monotonic() - t0 > self.args.max_seconds:
                self.g.stop.set()
            if time.monotonic() - last_ckpt > self.args.checkpoint_every_s:
                self.checkpoint()
                last_ckpt = time.monotonic()

    @staticmethod
    def _queue_may_hold(out: Any) -> bool:
        try:
            return not out.empty()
        except (OSError, ValueError):
            return False

    def _fail(self, msg: WorkerFailed) -> None:
        log.error("worker %d failed: %s: %s\n%s", msg.worker_id, msg.exc_type, msg.message, msg.traceback)
        self._failures.append(msg)
        self.g.stop.set()

    def _handle(self, msg: WorkerMessage, finished: set[int]) -> None:
        if isinstance(msg, UpdateReport):
            self._window.append(msg)
            self._log_update(msg)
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

    def _log_update(self, u: UpdateReport) -> None:
        if self._tb is None:
            return
        self._tb.scalars({"train/actor_loss": u.policy_loss, "train/critic_loss": u.value_loss,
                          "train/entropy": u.entropy, "train/grad_norm": u.grad_norm,
                          "icm/inverse_loss": u.inverse_loss, "icm/forward_loss": u.forward_loss,
                          "rollout/extrinsic_reward": u.ext_reward_mean,
                          "rollout/intrinsic_reward": u.int_reward_mean,
                          "train/learning_rate": self.args.learning_rate}, u.env_steps)

    def _on_episode(self, e: EpisodeReport) -> None:
        self.result.episodes.append(e)
        hp = self.g.hyper.read()
        if self.srcw is not None:
            changes = self.srcw.observe(self._episode_metrics(e))
            if changes:
                self.g.hyper.write(self.srcw.current)
                hp = self.srcw.current
                for c in changes:
                    self.result.srcw_changes.append({**asdict(c), "env_steps": e.env_steps})
                    if self._tb is not None:
                        self._tb.text("srcw/changes", f"step {e.env_steps}: {c.name} {c.old:.4g} -> "
                                                      f"{c.new:.4g} ({c.reason})")
        self._window.clear()
        self.result.hyper_history.append((e.env_steps, hp.as_dict()))
        if self._tb is not None:
            self._tb.scalars({f"srcw/{k}": v for k, v in hp.as_dict().items()}, e.env_steps)
            self._tb.scalars({"rollout/cumulative_reward": e.ext_return,
                              "rollout/intrinsic_return": e.int_return,
                              "rollout/episode_length_mean": e.length,
                              "tracking/mean_slot_distance_m": e.mean_slot_distance_m,
                              "tracking/time_within_150m_frac": e.time_within_150m_frac}, e.env_steps)

    def _episode_metrics(self, e: EpisodeReport) -> EpisodeMetrics:
        w = self._window

        def mean(xs: list[float]) -> float:
            return float(np.mean(xs)) if xs else math.nan

        return EpisodeMetrics(ext_return=e.ext_return, int_return=e.int_return,
                              entropy_per_dim=mean([u.entropy for u in w]),
                              grad_norm=mean([u.grad_norm for u in w]) if w else 0.0,
                              value_loss=mean([u.value_loss for u in w]) if w else 0.0,
                              policy_loss=mean([u.policy_loss for u in w]) if w else 0.0,
                              forward_loss=mean([u.forward_loss for u in w]),
                              inverse_loss=mean([u.inverse_loss for u in w]))

    def _shutdown(self, procs: list[Any], out: Any) -> None:
        """Stop every worker: signal, drain the queue while they close, then terminate stragglers."""
        self.g.stop.set()
        deadline = time.monotonic() + 30.0
        while any(p.is_alive() for p in procs) and time.monotonic() < deadline:
            try:
                msg = out.get(timeout=0.2)
                if isinstance(msg, WorkerFailed):
                    self._fail(msg)
                elif isinstance(msg, EpisodeReport):
                    self.result.episodes.append(msg)
            except queue_mod.Empty:
                pass
        for p in procs:
            if p.is_alive():
                log.warning("worker %s did not stop in time; terminating it", p.name)
                p.terminate()
            p.join(timeout=5.0)


def train(args: Args, env_factory: EnvFactory) -> TrainResult:
    """Run A3C (plain, with ICM, or with ICM and SRCW) as ``args`` says; see the module docstring."""
    return Learner(args, env_factory).run()


# ---------------------------------------------------------------------------------------------------
# The trackers' environment: one SwarmEnv (its own fdm_servers) per worker
# ---------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SwarmSpec:
    """The swarm each worker flies (a picklable description; the env is built inside the worker)."""

    n_trackers: int = 2
    """Trackers per swarm; all of them act with the one global policy."""
    reward_mode: str = "dense"
    """``dense``, ``delayed`` or ``sparse`` (``agents.rewards``)."""
    episode_s: float = 60.0
    """Training episode length, simulated seconds (evaluation uses 120 s)."""
    action_mode: str = "attitude"
    """``attitude`` (setpoints held by the agent-side stabiliser) or ``surface``."""
    target_policy: str | None = None
    """Path of a target policy file (``None``: the scripted autopilot flies the target)."""


def swarm_config(spec: SwarmSpec) -> Any:
    """The ``SwarmEnvConfig`` a spec stands for (imports the envs lazily: workers pay, not importers)."""
    from agents.envs import SwarmEnvConfig
    from agents.rewards import TrackerRewardConfig

    # Policy files share one format (``agents.policies``); the deterministic action flies the target.
    target = load_tracker_policy(spec.target_policy) if spec.target_policy is not None else None
    return SwarmEnvConfig(n_trackers=spec.n_trackers, episode_s=spec.episode_s,
                          action_mode=spec.action_mode,  # type: ignore[arg-type]
                          reward=TrackerRewardConfig(mode=spec.reward_mode),  # type: ignore[arg-type]
                          target_policy=target)


def make_swarm_env(worker_id: int, seed: int, spec: SwarmSpec) -> Any:
    """``EnvFactory`` for ``functools.partial(make_swarm_env, spec=...)``: a SwarmEnv with its servers."""
    from agents.envs import SwarmEnv

    return SwarmEnv(swarm_config(spec))


def train_with_spec(args: Args, spec: SwarmSpec, factory: Callable[..., Any] = make_swarm_env) -> TrainResult:
    """``train`` on the swarm ``spec`` describes."""
    return train(args, functools.partial(factory, spec=spec))


# ---------------------------------------------------------------------------------------------------
# Shipping and loading a trained tracker policy
# ---------------------------------------------------------------------------------------------------
def save_warm_start(path: Path | str, policy: ActorCritic, card: dict[str, Any]) -> Path:
    """Write a whole actor-critic (critic included) for ``Args.init_policy`` (``agents.checkpoints``)."""
    return checkpoints.save_checkpoint(path, model=policy, optimizer=None, step=int(card.get("env_steps", 0)),
                                       config={"network": policy.config.to_dict(), **json_safe(card)})


def save_tracker_policy(path: Path | str, policy: ActorCritic, card: dict[str, Any]) -> Path:
    """Ship a tracker policy in the shared policy format (``agents.policies``), JSON card beside it."""
    from agents.policies import save_policy

    return save_policy(path, policy, card=json_safe(card))


def load_tracker_policy(path: Path | str) -> Callable[[np.ndarray], np.ndarray]:
    """A deterministic tracker policy: observation(s) -> action(s) in [-1, 1], for ``testbed up``.

    Accepts one observation ``(obs_dim,)`` or a batch ``(N, obs_dim)`` and answers in the same
    rank. The file format and loader are the shared ones of ``agents.policies`` (loaded with
    ``torch.load(weights_only=True)``); bad files and shapes raise ``PolicyFileError``.
    """
    from agents.policies import load_target_policy

    return load_target_policy(path)
