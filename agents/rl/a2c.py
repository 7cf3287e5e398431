"""Synchronous advantage actor-critic (A2C) for the target aircraft. Read it top to bottom.

One learner steps ``num_envs`` environments together (each ``TargetEnv`` owns its own fdm_server
process, so the servers integrate in parallel while the learner waits), collects ``num_steps``
steps from each into a ``RolloutStorage``, computes GAE advantages and bootstrapped returns, and
takes one gradient step on ``actor loss + vf_coef * critic loss + ent_coef * entropy loss``.
Truncated episodes (time limits) bootstrap from the critic's value of the final observation;
terminated ones (crashes) do not. Checkpoints are atomic and ``resume=True`` continues a run.

The maths lives in ``agents.rl.rollout`` and ``agents.rl.networks`` (unit-tested); this file is the loop.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F

from agents.rl import tensorboard as tb
from agents.rl.checkpoints import load_checkpoint, require_checkpoint, restore, save_checkpoint
from agents.rl.networks import ActorCritic, FastActor, NetworkConfig
from agents.rl.rollout import RolloutBatch, RolloutStorage

EnvFactory = Callable[[], gym.Env[Any, Any]]


@dataclass(frozen=True)
class Args:
    """Every A2C hyperparameter, with the reason for its default.

    References: SB3's A2C defaults (lr 7e-4, n_steps 5, RMSprop, grad clip 0.5, ent 0.0) and A3C
    lore (pytorch-a3c: Adam 1e-4, n 20, ent 0.01, clip 40-50). Where they disagree the choice is
    said below.
    """

    seed: int = 1
    """Seeds torch and the environments (env ``i`` of a rollout gets ``seed + 1000 * i``)."""
    num_envs: int = 4
    """Environments (fdm_server processes) stepped together. 4 keeps two cores busy while the learner
    works, and decorrelates the batch 4-fold."""
    num_steps: int = 5
    """Rollout length n per env (batch = num_envs * num_steps). SB3's 5 over A3C's 20: on TargetEnv,
    with env steps the scarce resource, more (smaller) updates per step learnt faster -- 5-minute
    runs here reached 9.8 deg heading error with n=5 against 14.5 deg with n=16."""
    total_timesteps: int = 2_000_000
    """Stop after this many env steps (summed over envs); also the horizon of the LR schedule."""
    budget_s: float = math.inf
    """Stop after this much wall-clock time (of this process: a resumed run gets a fresh budget); the
    LR schedule follows whichever budget runs out first."""
    learning_rate: float = 7e-4
    """Initial learning rate (SB3's A2C default, the rate RMSprop A2C is known to be stable at)."""
    anneal_lr: bool = True
    """Decay the learning rate linearly to 0 over the budget (late updates then only polish)."""
    optimizer: str = "rmsprop"
    """``rmsprop`` (alpha 0.99, eps 1e-5: the A2C paper's and SB3's) or ``adam`` (A3C ports')."""
    rmsprop_alpha: float = 0.99
    """RMSprop smoothing constant."""
    optimizer_eps: float = 1e-5
    """Optimiser epsilon (1e-5, not torch's 1e-8: keeps early steps from exploding on tiny gradients)."""
    gamma: float = 0.99
    """Discount: a 100-step (10 s) horizon, a third of the 30 s the target has to settle."""
    gae_lambda: float = 0.95
    """GAE lambda. Both references use 1.0 (plain n-step returns); 0.95 trades a little bias for much
    less variance on a dense, smooth flight reward."""
    ent_coef: float = 0.0
    """Entropy bonus weight. SB3's 0.0 over A3C's 0.01: 0.01 suits a bounded softmax; a Gaussian's
    entropy is unbounded and the bonus would just push the learned std up."""
    vf_coef: float = 0.5
    """Critic loss weight (both references agree)."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clip. SB3's 0.5 over A3C's 40: A3C sums the loss over steps, we average it
    over the batch, so our gradient norms are O(1) and 40 would never bite."""
    normalize_advantage: bool = False
    """Standardise advantages per batch (off, as SB3's A2C: with 64 samples it adds noise)."""
    hidden: tuple[int, ...] = (64, 64)
    """Hidden widths of the actor and critic MLPs (small: the shipped policy stays well under 1 MB)."""
    log_std_init: float = -0.5
    """Initial log std of the Gaussian policy."""
    reward_scale: float = 1.0
    """Multiplies rewards before learning (logged returns are unscaled)."""
    run_dir: str = "runs/a2c"
    """Where checkpoint.pt, checkpoint.json and the TensorBoard events (tb/) go."""
    resume: bool = False
    """Continue from ``run_dir/checkpoint.pt`` if it exists (step count, weights, optimiser)."""
    checkpoint_every_s: float = 60.0
    """Wall-clock seconds between checkpoints (and one at the end)."""
    log_every: int = 20
    """Updates between TensorBoard/console lines."""
    torch_threads: int = 1
    """torch threads in this process (1: the envs' servers need the other core)."""
    env_threads: bool = True
    """Step envs that cannot split their step from worker threads (``EnvSet``), overlapping their
    waits; envs that split it (``TargetEnv``) are always stepped send-all-then-receive-all in this
    thread. Turn it off for in-process envs, where threads only add overhead."""
    env_split: bool = True
    """Use the envs' split step when they all have one (``EnvSet``); off: threads or a loop."""
    pipeline: bool = True
    """With split envs, alternate the rollout between two halves of the envs: act for one half and
    send its controls while the other half's servers integrate (``EnvSet.groups``). Same samples,
    same update; only the order in which the envs are served changes."""


@dataclass
class TrainResult:
    """What ``train`` returns: the model and a summary of the run."""

    model: ActorCritic
    global_step: int
    updates: int
    elapsed_s: float
    episode_returns: list[float]
    checkpoint: Path


def _step_and_reset(env: gym.Env[Any, Any], action: np.ndarray) -> tuple[Any, Any, float, bool, bool,
                                                                          dict[str, Any]]:
    """``(next obs, final obs, reward, terminated, truncated, info)``; a finished episode is reset at once."""
    return _reset_if_done(env, *env.step(action))


def _reset_if_done(env: gym.Env[Any, Any], obs: Any, reward: Any, term: Any, trunc: Any,
                   info: dict[str, Any]) -> tuple[Any, Any, float, bool, bool, dict[str, Any]]:
    return (env.reset()[0] if term or trunc else obs), obs, float(reward), bool(term), bool(trunc), info


def splits_step(env: gym.Env[Any, Any]) -> bool:
    """Whether ``env`` offers ``step`` in two halves, ``step_send(action)`` and ``step_receive()``
    (``TargetEnv`` does: send the controls, later wait for the server's state)."""
    return callable(getattr(env, "step_send", None)) and callable(getattr(env, "step_receive", None))


class EnvSet:
    """Steps several envs as one, resetting finished episodes and keeping their final observation.

    Three ways to step, chosen once:

    * **split** (every env ``splits_step``, e.g. ``TargetEnv``): send every env's controls first,
      then collect every reply, in this thread. Every server integrates at once while the others'
      datagrams are on their way; no thread hand-offs. 1.4-2.3x the env steps/s of a plain loop and
      of worker threads on 4 TargetEnvs here (``bench/a2c_throughput.py``, docs/results.md).
    * **threads** (``threads=True``, envs that block without splitting): each env steps in its own
      worker thread, so their waits overlap (the GIL is released while a socket waits).
    * **loop**: one env after another (in-process envs such as jsbgym's, toy envs: ``threads=False``).
    """

    def __init__(self, envs: Sequence[gym.Env[Any, Any]], threads: bool = True, split: bool = True) -> None:
        self.envs = list(envs)
        self.split = split and len(self.envs) > 1 and all(splits_step(env) for env in self.envs)
        use_pool = threads and len(self.envs) > 1 and not self.split
        self._pool = ThreadPoolExecutor(len(self.envs), "envset") if use_pool else None
        self._actions: dict[int, np.ndarray] = {}  # sent, not yet received, by first env index

    @property
    def mode(self) -> str:
        """``split``, ``threads`` or ``loop`` (see the class docstring)."""
        return "split" if self.split else "threads" if self._pool is not None else "loop"

    def reset(self, seed: int) -> np.ndarray:
        return np.stack([env.reset(seed=seed + 1000 * i)[0] for i, env in enumerate(self.envs)])

    def groups(self, pipeline: bool) -> list[slice]:
        """The envs in the groups a pipelined rollout alternates between: two halves when the envs
        split their step (one half's servers integrate while the learner handles the other half),
        else one group of all."""
        n = len(self.envs)
        if pipeline and self.split and n >= 2:
            return [slice(0, n // 2), slice(n // 2, n)]
        return [slice(0, n)]

    def send(self, part: slice, actions: np.ndarray) -> None:
        """Start stepping ``envs[part]`` with ``actions`` (one row per env); finish with ``receive``.
        Only split envs start anything here; the others step in ``receive``."""
        if len(actions) != len(self.envs[part]):
            raise ValueError(f"{len(self.envs[part])} envs need {len(actions)} actions")
        if self.split:
            for env, a in zip(self.envs[part], actions, strict=True):
                env.step_send(a)  # type: ignore[attr-defined]
        self._actions[part.start or 0] = actions

    def receive(self, part: slice) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                            np.ndarray, list[dict[str, Any]]]:
        """Finish the step ``send(part, ...)`` began: ``obs, rewards, terminated, truncated,
        final_obs, infos`` of ``envs[part]`` (``final_obs`` holds the pre-reset observation of envs
        whose episode ended, the new observation elsewhere)."""
        actions = self._actions.pop(part.start or 0)
        envs = self.envs[part]
        if self.split:
            results = [_reset_if_done(env, *env.step_receive()) for env in envs]  # type: ignore[attr-defined]
        elif self._pool is not None:
            results = list(self._pool.map(_step_and_reset, envs, actions))
        else:
            results = [_step_and_reset(env, a) for env, a in zip(envs, actions, strict=True)]
        obs, final, reward, term, trunc, infos = zip(*results, strict=True)
        return (np.stack(obs), np.array(reward, dtype=np.float32), np.array(term), np.array(trunc),
                np.stack(final), list(infos))

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                                 np.ndarray, list[dict[str, Any]]]:
        """``send`` then ``receive`` for every env."""
        every = slice(0, len(self.envs))
        self.send(every, actions)
        return self.receive(every)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
        for env in self.envs:
            env.close()


def network_config(envs: EnvSet, args: Args) -> NetworkConfig:
    """Check the spaces (flat Box observations, Box actions in [-1, 1]) and size the network."""
    obs_space, act_space = envs.envs[0].observation_space, envs.envs[0].action_space
    if not (isinstance(obs_space, gym.spaces.Box) and len(obs_space.shape) == 1):
        raise ValueError(f"A2C needs a flat Box observation space, got {obs_space}")
    if not (isinstance(act_space, gym.spaces.Box) and len(act_space.shape) == 1
            and np.all(act_space.low == -1) and np.all(act_space.high == 1)):
        raise ValueError(f"A2C needs a flat Box(-1, 1) action space (rescale it), got {act_space}")
    return NetworkConfig(obs_dim=obs_space.shape[0], act_dim=act_space.shape[0], hidden=tuple(args.hidden),
                         log_std_init=args.log_std_init)


def make_optimizer(args: Args, model: ActorCritic) -> torch.optim.Optimizer:
    if args.optimizer == "rmsprop":
        # foreach: the multi-tensor kernels, measured 145 vs 228 us per step for this small network
        return torch.optim.RMSprop(model.parameters(), lr=args.learning_rate, alpha=args.rmsprop_alpha,
                                   eps=args.optimizer_eps, foreach=True)
    if args.optimizer == "adam":
        return torch.optim.Adam(model.parameters(), lr=args.learning_rate, eps=args.optimizer_eps,
                                foreach=True)
    raise ValueError(f"optimizer must be 'rmsprop' or 'adam', got {args.optimizer!r}")


def a2c_update(model: ActorCritic, optimizer: torch.optim.Optimizer, batch: RolloutBatch,
               args: Args) -> dict[str, float]:
    """One gradient step on a finished rollout; returns the losses for logging."""
    obs, actions = torch.from_numpy(batch.obs), torch.from_numpy(batch.actions)
    advantages, returns = torch.from_numpy(batch.advantages), torch.from_numpy(batch.returns)
    if args.normalize_advantage:
        advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
    log_prob, entropy, value = model.evaluate(obs, actions)
    actor_loss = -(advantages * log_prob).mean()
    critic_loss = F.mse_loss(value, returns)
    entropy_loss = -entropy.mean()
    loss = actor_loss + args.vf_coef * critic_loss + args.ent_coef * entropy_loss
    optimizer.zero_grad()
    loss.backward()
    torch.nn.utils.clip_grad_norm_(model.parameters(), args.max_grad_norm, foreach=True)
    optimizer.step()
    # entropy_loss is SB3's (-mean of the summed entropy); the entropy panel is per action dimension,
    # the same scale as the A3C learners log
    return {tb.ACTOR_LOSS: actor_loss.item(), tb.CRITIC_LOSS: critic_loss.item(),
            tb.ENTROPY_LOSS: entropy_loss.item(), tb.ENTROPY: -entropy_loss.item() / actions.shape[-1]}


def flight_errors(info: dict[str, Any]) -> tuple[float, float] | None:
    """``(|heading error| deg, |altitude error| m)`` from a TargetEnv info dict, if it reports them."""
    try:
        return abs(float(info["heading_error_deg"])), abs(float(info["alt_error_m"]))
    except (KeyError, TypeError, ValueError):
        return None


def config_dict(args: Args, net: NetworkConfig, env_config: dict[str, Any] | None) -> dict[str, Any]:
    """The run's full configuration as plain JSON (saved beside every checkpoint)."""
    a = dataclasses.asdict(args)
    a["hidden"] = list(args.hidden)
    a["budget_s"] = None if math.isinf(args.budget_s) else args.budget_s
    return {"algorithm": "a2c", "args": a, "network": net.to_dict(), "env": env_config or {}}


def train(args: Args, env_fns: Sequence[EnvFactory], *, env_config: dict[str, Any] | None = None,
          log: Callable[[str], None] = print) -> TrainResult:
    """Train an ``ActorCritic`` on ``len(env_fns)`` environments (``args.num_envs`` must match)."""
    if len(env_fns) != args.num_envs:
        raise ValueError(f"args.num_envs is {args.num_envs} but {len(env_fns)} env factories were given")
    torch.set_num_threads(args.torch_threads)
    torch.manual_seed(args.seed)
    run_dir = Path(args.run_dir)
    ckpt_path = run_dir / "checkpoint.pt"
    if args.resume:
        load_checkpoint(require_checkpoint(ckpt_path))  # nothing or junk to resume: said before servers start
    # the servers start in this thread
    envs = EnvSet([fn() for fn in env_fns], threads=args.env_threads, split=args.env_split)
    try:
        net = network_config(envs, args)
        model = ActorCritic(net)
        optimizer = make_optimizer(args, model)
        config = config_dict(args, net, env_config)
        global_step = update = 0
        if args.resume:
            ckpt = restore(ckpt_path, model, optimizer)
            global_step, update = ckpt.step, int(ckpt.extra["update"])
            torch.set_rng_state(ckpt.extra["torch_rng"])
            log(f"resumed from {ckpt_path} at step {global_step} (update {update})")
        writer = tb.TensorBoardLogger(run_dir / "tb", purge_step=global_step + 1 if global_step else None)
        writer.text("config", "```\n" + json.dumps(config, indent=2) + "\n```")
        storage = RolloutStorage(args.num_steps, args.num_envs, (net.obs_dim,), (net.act_dim,))
        with writer:
            return _loop(args, envs, model, optimizer, storage, writer, config, ckpt_path,
                         global_step, update, log)
    finally:
        envs.close()


class _Tally:
    """Episode returns, lengths and flight errors seen during collection (for logs and the result)."""

    def __init__(self, num_envs: int) -> None:
        self.ep_return, self.ep_len = np.zeros(num_envs), np.zeros(num_envs, dtype=np.int64)
        self.returns_window: deque[float] = deque(maxlen=20)
        self.lengths_window: deque[int] = deque(maxlen=20)
        self.all_returns: list[float] = []
        self.err_sum, self.err_n = np.zeros(2), 0

    def add(self, part: slice, reward: np.ndarray, done: np.ndarray, infos: list[dict[str, Any]]) -> None:
        self.ep_return[part] += reward
        self.ep_len[part] += 1
        for i in np.flatnonzero(done) + (part.start or 0):
            self.returns_window.append(float(self.ep_return[i]))
            self.lengths_window.append(int(self.ep_len[i]))
            self.all_returns.append(float(self.ep_return[i]))
            self.ep_return[i], self.ep_len[i] = 0.0, 0
        for info in infos:
            errs = flight_errors(info)
            if errs is not None:
                self.err_sum += errs
                self.err_n += 1

    def flight_error_means(self) -> tuple[float, float]:
        """Mean |heading error| and |altitude error| since the last call (NaN without reports)."""
        out = (self.err_sum[0] / self.err_n, self.err_sum[1] / self.err_n) if self.err_n else (math.nan,) * 2
        self.err_sum, self.err_n = np.zeros(2), 0
        return float(out[0]), float(out[1])


def collect(args: Args, envs: EnvSet, actor: FastActor, storage: RolloutStorage, obs: np.ndarray,
            tally: _Tally) -> np.ndarray:
    """Fill ``storage`` with ``args.num_steps`` steps of every env from ``obs``; returns the
    observation after the last step.

    The envs are served in the groups ``EnvSet.groups`` gives: each group's actions are chosen and
    sent, then the next group's, and a group's replies are read only when its turn comes again, so
    with split envs one half's servers integrate while the learner acts for the other half. Every
    env still takes exactly ``num_steps`` steps from the current policy, as in plain A2C.
    """
    groups = envs.groups(args.pipeline)
    storage.reset()
    sent: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
    row: list[tuple[np.ndarray, ...]] = []

    def act_and_send(part: slice) -> None:
        o = obs[part].copy()
        action, log_prob, value = actor.act(o)
        envs.send(part, np.clip(action, -1.0, 1.0))
        sent.append((o, action, log_prob, value))

    def finish(part: slice) -> None:
        o, action, log_prob, value = sent.pop(0)
        next_obs, reward, term, trunc, final_obs, infos = envs.receive(part)
        final_value = np.zeros(len(reward), dtype=np.float32)
        if trunc.any():  # bootstrap a time limit from the value of where the aircraft actually was
            final_value[trunc] = actor.value(final_obs[trunc])
        row.append((o, action, log_prob, value, reward * args.reward_scale, term, trunc, final_value))
        tally.add(part, reward, term | trunc, infos)
        obs[part] = next_obs
        if len(row) == len(groups):  # every group has answered this step: one storage row
            storage.add(*(np.concatenate(column) for column in zip(*row, strict=True)))
            row.clear()

    for t in range(args.num_steps):
        for part in groups:
            if t:
                finish(part)
            act_and_send(part)
    for part in groups:
        finish(part)
    return obs


def _loop(args: Args, envs: EnvSet, model: ActorCritic, optimizer: torch.optim.Optimizer,
          storage: RolloutStorage, writer: tb.TensorBoardLogger, config: dict[str, Any], ckpt_path: Path,
          global_step: int, update: int, log: Callable[[str], None]) -> TrainResult:
    obs = envs.reset(seed=args.seed + 7919 * update)  # a resumed run flies new courses
    tally = _Tally(args.num_envs)
    actor = FastActor(model, seed=args.seed + 7919 * update)
    start = last_ckpt = last_log = time.perf_counter()
    start_step, log_step = global_step, global_step

    def save() -> None:
        extra = {"update": update, "torch_rng": torch.get_rng_state(),
                 "elapsed_s": time.perf_counter() - start}
        save_checkpoint(ckpt_path, model=model, optimizer=optimizer, step=global_step, config=config,
                        extra=extra)

    # SIGINT/SIGTERM (agents.rl.run_guard): stop after the current update, checkpoint, raise Stopped.
    # Ctrl-C also reaches the envs' servers (same process group): the failing step then ends the loop.
    from agents.rl.run_guard import Stopped, stop_requested

    try:
        while global_step < args.total_timesteps and time.perf_counter() - start < args.budget_s \
            and not stop_requested():
            # Linear LR decay over whichever budget (steps or seconds) runs out first.
            progress = max(global_step / args.total_timesteps, (time.perf_counter() - start) / args.budget_s)
            lr = args.learning_rate * (1.0 - progress) if args.anneal_lr else args.learning_rate
            for group in optimizer.param_groups:
                group["lr"] = lr

            # ---- collect num_steps steps from every env ----
            obs = collect(args, envs, actor, storage, obs, tally)
            global_step += args.num_steps * args.num_envs

            # ---- learn from it ----
            last_values = actor.value(obs)
            batch = storage.batch(last_values, gamma=args.gamma, gae_lambda=args.gae_lambda)
            model.obs_norm.update(torch.from_numpy(batch.obs))
            losses = a2c_update(model, optimizer, batch, args)
            update += 1

            now = time.perf_counter()
            if update % args.log_every == 0:
                fps = (global_step - log_step) / max(now - last_log, 1e-9)
                heading_err, alt_err = tally.flight_error_means()
                rw, lw = tally.returns_window, tally.lengths_window
                applied = float(optimizer.param_groups[0]["lr"])  # one group: actor and critic share it
                metrics = {**losses, tb.LEARNING_RATE: applied, tb.learning_rate_tag("actor_critic"): applied,
                           tb.FPS: fps,
                           tb.CUMULATIVE_REWARD: float(np.mean(rw)) if rw else math.nan,
                           tb.EPISODE_LENGTH_MEAN: float(np.mean(lw)) if lw else math.nan,
                           tb.HEADING_ERROR_DEG: heading_err, tb.ALTITUDE_ERROR_M: alt_err}
                writer.scalars(metrics, global_step)
                log(f"update {update:6d} step {global_step:8d} fps {fps:6.0f} "
                    f"return {metrics[tb.CUMULATIVE_REWARD]:9.2f} len {metrics[tb.EPISODE_LENGTH_MEAN]:6.1f} "
                    f"hdg {metrics[tb.HEADING_ERROR_DEG]:5.1f} deg alt {metrics[tb.ALTITUDE_ERROR_M]:6.1f} m "
                    f"critic {losses[tb.CRITIC_LOSS]:.3g} lr {lr:.2e}")
                last_log, log_step = now, global_step
            if now - last_ckpt >= args.checkpoint_every_s:
                save()
                last_ckpt = now

    except Exception:
        if not stop_requested():
            raise
    save()
    if stop_requested():
        log(f"stopped by a signal at step {global_step}: checkpoint {ckpt_path}")
        raise Stopped(global_step, str(ckpt_path))
    elapsed = time.perf_counter() - start
    log(f"done: {global_step - start_step} steps in {elapsed:.1f} s "
        f"({(global_step - start_step) / max(elapsed, 1e-9):.0f} steps/s), checkpoint {ckpt_path}")
    return TrainResult(model=model, global_step=global_step, updates=update, elapsed_s=elapsed,
                       episode_returns=tally.all_returns, checkpoint=ckpt_path)
