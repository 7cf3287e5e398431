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

Flat storage. ``flatten_parameters`` moves a parameter list into one contiguous shared buffer (the
parameters become views of it, values kept). An optimiser over such a list keeps its moments in one
buffer laid out the same way and, when every parameter has a gradient, updates the whole buffer with
one kernel per operation instead of one per parameter (``apply`` also takes the gradients as one flat
tensor in that layout). The arithmetic is the same element by element; only the dispatch changes.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import torch
import torch.multiprocessing as mp
from torch import nn


def flatten_parameters(params: Iterable[nn.Parameter]) -> torch.Tensor:
    """Move ``params`` (trainable ones, in order) into one contiguous shared buffer; returns it.

    Each parameter becomes a view of its slice (``p.data`` is rebound, the value is kept), so the
    module, its ``state_dict`` and the processes it is sent to all see the one buffer. Call it before
    an optimiser or anything else keeps references to the old tensors.
    """
    ps = [p for p in params if p.requires_grad]
    if not ps:
        raise ValueError("flatten_parameters: no trainable parameters given")
    if len({p.dtype for p in ps}) != 1:
        dtypes = sorted({str(p.dtype) for p in ps})
        raise ValueError(f"flatten_parameters: parameters of several dtypes {dtypes}")
    flat: torch.Tensor = torch.empty(sum(p.numel() for p in ps), dtype=ps[0].dtype).share_memory_()
    offset = 0
    with torch.no_grad():
        for p in ps:
            n = p.numel()
            view = flat[offset:offset + n].view(p.shape)
            view.copy_(p)
            p.data = view
            offset += n
    return flat


def flat_view(tensors: Sequence[torch.Tensor]) -> torch.Tensor | None:
    """One 1-D tensor over ``tensors`` when they are contiguous, back-to-back slices of one storage in
    this order (as ``flatten_parameters`` leaves them), else None."""
    first = tensors[0]
    storage, start = first.untyped_storage().data_ptr(), first.storage_offset()
    offset = start
    for t in tensors:
        if (t.untyped_storage().data_ptr() != storage or t.storage_offset() != offset
                or not t.is_contiguous() or t.dtype != first.dtype):
            return None
        offset += t.numel()
    return torch.as_strided(first.detach(), (offset - start,), (1,), start)


