"""The A3C-ICM update of one rollout: the intrinsic reward and the actor-critic loss (Mnih et al. 2016,
Pathak et al. 2017). The one copy of this maths: the offline workers (``agents.rl.a3c.worker``) and
the online trackers of ``testbed up --learn`` (``agents.rl.a3c.online.tracker``) both call it.

A rollout is ``T`` steps of ``N`` agents (``agents.rl.rollout.RolloutStorage``) plus the observation
after each step and a ``(T, N)`` mask of the rows where an agent was flying; every mean below is over
those rows only (a finished agent's rows are terminal no-ops). Per update:

1. ``intrinsic_reward``: the ICM's forward error on every flying row, ``r_int`` (normalised if the
   ``ICMConfig`` says so), and the ICM loss to train it on;
2. ``actor_critic_loss``: rewards ``reward_scale * (r_ext + icm_beta * r_int)`` (the total divided by its
   running standard deviation first when Table 1's ``reward_normalization`` is on), bootstrapped n-step
   returns (GAE with ``gae_lambda = 1``) and ``A = R - V(s)``, the policy loss ``-mean(log pi * A)``,
   the critic loss ``0.5 * mean((R - V)^2)`` and the entropy; ``update_loss`` weighs them, dropping the
   actor's terms during the critic warm-up; with ``bound_coef > 0`` (``Args.action_bound_coef``, not
   part of the published A3C loss) the actor also pays ``action_bound_loss`` for means outside [-1, 1];
3. ``backward`` (one pass for both losses: the ICM and the actor-critic share no parameter, so each
   network gets exactly its own loss's gradients) and ``clip_gradients`` (one global norm per network).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from agents.rl.icm import ICM, CuriosityReward
from agents.rl.networks import ActorCritic, clip_action
from agents.rl.rollout import RolloutStorage, compute_gae
from agents.rl.srcw import TotalRewardNormaliser

__all__ = ["ActorCriticLoss", "Intrinsic", "action_bound_loss", "actor_critic_loss", "backward",
           "clip_gradients", "intrinsic_reward", "update_loss"]


@dataclass(frozen=True)
class Intrinsic:
    """The ICM's part of one update."""

    reward: np.ndarray
    """``r_int`` per row, ``(T, N)`` float32, 0 where the agent was not flying."""
    loss: torch.Tensor | None
    """The ICM loss to train it on (None: no ICM, or no row to learn from)."""
    inverse_loss: float
    forward_loss: float


@dataclass(frozen=True)
class ActorCriticLoss:
    """The actor-critic part of one update (``loss`` is differentiable; the rest is for the logs)."""

    loss: torch.Tensor
    policy_loss: torch.Tensor
    value_loss: torch.Tensor
    entropy: torch.Tensor
    """Summed over the action components (per row), masked mean over rows."""
    ext_reward_mean: float
    """Mean extrinsic reward over the flying rows, before mixing and scaling."""
    int_reward_mean: float
    """Mean ``r_int`` over the flying rows."""


def intrinsic_reward(icm: ICM | None, curiosity: CuriosityReward, obs_norm: nn.Module, obs: np.ndarray,
                     actions: np.ndarray, next_obs: np.ndarray, active: np.ndarray) -> Intrinsic:
    """``r_int`` per row and the ICM loss over the flying rows of a rollout.

    ``obs``/``next_obs`` are ``(T, N, obs_dim)``, ``actions`` ``(T, N, act_dim)`` (the raw samples: the
    ICM regresses the clipped action the environment applied), ``active`` ``(T, N)`` bool. The ICM reads
    observations through the policy's normaliser ``obs_norm``, as the policy does.
    """
    t, n = active.shape
    if icm is None or not active.any():
        return Intrinsic(np.zeros((t, n), np.float32), None, math.nan, math.nan)
    mask = torch.from_numpy(np.ascontiguousarray(active).reshape(-1))
    d, a = obs.shape[-1], actions.shape[-1]
    o = obs_norm(torch.from_numpy(np.ascontiguousarray(obs).reshape(-1, d))[mask])
    nxt = obs_norm(torch.from_numpy(np.ascontiguousarray(next_obs).reshape(-1, d))[mask])
    act = clip_action(torch.from_numpy(np.ascontiguousarray(actions).reshape(-1, a))[mask])
    out = icm(o, act, nxt)
    flat = np.zeros(t * n, np.float32)
    flat[mask.numpy()] = curiosity(out.intrinsic_reward).numpy()
    return Intrinsic(flat.reshape(t, n), out.loss, float(out.inverse_loss.detach()),
                     float(out.forward_loss.detach()))


