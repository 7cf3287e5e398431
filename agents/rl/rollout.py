"""Rollout storage, n-step returns and GAE(lambda) for on-policy actor-critic learners (pure numpy).

No environment, no network, no torch: arrays in, arrays out, so the maths is tested against hand
computed values (``tests/agents/test_rollout.py``) and shared by ``a2c`` (target) and ``a3c``
(trackers).

Conventions (one row per step ``t`` of a rollout of ``T`` steps over ``E`` environments):

* ``obs[t]`` is the observation the action ``actions[t]`` was chosen from; ``values[t] = V(obs[t])``.
* ``rewards[t]``, ``terminated[t]`` and ``truncated[t]`` come from the ``env.step`` that
  ``actions[t]`` caused, i.e. they describe the transition ``obs[t] -> obs[t+1]``.
* ``terminated[t]``: the episode reached a terminal state (crash, capture): the future is worth 0.
* ``truncated[t]``: the episode was cut by a time limit or an outside reset. The state after it is
  *not* terminal, so its worth is bootstrapped from ``final_values[t] = V(final_obs)``, the value of
  the observation the env returned before the automatic reset (Gymnasium's ``final_obs``). Where
  ``truncated[t]`` is false, ``final_values[t]`` is ignored.
* After either flag the next row starts a new episode: nothing is propagated across it.
* ``last_values[e] = V(obs[T])``: the value of the observation after the last stored step, used to
  bootstrap the final row when it did not end an episode.

If both flags are set (Gymnasium allows it) termination wins: a terminal state is worth 0.

The one-step TD error is ``delta[t] = r[t] + gamma * next_value[t] * (1 - terminated[t]) - values[t]``
with ``next_value[t]`` = ``final_values[t]`` if truncated, else ``values[t+1]`` (or ``last_values``
for the last row). GAE is ``A[t] = delta[t] + gamma * lam * (1 - done[t]) * A[t+1]`` and the critic's
target is ``returns = A + values`` (Schulman et al. 2016). With ``lam = 1`` this equals the
bootstrapped n-step return of ``n_step_returns`` (the A3C/A2C return of Mnih et al. 2016).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float32]
BoolArray = NDArray[np.bool_]


def _next_values(values: FloatArray, last_values: FloatArray, truncated: BoolArray,
                 final_values: FloatArray) -> FloatArray:
    """V(s_{t+1}) per row: the next row's value, ``last_values`` after the last row, and the final
    observation's value where the episode was truncated (the next row belongs to a new episode)."""
    nxt = np.empty_like(values)
    nxt[:-1] = values[1:]
    nxt[-1] = last_values
    return np.where(truncated, final_values, nxt).astype(values.dtype, copy=False)


def _as_inputs(rewards: ArrayLike, values: ArrayLike, terminated: ArrayLike, truncated: ArrayLike,
               final_values: ArrayLike | None) -> tuple[FloatArray, FloatArray, BoolArray, BoolArray,
                                                        FloatArray]:
    r = np.asarray(rewards, dtype=np.float32)
    if r.ndim != 2:
        raise ValueError(f"rewards must have shape (T, E), got {r.shape}")
    v = np.asarray(values, dtype=np.float32)
    term = np.asarray(terminated, dtype=np.bool_)
    trunc = np.asarray(truncated, dtype=np.bool_)
    fin = np.zeros_like(r) if final_values is None else np.asarray(final_values, dtype=np.float32)
    for name, arr in (("values", v), ("terminated", term), ("truncated", trunc), ("final_values", fin)):
        if arr.shape != r.shape:
            raise ValueError(f"{name} must have the shape of rewards {r.shape}, got {arr.shape}")
    return r, v, term, trunc, fin


def _as_last(last_values: ArrayLike, num_envs: int) -> FloatArray:
    last = np.asarray(last_values, dtype=np.float32)
    if last.shape != (num_envs,):
        raise ValueError(f"last_values must have shape ({num_envs},), got {last.shape}")
    return last


def compute_gae(rewards: ArrayLike, values: ArrayLike, terminated: ArrayLike, truncated: ArrayLike,
                last_values: ArrayLike, *, gamma: float, gae_lambda: float,
                final_values: ArrayLike | None = None) -> tuple[FloatArray, FloatArray]:
    """Generalised advantage estimates and critic targets for a ``(T, E)`` rollout.

    Args:
        rewards, values, terminated, truncated, final_values: ``(T, E)`` arrays (module docstring).
        last_values: ``(E,)`` value of the observation after the last row.
        gamma: discount factor in [0, 1].
        gae_lambda: GAE lambda in [0, 1]; 0 gives one-step TD advantages, 1 gives n-step returns.

    Returns:
        ``(advantages, returns)``, both float32 ``(T, E)``; ``returns = advantages + values``.
    """
    if not (0.0 <= gamma <= 1.0 and 0.0 <= gae_lambda <= 1.0):
        raise ValueError(f"gamma and gae_lambda must lie in [0, 1], got {gamma}, {gae_lambda}")
    r, v, term, trunc, fin = _as_inputs(rewards, values, terminated, truncated, final_values)
    last = _as_last(last_values, r.shape[1])
    nxt = _next_values(v, last, trunc, fin)
    not_terminal = 1.0 - term.astype(np.float32)
    continues = 1.0 - (term | trunc).astype(np.float32)
    deltas = r + gamma * nxt * not_terminal - v
    advantages = np.zeros_like(r)
    running = np.zeros(r.shape[1], dtype=np.float32)
    for t in range(r.shape[0] - 1, -1, -1):
        running = deltas[t] + gamma * gae_lambda * continues[t] * running
        advantages[t] = running
    return advantages, advantages + v