def _flat_zeros(like: Sequence[torch.Tensor]) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """A zeroed shared buffer for ``like`` and its per-tensor views (same layout as ``flat_view``)."""
    flat: torch.Tensor = torch.zeros(sum(t.numel() for t in like), dtype=like[0].dtype).share_memory_()
    views, offset = [], 0
    for t in like:
        views.append(flat[offset:offset + t.numel()].view(t.shape))
        offset += t.numel()
    return flat, views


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
        self.numel = sum(p.numel() for p in self.params)
        self.flat_params = flat_view(self.params)
        """The parameters as one 1-D view (None unless they were ``flatten_parameters``'d)."""
        # (start, stop, lr scale): maximal runs of equal scale, each updated by one kernel
        self._runs: list[tuple[int, int, float]] = []
        offset = 0
        for p, s in zip(self.params, self.lr_scales, strict=True):
            if self._runs and self._runs[-1][2] == s:
                self._runs[-1] = (self._runs[-1][0], offset + p.numel(), s)
            else:
                self._runs.append((offset, offset + p.numel(), s))
            offset += p.numel()
        self._scratch: torch.Tensor | None = None  # per process (not pickled): the flat update's denominator

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_scratch"] = None  # each process makes its own; sharing it would race
        return state

    def _denominator(self) -> torch.Tensor:
        if self._scratch is None:
            self._scratch = torch.empty(self.numel, dtype=self.params[0].dtype)
        return self._scratch

    def _add_runs(self, source: torch.Tensor, denom: torch.Tensor, value: float) -> None:
        """``flat_params[run] += value * scale * source[run] / denom[run]`` for each run of equal lr scale."""
        assert self.flat_params is not None
        if len(self._runs) == 1:
            self.flat_params.addcdiv_(source, denom, value=value * self._runs[0][2])
            return
        for a, b, scale in self._runs:
            self.flat_params[a:b].addcdiv_(source[a:b], denom[a:b], value=value * scale)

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

    def apply(self, grads: Sequence[torch.Tensor | None] | torch.Tensor, lr: float | None = None) -> int:
        """Apply one update from ``grads`` (aligned with ``self.params``; ``None`` = no gradient), or
        from one 1-D tensor holding every parameter's gradient back to back in ``self.params`` order.

        ``lr`` overrides the learning rate for this update (SRCW tunes the curiosity learning rate
        live). Returns the global step number of this update (1 for the first).
        """
        flat: torch.Tensor | None = None
        if isinstance(grads, torch.Tensor):
            if grads.shape != (self.numel,):
                raise ValueError(f"shared optimiser: flat gradient has shape {tuple(grads.shape)}, "
                                 f"expected ({self.numel},)")
            flat = grads
        else:
            self._check(grads)
            if self.flat_params is not None and all(g is not None for g in grads):
                flat = torch.cat([g.reshape(-1) for g in grads if g is not None])
        if flat is not None and self.flat_params is None:  # parameters not flattened: per-tensor path
            grads, flat = self._split(flat), None
        step_lr = self.lr if lr is None else float(lr)
        with self.lock, torch.no_grad():
            self.step_count += 1
            step = int(self.step_count.item())
            if flat is not None:
                self._update_flat(flat, step, step_lr)
            else:
                assert not isinstance(grads, torch.Tensor)
                self._update(grads, step, step_lr)
        return step

    def _split(self, flat: torch.Tensor) -> list[torch.Tensor | None]:
        """Per-parameter views of a flat gradient."""
        out: list[torch.Tensor | None] = []
        offset = 0
        for p in self.params:
            out.append(flat[offset:offset + p.numel()].view(p.shape))
            offset += p.numel()
        return out

    def _update(self, grads: Sequence[torch.Tensor | None], step: int, lr: float) -> None:
        raise NotImplementedError

    def _update_flat(self, grad: torch.Tensor, step: int, lr: float) -> None:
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
        self._exp_avg_flat, self.exp_avg = _flat_zeros(self.params)
        self._exp_avg_sq_flat, self.exp_avg_sq = _flat_zeros(self.params)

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

    def _update_flat(self, grad: torch.Tensor, step: int, lr: float) -> None:
        # _update's operations, in the same order, each over the whole buffer at once
        assert self.flat_params is not None
        bias1 = 1.0 - self.beta1**step
        bias2 = 1.0 - self.beta2**step
        step_size = lr / bias1
        m, v = self._exp_avg_flat, self._exp_avg_sq_flat
        m.mul_(self.beta1).add_(grad, alpha=1.0 - self.beta1)
        v.mul_(self.beta2).addcmul_(grad, grad, value=1.0 - self.beta2)
        denom = torch.sqrt(v, out=self._denominator()).div_(math.sqrt(bias2)).add_(self.eps)
        self._add_runs(m, denom, -step_size)


class SharedRMSprop(_SharedOptimiser):
    """RMSprop (no momentum, not centred) with a shared square average, as in the A3C paper.

    Same rule as ``torch.optim.RMSprop(alpha=..., eps=...)``.
    """

    def __init__(self, params: Iterable[nn.Parameter], lr: float = 7e-4, alpha: float = 0.99,
                 eps: float = 1e-5, lr_scales: Sequence[float] | None = None) -> None:
        super().__init__(params, lr, lr_scales)
        self.alpha = float(alpha)
        self.eps = float(eps)
        self._square_avg_flat, self.square_avg = _flat_zeros(self.params)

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

    def _update_flat(self, grad: torch.Tensor, step: int, lr: float) -> None:
        assert self.flat_params is not None
        s = self._square_avg_flat
        s.mul_(self.alpha).addcmul_(grad, grad, value=1.0 - self.alpha)
        denom = torch.sqrt(s, out=self._denominator()).add_(self.eps)
        self._add_runs(grad, denom, -lr)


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