def update_loss(policy_loss: torch.Tensor, value_loss: torch.Tensor, entropy: torch.Tensor,
                value_coef: float, entropy_coef: float, critic_only: bool) -> torch.Tensor:
    """The actor-critic loss of one update; ``critic_only`` (the critic warm-up) drops the actor terms,
    so the actor gets no gradient at all and the shared optimiser leaves it untouched."""
    if critic_only:
        return value_coef * value_loss
    return policy_loss + value_coef * value_loss - entropy_coef * entropy


def action_bound_loss(mean: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """``sum_i relu(|mean_i| - 1)^2`` per row, masked mean over rows: zero while every component of the
    Gaussian mean ``(rows, act_dim)`` is inside the action box [-1, 1]."""
    excess = (mean.abs() - 1.0).clamp(min=0.0).pow(2).sum(-1)
    return (excess * mask).sum() / mask.sum().clamp(min=1.0)


def actor_critic_loss(net: ActorCritic, rollout: RolloutStorage, active: np.ndarray, r_int: np.ndarray,
                      last_obs: np.ndarray, *, gamma: float, gae_lambda: float, value_coef: float,
                      entropy_coef: float, icm_beta: float, reward_scale: float,
                      critic_only: bool, normaliser: TotalRewardNormaliser | None = None,
                      normalise: bool = False, return_std: float = 1.0,
                      bound_coef: float = 0.0) -> ActorCriticLoss:
    """The A3C loss of a full rollout (module docstring, step 2); ``rollout`` is not modified.

    ``last_obs`` ``(N, obs_dim)`` is the observation after the last row (its value bootstraps the
    returns); a time-limit cut inside the rollout is bootstrapped from ``rollout.final_values``.
    ``return_std`` divides the rewards last (``Args.return_normalization``; 1: off), clipped to
    +-10 like ``agents.rl.return_norm.ReturnStats.scale``. ``bound_coef`` weighs
    ``action_bound_loss`` on the actor's mean (``Args.action_bound_coef``; 0: off).
    """
    ext = rollout.rewards
    total = ext + np.float32(icm_beta) * r_int  # eq. 4, with Table 1's icm_beta
    if normaliser is not None and active.any():  # Table 1's reward_normalization: the total reward
        total = total.copy()
        total[active] = normaliser(total[active], normalise)
    rewards = total * np.float32(reward_scale)
    if return_std != 1.0:
        rewards = np.clip(rewards / np.float32(return_std), -10.0, 10.0).astype(np.float32)
    with torch.no_grad():
        last_v = net.value(torch.from_numpy(np.ascontiguousarray(last_obs, np.float32))).numpy()
    adv, ret = compute_gae(rewards, rollout.values, rollout.terminated, rollout.truncated, last_v,
                           gamma=gamma, gae_lambda=gae_lambda, final_values=rollout.final_values)
    d, a = rollout.obs.shape[-1], rollout.actions.shape[-1]
    m = torch.from_numpy(np.ascontiguousarray(active).reshape(-1)).float()
    denom = m.sum().clamp(min=1.0)
    logp, ent, v = net.evaluate(torch.from_numpy(rollout.obs.reshape(-1, d)),
                                torch.from_numpy(rollout.actions.reshape(-1, a)))
    adv_t, ret_t = torch.from_numpy(adv.reshape(-1)), torch.from_numpy(ret.reshape(-1))
    policy_loss = -(logp * adv_t * m).sum() / denom
    value_loss = 0.5 * ((ret_t - v).pow(2) * m).sum() / denom
    entropy = (ent * m).sum() / denom
    loss = update_loss(policy_loss, value_loss, entropy, value_coef, entropy_coef, critic_only)
    if bound_coef > 0.0 and not critic_only:
        obs = torch.from_numpy(rollout.obs.reshape(-1, d))
        loss = loss + bound_coef * action_bound_loss(net.actor(net.obs_norm(obs)), m)
    any_active = bool(active.any())
    return ActorCriticLoss(loss, policy_loss, value_loss, entropy,
                           float(ext[active].mean()) if any_active else 0.0,
                           float(r_int[active].mean()) if any_active else 0.0)


def backward(ac: ActorCriticLoss, intrinsic: Intrinsic, net: nn.Module, icm: nn.Module | None) -> None:
    """Fresh gradients of both losses on ``net`` (and ``icm``): one backward pass over their sum."""
    net.zero_grad(set_to_none=True)
    if icm is not None and intrinsic.loss is not None:
        icm.zero_grad(set_to_none=True)
        torch.autograd.backward(ac.loss + intrinsic.loss)
    else:
        torch.autograd.backward(ac.loss)


def clip_gradients(params: list[nn.Parameter], max_norm: float) -> float:
    """Clip the gradients of ``params`` in place to one global norm; returns the norm before clipping
    (non-finite: the update must not be applied)."""
    return float(nn.utils.clip_grad_norm_(params, max_norm, foreach=True))
