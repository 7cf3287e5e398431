"""Intrinsic Curiosity Module (Pathak et al., 2017) for continuous actions.

Three parts, one ``nn.Module``:

* feature encoder ``phi(s)`` -- an MLP on the state vector (the testbed's observations are vectors,
  not pixels, so the paper's conv head becomes two ``Linear`` layers);
* inverse model ``g(phi(s_t), phi(s_{t+1})) -> a_hat`` -- with continuous actions a *regression*
  head (tanh output, mean-squared error against the clipped action) replaces the paper's softmax;
  it is what shapes ``phi`` to keep only what the agent's actions influence;
* forward model -- its squared error is the curiosity. Two variants (``ICMConfig.reward_space``):

  - ``"state"``, the paper's eqs. 1-2 exactly as written: ``s_hat_{t+1} = f_forward(s_t, a_t)``
    (eq. 1) on the state itself, and ``r_intrinsic = ||s_hat_{t+1} - s_{t+1}||^2`` (eq. 2, the
    squared Euclidean norm: a sum over the state's components). The encoder then feeds only the
    inverse model.
  - ``"feature"``, Pathak et al.'s form: ``f(phi(s_t), a_t) -> phi_hat(s_{t+1})`` and
    ``r_int = 0.5 * mean((phi_hat - phi(s_{t+1}))^2)`` over the features -- the inverse model shapes
    ``phi`` to keep what the agent's actions influence, so unpredictable but uncontrollable parts of
    the state (the target's manoeuvres) earn no curiosity.

  The default is the one a measurement chose (``ICMConfig.reward_space``; ``bench/icm_reward_space``).

The "state" ``s`` is the observation the policy sees (after its running normaliser). The agent is
trained on ``r_ext + icm_beta * r_int`` (eq. 4 with Table 1's ``icm_beta``); icm_beta is not part of
this module because SRCW tunes it live.

Two learning rates, as Table 1 has them (``parameter_groups``): ``icm_learning_rate`` is "the
learning rate for the ICM's internal forward and inverse models" -- it drives the two heads;
``curiosity_learning_rate``, "specifically for curiosity-based updates", drives the shared feature
encoder ``phi`` whose representation decides what counts as novel. Each group has its own optimiser
in the learners, so SRCW can move one without the other.

Loss ``inverse_loss_weight * L_inv + forward_loss_weight * L_fwd`` (the reference implementation's
``(1-beta) L_inv + beta L_fwd`` with beta = 0.2, times its LR scale 10, gives 8 and 2; we default to
0.8 and 0.2 and let the ICM have its own learning rate instead of a scale). The forward loss does
not push on the *target* features ``phi(s_{t+1})`` (detached): otherwise the cheapest way to cut the
forward error is to shrink every feature towards zero and curiosity vanishes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import torch
from torch import nn


@dataclass(frozen=True)
class ICMConfig:
    """Shape and loss weights of the ICM."""

    feature_dim: int = 64
    """Size of phi(s) (Table 1's ``feature_dim``, 64 .. 256; the reference uses 288 for 42x42 frames)."""
    hidden_dim: int = 128
    """Hidden width of encoder, inverse and forward MLPs (reference: 256 for pixel features)."""
    inverse_loss_weight: float = 0.8
    """Weight of the inverse (action regression) loss; 1 - beta with the paper's beta = 0.2."""
    forward_loss_weight: float = 0.2
    """Weight of the forward (feature prediction) loss; the paper's beta = 0.2."""
    reward_space: Literal["feature", "state"] = "feature"
    """Where the forward error that makes the intrinsic reward is measured: ``"state"`` is eq. 2 as
    written, ``"feature"`` Pathak et al.'s feature space (module docstring). Default chosen by
    measurement: on recorded swarm transitions the feature-space reward ranks novel transitions
    above familiar ones better (README "Where we depart from the paper", ``bench/icm_reward_space.py``)."""
    normalise_reward: bool = False
    """Divide r_int alone by a running standard deviation. Not the paper's normalisation (that is of
    the total reward, ``agents.rl.srcw.TotalRewardNormaliser``); off by default."""
    action_clip: float = 1.0
    """Actions are regressed after clipping to +-action_clip (what the environment applies)."""

    def __post_init__(self) -> None:
        if self.feature_dim < 1 or self.hidden_dim < 1:
            raise ValueError("ICMConfig: feature_dim and hidden_dim must be >= 1")
        if self.inverse_loss_weight < 0 or self.forward_loss_weight < 0:
            raise ValueError("ICMConfig: loss weights must be >= 0")
        if self.reward_space not in ("feature", "state"):
            raise ValueError(f"ICMConfig: reward_space must be 'feature' or 'state', "
                             f"got {self.reward_space!r}")


@dataclass(frozen=True)
class ICMOutput:
    """Everything one ICM pass over a batch of transitions gives."""

    loss: torch.Tensor  # weighted sum, scalar, differentiable
    inverse_loss: torch.Tensor  # scalar
    forward_loss: torch.Tensor  # scalar
    intrinsic_reward: torch.Tensor  # (batch,), detached, before normalisation


def _mlp(n_in: int, n_hidden: int, n_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(n_in, n_hidden), nn.ELU(), nn.Linear(n_hidden, n_out))


class ICM(nn.Module):
    """Feature encoder + inverse model + forward model for continuous actions."""

    def __init__(self, obs_dim: int, act_dim: int, config: ICMConfig | None = None) -> None:
        super().__init__()
        if obs_dim < 1 or act_dim < 1:
            raise ValueError(f"ICM: obs_dim and act_dim must be >= 1, got {obs_dim}, {act_dim}")
        self.config = config or ICMConfig()
        c = self.config
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.encoder = _mlp(obs_dim, c.hidden_dim, c.feature_dim)
        self.inverse = nn.Sequential(_mlp(2 * c.feature_dim, c.hidden_dim, act_dim), nn.Tanh())
        if c.reward_space == "feature":
            self.forward_model = _mlp(c.feature_dim + act_dim, c.hidden_dim, c.feature_dim)
        else:  # eq. 1: f_forward(s_t, a_t) on the state itself
            self.forward_model = _mlp(obs_dim + act_dim, c.hidden_dim, obs_dim)

    def parameter_groups(self) -> dict[str, list[nn.Parameter]]:
        """Trainable parameters by the Table 1 learning rate that drives them: ``icm_learning_rate`` for
        the forward and inverse models, ``curiosity_learning_rate`` for the feature encoder."""
        # in ``named_parameters`` order, so a list of names filtered the same way lines up with each
        named = [(n, p) for n, p in self.named_parameters() if p.requires_grad]
        heads = [p for n, p in named if not n.startswith("encoder.")]
        encoder = [p for n, p in named if n.startswith("encoder.")]
        return {"icm_learning_rate": heads, "curiosity_learning_rate": encoder}

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        """phi(s) for a batch of observations (batch, obs_dim) -> (batch, feature_dim)."""
        phi: torch.Tensor = self.encoder(obs)
        return phi

    def forward(self, obs: torch.Tensor, action: torch.Tensor, next_obs: torch.Tensor) -> ICMOutput:
        """Losses and intrinsic reward for transitions (s_t, a_t, s_{t+1}), each batch-first."""
        self._check_shapes(obs, action, next_obs)
        c = self.config
        a = action.clamp(-c.action_clip, c.action_clip) / c.action_clip
        phi, phi_next = self.features(obs), self.features(next_obs)
        a_hat = self.inverse(torch.cat([phi, phi_next], dim=-1))
        inverse_loss = 0.5 * (a_hat - a).pow(2).mean()
        if c.reward_space == "feature":
            pred = self.forward_model(torch.cat([phi, a], dim=-1))
            per_sample = 0.5 * (pred - phi_next.detach()).pow(2).mean(dim=-1)
        else:  # eq. 2: r = ||s_hat_{t+1} - s_{t+1}||^2
            pred = self.forward_model(torch.cat([obs, a], dim=-1))
            per_sample = (pred - next_obs).pow(2).sum(dim=-1)
        forward_loss = per_sample.mean()
        loss = c.inverse_loss_weight * inverse_loss + c.forward_loss_weight * forward_loss
        return ICMOutput(loss, inverse_loss, forward_loss, per_sample.detach())

    def _check_shapes(self, obs: torch.Tensor, action: torch.Tensor, next_obs: torch.Tensor) -> None:
        ok = (obs.dim() == 2 and obs.shape[1] == self.obs_dim and next_obs.shape == obs.shape
              and action.dim() == 2 and action.shape == (obs.shape[0], self.act_dim))
        if not ok:
            raise ValueError(
                f"ICM expects obs/next_obs (B, {self.obs_dim}) and action (B, {self.act_dim}); got "
                f"{tuple(obs.shape)}, {tuple(action.shape)}, {tuple(next_obs.shape)}"
            )


class RunningStd:
    """Running standard deviation of a reward stream (Chan et al.'s parallel update), per worker.

    Kept outside the module on purpose: the ICM's parameters are shared between workers and
    re-synchronised from the global copy, and statistics stored as buffers would be overwritten.
    """

    def __init__(self, eps: float = 1e-8) -> None:
        self.mean, self.var, self.count, self.eps = 0.0, 1.0, eps, eps

    def update(self, x: torch.Tensor) -> None:
        """Fold in a batch of values."""
        n = int(x.numel())
        if n == 0:
            return
        b_mean, b_var = float(x.mean()), float(x.var(unbiased=False))
        delta, total = b_mean - self.mean, self.count + n
        self.mean += delta * n / total
        m2 = self.var * self.count + b_var * n + delta * delta * self.count * n / total
        self.var, self.count = m2 / total, total

    @property
    def std(self) -> float:
        """sqrt(var), never below sqrt(eps)."""
        return math.sqrt(max(self.var, self.eps))


class CuriosityReward:
    """Turns an ICM pass into the per-step intrinsic reward, normalised if the config says so."""

    def __init__(self, config: ICMConfig) -> None:
        self.normalise = config.normalise_reward
        self.stats = RunningStd()

    def __call__(self, raw: torch.Tensor) -> torch.Tensor:
        """raw (batch,) -> reward (batch,), detached."""
        raw = raw.detach()
        if not self.normalise:
            return raw
        self.stats.update(raw)
        return raw / self.stats.std
