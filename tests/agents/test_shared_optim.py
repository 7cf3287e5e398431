"""The shared optimisers: same maths as torch's, and one step count for every process."""

from __future__ import annotations

import torch
import torch.multiprocessing as mp
from torch import nn

from agents.rl.shared_optim import (
    SharedAdam,
    SharedRMSprop,
    load_state_tensors,
    make_shared_optimiser,
    state_tensors,
)


def _model(seed: int = 0) -> nn.Module:
    torch.manual_seed(seed)
    return nn.Sequential(nn.Linear(3, 4), nn.Tanh(), nn.Linear(4, 2))


def _grads_for(model: nn.Module, x: torch.Tensor) -> list[torch.Tensor]:
    model.zero_grad()
    model(x).pow(2).sum().backward()
    return [p.grad.detach().clone() for p in model.parameters()]  # type: ignore[union-attr]


def test_single_process_adam_matches_torch_adam() -> None:
    ours, ref = _model(), _model()
    ours.share_memory()
    opt = SharedAdam(ours.parameters(), lr=1e-2)
    ref_opt = torch.optim.Adam(ref.parameters(), lr=1e-2)
    gen = torch.Generator().manual_seed(1)
    for _ in range(25):
        x = torch.randn(5, 3, generator=gen)
        opt.apply(_grads_for(ours, x))
        ref_opt.zero_grad()
        ref(x).pow(2).sum().backward()
        ref_opt.step()
    for a, b in zip(ours.parameters(), ref.parameters(), strict=True):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)
    assert opt.steps == 25


def test_single_process_rmsprop_matches_torch_rmsprop() -> None:
    ours, ref = _model(), _model()
    ours.share_memory()
    opt = SharedRMSprop(ours.parameters(), lr=1e-2, alpha=0.99, eps=1e-5)
    ref_opt = torch.optim.RMSprop(ref.parameters(), lr=1e-2, alpha=0.99, eps=1e-5)
    gen = torch.Generator().manual_seed(2)
    for _ in range(10):
        x = torch.randn(5, 3, generator=gen)
        opt.apply(_grads_for(ours, x))
        ref_opt.zero_grad()
        ref(x).pow(2).sum().backward()
        ref_opt.step()
    for a, b in zip(ours.parameters(), ref.parameters(), strict=True):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


def _worker(opt: SharedAdam, n: int, grad_value: float) -> None:
    torch.set_num_threads(1)
    for _ in range(n):
        opt.apply([torch.full_like(p, grad_value) for p in opt.params])


def test_step_count_and_moments_are_shared_across_processes() -> None:
    """Two processes x 30 updates == one Adam run of 60 updates (constant gradient).

    With a per-process step count (pytorch-a3c#12) each process would bias-correct as if at step
    1..30, and the parameters would end elsewhere.
    """
    ours, ref = _model(), _model()
    ours.share_memory()
    opt = SharedAdam(ours.parameters(), lr=1e-2)
    ctx = mp.get_context("spawn")
    procs = [ctx.Process(target=_worker, args=(opt, 30, 0.5)) for _ in range(2)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(timeout=60)
        assert p.exitcode == 0
    assert opt.steps == 60
    ref_opt = torch.optim.Adam(ref.parameters(), lr=1e-2)
    for _ in range(60):
        for p in ref.parameters():
            p.grad = torch.full_like(p, 0.5)
        ref_opt.step()
    for a, b in zip(ours.parameters(), ref.parameters(), strict=True):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(opt.exp_avg[0], torch.full_like(opt.exp_avg[0], 0.5 * (1 - 0.9**60)))


def test_state_round_trip_and_errors() -> None:
    m = _model()
    m.share_memory()
    opt = make_shared_optimiser("adam", m.parameters(), lr=1e-3)
    opt.apply([torch.ones_like(p) for p in opt.params])
    saved = {k: v.clone() for k, v in state_tensors(opt).items()}
    m2 = _model()
    m2.share_memory()
    opt2 = make_shared_optimiser("adam", m2.parameters(), lr=1e-3)
    load_state_tensors(opt2, saved)
    assert opt2.steps == 1
    torch.testing.assert_close(opt2.exp_avg_sq[1], opt.exp_avg_sq[1])  # type: ignore[attr-defined]
    try:
        opt.apply([torch.ones(7)])
    except ValueError as e:
        assert "gradients" in str(e)
    else:
        raise AssertionError("a wrong gradient list must be refused")
    try:
        SharedAdam(_model().parameters())
    except ValueError as e:
        assert "share_memory" in str(e)
    else:
        raise AssertionError("unshared parameters must be refused")
