"""Which intrinsic reward tells novel swarm transitions from familiar ones: eq. 2 or feature space?

``python -m bench.icm_reward_space [--steps N] [--seeds K]``

Records tracker transitions from a real ``SwarmEnv`` (JSBSim servers on loopback, 2 trackers, the
scripted target): *familiar* ones flown with gentle random actions (N(0, 0.2) per component),
*mildly novel* ones with N(0, 0.4) and *novel* ones with hard manoeuvres (each component +-0.9,
its sign redrawn every 10 steps), all with observations normalised by the familiar set's statistics
(as the policy's running normaliser would). For each ``ICMConfig.reward_space`` and seed, an ICM of
the baseline's sizes is trained on 80 % of the familiar set (Adam, one rate for both groups) and
then scores the held-out familiar, the mildly novel and the novel transitions.

Figures of merit, both rank based (the two rewards' scales differ by orders of magnitude):
``spearman`` -- the rank correlation of r_int with a model-free novelty, the distance of the
transition (s, a, s') to its nearest neighbour in the training set, over all held-out transitions;
``auc_mild`` -- the probability that a mildly novel transition earns more curiosity than a familiar
one. ``--noise-dims K`` appends K observation components of pure N(0, 1) noise (an uncontrollable,
unpredictable sensor: the case where a state-space error rewards noise). Prints one JSON line per
(space, seed) and a summary.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

from agents.rl.rank_stats import spearman


def record(steps: int, mode: str, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(obs, action, next_obs) rows of every active tracker for ``steps`` swarm steps."""
    from agents.rl.a3c.agents_view import AgentsView
    from agents.rl.a3c.envs import SwarmSpec, make_swarm_env

    view = AgentsView(make_swarm_env(0, seed, SwarmSpec(episode_s=30.0)))
    rng = np.random.default_rng(seed)
    rows: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    try:
        obs = view.reset(seed=seed)
        sign = rng.choice([-1.0, 1.0], size=(view.n, view.act_dim))
        for t in range(steps):
            if mode in ("familiar", "mild"):
                sd = 0.2 if mode == "familiar" else 0.4
                act = np.clip(rng.normal(0.0, sd, (view.n, view.act_dim)), -1, 1)
            else:
                if t % 10 == 0:
                    sign = rng.choice([-1.0, 1.0], size=(view.n, view.act_dim))
                act = 0.9 * sign
            act = act.astype(np.float32)
            res = view.step(act)
            for i in np.flatnonzero(res.active):
                rows.append((obs[i].copy(), act[i].copy(), res.obs[i].copy()))
            obs = res.obs
            if res.episode_over:
                obs = view.reset()
    finally:
        view.close()
    o, a, n = (np.stack(x).astype(np.float32) for x in zip(*rows, strict=True))
    return o, a, n


def auc(novel: np.ndarray, familiar: np.ndarray) -> float:
    """P(novel > familiar) + P(tie) / 2 by mid-ranks (Mann-Whitney U / (n1 n2)); 0.5 when the two
    cannot be told apart."""
    from agents.rl.rank_stats import midranks

    ranks = midranks(np.concatenate([novel, familiar]))
    r1 = ranks[: len(novel)].sum()
    return float((r1 - len(novel) * (len(novel) + 1) / 2) / (len(novel) * len(familiar)))


