"""ICM: eq. 1-2 exactly, the feature-space variant, the two learning-rate groups, losses that fall on
a learnable transition, curiosity that is higher for novelty."""

from __future__ import annotations

import pytest
import torch

from agents.rl.icm import ICM, CuriosityReward, ICMConfig, RunningStd

OBS, ACT = 6, 2


def _transitions(n: int, gen: torch.Generator, dynamics: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """s' = tanh(s @ A + a @ B): the action is recoverable from (s, s'), as in a real aircraft."""
    s = torch.randn(n, OBS, generator=gen)
    a = torch.rand(n, ACT, generator=gen) * 2 - 1
    s_next = torch.tanh(s @ dynamics[:OBS] + a @ dynamics[OBS:])
    return s, a, s_next


def _train(icm: ICM, steps: int, seed: int = 0) -> tuple[list[float], list[float], torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    dyn = torch.randn(OBS + ACT, OBS, generator=gen) * 0.7
    opt = torch.optim.Adam(icm.parameters(), lr=3e-3)
    inv, fwd = [], []
    for _ in range(steps):
        out = icm(*_transitions(128, gen, dyn))
        opt.zero_grad()
        out.loss.backward()
        opt.step()
        inv.append(float(out.inverse_loss.detach()))
        fwd.append(float(out.forward_loss.detach()))
    return inv, fwd, dyn


def test_shapes() -> None:
    icm = ICM(OBS, ACT, ICMConfig(feature_dim=16, hidden_dim=32))
    s, a = torch.randn(5, OBS), torch.randn(5, ACT)
    out = icm(s, a, torch.randn(5, OBS))
    assert icm.features(s).shape == (5, 16)
    assert out.intrinsic_reward.shape == (5,)
    assert out.loss.dim() == 0 and out.loss.requires_grad
    assert not out.intrinsic_reward.requires_grad
    assert (out.intrinsic_reward >= 0).all()
    with pytest.raises(ValueError, match="ICM expects"):
        icm(s, torch.randn(5, ACT + 1), s)
    with pytest.raises(ValueError, match="reward_space"):
        ICMConfig(reward_space="pixels")  # type: ignore[arg-type]


@pytest.mark.parametrize("space", ["feature", "state"])
def test_losses_fall_on_a_learnable_transition(space: str) -> None:
    torch.manual_seed(0)
    icm = ICM(OBS, ACT, ICMConfig(feature_dim=16, hidden_dim=64, reward_space=space))  # type: ignore[arg-type]
    inv, fwd, dyn = _train(icm, 300)
    first_inv, last_inv = sum(inv[:10]) / 10, sum(inv[-10:]) / 10
    # Random actions in [-1, 1] give an inverse loss of about 0.5 * E[a^2] = 1/6 for a blind guess.
    assert last_inv < 0.5 * first_inv and last_inv < 0.08
    # The forward target moves with phi in feature space, so judge the forward model by the share
    # of the target's variance it leaves unexplained on fresh transitions.
    s, a, s_next = _transitions(512, torch.Generator().manual_seed(7), dyn)
    with torch.no_grad():
        out = icm(s, a, s_next)
        if space == "feature":  # 0.5 * mean over features
            unexplained = float(2 * out.forward_loss) / float(icm.features(s_next).var(dim=0).mean())
        else:  # eq. 2: sum over the state's components
            unexplained = float(out.forward_loss) / float(s_next.var(dim=0).sum())
    assert unexplained < 0.2
    assert sum(fwd[-10:]) < sum(fwd[:10])


def test_curiosity_is_higher_for_unfamiliar_dynamics() -> None:
    torch.manual_seed(1)
    icm = ICM(OBS, ACT, ICMConfig(feature_dim=16, hidden_dim=64, reward_space="state"))
    _, _, dyn = _train(icm, 300, seed=1)
    gen = torch.Generator().manual_seed(99)
    with torch.no_grad():
        familiar = icm(*_transitions(256, gen, dyn)).intrinsic_reward.mean()
        novel = icm(*_transitions(256, gen, -dyn)).intrinsic_reward.mean()
    assert novel > 3 * familiar


def test_reward_normalisation() -> None:
    gen = torch.Generator().manual_seed(3)
    stats = RunningStd()
    xs = [torch.randn(100, generator=gen) * 5 + 2 for _ in range(20)]
    for x in xs:
        stats.update(x)
    allx = torch.cat(xs)
    assert stats.mean == pytest.approx(float(allx.mean()), rel=1e-6)
    assert stats.std == pytest.approx(float(allx.std(unbiased=False)), rel=1e-6)
    norm = CuriosityReward(ICMConfig(normalise_reward=True))
    raw = CuriosityReward(ICMConfig(normalise_reward=False))
    big = torch.randn(400, generator=gen) * 20 + 5
    assert torch.equal(raw(big), big)
    assert float(norm(big).std()) == pytest.approx(1.0, abs=0.05)


def test_icm_loss_has_no_gradient_path_into_the_actor_critic() -> None:
    """The A3C worker backpropagates the actor-critic and ICM losses in one pass; that is exact only
    because the ICM, fed observations through the policy's normaliser, reaches none of its parameters."""
    from agents.rl.networks import ActorCritic, NetworkConfig

    policy = ActorCritic(NetworkConfig(obs_dim=6, act_dim=2))
    policy.obs_norm.update(torch.randn(40, 6) * 2.0)
    icm = ICM(6, 2, ICMConfig())
    obs, nxt = policy.obs_norm(torch.randn(20, 6)), policy.obs_norm(torch.randn(20, 6))
    out = icm(obs, torch.rand(20, 2) * 2 - 1, nxt)
    out.loss.backward()
    assert all(p.grad is None for p in policy.parameters())
    assert all(p.grad is not None for p in icm.parameters() if p.requires_grad)


def test_state_space_reward_is_eq_2_exactly() -> None:
    """s_hat = f_forward(s_t, a_t) on the state itself (eq. 1); r = ||s_hat - s_{t+1}||^2 (eq. 2)."""
    torch.manual_seed(2)
    icm = ICM(OBS, ACT, ICMConfig(feature_dim=16, hidden_dim=32, reward_space="state"))
    s, a, s_next = torch.randn(7, OBS), torch.rand(7, ACT) * 2 - 1, torch.randn(7, OBS)
    first = icm.forward_model[0]
    assert isinstance(first, torch.nn.Linear) and first.in_features == OBS + ACT
    out = icm(s, a, s_next)
    with torch.no_grad():
        s_hat = icm.forward_model(torch.cat([s, a], dim=-1))
        by_hand = [sum((float(s_hat[i, j]) - float(s_next[i, j])) ** 2 for j in range(OBS)) for i in range(7)]
    assert out.intrinsic_reward.tolist() == pytest.approx(by_hand, rel=1e-5)
    assert float(out.forward_loss.detach()) == pytest.approx(sum(by_hand) / 7, rel=1e-5)


def test_feature_space_reward_is_half_mean_squared_feature_error() -> None:
    torch.manual_seed(3)
    icm = ICM(OBS, ACT, ICMConfig(feature_dim=16, hidden_dim=32, reward_space="feature"))
    s, a, s_next = torch.randn(5, OBS), torch.rand(5, ACT) * 2 - 1, torch.randn(5, OBS)
    out = icm(s, a, s_next)
    with torch.no_grad():
        phi_hat = icm.forward_model(torch.cat([icm.features(s), a], dim=-1))
        by_hand = 0.5 * (phi_hat - icm.features(s_next)).pow(2).mean(dim=-1)
    assert torch.allclose(out.intrinsic_reward, by_hand, rtol=1e-5)
    w = icm.config
    inv, fwd = float(out.inverse_loss.detach()), float(out.forward_loss.detach())
    expected = w.inverse_loss_weight * inv + w.forward_loss_weight * fwd
    assert float(out.loss.detach()) == pytest.approx(expected, rel=1e-6)


@pytest.mark.parametrize("space", ["feature", "state"])
def test_two_learning_rates_drive_disjoint_parameter_groups(space: str) -> None:
    """icm_learning_rate moves the forward and inverse models only; curiosity_learning_rate the encoder."""
    torch.manual_seed(4)
    icm = ICM(OBS, ACT, ICMConfig(feature_dim=16, hidden_dim=32, reward_space=space))  # type: ignore[arg-type]
    groups = icm.parameter_groups()
    assert set(groups) == {"icm_learning_rate", "curiosity_learning_rate"}
    ids = {name: {id(p) for p in ps} for name, ps in groups.items()}
    assert not ids["icm_learning_rate"] & ids["curiosity_learning_rate"]
    assert ids["icm_learning_rate"] | ids["curiosity_learning_rate"] == {id(p) for p in icm.parameters()}
    assert ids["curiosity_learning_rate"] == {id(p) for p in icm.encoder.parameters()}
    opt = torch.optim.SGD([{"params": groups["icm_learning_rate"], "lr": 0.0},
                           {"params": groups["curiosity_learning_rate"], "lr": 0.1}])
    before = {id(p): p.detach().clone() for p in icm.parameters()}
    icm(torch.randn(32, OBS), torch.rand(32, ACT) * 2 - 1, torch.randn(32, OBS)).loss.backward()
    opt.step()
    moved = {id(p) for p in icm.parameters() if not torch.equal(before[id(p)], p.detach())}
    assert moved == ids["curiosity_learning_rate"]