def n_step_returns(rewards: ArrayLike, terminated: ArrayLike, truncated: ArrayLike,
                   last_values: ArrayLike, *, gamma: float,
                   final_values: ArrayLike | None = None) -> FloatArray:
    """Bootstrapped n-step discounted returns ``R[t] = r[t] + gamma * R[t+1]`` over a ``(T, E)`` rollout.

    ``R`` after the last row is ``last_values``; after a terminal step it is 0 and after a truncated
    step it is ``final_values[t]``. Row ``t`` therefore looks ``T - t`` steps ahead at most, as in A3C.
    Written independently of ``compute_gae`` (it needs no values), so each checks the other at lam=1.
    """
    if not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma must lie in [0, 1], got {gamma}")
    r, _, term, trunc, fin = _as_inputs(rewards, np.zeros_like(np.asarray(rewards, np.float32)),
                                        terminated, truncated, final_values)
    running = _as_last(last_values, r.shape[1]).copy()
    out = np.zeros_like(r)
    for t in range(r.shape[0] - 1, -1, -1):
        tail = np.where(term[t], 0.0, np.where(trunc[t], fin[t], running))
        running = (r[t] + gamma * tail).astype(np.float32)
        out[t] = running
    return out


class RolloutBatch(NamedTuple):
    """A finished rollout flattened to ``T * E`` samples (row-major: step, then env)."""

    obs: FloatArray
    actions: FloatArray
    log_probs: FloatArray
    values: FloatArray
    advantages: FloatArray
    returns: FloatArray


@dataclass
class RolloutStorage:
    """Fixed-size buffer for ``num_steps`` steps of ``num_envs`` environments.

    Usage per update::

        storage.reset()
        for _ in range(storage.num_steps):
            storage.add(obs, action, log_prob, value, reward, terminated, truncated, final_value)
        batch = storage.batch(last_values, gamma=0.99, gae_lambda=0.95)

    ``final_value`` is the critic's value of the pre-reset observation where ``truncated`` is true
    (anything where it is false). ``log_probs`` are stored for logging and for learners that need the
    behaviour policy; A2C recomputes them with gradients from ``obs`` and ``actions``.
    """

    num_steps: int
    num_envs: int
    obs_shape: tuple[int, ...]
    action_shape: tuple[int, ...]

    def __post_init__(self) -> None:
        if self.num_steps < 1 or self.num_envs < 1:
            raise ValueError(f"num_steps and num_envs must be >= 1, got {self.num_steps}, {self.num_envs}")
        te = (self.num_steps, self.num_envs)
        self.obs = np.zeros(te + tuple(self.obs_shape), dtype=np.float32)
        self.actions = np.zeros(te + tuple(self.action_shape), dtype=np.float32)
        self.log_probs = np.zeros(te, dtype=np.float32)
        self.values = np.zeros(te, dtype=np.float32)
        self.rewards = np.zeros(te, dtype=np.float32)
        self.terminated = np.zeros(te, dtype=np.bool_)
        self.truncated = np.zeros(te, dtype=np.bool_)
        self.final_values = np.zeros(te, dtype=np.float32)
        self.step = 0

    @property
    def full(self) -> bool:
        """True once ``num_steps`` rows have been added since the last ``reset``."""
        return self.step == self.num_steps

    def reset(self) -> None:
        """Start a new rollout (old rows are overwritten, not cleared)."""
        self.step = 0

    def add(self, obs: ArrayLike, action: ArrayLike, log_prob: ArrayLike, value: ArrayLike,
            reward: ArrayLike, terminated: ArrayLike, truncated: ArrayLike,
            final_value: ArrayLike | None = None) -> None:
        """Store one step of every env (each argument has a leading ``num_envs`` axis)."""
        if self.full:
            raise IndexError(f"rollout already holds {self.num_steps} steps; call reset() first")
        t = self.step
        for name, dst, src in (("obs", self.obs, obs), ("action", self.actions, action),
                               ("log_prob", self.log_probs, log_prob), ("value", self.values, value),
                               ("reward", self.rewards, reward), ("terminated", self.terminated, terminated),
                               ("truncated", self.truncated, truncated)):
            arr = np.asarray(src)
            if arr.shape != dst.shape[1:]:
                raise ValueError(f"{name} must have shape {dst.shape[1:]}, got {arr.shape}")
            dst[t] = arr
        self.final_values[t] = 0.0 if final_value is None else np.asarray(final_value, dtype=np.float32)
        self.step += 1

    def advantages_and_returns(self, last_values: ArrayLike, *, gamma: float,
                               gae_lambda: float) -> tuple[FloatArray, FloatArray]:
        """GAE advantages and returns, ``(T, E)`` each, for the stored (full) rollout."""
        if not self.full:
            raise ValueError(f"rollout holds {self.step} of {self.num_steps} steps")
        return compute_gae(self.rewards, self.values, self.terminated, self.truncated, last_values,
                           gamma=gamma, gae_lambda=gae_lambda, final_values=self.final_values)

    def batch(self, last_values: ArrayLike, *, gamma: float, gae_lambda: float) -> RolloutBatch:
        """Compute advantages and flatten everything to ``T * E`` samples."""
        adv, ret = self.advantages_and_returns(last_values, gamma=gamma, gae_lambda=gae_lambda)
        n = self.num_steps * self.num_envs
        return RolloutBatch(
            obs=self.obs.reshape((n,) + tuple(self.obs_shape)),
            actions=self.actions.reshape((n,) + tuple(self.action_shape)),
            log_probs=self.log_probs.reshape(n),
            values=self.values.reshape(n),
            advantages=adv.reshape(n),
            returns=ret.reshape(n),
        )