def knn_novelty(train: torch.Tensor, x: torch.Tensor) -> np.ndarray:
    """Distance of each row of ``x`` to its nearest row of ``train``."""
    out = [torch.cdist(chunk, train).min(dim=1).values for chunk in torch.split(x, 512)]
    return torch.cat(out).numpy()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=3000, help="swarm steps recorded per behaviour")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--epochs", type=int, default=30)
    p.add_argument("--noise-dims", type=int, default=0, help="pure-noise observation components appended")
    a = p.parse_args()
    from agents.rl.icm import ICM, ICMConfig
    from agents.rl.srcw import Hyperparams

    torch.set_num_threads(1)
    t0 = time.monotonic()
    fam = record(a.steps, "familiar", 1)
    mild = record(a.steps // 3, "mild", 3)
    nov = record(a.steps // 3, "novel", 2)
    rec_s = time.monotonic() - t0
    if a.noise_dims:
        noise = np.random.default_rng(7)

        def noisy(d: tuple[np.ndarray, np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            o, ac, nx = d
            extra = noise.normal(0.0, 1.0, (len(o) + 1, a.noise_dims)).astype(np.float32)
            return np.hstack([o, extra[:-1]]), ac, np.hstack([nx, extra[1:]])

        fam, mild, nov = noisy(fam), noisy(mild), noisy(nov)
    mean, std = fam[0].mean(0), fam[0].std(0) + 1e-6
    def norm(x: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.clip((x - mean) / std, -10, 10).astype(np.float32))
    n_fam = len(fam[0])
    split = int(0.8 * n_fam)
    hp = Hyperparams()
    results: dict[str, list[float]] = {"state": [], "feature": []}
    results_auc: dict[str, list[float]] = {"state": [], "feature": []}

    def joint(so: np.ndarray, sa: np.ndarray, sn: np.ndarray) -> torch.Tensor:
        return torch.cat([norm(so), torch.from_numpy(sa), norm(sn)], dim=1)

    train_x = joint(fam[0][:split], fam[1][:split], fam[2][:split])
    for space in ("state", "feature"):
        for seed in range(a.seeds):
            torch.manual_seed(seed)
            tr, te = np.arange(split), np.arange(split, n_fam)  # held-out = the later flight
            icm = ICM(fam[0].shape[1], fam[1].shape[1],
                      ICMConfig(feature_dim=hp.feature_dim, reward_space=space))
            g = icm.parameter_groups()
            opt = torch.optim.Adam([{"params": g["icm_learning_rate"], "lr": 1e-3},
                                    {"params": g["curiosity_learning_rate"], "lr": 1e-3}])
            o, ac, nx = norm(fam[0][tr]), torch.from_numpy(fam[1][tr]), norm(fam[2][tr])
            for _ in range(a.epochs):
                for b in torch.split(torch.randperm(len(tr)), 128):
                    out = icm(o[b], ac[b], nx[b])
                    opt.zero_grad()
                    out.loss.backward()
                    opt.step()
            sets = {"familiar": (fam[0][te], fam[1][te], fam[2][te]), "mild": mild, "novel": nov}
            r: dict[str, np.ndarray] = {}
            with torch.no_grad():
                for k, (so, sa, sn) in sets.items():
                    r[k] = icm(norm(so), torch.from_numpy(sa), norm(sn)).intrinsic_reward.numpy()
            novelty = np.concatenate([knn_novelty(train_x, joint(*sets[k])) for k in sets])
            rho = spearman(np.concatenate([r[k] for k in sets]), novelty)
            score = auc(r["mild"], r["familiar"])
            results[space].append(rho)
            results_auc[space].append(score)
            print(json.dumps({"reward_space": space, "seed": seed, "spearman": round(rho, 4),
                              "auc_mild": round(score, 4),
                              "auc_novel": round(auc(r["novel"], r["familiar"]), 4),
                              **{f"mean_{k}": float(v.mean()) for k, v in r.items()}}))
    print(json.dumps({"transitions": {"familiar": n_fam, "novel": len(nov[0])}, "record_s": round(rec_s, 1),
                      "total_s": round(time.monotonic() - t0, 1),
                      **{f"spearman_{k}": [round(float(np.mean(v)), 4), round(float(np.std(v)), 4)]
                         for k, v in results.items()},
                      **{f"auc_mild_{k}": [round(float(np.mean(v)), 4), round(float(np.std(v)), 4)]
                         for k, v in results_auc.items()}}))


if __name__ == "__main__":
    main()
