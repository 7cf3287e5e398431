"""Why curiosity does or does not help: what a trained run's ICM rewards, and how much.

Loads the final checkpoint of an A3C-ICM(-SRCW) run folder (its policy, observation normaliser and
ICM), flies evaluation courses of ``SwarmEnv`` (2 trackers, the shipped A2C target, 120 s) with
three pilots, and scores every tracker transition with that ICM exactly as training does
(``agents.rl.a3c.losses.intrinsic_reward``: the policy's normaliser, the clipped action, the raw
forward error):

* ``policy`` -- the run's own policy, stochastic as in training: the states the ICM was trained on;
* ``slot`` -- the shipped tracker policy (``--slot-policy``, deterministic), which joins and holds the
  slot: the states a learner has to find, and the ones a sparse reward pays for (the scripted law
  would fly them too, but its controls are not actions the ICM could score);
* ``random`` -- uniform random actions in [-1, 1].

Per pilot it reports the intrinsic reward per step (raw and times the run's final ``icm_beta``)
beside the extrinsic reward of the run's reward mode, the intrinsic reward by slot-distance band,
its Spearman rank correlation with the slot distance (negative: curiosity pays more near the slot),
and what the forward model predicts: the fraction of the next features' variance it explains (R^2),
next to the R^2 of "the features do not change" (persistence), over the same transitions.

    python scripts/icm_diagnosis.py runs/delayed_reward/sparse-a3c-icm-srcw-s1
    python scripts/icm_diagnosis.py runs/delayed_reward/dense-a3c-icm-s1 --seeds 910000 --json
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from agents.rl.rank_stats import spearman

BANDS_M = (0.0, 50.0, 150.0, 500.0, 1500.0, float("inf"))
PILOTS = ("policy", "slot", "random")


def load_run(run_dir: Path) -> tuple[Any, Any, dict[str, Any]]:
    """(actor-critic, ICM, final hyperparameters) from a run folder's checkpoint.pt."""
    from agents.rl import checkpoints
    from agents.rl.icm import ICM, ICMConfig
    from agents.rl.networks import ActorCritic, NetworkConfig

    ck = checkpoints.load_checkpoint(run_dir / "checkpoint.pt")
    net = NetworkConfig.from_dict(ck.extra["network"])
    policy = ActorCritic(net)
    state = ck.model_state
    policy.load_state_dict({k[len("policy."):]: v for k, v in state.items() if k.startswith("policy.")})
    if "icm.encoder.0.weight" not in state:
        raise SystemExit(f"{run_dir}: the run has no ICM (plain A3C): nothing to diagnose")
    hyper = dict(ck.extra["hyper"])
    feature_dim = int(state["icm.encoder.2.weight"].shape[0])  # SRCW may have resized it
    icm_cfg = ICMConfig(**{**ck.config["icm"], "feature_dim": feature_dim})
    icm = ICM(net.obs_dim, net.act_dim, icm_cfg)
    icm.load_state_dict({k[len("icm."):]: v for k, v in state.items() if k.startswith("icm.")})
    policy.eval()
    icm.eval()
    return policy, icm, hyper


def fly(pilot: str, policy: Any, seeds: list[int], reward_mode: str, target_policy: str,
        slot_policy: str) -> dict[str, np.ndarray]:
    """Every tracker transition of the episodes: obs, action, next_obs, slot distance, r_ext."""
    import torch

    from agents.envs import SwarmEnv
    from agents.rl.a3c import swarm_config
    from agents.rl.a3c.envs import SwarmSpec
    from agents.rl.a3c.policy_files import load_tracker_policy

    spec = SwarmSpec(n_trackers=2, target_policy=target_policy, episode_s=120.0, reward_mode=reward_mode)
    env = SwarmEnv(replace(swarm_config(spec), episode_s=120.0, curriculum=None))
    holder = load_tracker_policy(slot_policy) if pilot == "slot" else None
    rows: dict[str, list[Any]] = {"obs": [], "act": [], "next": [], "dist": [], "r_ext": []}
    try:
        for seed in seeds:
            rng = np.random.default_rng(seed)
            obs, _ = env.reset(seed=seed)
            while env.agents:
                agents = list(env.agents)
                if holder is not None:
                    acts: dict[str, np.ndarray] = {a: holder(obs[a]) for a in agents}
                elif pilot == "random":
                    acts = {a: rng.uniform(-1, 1, 4).astype(np.float32) for a in agents}
                else:
                    with torch.no_grad():
                        x = torch.as_tensor(np.stack([obs[a] for a in agents]), dtype=torch.float32)
                        sample, _, _ = policy.act(x)
                    acts = {a: sample[i].numpy() for i, a in enumerate(agents)}
                nxt, rew, _, _, infos = env.step(acts)
                for a in agents:
                    if a not in nxt:
                        continue
                    rows["obs"].append(obs[a])
                    rows["act"].append(np.asarray(acts[a], np.float32))
                    rows["next"].append(nxt[a])
                    rows["dist"].append(float(infos[a]["slot_distance_m"]))
                    rows["r_ext"].append(float(rew[a]))
                obs = nxt
    finally:
        env.close()
    return {k: np.asarray(v, np.float32) for k, v in rows.items()}


