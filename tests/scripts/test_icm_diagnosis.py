"""The ICM diagnosis reads a run's checkpoint and scores transitions exactly as training does."""

from __future__ import annotations

import math
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from agents.rl import checkpoints
from agents.rl.a3c.losses import intrinsic_reward
from agents.rl.icm import ICM, CuriosityReward, ICMConfig
from agents.rl.networks import ActorCritic, NetworkConfig
from tests.scripts.script_module import load_script

diag = load_script("icm_diagnosis")
OBS, ACT = 11, 4


def _run_dir(tmp_path: Path, feature_dim: int) -> tuple[Path, ActorCritic, ICM]:
    """A run folder as the A3C learner writes it: policy and ICM under one ModuleDict."""
    torch.manual_seed(3)
    policy = ActorCritic(NetworkConfig(OBS, ACT, (16, 16), -1.0))
    with torch.no_grad():  # a normaliser that has seen data, so reading it through matters
        policy.obs_norm.mean.copy_(torch.linspace(-1, 1, OBS))
        policy.obs_norm.var.copy_(torch.linspace(0.5, 4.0, OBS))
    icm = ICM(OBS, ACT, ICMConfig(feature_dim=feature_dim, hidden_dim=32))
    cfg = asdict(ICMConfig(hidden_dim=32))  # the config's feature_dim is the initial one; SRCW resizes
    both = nn.ModuleDict({"policy": policy, "icm": icm})
    checkpoints.save_checkpoint(tmp_path / "checkpoint.pt", model=both, optimizer=None, step=1000,
                                config={"icm": cfg},
                                extra={"network": policy.config.to_dict(), "hyper": {"icm_beta": 0.25}})
    return tmp_path, policy, icm


def test_load_run_rebuilds_the_checkpointed_networks(tmp_path: Path) -> None:
    run, policy, icm = _run_dir(tmp_path, feature_dim=24)
    p2, icm2, hyper = diag.load_run(run)
    assert hyper["icm_beta"] == 0.25
    assert icm2.config.feature_dim == 24 and icm2.config.hidden_dim == 32
    for a, b in ((policy, p2), (icm, icm2)):
        sa, sb = a.state_dict(), b.state_dict()
        assert sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


def test_score_is_the_intrinsic_reward_of_training(tmp_path: Path) -> None:
    run, _, _ = _run_dir(tmp_path, feature_dim=24)
    policy, icm, _ = diag.load_run(run)
    rng = np.random.default_rng(0)
    t = {"obs": rng.normal(size=(40, OBS)).astype(np.float32),
         "act": rng.uniform(-1.5, 1.5, (40, ACT)).astype(np.float32),  # beyond the bound: clipped
         "next": rng.normal(size=(40, OBS)).astype(np.float32)}
    s = diag.score(icm, policy, t)
    trained = intrinsic_reward(icm, CuriosityReward(icm.config), policy.obs_norm, t["obs"][:, None],
                               t["act"][:, None], t["next"][:, None], np.ones((40, 1), bool))
    np.testing.assert_allclose(s["r_int"], trained.reward[:, 0], rtol=1e-6)
    # the feature-space forward error is r_int itself: 0.5 * mean over features
    np.testing.assert_allclose(0.5 * ((s["pred"] - s["target"]) ** 2).mean(1), s["r_int"], rtol=1e-5)


def test_plain_a3c_run_is_refused(tmp_path: Path) -> None:
    policy = ActorCritic(NetworkConfig(OBS, ACT, (16, 16), -1.0))
    checkpoints.save_checkpoint(tmp_path / "checkpoint.pt", model=nn.ModuleDict({"policy": policy}),
                                optimizer=None, step=1, config={}, extra={"network": policy.config.to_dict()})
    with pytest.raises(SystemExit, match="no ICM"):
        diag.load_run(tmp_path)


def test_r_squared_and_report() -> None:
    rng = np.random.default_rng(1)
    target = rng.normal(size=(200, 5))
    assert diag.r_squared(target, target) == 1.0
    assert diag.r_squared(np.broadcast_to(target.mean(0), target.shape), target) == pytest.approx(0.0)
    assert diag.r_squared(target + rng.normal(size=target.shape), target) < 0.5
    dist = np.array([10.0, 20.0, 100.0, 300.0, 1000.0, 2000.0], np.float32)
    r_int = dist / 1000.0  # curiosity that grows with the distance from the slot
    t = {"dist": dist, "r_ext": -dist / 100.0}
    s = {"r_int": r_int, "pred": target[:6], "target": target[:6], "before": target[:6]}
    r = diag.report("random", t, s, beta=0.5)
    assert r["spearman_r_int_vs_distance"] == 1.0
    assert r["beta_r_int_per_step"] == pytest.approx(0.5 * r["r_int_per_step"])
    bands = r["r_int_by_distance"]
    assert bands["0-50 m"] == {"steps": 2, "r_int": pytest.approx(0.015)}
    assert bands["50-150 m"]["steps"] == 1 and bands[">1500 m"]["steps"] == 1
    assert sum(b["steps"] for b in bands.values()) == len(dist)
    assert not math.isnan(r["forward_r2"])
