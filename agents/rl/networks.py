"""Actor-critic networks for continuous control: Gaussian policy, value head, observation normaliser.

Design choices (and why):

* **Separate actor and critic MLPs** (tanh, 64-64 by default, as SB3's A2C/PPO ``MlpPolicy``): the
  critic's loss scale then never reshapes the policy's features, which matters with one optimiser.
* **Orthogonal init** (gain sqrt(2) hidden, 0.01 policy head, 1.0 value head): the policy starts
  near a zero-mean action with the same spread everywhere, the standard A2C/PPO recipe.
* **State-independent log-std** (one learned parameter per action dimension): exploration noise is
  a global knob the entropy term acts on directly; a state-dependent head adds variance to an
  estimator (A2C's) that has plenty already.
* **Clipped, not tanh-squashed, actions**: the Gaussian sample is stored and scored unchanged (so its
  log-probability is exact, no Jacobian term and no atanh of a saturated value), and only what the
  environment receives is clipped to [-1, 1]. The deterministic action is then ``clip(mean)``, which
  saturates exactly like the scripted PID pilot it is compared with.
* **Observation normaliser inside the model** (running mean/variance buffers): it travels with the
  weights in the state dict, so a shipped policy needs no separate statistics file.
* **A numpy path for acting** (``FastActor``): a rollout samples one action per env step from a batch
  of 1-4 observations, where torch's per-module dispatch costs ~100 us and the arithmetic ~2 us.
  ``FastActor`` reads the same parameters through numpy views (no copy: in-place optimiser steps and
  ``load_state_dict`` show through) and computes the same mean, value and log-probability in ~22 us.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn
from torch.distributions import Normal

_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


@dataclass(frozen=True)
class NetworkConfig:
    """Shape of an ``ActorCritic``; saved with every checkpoint and policy so it can be rebuilt."""

    obs_dim: int
    """Length of the (flat) observation vector."""
    act_dim: int
    """Number of continuous action components, each in [-1, 1]."""
    hidden: tuple[int, ...] = (64, 64)
    """Hidden layer widths of both the actor and the critic MLP."""
    log_std_init: float = -0.5
    """Initial log standard deviation of the policy (std 0.61: explores, but rarely hits the clip)."""

    def to_dict(self) -> dict[str, object]:
        """Plain-JSON form (the hidden tuple becomes a list)."""
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, object]) -> NetworkConfig:
        """Inverse of ``to_dict``; raises ``ValueError`` naming a missing key."""
        try:
            return cls(obs_dim=int(d["obs_dim"]), act_dim=int(d["act_dim"]),  # type: ignore[call-overload]
                       hidden=tuple(int(h) for h in d["hidden"]),  # type: ignore[attr-defined]
                       log_std_init=float(d.get("log_std_init", -0.5)))  # type: ignore[arg-type]
        except KeyError as exc:
            raise ValueError(f"network config lacks {exc.args[0]!r}: {d}") from None


def layer_init(layer: nn.Linear, gain: float = math.sqrt(2.0)) -> nn.Linear:
    """Orthogonal weights with ``gain``, zero bias."""
    nn.init.orthogonal_(layer.weight, gain)
    nn.init.zeros_(layer.bias)
    return layer


def mlp(in_dim: int, hidden: tuple[int, ...], out_dim: int, out_gain: float) -> nn.Sequential:
    """Tanh MLP with orthogonal init; the last layer uses ``out_gain``."""
    layers: list[nn.Module] = []
    for width in hidden:
        layers += [layer_init(nn.Linear(in_dim, width)), nn.Tanh()]
        in_dim = width
    layers.append(layer_init(nn.Linear(in_dim, out_dim), out_gain))
    return nn.Sequential(*layers)


class ObsNormalizer(nn.Module):
    """Running mean/variance of observations (Chan et al.'s parallel update), applied as a clipped z-score.

    Statistics change only when ``update`` is called; A2C calls it once per rollout with that rollout's
    observations, just before the gradient step (as SB3's ``VecNormalize`` folds in what it has seen).
    """

    mean: torch.Tensor
    var: torch.Tensor
    count: torch.Tensor

    def __init__(self, dim: int, clip: float = 10.0, eps: float = 1e-8) -> None:
        super().__init__()
        self.clip = clip
        self.eps = eps
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(dim, dtype=torch.float64))
        self.register_buffer("count", torch.tensor(0.0, dtype=torch.float64))
        self._cache: tuple[float, torch.Tensor, torch.Tensor] | None = None

    @torch.no_grad()
    def update(self, batch: torch.Tensor) -> None:
        """Fold a ``(N, dim)`` batch into the statistics."""
        self.fold(*self.moments(batch, self.mean.shape[0]))

    @staticmethod
    @torch.no_grad()
    def moments(batch: torch.Tensor, dim: int) -> tuple[float, np.ndarray, np.ndarray]:
        """A ``(N, dim)`` batch's count, mean and biased variance (float64), as ``fold`` takes them."""
        x = batch.reshape(-1, dim).to(torch.float64)
        if x.shape[0] == 0:
            return 0.0, np.zeros(dim), np.ones(dim)
        return float(x.shape[0]), x.mean(0).numpy(), x.var(0, unbiased=False).numpy()

    def fold(self, n: float, b_mean: np.ndarray, b_var: np.ndarray) -> None:
        """Fold a batch's ``moments`` into the statistics, in place (Chan et al.)."""
        if n == 0:
            return
        # numpy over views of the buffers: the float64 operations a tensor version would do, in the
        # same order, without a dispatch for each of them on these tiny vectors
        mean, var, count = self.mean.numpy(), self.var.numpy(), self.count.numpy()
        c = float(count)
        total = c + n
        delta = b_mean - mean
        m2 = var * c + b_var * n + delta * delta * c * n / total
        mean += delta * n / total
        var[...] = m2 / total
        count[...] = total

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        count = float(self.count)
        if count == 0.0:
            return obs
        if self._cache is None or self._cache[0] != count:  # float32 copies, refreshed when stats change
            self._cache = (count, self.mean.float(), torch.rsqrt(self.var + self.eps).float())
        _, mean, inv_std = self._cache
        return ((obs - mean) * inv_std).clamp(-self.clip, self.clip)


class ActorCritic(nn.Module):
    """Gaussian actor and value critic over a flat observation (see the module docstring)."""

    def __init__(self, config: NetworkConfig) -> None:
        super().__init__()
        self.config = config
        self.obs_norm = ObsNormalizer(config.obs_dim)
        self.actor = mlp(config.obs_dim, config.hidden, config.act_dim, out_gain=0.01)
        self.critic = mlp(config.obs_dim, config.hidden, 1, out_gain=1.0)
        self.log_std = nn.Parameter(torch.full((config.act_dim,), float(config.log_std_init)))

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        """``V(obs)``, shape ``obs.shape[:-1]``."""
        v: torch.Tensor = self.critic(self.obs_norm(obs)).squeeze(-1)
        return v

    @torch.no_grad()
    def act(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Sample for a rollout: ``(raw action, log-prob, value)``; clip the action before the env."""
        z = self.obs_norm(obs)  # once for both heads: this runs every env step
        mean, std = self.actor(z), self.log_std.exp()
        noise = torch.randn_like(mean)
        log_prob = (-0.5 * noise.pow(2) - self.log_std - _HALF_LOG_2PI).sum(-1)
        return mean + std * noise, log_prob, self.critic(z).squeeze(-1)

    def evaluate(self, obs: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor,
                                                                         torch.Tensor]:
        """With gradients: ``(log-prob of actions, entropy, value)``, each of shape ``obs.shape[:-1]``."""
        z = self.obs_norm(obs)
        mean = self.actor(z)
        dist = Normal(mean, self.log_std.exp().expand_as(mean), validate_args=False)
        return dist.log_prob(actions).sum(-1), dist.entropy().sum(-1), self.critic(z).squeeze(-1)

    @torch.no_grad()
    def mean_action(self, obs: torch.Tensor) -> torch.Tensor:
        """The deterministic action, ``clip(mean, -1, 1)``."""
        mean: torch.Tensor = self.actor(self.obs_norm(obs)).clamp(-1.0, 1.0)
        return mean


class FastActor:
    """``ActorCritic.act`` in numpy, over live views of ``model``'s parameters (module docstring).

    ``act(obs)`` returns ``(raw action, log-prob, value)`` as float32 arrays, like ``model.act`` with
    its own random stream (``seed``). The views stay valid as long as the model's tensors are updated
    in place (optimisers, ``load_state_dict``, ``ObsNormalizer.update``); a model whose parameters are
    replaced by new tensors needs a new ``FastActor``.
    """

    def __init__(self, model: ActorCritic, seed: int | None = None) -> None:
        self.model = model
        self.rng = np.random.default_rng(seed)
        self._actor = self._layers(model.actor)
        self._critic = self._layers(model.critic)
        self._log_std = model.log_std.detach().numpy()
        self._count_view = model.obs_norm.count.numpy()  # 0-d view: reading it skips torch's dispatch
        self._norm_count = -1.0
        self._mean = np.zeros(model.config.obs_dim, np.float32)
        self._inv_std = np.ones(model.config.obs_dim, np.float32)

    @staticmethod
    def _layers(net: nn.Sequential) -> list[tuple[np.ndarray, np.ndarray]]:
        layers = [m for m in net if isinstance(m, nn.Linear)]
        if len(layers) != sum(1 for _ in net) // 2 + 1 or not all(
            isinstance(m, nn.Tanh) for m in list(net)[1::2]
        ):
            raise TypeError("FastActor expects Linear/Tanh MLPs as built by networks.mlp")
        return [(m.weight.detach().numpy().T, m.bias.detach().numpy()) for m in layers]

    def _normalise(self, obs: np.ndarray) -> np.ndarray:
        norm = self.model.obs_norm
        count = float(self._count_view)
        if count == 0.0:
            return obs
        if count != self._norm_count:  # float32 copies, refreshed when the statistics change
            self._mean = norm.mean.numpy().astype(np.float32)
            self._inv_std = (1.0 / np.sqrt(norm.var.numpy() + norm.eps)).astype(np.float32)
            self._norm_count = count
        out: np.ndarray = np.clip((obs - self._mean) * self._inv_std, -norm.clip, norm.clip)
        return out

    @staticmethod
    def _mlp(layers: list[tuple[np.ndarray, np.ndarray]], x: np.ndarray) -> np.ndarray:
        for w, b in layers[:-1]:
            x = np.tanh(x @ w + b)
        w, b = layers[-1]
        out: np.ndarray = x @ w + b
        return out

    def act(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Sample for a rollout: ``(raw action, log-prob, value)``; clip the action before the env."""
        z = self._normalise(np.asarray(obs, dtype=np.float32))
        mean = self._mlp(self._actor, z)
        noise = self.rng.standard_normal(mean.shape, dtype=np.float32)
        log_std = self._log_std
        log_prob = (-0.5 * noise * noise - log_std - np.float32(_HALF_LOG_2PI)).sum(-1)
        action = mean + np.exp(log_std) * noise
        value = self._mlp(self._critic, z)[..., 0]
        return action.astype(np.float32), log_prob.astype(np.float32), value.astype(np.float32)

    def mean_action(self, obs: np.ndarray) -> np.ndarray:
        """The deterministic action, ``clip(mean, -1, 1)``, as float32 (``ActorCritic.mean_action``)."""
        mean = self._mlp(self._actor, self._normalise(np.asarray(obs, dtype=np.float32)))
        out: np.ndarray = np.clip(mean, -1.0, 1.0).astype(np.float32)
        return out

    def value(self, obs: np.ndarray) -> np.ndarray:
        """``V(obs)`` as float32."""
        out: np.ndarray = self._mlp(self._critic, self._normalise(np.asarray(obs, np.float32)))[..., 0]
        return out.astype(np.float32)


def bound_log_std_(model: ActorCritic, log_std_max: float | None) -> None:
    """Project the policy's log-std onto ``<= log_std_max`` in place (``Args.log_std_max``; None: no-op).

    In place, so ``FastActor`` views and shared-memory tensors stay valid. Called after every update of
    the actor-critic, it makes the bound a constraint of the optimisation, not of the distribution:
    the log-prob and entropy keep their plain Gaussian form.
    """
    if log_std_max is not None:
        with torch.no_grad():
            model.log_std.clamp_(max=float(log_std_max))


def clip_action(action: torch.Tensor) -> torch.Tensor:
    """What the environment receives for a sampled action."""
    return action.clamp(-1.0, 1.0)
