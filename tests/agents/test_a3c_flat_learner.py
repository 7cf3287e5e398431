"""The learner's flat storage does the same maths: flat parameter buffers and flat gradient packets
give bit-identical updates to the per-tensor optimiser, the observation moments fold in exactly as
the tensor formula, and parameter snapshots round-trip."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest
import torch
import torch.multiprocessing as mp
from torch import nn

from agents.rl.a3c.args import Args
from agents.rl.a3c.gradient_worker import FlatGrads, GradientPacket, StatePacker, apply_packet, make_task
from agents.rl.a3c.messages import UpdateReport
from agents.rl.a3c.shared import build_shared
from agents.rl.networks import ObsNormalizer
from agents.rl.shared_optim import SharedAdam, SharedRMSprop, flat_view, flatten_parameters


def _net(seed: int) -> nn.Module:
    torch.manual_seed(seed)
    return nn.Sequential(nn.Linear(7, 33), nn.Tanh(), nn.Linear(33, 19), nn.Linear(19, 3))


@pytest.mark.parametrize("cls", [SharedAdam, SharedRMSprop])
def test_flat_buffers_update_exactly_as_per_tensor_ones(cls: type[SharedAdam] | type[SharedRMSprop]) -> None:
    per_tensor, flat = _net(0), _net(0)
    per_tensor.share_memory()
    flat.share_memory()
    before = [p.detach().clone() for p in flat.parameters()]
    buffer = flatten_parameters(flat.parameters())
    assert all(torch.equal(a, b) for a, b in zip(before, flat.parameters(), strict=True))  # values kept
    assert buffer.numel() == sum(p.numel() for p in flat.parameters())
    scales = [0.5, 0.5, 1.0, 1.0, 0.5, 0.25]  # three runs of equal scale
    ref = cls(per_tensor.parameters(), lr=1e-2, lr_scales=scales)
    opt = cls(flat.parameters(), lr=1e-2, lr_scales=scales)
    assert ref.flat_params is None and opt.flat_params is not None
    assert opt.flat_params.data_ptr() == buffer.data_ptr()
    gen = torch.Generator().manual_seed(3)
    for i in range(60):
        grads: list[torch.Tensor | None] = [torch.randn(p.shape, generator=gen) for p in flat.parameters()]
        if i % 7 == 3:
            grads[1] = None  # one parameter without a gradient: the per-tensor path, on the same buffers
        ref.apply(grads)
        if i % 3 == 0 and all(g is not None for g in grads):  # the flat form a packet carries
            opt.apply(torch.cat([g.reshape(-1) for g in grads if g is not None]))
        else:
            opt.apply(grads)
    assert opt.steps == ref.steps == 60
    for a, b in zip(per_tensor.parameters(), flat.parameters(), strict=True):
        assert torch.equal(a, b)
    assert not torch.equal(next(flat.parameters()), before[0])  # the updates moved the parameters
    with pytest.raises(ValueError, match="flat gradient has shape"):
        opt.apply(torch.zeros(3))


def test_flat_view_is_none_unless_the_tensors_are_back_to_back() -> None:
    a, b = torch.zeros(3), torch.zeros(4)
    assert flat_view([a, b]) is None
    buf = torch.arange(10.0)
    v = flat_view([buf[0:4].view(2, 2), buf[4:10]])
    assert v is not None and torch.equal(v, buf)
    assert flat_view([buf[4:10], buf[0:4]]) is None  # out of order


def _worker(opt: SharedAdam, n: int) -> None:
    torch.set_num_threads(1)
    for _ in range(n):
        opt.apply(torch.full((opt.numel,), 0.5))


@pytest.mark.process
def test_flat_buffers_stay_shared_across_spawned_processes() -> None:
    ours, ref = _net(1), _net(1)
    ours.share_memory()
    flatten_parameters(ours.parameters())
    opt = SharedAdam(ours.parameters(), lr=1e-2)
    procs = [mp.get_context("spawn").Process(target=_worker, args=(opt, 20)) for _ in range(2)]
    for proc in procs:
        proc.start()
    for proc in procs:
        proc.join(timeout=60)
        assert proc.exitcode == 0
    assert opt.steps == 40
    ref_opt = torch.optim.Adam(ref.parameters(), lr=1e-2)
    for _ in range(40):
        for p in ref.parameters():
            p.grad = torch.full_like(p, 0.5)
        ref_opt.step()
    for a, b in zip(ours.parameters(), ref.parameters(), strict=True):  # the module saw every update
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


def _read_only(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False  # what Ray hands the learner
    return a


def test_a_flat_packet_updates_the_global_state_as_per_tensor_gradients_do() -> None:
    args = Args(mode="a3c-icm", workers=1, hidden=(16,), seed=2, tensorboard=False, critic_warmup_updates=0)
    torch.manual_seed(0)
    g = build_shared(args, 5, 2, args.hyper)
    torch.manual_seed(0)
    ref = build_shared(args, 5, 2, args.hyper)
    assert g.icm is not None and ref.icm is not None
    assert g.policy_opt.flat_params is not None and g.icm_opt.flat_params is not None
    assert g.curiosity_opt.flat_params is not None
    rng = np.random.default_rng(4)
    for i in range(8):
        grads = {name: [torch.from_numpy(rng.normal(0, 1e-2, tuple(p.shape)).astype(np.float32))
                        for p in opt.params] for name, opt in
                 (("policy", ref.policy_opt), ("icm", ref.icm_opt), ("curiosity", ref.curiosity_opt))}
        pol: list[torch.Tensor | None] = list(grads["policy"])
        if i == 5:
            pol[0] = None  # the actor without a gradient (critic warm-up): the packet says which
        rows = torch.from_numpy(rng.normal(1, 2, (12, 5)).astype(np.float32))
        ref.policy_opt.apply(pol)
        ref.icm_opt.apply(grads["icm"], lr=1e-3)
        ref.curiosity_opt.apply(grads["curiosity"], lr=2e-3)
        ref.policy.obs_norm.update(rows)

        def packed(gs: list[torch.Tensor | None]) -> FlatGrads:
            f = FlatGrads.of(gs)
            return FlatGrads(_read_only(f.values), f.present)

        n, mean, var = ObsNormalizer.moments(rows, 5)
        moments = (n, _read_only(mean), _read_only(var))
        packet = GradientPacket(0, "x", "x", 0, 12, packed(pol), packed(list(grads["icm"])), 1e-3,
                                packed(list(grads["curiosity"])), 2e-3, moments,
                                [UpdateReport(0, 0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)])
        packet = pickle.loads(pickle.dumps(packet, protocol=5))
        assert (packet.policy_grads is not None and
                (packet.policy_grads.present is None) == (i != 5))
        (report,) = apply_packet(g, packet, freeze_obs_norm=False)
        assert isinstance(report, UpdateReport)
        assert report.update == i + 1 and report.env_steps == 12 * (i + 1)
    for mine, theirs in ((g.policy, ref.policy), (g.icm, ref.icm)):
        a, b = mine.state_dict(), theirs.state_dict()
        assert a.keys() == b.keys()
        for k in a:
            assert torch.equal(a[k], b[k]), k
    assert float(g.policy.obs_norm.count) == 8 * 12


def test_folding_moments_is_the_tensor_formula_bit_for_bit() -> None:
    rng = np.random.default_rng(7)
    norm = ObsNormalizer(4)
    mean, var, count = torch.zeros(4, dtype=torch.float64), torch.ones(4, dtype=torch.float64), \
        torch.tensor(0.0, dtype=torch.float64)
    for n in (1, 40, 3, 40, 0, 17):
        x = torch.from_numpy(rng.normal(3, 5, (n, 4)))
        norm.update(x)
        if n:  # Chan et al.'s update written on tensors
            b_mean, b_var = x.mean(0), x.var(0, unbiased=False)
            total = count + n
            delta = b_mean - mean
            m2 = var * count + b_var * n + delta.pow(2) * count * n / total
            mean, var, count = mean + delta * n / total, m2 / total, total
    assert torch.equal(norm.mean, mean) and torch.equal(norm.var, var) and torch.equal(norm.count, count)


def test_parameter_snapshots_round_trip_and_refuse_another_shape() -> None:
    src, dst = _net(5), _net(6)
    src.register_buffer("stats", torch.arange(3, dtype=torch.float64))
    dst.register_buffer("stats", torch.zeros(3, dtype=torch.float64))
    state = {k: _read_only(v) for k, v in StatePacker(src).pack().items()}
    assert set(state) == {"float32", "float64"} and state["float64"].shape == (3,)
    dst_tensors = [t.data_ptr() for t in dst.state_dict().values()]
    StatePacker(dst).load(state)
    for k, v in src.state_dict().items():
        assert torch.equal(dst.state_dict()[k], v), k
    assert [t.data_ptr() for t in dst.state_dict().values()] == dst_tensors  # loaded in place
    other = nn.Sequential(nn.Linear(7, 5))
    with pytest.raises(ValueError, match="parameter snapshot has arrays"):
        StatePacker(other).load(state)


def test_a_task_snapshot_is_a_copy_of_the_global_networks() -> None:
    args = Args(mode="a3c-icm", workers=1, hidden=(8,), tensorboard=False)
    g = build_shared(args, 3, 1, args.hyper)
    task = make_task(g)
    mirror = copy.deepcopy(g.policy)
    with torch.no_grad():
        for p in mirror.parameters():
            p.zero_()
    StatePacker(mirror).load(task.policy)
    for k, v in g.policy.state_dict().items():
        assert torch.equal(mirror.state_dict()[k], v), k
    with torch.no_grad():
        next(g.policy.parameters()).add_(1.0)  # the global network moves on; the task does not
    assert not np.array_equal(task.policy["float32"], make_task(g).policy["float32"])
