"""Optimisers whose whole state lives in shared memory, for asynchronous (A3C) workers.

Every tensor of the optimiser state -- Adam's first and second moments *and its step count*,
RMSprop's square average -- is allocated eagerly and moved to shared memory before the workers
start, so every worker process updates the same statistics. pytorch-a3c's ``SharedAdam`` once kept
the step count as a per-process Python int (ikostrikov/pytorch-a3c#12): each worker then applied
its own bias correction, as if Adam had just started, for as long as it ran. Here the step count is
one shared ``int64`` tensor incremented under a shared lock, together with the moment updates, so
the bias correction uses the number of updates the *global* network has received.

Workers pass their local gradients explicitly (``apply(grads)``) instead of aliasing the global
parameters' ``.grad`` to local tensors (the subtle ``ensure_shared_grads`` of pytorch-a3c#49): the
global parameters never carry a ``.grad`` and nothing depends on which process touched them first.

The lock serialises one optimiser update at a time (a few hundred microseconds for the testbed's
small networks); gradient computation, the expensive part, stays fully parallel.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import torch
import torch.multiprocessing as mp
from torch import nn


class _SharedOptimiser:
    """Common part: parameter list, shared step counter, shared lock, learning rate."""

    def __init__(self, params: Iterable[nn.Parameter], lr: float,
                 lr_scales: Sequence[float] | None = None) -> None:
        self.params: list[nn.Parameter] = [p for p in params if p.requires_grad]
        if not self.params:
            raise ValueError("shared optimiser: no trainable parameters given")
        if not lr > 0.0:
            raise ValueError(f"shared optimiser: learning rate must be > 0, got {lr!r}")
        # per-parameter multipliers of the learning rate (e.g. a slower actor than critic)
        self.lr_scales = [1.0] * len(self.params) if lr_scales is None else [float(x) for x in lr_scales]
        if len(self.lr_scales) != len(self.params) or not all(x > 0.0 for x in self.lr_scales):
            raise ValueError(f"shared optimiser: lr_scales must be {len(self.params)} positive numbers, "
                             f"got {list(lr_scales or [])}")
        for p in self.params:
            if not p.is_shared():
                raise ValueError(
                    "shared optimiser: parameters must be in shared memory; call model.share_memory() first"
                )
        self.lr = float(lr)
        self.step_count = torch.zeros((), dtype=torch.int64).share_memory_()
        self.lock: Any = mp.get_context("spawn").Lock()

    @property
    def steps(self) -> int:
        """How many updates the shared parameters have received, over all processes."""
        return int(self.step_count.item())

    def _check(self, grads: Sequence[torch.Tensor | None]) -> None:
        if len(grads) != len(self.params):
            raise ValueError(f"shared optimiser: got {len(grads)} gradients "
                             f"for {len(self.params)} parameters")
        for i, (g, p) in enumerate(zip(grads, self.params, strict=True)):
            if g is not None and g.shape != p.shape:
                raise ValueError(f"shared optimiser: gradient {i} has shape {tuple(g.shape)}, "
                                 f"parameter has {tuple(p.shape)}")

    def apply(self, grads: Sequence[torch.Tensor | None], lr: float | None = None) -> int:
        """Apply one update from ``grads`` (aligned with ``self.params``; ``None`` = no gradient).

        ``lr`` overrides the learning rate for this update (SRCW tunes the curiosity learning rate
        live). Returns the global step number of this update (1 for the first).
        """
        self._check(grads)
        step_lr = self.lr if lr is None else float(lr)
        with self.lock, torch.no_grad():
            self.step_count += 1
            step = int(self.step_count.item())
            self._update(grads, step, step_lr)
        return step

    def _update(self, grads: Sequence[torch.Tensor | None], step: int, lr: float) -> None:
        raise NotImplementedError


class SharedAdam(_SharedOptimiser):
    """Adam (Kingma & Ba) with moments and step count shared by every process.

    Update rule identical to ``torch.optim.Adam`` (no weight decay, no amsgrad), so a
    single-process run of ``apply`` matches it to rounding.
    """

    def __init__(self, params: Iterable[nn.Parameter], lr: float = 1e-4,
                 betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8,
                 lr_scales: Sequence[float] | None = None) -> None:
        super().__init__(params, lr, lr_scales)
        self.beta1, self.beta2 = float(betas[0]), float(betas[1])
        self.eps = float(eps)
        self.exp_avg = [torch.zeros_like(p).share_memory_() for p in self.params]
        self.exp_avg_sq = [torch.zeros_like(p).share_memory_() for p in self.params]

    def _update(self, grads: Sequence[torch.Tensor | None], step: int, lr: float) -> None:
        bias1 = 1.0 - self.beta1**step
        bias2 = 1.0 - self.beta2**step
        step_size = lr / bias1
        live = [i for i, g in enumerate(grads) if g is not None]
        if not live:
            return
        gs = [g for g in grads if g is not None]
        ps: list[torch.Tensor] = [self.params[i] for i in live]
        ms, vs = [self.exp_avg[i] for i in live], [self.exp_avg_sq[i] for i in live]
        # The same arithmetic as one loop of mul_/add_/addcmul_/sqrt/addcdiv_ per parameter, in a few
        # multi-tensor kernels (about 5x fewer dispatches for the 10-20 small tensors here).
        torch._foreach_mul_(ms, self.beta1)
        torch._foreach_add_(ms, gs, alpha=1.0 - self.beta1)
        torch._foreach_mul_(vs, self.beta2)
        torch._foreach_addcmul_(vs, gs, gs, value=1.0 - self.beta2)
        denom = torch._foreach_sqrt(vs)
        torch._foreach_div_(denom, math.sqrt(bias2))
        torch._foreach_add_(denom, self.eps)
        torch._foreach_addcdiv_(ps, ms, denom, [-step_size * self.lr_scales[i] for i in live])


class SharedRMSprop(_SharedOptimiser):
    """RMSprop (no momentum, not centred) with a shared square average, as in the A3C paper.

    Same rule as ``torch.optim.RMSprop(alpha=..., eps=...)``.
    """

    def __init__(self, params: Iterable[nn.Parameter], lr: float = 7e-4, alpha: float = 0.99,
                 eps: float = 1e-5, lr_scales: Sequence[float] | None = None) -> None:
        super().__init__(params, lr, lr_scales)
        self.alpha = float(alpha)
        self.eps = float(eps)
        self.square_avg = [torch.zeros_like(p).share_memory_() for p in self.params]

    def _update(self, grads: Sequence[torch.Tensor | None], step: int, lr: float) -> None:
        live = [i for i, g in enumerate(grads) if g is not None]
        if not live:
            return
        gs = [g for g in grads if g is not None]
        ps: list[torch.Tensor] = [self.params[i] for i in live]
        ss = [self.square_avg[i] for i in live]
        torch._foreach_mul_(ss, self.alpha)
        torch._foreach_addcmul_(ss, gs, gs, value=1.0 - self.alpha)
        denom = torch._foreach_sqrt(ss)
        torch._foreach_add_(denom, self.eps)
        torch._foreach_addcdiv_(ps, gs, denom, [-lr * self.lr_scales[i] for i in live])


def make_shared_optimiser(kind: str, params: Iterable[nn.Parameter], lr: float,
                          lr_scales: Sequence[float] | None = None) -> _SharedOptimiser:
    """``kind`` is ``"adam"`` or ``"rmsprop"``; ``lr_scales`` multiplies ``lr`` per (trainable) parameter."""
    if kind == "adam":
        return SharedAdam(params, lr=lr, lr_scales=lr_scales)
    if kind == "rmsprop":
        return SharedRMSprop(params, lr=lr, lr_scales=lr_scales)
    raise ValueError(f"unknown shared optimiser {kind!r}; expected 'adam' or 'rmsprop'")


def state_tensors(opt: _SharedOptimiser) -> dict[str, torch.Tensor]:
    """The optimiser state as a flat name -> tensor dict (for checkpoints)."""
    out: dict[str, torch.Tensor] = {"step_count": opt.step_count}
    for name in ("exp_avg", "exp_avg_sq", "square_avg"):
        for i, t in enumerate(getattr(opt, name, [])):
            out[f"{name}.{i}"] = t
    return out


def load_state_tensors(opt: _SharedOptimiser, state: dict[str, torch.Tensor]) -> None:
    """Copy a ``state_tensors`` dict back in place (the shared storage is kept)."""
    mine = state_tensors(opt)
    missing = sorted(set(mine) - set(state))
    if missing:
        raise ValueError(f"optimiser state is missing {missing[:3]}... ({len(missing)} tensors)")
    with torch.no_grad():
        for k, t in mine.items():
            if state[k].shape != t.shape:
                raise ValueError(f"optimiser state {k}: shape {tuple(state[k].shape)} != {tuple(t.shape)}")
            t.copy_(state[k])
