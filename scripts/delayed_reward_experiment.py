"""The delayed-reward experiment: A3C-ICM-SRCW vs A3C-ICM (fixed) vs plain A3C, delayed and sparse rewards.

For every reward mode x algorithm x seed, train trackers (SwarmEnv, 2 workers, 2 trackers each) for
the same environment-step budget and record each episode's mean distance to the formation slot.
The score is the number of environment steps until the running mean (over ``--smooth`` episodes)
of that distance first falls below ``--threshold-m``; a run that never gets there is reported as
"not reached" with its best smoothed distance. Outputs (``--out``): ``results.json`` (every
episode of every run), ``learning_curves.png`` and a Markdown table on stdout.

    python scripts/delayed_reward_experiment.py --budget-steps 20000 --seeds 1 2 3
    python scripts/delayed_reward_experiment.py --small          # a smoke-sized run (minutes)
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

ALGOS = ("a3c-icm-srcw", "a3c-icm", "a3c")


def steps_to_threshold(steps: list[int], dist_m: list[float], threshold_m: float, smooth: int) -> int | None:
    """First env-step count at which the trailing mean of ``smooth`` episodes is <= threshold."""
    d = np.asarray(dist_m, dtype=float)
    for i in range(len(d)):
        window = d[max(0, i - smooth + 1): i + 1]
        window = window[np.isfinite(window)]
        if len(window) == smooth and window.mean() <= threshold_m:
            return int(steps[i])
    return None


def best_smoothed(dist_m: list[float], smooth: int) -> float:
    """Lowest trailing mean over ``smooth`` episodes (nan if there were fewer episodes)."""
    d = np.asarray(dist_m, dtype=float)
    if len(d) < smooth:
        return math.nan
    return float(np.convolve(d, np.ones(smooth) / smooth, mode="valid").min())


def run_one(reward_mode: str, algo: str, seed: int, cli: argparse.Namespace) -> dict[str, Any]:
    """Train one configuration and return its learning curve."""
    from agents.rl.a3c import Args, SwarmSpec, make_swarm_env, train_with_spec

    spec = SwarmSpec(n_trackers=cli.trackers, reward_mode=reward_mode, episode_s=cli.episode_s)
    args = Args(mode=algo, seed=seed, workers=cli.workers, total_env_steps=cli.budget_steps,
                max_seconds=cli.max_seconds, run_dir=str(Path(cli.out) / f"{reward_mode}-{algo}-s{seed}"),
                tensorboard=True, checkpoint_every_s=1e9)
    t0 = time.monotonic()
    result = train_with_spec(args, spec, make_swarm_env)
    eps = sorted(result.episodes, key=lambda e: e.env_steps)
    steps = [e.env_steps for e in eps]
    dist = [e.mean_slot_distance_m for e in eps]
    return {"reward_mode": reward_mode, "algo": algo, "seed": seed, "env_steps": result.env_steps,
            "wall_s": round(time.monotonic() - t0, 1), "env_steps_per_s": round(result.env_steps_per_s, 1),
            "episode_steps": steps, "episode_slot_distance_m": dist,
            "episode_ext_return": [e.ext_return for e in eps],
            "steps_to_threshold": steps_to_threshold(steps, dist, cli.threshold_m, cli.smooth),
            "best_smoothed_distance_m": best_smoothed(dist, cli.smooth),
            "final_hyper": result.hyper.as_dict(), "srcw_changes": len(result.srcw_changes)}


def table(runs: list[dict[str, Any]], cli: argparse.Namespace) -> str:
    """Markdown: per mode x algo, seeds reaching the threshold, median steps, best smoothed distance."""
    lines = [f"| reward | algorithm | reached {cli.threshold_m:g} m (seeds) | median steps to reach | "
             f"best {cli.smooth}-episode mean distance, m (per seed) | steps/s |",
             "|---|---|---|---|---|---|"]
    for mode in cli.modes:
        for algo in cli.algos:
            rs = [r for r in runs if r["reward_mode"] == mode and r["algo"] == algo]
            if not rs:
                continue
            reached = [r["steps_to_threshold"] for r in rs if r["steps_to_threshold"] is not None]
            med = f"{int(np.median(reached))}" if reached else "not reached"
            best = ", ".join(f"{r['best_smoothed_distance_m']:.0f}" for r in rs)
            sps = np.mean([r["env_steps_per_s"] for r in rs])
            lines.append(f"| {mode} | {algo} | {len(reached)}/{len(rs)} | {med} | {best} | {sps:.0f} |")
    return "\n".join(lines)


def plot(runs: list[dict[str, Any]], cli: argparse.Namespace, path: Path) -> None:
    """One panel per reward mode: smoothed slot distance vs env steps, mean over seeds, per algorithm."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(cli.modes), figsize=(6 * len(cli.modes), 4), squeeze=False)
    grid = np.linspace(0, cli.budget_steps, 50)
    for ax, mode in zip(axes[0], cli.modes, strict=True):
        for algo in cli.algos:
            curves = []
            for r in (r for r in runs if r["reward_mode"] == mode and r["algo"] == algo):
                d = np.asarray(r["episode_slot_distance_m"], float)
                s = np.asarray(r["episode_steps"], float)
                if len(d) < cli.smooth:
                    continue
                sm = np.convolve(d, np.ones(cli.smooth) / cli.smooth, mode="valid")
                curves.append(np.interp(grid, s[cli.smooth - 1:], sm, left=np.nan))
                ax.plot(s[cli.smooth - 1:], sm, lw=0.5, alpha=0.35, color=_colour(algo))
            if curves:
                with np.errstate(all="ignore"), warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)  # grid points before any episode
                    mean = np.nanmean(np.vstack(curves), axis=0)
                ax.plot(grid, mean, lw=2, color=_colour(algo), label=algo)
        ax.axhline(cli.threshold_m, ls="--", color="grey", lw=1)
        ax.set(title=f"reward mode: {mode}", xlabel="environment steps (all workers)",
               ylabel=f"slot distance, m ({cli.smooth}-episode mean)")
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _colour(algo: str) -> str:
    return {"a3c-icm-srcw": "tab:red", "a3c-icm": "tab:blue", "a3c": "tab:green"}[algo]


