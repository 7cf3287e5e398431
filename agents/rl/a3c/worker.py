"""One asynchronous A3C actor-learner (``Worker``): collect ``t_max`` steps, compute the update, apply it.

A worker runs in its own spawned process (``agents.rl.a3c.procs.worker_main``). Each round it copies
the global weights into its local networks, collects a rollout from its ``AgentsView`` (every agent of
the swarm acts with the same policy; their transitions are rows of one rollout), computes the losses and
gradients with ``agents.rl.a3c.losses`` and hands the clipped gradients to the shared optimisers of
``agents.rl.a3c.shared.Shared``. Episode and update reports go to the learner over ``out``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from agents.rl.a3c.agents_view import AgentsView, EpisodeTally, SwarmsView
from agents.rl.a3c.args import Args
from agents.rl.a3c.losses import (
    ActorCriticLoss,
    Intrinsic,
    actor_critic_loss,
    backward,
    clip_gradients,
    intrinsic_reward,
)
from agents.rl.a3c.messages import EpisodeReport, UpdateReport
from agents.rl.a3c.shared import Shared
from agents.rl.icm import ICM, CuriosityReward
from agents.rl.networks import ActorCritic, FastActor, bound_log_std_
from agents.rl.return_norm import ReturnStats, ReturnTracker
from agents.rl.rollout import RolloutStorage
from agents.rl.srcw import Hyperparams, TotalRewardNormaliser

__all__ = ["Rollout", "Worker"]


@dataclass
class Rollout:
    """One collected rollout of a worker: the storage, the observation after each step, the mask of
    flying rows, the observation after the last step."""

    storage: RolloutStorage
    next_obs: np.ndarray  # (T, N, obs_dim)
    active: np.ndarray  # (T, N) bool
    last_obs: np.ndarray  # (N, obs_dim)


class Worker:
    """One asynchronous actor-learner. ``run`` loops until the stop event or the step budget."""

    def __init__(self, worker_id: int, args: Args, view: AgentsView | SwarmsView, shared: Shared,
                 out: Any) -> None:
        self.id, self.args, self.view, self.g, self.out = worker_id, args, view, shared, out
        self.local = ActorCritic(shared.policy.config)
        # the global ICM's config: with SRCW its feature size and loss weights are the tuner's draw
        self.local_icm = ICM(view.obs_dim, view.act_dim, shared.icm.config) \
            if shared.icm is not None else None
        self.curiosity = CuriosityReward(args.icm)
        self.reward_normaliser = TotalRewardNormaliser()  # Table 1's reward_normalization (total reward)
        # Args.return_normalization: the run's shared statistics; a backend that shares none (a remote
        # worker's mirror) gets this worker's own
        self.return_stats: ReturnStats | None = None
        if args.return_normalization:
            self.return_stats = shared.return_stats if shared.return_stats is not None else ReturnStats()
        self.returns = ReturnTracker(view.n, args.gamma)
        self._seen_returns: list[np.ndarray] = []
        first = shared.hyper.read().rollout_length
        self.storage = RolloutStorage(first, view.n, (view.obs_dim,), (view.act_dim,))
        self.episode = 0
        self.local_steps = 0
        self._t_run = time.monotonic()  # Args.lr_anneal's clock: from this worker's start
        self.obs = view.reset(seed=args.seed * 1000 + worker_id)
        self.tallies = [EpisodeTally(rows.stop - rows.start) for rows in view.groups]
        self.n_envs = len(view.parts)  # environment steps per view step
        self.actor = FastActor(self.local, seed=args.seed * 1000 + worker_id)  # numpy views of local
        self._policy_params = [p for p in self.local.parameters() if p.requires_grad]
        # the ICM's two Table 1 learning-rate groups: forward and inverse models, then the encoder
        groups = self.local_icm.parameter_groups() if self.local_icm is not None else {}
        self._icm_head_params = groups.get("icm_learning_rate", [])
        self._icm_encoder_params = groups.get("curiosity_learning_rate", [])
        self._icm_params = self._icm_head_params + self._icm_encoder_params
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
            roll = self._collect(hp.rollout_length)
            self._learn(roll, hp)

    def _sync(self) -> None:
        """Copy the shared weights (and normaliser statistics) into the local networks, in place, so
        ``self.actor``'s numpy views see them."""
        with torch.no_grad():
            for mine, theirs in self._sync_pairs:
                mine.copy_(theirs)

    def _collect(self, length: int) -> Rollout:
        """``length`` steps (Table 1's rollout_length, live: SRCW's optional adjustment may change it).

        Each environment of the view (``view.parts``, rows ``view.groups``) is sent its next actions
        as soon as its states are in, before the next environment's are read: with several
        environments, one's servers integrate while the worker handles another's states and acts
        for it. With one environment this is step, read, act, as in any A3C worker."""
        v = self.view
        if self.storage.num_steps != length:
            self.storage = RolloutStorage(length, v.n, (v.obs_dim,), (v.act_dim,))
        st = self.storage
        st.reset()
        next_obs = np.zeros((length, v.n, v.obs_dim), np.float32)
        active = np.zeros((length, v.n), bool)
        parts = list(zip(v.parts, v.groups, strict=True))
        obs = self.obs
        action, logp, value = self.actor.act(obs)
        for part, rows in parts:
            part.step_async(np.clip(action[rows], -1.0, 1.0))
        for t in range(length):
            more = t + 1 < length
            self._count_steps()
            stepped, after = np.empty_like(obs), np.empty_like(obs)
            rewards, term, trunc = np.zeros(v.n), np.zeros(v.n, bool), np.zeros(v.n, bool)
            final: np.ndarray | None = None
            nxt = (np.empty_like(action), np.empty_like(logp), np.empty_like(value)) if more else None
            for g, (part, rows) in enumerate(parts):
                res = part.step_wait()
                if res.truncated.any():  # bootstrap a time-limit cut from the pre-reset observation
                    final = np.zeros(v.n, np.float32) if final is None else final
                    final[rows] = self.actor.value(res.obs)
                rewards[rows] = np.where(res.active, res.rewards, 0.0)
                dead = ~res.active  # inactive slots: a terminal no-op row, masked out of every loss
                term[rows], trunc[rows] = res.terminated | dead, res.truncated
                stepped[rows], active[t, rows] = res.obs, res.active
                if self.return_stats is not None:
                    self._seen_returns.append(self.returns.step(rewards[rows], res.active,
                                                                term[rows] | trunc[rows], rows))
                self.tallies[g].add(res)
                after[rows] = self._end_episode(g) if res.episode_over else res.obs
                if nxt is not None:
                    a, lp, val = self.actor.act(after[rows])
                    part.step_async(np.clip(a, -1.0, 1.0))
                    nxt[0][rows], nxt[1][rows], nxt[2][rows] = a, lp, val
            st.add(obs, action, logp, value, rewards, term, trunc, final)
            next_obs[t] = stepped
            obs = after
            if nxt is not None:
                action, logp, value = nxt
        self.obs = obs
        return Rollout(st, next_obs, active, obs.copy())

    def _count_steps(self) -> None:
        """One step of every environment of the view; the step that reaches the budget is stamped
        (``Shared.budget_reached``)."""
        self.local_steps += self.n_envs
        counter, reached = self.g.env_steps, self.g.budget_reached
        with counter.get_lock():
            counter.value += self.n_envs
            if reached is not None and counter.value >= self.args.total_env_steps and math.isnan(reached[0]):
                reached[0], reached[1] = time.monotonic(), float(counter.value)

    def _end_episode(self, group: int = 0) -> np.ndarray:
        """Report environment ``group``'s episode and start its next one (the other environments of a
        ``SwarmsView`` fly on); returns its rows' first observations."""
        t, rows = self.tallies[group], self.view.groups[group]
        mean_d, within = t.slot_stats()
        self.out.put(EpisodeReport(self.id, self.episode, int(self.g.env_steps.value), t.length,
                                   float(t.ext.mean()), float(t.int_.mean()), mean_d, within))
        self.episode += 1
        self.tallies[group] = EpisodeTally(rows.stop - rows.start)
        self.returns.reset(rows)
        return self.view.parts[group].reset()

    def gradients(self, roll: Rollout, hp: Hyperparams) -> tuple[ActorCriticLoss, Intrinsic, float, float]:
        """The update of ``roll`` on the local networks (``agents.rl.a3c.losses``): their ``.grad`` are
        left clipped; returns the losses and the actor-critic's and the ICM's norms before clipping."""
        a, st = self.args, roll.storage
        intrinsic = intrinsic_reward(self.local_icm, self.curiosity, self.local.obs_norm, st.obs, st.actions,
                                     roll.next_obs, roll.active)
        warming = self.g.policy_opt.steps < a.critic_warmup_updates
        divisor = self._fold_returns()
        ac = actor_critic_loss(self.local, st, roll.active, intrinsic.reward, roll.last_obs, gamma=a.gamma,
                               gae_lambda=a.gae_lambda, value_coef=a.value_coef,
                               entropy_coef=hp.entropy_coefficient, icm_beta=hp.icm_beta,
                               reward_scale=a.reward_scale, critic_only=warming,
                               normaliser=self.reward_normaliser, normalise=hp.reward_normalization,
                               return_std=divisor, bound_coef=a.action_bound_coef)
        backward(ac, intrinsic, self.local, self.local_icm)
        grad_norm = clip_gradients(self._policy_params, hp.gradient_clipping_norm)
        icm_norm = clip_gradients(self._icm_params, hp.gradient_clipping_norm) \
            if intrinsic.loss is not None else math.nan
        return ac, intrinsic, grad_norm, icm_norm

    def _fold_returns(self) -> float:
        """Fold the returns of the last rollout into the return statistics; the divisor of its rewards
        (1 without ``Args.return_normalization``)."""
        stats = self.return_stats
        if stats is None:
            return 1.0
        if self._seen_returns:
            seen = np.concatenate(self._seen_returns)
            self._seen_returns.clear()
            with self.g.policy_opt.lock:  # shared buffers, like the observation statistics: one writer
                stats.fold(seen)
        return stats.std

    def _learn(self, roll: Rollout, hp: Hyperparams) -> None:
        ac, intrinsic, grad_norm, icm_norm = self.gradients(roll, hp)
        per_row = intrinsic.reward.sum(0)
        for tally, rows in zip(self.tallies, self.view.groups, strict=True):
            tally.int_ += per_row[rows]
        # a non-finite gradient is reported (SRCW reacts), never applied
        a = self.args
        applied = math.isfinite(grad_norm)
        warming = self.g.policy_opt.steps < a.critic_warmup_updates  # the actor got no gradient
        lr = a.policy_learning_rate(int(self.g.env_steps.value), time.monotonic() - self._t_run)
        if applied:
            self.g.policy_opt.apply([p.grad for p in self._policy_params], lr=lr)
            bound_log_std_(self.g.policy, a.log_std_max)
        icm_applied = intrinsic.loss is not None and math.isfinite(icm_norm)
        if icm_applied:
            self.g.icm_opt.apply([p.grad for p in self._icm_head_params], lr=hp.icm_learning_rate)
            self.g.curiosity_opt.apply([p.grad for p in self._icm_encoder_params],
                                       lr=hp.curiosity_learning_rate)
        rates = [("actor", lr * a.actor_lr_scale if applied and not warming else 0.0),
                 ("critic", lr if applied else 0.0)]
        if self.local_icm is not None:
            rates += [("icm", hp.icm_learning_rate if icm_applied else 0.0),
                      ("curiosity", hp.curiosity_learning_rate if icm_applied else 0.0)]
        if not self.args.freeze_obs_norm:
            obs = torch.from_numpy(roll.storage.obs[roll.active])
            with self.g.policy_opt.lock:  # the normaliser's buffers are shared too; one writer at a time
                self.g.policy.obs_norm.update(obs)
        self.out.put(UpdateReport(
            self.id, self.g.policy_opt.steps, int(self.g.env_steps.value), float(ac.policy_loss.detach()),
            float(ac.value_loss.detach()), float(ac.entropy.detach()) / self.view.act_dim, grad_norm,
            intrinsic.inverse_loss, intrinsic.forward_loss, ac.ext_reward_mean, ac.int_reward_mean,
            entropy_loss=-float(ac.entropy.detach()), learning_rates=tuple(rates)))