def score(icm: Any, policy: Any, t: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Per transition: r_int as training computes it, and the forward model's feature prediction."""
    import torch

    from agents.rl.networks import clip_action

    with torch.no_grad():
        o = policy.obs_norm(torch.from_numpy(t["obs"]))
        n = policy.obs_norm(torch.from_numpy(t["next"]))
        a = clip_action(torch.from_numpy(t["act"]))
        out = icm(o, a, n)
        phi, phi_next = icm.features(o), icm.features(n)
        if icm.config.reward_space == "feature":
            pred = icm.forward_model(torch.cat([phi, a], dim=-1))
            target, before = phi_next, phi
        else:
            pred = icm.forward_model(torch.cat([o, a], dim=-1))
            target, before = n, o
    return {"r_int": out.intrinsic_reward.numpy(), "pred": pred.numpy(), "target": target.numpy(),
            "before": before.numpy()}


def r_squared(pred: np.ndarray, target: np.ndarray) -> float:
    """1 - SSE / SST over all components (the variance of the target about its mean)."""
    sst = float(((target - target.mean(0)) ** 2).sum())
    return 1.0 - float(((pred - target) ** 2).sum()) / sst if sst > 0 else float("nan")


def report(pilot: str, t: dict[str, np.ndarray], s: dict[str, np.ndarray], beta: float) -> dict[str, Any]:
    r_int, dist = s["r_int"].astype(float), t["dist"].astype(float)
    bands = {}
    for lo, hi in zip(BANDS_M[:-1], BANDS_M[1:], strict=True):
        m = (dist >= lo) & (dist < hi)
        label = f"{lo:.0f}-{hi:.0f} m" if np.isfinite(hi) else f">{lo:.0f} m"
        bands[label] = {"steps": int(m.sum()), "r_int": float(r_int[m].mean()) if m.any() else None}
    rho = spearman(r_int, dist) if len(dist) > 2 else float("nan")
    return {
        "pilot": pilot, "steps": len(dist),
        "mean_slot_distance_m": round(float(dist.mean()), 1),
        "r_int_per_step": float(r_int.mean()),
        "beta_r_int_per_step": float(beta * r_int.mean()),
        "r_ext_per_step": float(t["r_ext"].mean()),
        "abs_r_ext_per_step": float(np.abs(t["r_ext"]).mean()),
        "r_int_by_distance": bands,
        "spearman_r_int_vs_distance": round(float(rho), 3),
        "forward_r2": round(r_squared(s["pred"], s["target"]), 4),
        "persistence_r2": round(r_squared(s["before"], s["target"]), 4),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dir", type=Path, help="an A3C-ICM or A3C-ICM-SRCW run folder (checkpoint.pt)")
    p.add_argument("--seeds", nargs="+", type=int, default=[910000, 910001])
    p.add_argument("--pilots", nargs="+", choices=PILOTS, default=list(PILOTS))
    p.add_argument("--reward-mode", choices=("dense", "delayed", "sparse"), default=None,
                   help="the extrinsic reward to report beside r_int (default: the folder name's prefix)")
    p.add_argument("--target-policy", default="agents/policies/target_a2c.pt")
    p.add_argument("--slot-policy", default="agents/policies/tracker_a3c.pt",
                   help="the policy the 'slot' pilot flies")
    p.add_argument("--json", action="store_true", help="one JSON object instead of the table")
    cli = p.parse_args(argv)
    mode = cli.reward_mode or cli.run_dir.name.split("-")[0]
    if mode not in ("dense", "delayed", "sparse"):
        raise SystemExit(f"--reward-mode: cannot tell it from the folder name {cli.run_dir.name!r}")
    policy, icm, hyper = load_run(cli.run_dir)
    beta = float(hyper["icm_beta"])
    rows = []
    for pilot in cli.pilots:
        t = fly(pilot, policy, cli.seeds, mode, cli.target_policy, cli.slot_policy)
        rows.append(report(pilot, t, score(icm, policy, t), beta))
    out = {"run_dir": str(cli.run_dir), "reward_mode": mode, "seeds": cli.seeds, "icm_beta": beta,
           "reward_space": icm.config.reward_space, "feature_dim": icm.config.feature_dim, "pilots": rows}
    if cli.json:
        print(json.dumps(out))
        return 0
    print(f"{cli.run_dir} ({mode} reward, icm_beta {beta:.3g}, {icm.config.reward_space} space, "
          f"{icm.config.feature_dim} features), seeds {cli.seeds}")
    print("| pilot | mean slot m | r_int/step | beta*r_int/step | r_ext/step | rho(r_int, dist) "
          "| forward R^2 | persistence R^2 |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['pilot']} | {r['mean_slot_distance_m']} | {r['r_int_per_step']:.3g} | "
              f"{r['beta_r_int_per_step']:.3g} | {r['r_ext_per_step']:.3g} | "
              f"{r['spearman_r_int_vs_distance']} | {r['forward_r2']} | {r['persistence_r2']} |")
    labels = list(rows[0]["r_int_by_distance"])
    print("\nr_int per step by slot distance (steps in brackets)")
    print("| pilot | " + " | ".join(labels) + " |")
    print("|---|" + "---|" * len(labels))
    for r in rows:
        cells = [f"{b['r_int']:.3g} ({b['steps']})" if b["r_int"] is not None else "-"
                 for b in r["r_int_by_distance"].values()]
        print(f"| {r['pilot']} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