def parse(argv: list[str]) -> argparse.Namespace:
    """Command line."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--modes", nargs="+", default=["delayed", "sparse"],
                   choices=["dense", "delayed", "sparse"])
    p.add_argument("--algos", nargs="+", default=list(ALGOS), choices=list(ALGOS))
    p.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3])
    p.add_argument("--budget-steps", type=int, default=20_000, help="environment steps per run")
    p.add_argument("--max-seconds", type=float, default=600.0, help="wall-clock cap per run")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--trackers", type=int, default=2)
    p.add_argument("--episode-s", type=float, default=60.0, help="training episode length, seconds")
    p.add_argument("--threshold-m", type=float, default=150.0, help="tracking threshold (slot distance)")
    p.add_argument("--smooth", type=int, default=3, help="episodes in the trailing mean")
    p.add_argument("--out", default="runs/delayed_reward")
    p.add_argument("--keep", default=None,
                   help="results.json of an earlier run: its runs of other configurations join the table")
    p.add_argument("--small", action="store_true", help="smoke size: 1 seed, 2000 steps, 20 s episodes")
    cli = p.parse_args(argv)
    if cli.small:
        cli.seeds, cli.budget_steps, cli.episode_s, cli.smooth = cli.seeds[:1], 2000, 20.0, 2
    return cli


def main(argv: list[str] | None = None) -> int:
    """Run every configuration, write results.json and the PNG, print the table."""
    cli = parse(sys.argv[1:] if argv is None else argv)
    out = Path(cli.out)
    out.mkdir(parents=True, exist_ok=True)
    runs: list[dict[str, Any]] = []
    if cli.keep:
        todo = {(m, a, sd) for m in cli.modes for a in cli.algos for sd in cli.seeds}
        kept = json.loads(Path(cli.keep).read_text())["runs"]
        runs = [r for r in kept if (r["reward_mode"], r["algo"], r["seed"]) not in todo]
    for mode in cli.modes:
        for seed in cli.seeds:
            for algo in cli.algos:
                r = run_one(mode, algo, seed, cli)
                runs.append(r)
                print(f"{mode:8s} {algo:13s} seed {seed}: {r['env_steps']} steps in {r['wall_s']} s, "
                      f"to threshold: {r['steps_to_threshold']}, best {r['best_smoothed_distance_m']:.0f} m",
                      flush=True)
                command = ["python", "scripts/delayed_reward_experiment.py", *sys.argv[1:]]
                meta = {"command": " ".join(command),
                        "machine": f"{platform.node()} {platform.processor() or platform.machine()}",
                        "cli": {k: v for k, v in vars(replace_ns(cli)).items()}}
                (out / "results.json").write_text(json.dumps({"meta": meta, "runs": runs}, indent=1))
    # report over every configuration present (kept ones included), in the canonical order
    cli.modes = [m for m in ("dense", "delayed", "sparse") if any(r["reward_mode"] == m for r in runs)]
    cli.algos = [a for a in ALGOS if any(r["algo"] == a for r in runs)]
    plot(runs, cli, out / "learning_curves.png")
    print(table(runs, cli))
    return 0


def replace_ns(ns: argparse.Namespace) -> argparse.Namespace:
    """A JSON-friendly copy of the namespace."""
    return argparse.Namespace(**{k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(ns).items()})


if __name__ == "__main__":
    raise SystemExit(main())
