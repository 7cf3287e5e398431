"""ActorCritic, its initialisation and the observation normaliser."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from agents.rl.networks import ActorCritic, NetworkConfig, ObsNormalizer, clip_action

CFG = NetworkConfig(obs_dim=5, act_dim=3, hidden=(32, 16), log_std_init=-0.5)


def test_normaliser_matches_numpy_over_several_batches() -> None:
    rng = np.random.default_rng(1)
    batches = [rng.normal(loc=[3.0, -2.0], scale=[0.5, 4.0], size=(n, 2)) for n in (1, 7, 100)]
    norm = ObsNormalizer(2)
    for b in batches:
        norm.update(torch.as_tensor(b))
    every = np.concatenate(batches)
    np.testing.assert_allclose(norm.mean.numpy(), every.mean(0), rtol=1e-10)
    np.testing.assert_allclose(norm.var.numpy(), every.var(0), rtol=1e-10)
    assert float(norm.count) == len(every)
    z = norm(torch.as_tensor(every, dtype=torch.float32)).numpy()
    np.testing.assert_allclose(z.mean(0), 0.0, atol=1e-5)
    np.testing.assert_allclose(z.std(0), 1.0, atol=1e-4)


def test_normaliser_is_identity_before_any_update_and_clips_after() -> None:
    norm = ObsNormalizer(1, clip=3.0)
    x = torch.tensor([[1e6]])
    assert norm(x).item() == 1e6
    norm.update(torch.tensor([[0.0], [2.0]]))
    assert norm(x).item() == 3.0


def test_orthogonal_init_gains() -> None:
    torch.manual_seed(0)
    model = ActorCritic(CFG)
    first = model.actor[0].weight.detach()  # (32, 5): columns orthogonal, norm sqrt(2)
    np.testing.assert_allclose((first.T @ first).numpy(), 2.0 * np.eye(5), atol=1e-5)
    head = model.actor[-1].weight.detach()  # (3, 16): rows orthogonal, norm 0.01
    np.testing.assert_allclose((head @ head.T).numpy(), 1e-4 * np.eye(3), atol=1e-9)
    linears = [m for m in model.modules() if isinstance(m, torch.nn.Linear)]
    assert all(float(m.bias.detach().abs().max()) == 0.0 for m in linears)
    np.testing.assert_allclose(model.log_std.detach().numpy(), -0.5)


def test_act_returns_raw_samples_scored_unclipped() -> None:
    torch.manual_seed(0)
    model = ActorCritic(CFG)
    obs = torch.randn(4000, 5)
    action, logp, value = model.act(obs)
    assert action.shape == (4000, 3) and logp.shape == (4000,) and value.shape == (4000,)
    assert float(action.abs().max()) > 1.0, "with std 0.61 some samples must leave [-1, 1]"
    std = math.exp(-0.5)
    mean = model.actor(obs).detach()
    expected = torch.distributions.Normal(mean, std).log_prob(action).sum(-1)
    torch.testing.assert_close(logp, expected)
    assert float(clip_action(action).abs().max()) == 1.0
    np.testing.assert_allclose(float(action.std()), std, rtol=0.05)


def test_evaluate_has_gradients_for_every_parameter() -> None:
    model = ActorCritic(CFG)
    obs = torch.randn(8, 5)
    logp, entropy, value = model.evaluate(obs, torch.randn(8, 3))
    (logp.mean() + entropy.mean() + value.mean()).backward()
    missing = [n for n, p in model.named_parameters() if p.grad is None or not torch.any(p.grad != 0)]
    assert not missing
    # Entropy of a diagonal Gaussian: sum over dims of 0.5 * log(2*pi*e*sigma^2).
    np.testing.assert_allclose(entropy.detach().numpy(), 3 * (0.5 * math.log(2 * math.pi * math.e) - 0.5),
                               rtol=1e-6)


def test_mean_action_is_deterministic_and_bounded() -> None:
    model = ActorCritic(CFG)
    with torch.no_grad():
        model.actor[-1].bias.fill_(5.0)
    obs = torch.randn(10, 5)
    a1, a2 = model.mean_action(obs), model.mean_action(obs)
    torch.testing.assert_close(a1, a2)
    assert torch.all(a1 == 1.0)


def test_config_round_trip_and_state_dict_rebuild() -> None:
    model = ActorCritic(CFG)
    model.obs_norm.update(torch.randn(20, 5))
    again = ActorCritic(NetworkConfig.from_dict(CFG.to_dict()))
    again.load_state_dict(model.state_dict())
    obs = torch.randn(6, 5)
    torch.testing.assert_close(again.mean_action(obs), model.mean_action(obs))
    torch.testing.assert_close(again.value(obs), model.value(obs))
    with pytest.raises(ValueError, match="act_dim"):
        NetworkConfig.from_dict({"obs_dim": 5, "hidden": [8]})


def test_fast_actor_matches_the_torch_model_and_follows_its_updates() -> None:
    from agents.rl.networks import FastActor

    model = ActorCritic(NetworkConfig(obs_dim=5, act_dim=3, hidden=(16, 8)))
    fast = FastActor(model, seed=0)
    obs = np.random.default_rng(1).normal(size=(6, 5)).astype(np.float32) * 4.0

    def check() -> None:
        action, log_prob, value = fast.act(obs)
        assert action.dtype == log_prob.dtype == value.dtype == np.float32
        assert action.shape == (6, 3) and log_prob.shape == value.shape == (6,)
        with torch.no_grad():
            lp, _, v = model.evaluate(torch.from_numpy(obs), torch.from_numpy(action))
        np.testing.assert_allclose(log_prob, lp.numpy(), rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(value, v.numpy(), rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(fast.value(obs), v.numpy(), rtol=1e-5, atol=1e-5)
        with torch.no_grad():
            mean = model.mean_action(torch.from_numpy(obs)).numpy()
        assert fast.mean_action(obs).dtype == np.float32
        np.testing.assert_allclose(fast.mean_action(obs), mean, rtol=1e-5, atol=1e-6)

    check()  # before the normaliser has seen anything
    model.obs_norm.update(torch.randn(200, 5) * 3.0 + 2.0)  # statistics change in place
    check()
    opt = torch.optim.Adam(model.parameters(), lr=0.1)  # in-place optimiser steps show through
    model.evaluate(torch.from_numpy(obs), torch.zeros(6, 3))[2].sum().backward()
    opt.step()
    check()
    other = ActorCritic(NetworkConfig(obs_dim=5, act_dim=3, hidden=(16, 8)))
    model.load_state_dict(other.state_dict())  # so does load_state_dict (copies in place)
    check()

    # the samples are Gaussian around the mean with the model's std
    with torch.no_grad():
        model.log_std.fill_(-1.0)
        mean = model.actor(model.obs_norm(torch.from_numpy(obs[:1]))).numpy()[0]
    draws = np.stack([fast.act(obs[:1])[0][0] for _ in range(4000)])
    np.testing.assert_allclose(draws.mean(0), mean, atol=0.02)
    np.testing.assert_allclose(draws.std(0), np.exp(-1.0), rtol=0.05)


def test_fast_actor_refuses_a_network_it_cannot_mirror() -> None:
    from agents.rl.networks import FastActor

    model = ActorCritic(NetworkConfig(obs_dim=2, act_dim=1))
    model.actor[1] = torch.nn.ReLU()
    with pytest.raises(TypeError, match="Linear/Tanh"):
        FastActor(model)
