"""The delayed-reward experiment: plain A3C vs A3C-ICM (fixed hyperparameters) vs A3C-ICM-SRCW (paper preset).

For every reward mode x variant x seed, train trackers from scratch (SwarmEnv, ``--workers`` A3C
workers, ``--trackers`` trackers each, one shared policy) for the same budget (``--minutes`` of wall
clock and/or ``--budget-steps`` environment steps, whichever ends first) and record each episode's
mean distance to the formation slot. Reward modes (``agents.envs.rewards``): ``dense`` every step,
``delayed`` the reward of ``--delay-steps`` steps paid at once (checked: at least 5 s of flight and
longer than any rollout), ``sparse`` only inside the capture radius.

The score of a run is the number of environment steps until the trailing mean (``--smooth``
episodes) of that distance first falls to ``--threshold-m``; a run that never gets there is
censored (counted as slower than every run that did). Per mode x variant the report gives the
fraction of seeds that reached the threshold, the median steps to it with a bootstrap interval over
seeds (``--bootstrap`` resamples; "not reached" where the median or a bound is censored), and per mode
a two-sided exact Mann-Whitney test of A3C-ICM-SRCW against A3C on the censored scores (ties at
"not reached" share a rank; a random-permutation test past ``EXACT_LIMIT`` assignments), and the same
test on the best trailing-mean distance each run reached (which still ranks runs that all missed).

Outputs (``--out``): one run folder per configuration, ``MODE-VARIANT-sSEED`` (TensorBoard events and
checkpoint: ``testbed plot OUT/dense-*`` overlays the variants of a mode with seed bands; the script
prints those commands), ``results.json`` (every episode of every run, written after each run, so an
interrupted experiment keeps what finished; ``--keep`` merges an earlier file), ``learning_curves.png``
and Markdown tables on stdout.

    # the experiment of docs/results.md: 450k environment steps a run (6-20 min each on 2 cores),
    # one seed per command, pooled into one results.json with --keep
    python scripts/delayed_reward_experiment.py --modes delayed --variants a3c a3c-icm a3c-icm-srcw \\
        --seeds 1 --budget-steps 450000 --minutes 100 --out runs/delayed_reward \\
        --keep runs/delayed_reward/results.json
    # SRCW with the policy's log-std bounded (--log-std-max, a departure from the paper)
    python scripts/delayed_reward_experiment.py --modes delayed --variants a3c-icm-srcw --seeds 1 \\
        --budget-steps 450000 --minutes 100 --log-std-max -0.5 --out runs/delayed_reward_bounded
    # train nothing: the report over several results files (a later file's runs of a mode and
    # variant replace the earlier files' runs of it), e.g. the bounded SRCW runs against plain A3C
    python scripts/delayed_reward_experiment.py --report runs/delayed_reward/results.json \\
        runs/delayed_reward_bounded/results.json --modes delayed --variants a3c a3c-icm-srcw \\
        --out runs/report_bounded
    # one configuration run in chunks into several folders: pool each cell's seeds across the
    # files (--pool-seeds; refused if the files' recorded learner settings differ)
    python scripts/delayed_reward_experiment.py --report runs/delayed_reward/results.json \\
        runs/more_seeds/results.json --pool-seeds --out runs/report
    # one ingredient of the from-scratch learner changed (--set ARGS_FIELD=VALUE, hyper.NAME for
    # Table 1's fixed values), e.g. A3C's n-step returns instead of GAE, against dense plain A3C
    python scripts/delayed_reward_experiment.py --modes dense --variants a3c --seeds 1 2 3 \\
        --budget-steps 450000 --minutes 100 --set gae_lambda=1.0 --out runs/ablation/gae_lambda=1.0
    # an end-to-end check (2 seeds x 1 mode x 2 variants x 1 minute)
    python scripts/delayed_reward_experiment.py --modes delayed --variants a3c a3c-icm-srcw --seeds 1 2 \\
        --minutes 1 --out runs/delayed_check
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import platform
import sys
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agents.rl.rank_stats import midranks

VARIANTS = ("a3c", "a3c-icm", "a3c-icm-srcw")
"""Plain A3C; A3C with the ICM at fixed hyperparameters; A3C-ICM with SRCW's paper preset."""
MODES = ("dense", "delayed", "sparse")
EXACT_LIMIT = 200_000
"""Largest number of group assignments the Mann-Whitney test enumerates exactly."""


# -- scores -------------------------------------------------------------------------------------------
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
    """Lowest trailing mean over ``smooth`` episodes, over the windows whose episodes all have a
    distance (nan if no window has: fewer episodes, or none without a gap)."""
    d = np.asarray(dist_m, dtype=float)
    if len(d) < smooth:
        return math.nan
    means = np.convolve(d, np.ones(smooth) / smooth, mode="valid")
    finite = means[np.isfinite(means)]
    return float(finite.min()) if len(finite) else math.nan


def censored(scores: Sequence[float | None]) -> np.ndarray:
    """Scores with "not reached" (None) and "no score" (nan) as +inf: worse than any run with one."""
    return np.asarray([math.inf if s is None or s != s else float(s) for s in scores])


def bootstrap_median(scores: list[int | None], resamples: int, seed: int = 0,
                     level: float = 0.95) -> tuple[float, float, float]:
    """Median of the censored scores and its percentile bootstrap interval over seeds (inf = censored).

    The median of a sample with unreached runs is still defined while fewer than half are censored;
    an interval bound at inf says that the budget is too short to bound it."""
    x = censored(scores)
    if len(x) == 0:
        raise ValueError("bootstrap_median needs at least one score")
    rng = np.random.default_rng(seed)
    # sorted resamples: the median of an odd/even sample without averaging inf with a number
    samples = np.sort(x[rng.integers(0, len(x), size=(resamples, len(x)))], axis=1)
    meds = _median_sorted(samples)
    lo, hi = np.percentile(meds, [100 * (1 - level) / 2, 100 * (1 + level) / 2], method="lower")
    return float(_median_sorted(np.sort(x)[None, :])[0]), float(lo), float(hi)


def _median_sorted(rows: np.ndarray) -> np.ndarray:
    n = rows.shape[1]
    if n % 2:
        return rows[:, n // 2]
    a, b = rows[:, n // 2 - 1], rows[:, n // 2]
    with np.errstate(invalid="ignore"):
        return np.where(np.isinf(b), b, (a + b) / 2)


def mann_whitney(a: Sequence[float | None], b: Sequence[float | None], seed: int = 0,
                 permutations: int = 20_000) -> tuple[float, float]:
    """Two-sided Mann-Whitney test on censored scores: (U of ``a``, p-value).

    Exact (every assignment of the pooled ranks to the groups) up to ``EXACT_LIMIT`` assignments,
    else ``permutations`` random ones. Lower scores are better: U counts pairs where ``a`` is faster
    (ties half)."""
    x, y = censored(a), censored(b)
    if len(x) == 0 or len(y) == 0:
        raise ValueError("mann_whitney needs scores in both groups")
    pooled = np.concatenate([x, y])
    ranks = midranks(pooled)
    n, m = len(x), len(y)
    mean_r = n * (n + m + 1) / 2.0

    def dev(idx: np.ndarray) -> np.ndarray:
        return np.asarray(np.abs(ranks[idx].sum(axis=-1) - mean_r))

    observed = float(abs(ranks[:n].sum() - mean_r))
    if math.comb(n + m, n) <= EXACT_LIMIT:
        groups = np.asarray(list(itertools.combinations(range(n + m), n)))
    else:
        rng = np.random.default_rng(seed)
        groups = np.argsort(rng.random((permutations, n + m)), axis=1)[:, :n]
    as_extreme = int(np.sum(dev(groups) >= observed - 1e-9))
    if math.comb(n + m, n) <= EXACT_LIMIT:  # every assignment, the observed one among them
        p = as_extreme / len(groups)
    else:  # random assignments: count the observed one too, so p is never 0
        p = (as_extreme + 1) / (len(groups) + 1)
    # pairs where a is lower, ties half: n*m minus the Mann-Whitney U of a's rank sum
    u = float(n * m - (ranks[:n].sum() - n * (n + 1) / 2.0))
    return u, p


# -- runs ---------------------------------------------------------------------------------------------
def run_dir_of(out: Path, mode: str, variant: str, seed: int) -> Path:
    """The run folder of one configuration."""
    return out / f"{mode}-{variant}-s{seed}"


def run_one(mode: str, variant: str, seed: int, cli: argparse.Namespace) -> dict[str, Any]:
    """Train one configuration from scratch and return its learning curve and score."""
    from dataclasses import replace

    from agents.rl.a3c import Args, SwarmSpec, make_swarm_env, train_with_spec
    from agents.rl.recipes.trackers import TrackerOptions, a3c_args

    spec = SwarmSpec(n_trackers=cli.trackers, reward_mode=mode, episode_s=cli.episode_s,
                     delay_steps=cli.delay_steps, shaping_weight=cli.shaping, shaping_gamma=Args.gamma,
                     curriculum=cli.curriculum, target_policy=cli.target_policy)
    # the tracker recipe's learner settings (FROM_SCRATCH unless --classic) at a constant learning
    # rate, as every experiment in docs/results.md ran (--set lr_anneal=true anneals); a3c-icm-srcw runs
    # the --srcw preset (paper by default), whose draws replace the entropy, clip and rollout length;
    # a3c-icm keeps them fixed
    opts = TrackerOptions(mode=variant, from_scratch=not cli.classic, lr_anneal=False,  # type: ignore[arg-type]
                          reward_scale=cli.reward_scale, reward_mode=mode, delay_steps=cli.delay_steps,
                          workers=cli.workers, log_std_max=cli.log_std_max, srcw=cli.srcw)
    base = Args(mode=variant, seed=seed, workers=cli.workers)  # type: ignore[arg-type]
    args = replace(a3c_args(opts, base, None), total_env_steps=cli.budget_steps,
                   max_seconds=cli.minutes * 60.0, tensorboard=True,
                   run_dir=str(run_dir_of(Path(cli.out), mode, variant, seed)))
    args = with_overrides(args, cli.set)
    t0 = time.monotonic()
    result = train_with_spec(args, spec, make_swarm_env)
    eps = sorted(result.episodes, key=lambda e: e.env_steps)
    steps = [e.env_steps for e in eps]
    dist = [e.mean_slot_distance_m for e in eps]
    return {"reward_mode": mode, "variant": variant, "seed": seed, "env_steps": result.env_steps,
            "run_dir": args.run_dir,
            "wall_s": round(time.monotonic() - t0, 1), "env_steps_per_s": round(result.env_steps_per_s, 1),
            "episode_steps": steps, "episode_slot_distance_m": dist,
            "episode_ext_return": [e.ext_return for e in eps],
            "episode_int_return": [e.int_return for e in eps],
            "steps_to_threshold": steps_to_threshold(steps, dist, cli.threshold_m, cli.smooth),
            "best_smoothed_distance_m": best_smoothed(dist, cli.smooth),
            "final_hyper": result.hyper.as_dict(), "srcw_changes": len(result.srcw_changes),
            "srcw_preset": args.srcw if variant == "a3c-icm-srcw" else None, "overrides": dict(cli.set)}


def parse_override(text: str) -> tuple[str, Any]:
    """``FIELD=VALUE`` of ``--set``: FIELD an ``Args`` field or ``hyper.NAME`` (Table 1's fixed values),
    VALUE typed as the field's default is (``true``/``false``, ``none`` where the default is None)."""
    from dataclasses import fields

    from agents.rl.a3c import Args
    from agents.rl.srcw import Hyperparams

    key, eq, raw = text.partition("=")
    if not eq or not key or not raw:
        raise ValueError(f"--set {text!r}: need FIELD=VALUE")
    settable = {f.name for f in fields(Args)} - NOT_SETTABLE
    if key.startswith("hyper."):
        name = key[len("hyper."):]
        if name not in Hyperparams().as_dict():
            raise ValueError(f"--set {key}: Hyperparams has no field {name!r}; "
                             f"it has {', '.join(Hyperparams().as_dict())}")
        default: Any = getattr(Hyperparams(), name)
    elif key in settable:
        default = getattr(Args(), key)
    else:
        raise ValueError(f"--set {key}: not a field of Args that a run may set; those are "
                         f"{', '.join(sorted(settable))} and hyper.NAME")
    low = raw.strip().lower()
    if isinstance(default, bool):
        if low not in ("true", "false"):
            raise ValueError(f"--set {key}: true or false, got {raw!r}")
        return key, low == "true"
    if low == "none":
        if default is not None:
            raise ValueError(f"--set {key}: none is not a value of this field")
        return key, None
    try:
        value: Any = int(raw) if isinstance(default, int) else float(raw)
    except ValueError:
        raise ValueError(f"--set {key}: a number, got {raw!r}") from None
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"--set {key}: a finite number, got {raw!r}")
    return key, value


NOT_SETTABLE = frozenset({"mode", "seed", "workers", "hyper", "srcw", "srcw_thresholds", "total_env_steps",
                          "max_seconds", "run_dir", "resume", "init_policy", "tensorboard", "icm"})
"""``Args`` fields ``--set`` refuses: the experiment's own axes (variant, seed, budget, output) and the
structured ones (``hyper.NAME`` sets Table 1's values one at a time)."""


def with_overrides(args: Any, overrides: list[tuple[str, Any]]) -> Any:
    """``args`` (an ``Args``) with the ``--set`` values applied (its own checks run again)."""
    from dataclasses import replace

    plain = {k: v for k, v in overrides if not k.startswith("hyper.")}
    hyper = {k[len("hyper."):]: v for k, v in overrides if k.startswith("hyper.")}
    if hyper:
        plain["hyper"] = replace(args.hyper, **hyper)
    return replace(args, **plain) if plain else args


# -- report -------------------------------------------------------------------------------------------
def _fmt_steps(v: float) -> str:
    return "not reached" if math.isinf(v) else f"{v:.0f}"


def summary(runs: list[dict[str, Any]], cli: argparse.Namespace) -> dict[str, Any]:
    """Per mode x variant: seeds reaching the threshold, median steps with its bootstrap interval;
    per mode: the Mann-Whitney test of a3c-icm-srcw against a3c."""
    cells: dict[str, Any] = {}
    tests: dict[str, Any] = {}
    for mode in cli.modes:
        for variant in cli.variants:
            rs = [r for r in runs if r["reward_mode"] == mode and r["variant"] == variant]
            if not rs:
                continue
            scores = [r["steps_to_threshold"] for r in rs]
            med, lo, hi = bootstrap_median(scores, cli.bootstrap)
            cells[f"{mode}/{variant}"] = {
                "seeds": [r["seed"] for r in rs], "reached": sum(s is not None for s in scores),
                "runs": len(rs), "median_steps": med, "ci95": [lo, hi],
                "best_smoothed_distance_m": [r["best_smoothed_distance_m"] for r in rs],
                "env_steps": [r["env_steps"] for r in rs],
                "env_steps_per_s": float(np.mean([r["env_steps_per_s"] for r in rs]))}
        a3c = [r for r in runs if r["reward_mode"] == mode and r["variant"] == "a3c"]
        srcw = [r for r in runs if r["reward_mode"] == mode and r["variant"] == "a3c-icm-srcw"]
        if a3c and srcw:
            u, p = mann_whitney([r["steps_to_threshold"] for r in srcw],
                                [r["steps_to_threshold"] for r in a3c])
            # where few runs reach the threshold, the closest each run came still ranks them
            u_d, p_d = mann_whitney([r["best_smoothed_distance_m"] for r in srcw],
                                    [r["best_smoothed_distance_m"] for r in a3c])
            tests[mode] = {"u_srcw_faster": u, "p_two_sided": p, "n_srcw": len(srcw), "n_a3c": len(a3c),
                           "u_srcw_closer": u_d, "p_closer_two_sided": p_d}
    return {"cells": cells, "tests": tests}


def table(summ: dict[str, Any], cli: argparse.Namespace) -> str:
    """Markdown tables of ``summary``."""
    lines = [f"| reward | variant | reached {cli.threshold_m:g} m | median env steps to it (95 % bootstrap) "
             f"| best {cli.smooth}-episode mean distance, m (per seed) | env steps (per seed) | steps/s |",
             "|---|---|---|---|---|---|---|"]
    for key, c in summ["cells"].items():
        mode, variant = key.split("/")
        best = ", ".join("-" if math.isnan(b) else f"{b:.0f}" for b in c["best_smoothed_distance_m"])
        lines.append(f"| {mode} | {variant} | {c['reached']}/{c['runs']} | {_fmt_steps(c['median_steps'])} "
                     f"({_fmt_steps(c['ci95'][0])} .. {_fmt_steps(c['ci95'][1])}) | {best} | "
                     f"{', '.join(str(s) for s in c['env_steps'])} | {c['env_steps_per_s']:.0f} |")
    if summ["tests"]:
        lines += ["", "| reward | A3C-ICM-SRCW vs A3C: U (pairs where SRCW is faster) | n | p (two-sided) "
                  "| U on the best distance (pairs where SRCW came closer) | p (two-sided) |",
                  "|---|---|---|---|---|---|"]
        for mode, t in summ["tests"].items():
            pairs = t["n_srcw"] * t["n_a3c"]
            lines.append(f"| {mode} | {t['u_srcw_faster']:g} of {pairs} | "
                         f"{t['n_srcw']} vs {t['n_a3c']} | {t['p_two_sided']:.3f} | "
                         f"{t['u_srcw_closer']:g} of {pairs} | {t['p_closer_two_sided']:.3f} |")
    return "\n".join(lines)


def plot(runs: list[dict[str, Any]], cli: argparse.Namespace, path: Path) -> None:
    """One panel per reward mode: smoothed slot distance vs env steps, per seed and mean, per variant."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(cli.modes), figsize=(6 * len(cli.modes), 4), squeeze=False)
    top = max((r["env_steps"] for r in runs), default=1)
    grid = np.linspace(0, top, 50)
    for ax, mode in zip(axes[0], cli.modes, strict=True):
        for variant in cli.variants:
            curves = []
            for r in (r for r in runs if r["reward_mode"] == mode and r["variant"] == variant):
                d = np.asarray(r["episode_slot_distance_m"], float)
                s = np.asarray(r["episode_steps"], float)
                if len(d) < cli.smooth:
                    continue
                sm = np.convolve(d, np.ones(cli.smooth) / cli.smooth, mode="valid")
                curves.append(np.interp(grid, s[cli.smooth - 1:], sm, left=np.nan, right=np.nan))
                ax.plot(s[cli.smooth - 1:], sm, lw=0.5, alpha=0.35, color=_colour(variant))
            if curves:
                with np.errstate(all="ignore"), warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)  # grid points before any episode
                    mean = np.nanmean(np.vstack(curves), axis=0)
                ax.plot(grid, mean, lw=2, color=_colour(variant), label=f"{variant} ({len(curves)} seeds)")
        ax.axhline(cli.threshold_m, ls="--", color="grey", lw=1)
        ax.set(title=f"reward mode: {mode}", xlabel="environment steps (all workers)",
               ylabel=f"slot distance, m ({cli.smooth}-episode mean)")
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _colour(variant: str) -> str:
    return {"a3c-icm-srcw": "tab:red", "a3c-icm": "tab:blue", "a3c": "tab:green"}[variant]


def parse(argv: list[str]) -> argparse.Namespace:
    """Command line; a delay that does not delay is refused here, before any run starts."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--modes", nargs="+", default=list(MODES), choices=list(MODES))
    p.add_argument("--variants", "--algos", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    p.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3, 4, 5])
    p.add_argument("--minutes", type=float, default=12.0, help="wall-clock budget per run")
    p.add_argument("--max-seconds", type=float, default=None, help="wall-clock budget per run, seconds "
                   "(instead of --minutes)")
    p.add_argument("--budget-steps", type=int, default=10**9, help="environment-step budget per run")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--trackers", type=int, default=2)
    p.add_argument("--episode-s", type=float, default=120.0,
                   help="training episode length, seconds (the from-scratch recipe's 120)")
    p.add_argument("--delay-steps", type=int, default=50, help="delayed mode: steps paid at once")
    p.add_argument("--shaping", type=float, default=0.0,
                   help="potential-based shaping weight (0: off; it would undo the delay, so off by default)")
    p.add_argument("--curriculum", action="store_true", help="start-offset curriculum in training")
    p.add_argument("--reward-scale", type=float, default=None,
                   help="Args.reward_scale (default: the recipe's, 1 from scratch, 0.05 with --classic)")
    p.add_argument("--classic", action="store_true",
                   help="the recipe's settings without --from-scratch (A3C n-step returns over 20 steps, "
                        "Table 1's entropy and clip, rewards x 0.05); default: its FROM_SCRATCH settings at "
                        "a constant learning rate")
    p.add_argument("--log-std-max", type=float, default=None,
                   help="keep the policy's log-std <= this (Args.log_std_max, a departure from the paper)")
    p.add_argument("--srcw", default="paper", choices=["paper", "paper-entropy-0"],
                   help="SRCW preset of variant a3c-icm-srcw: paper (Table 1, the default) or "
                        "paper-entropy-0 (Table 1 with the entropy range reaching 0; not the paper's)")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="change one setting of every run's learner: an Args field (gae_lambda=1.0, t_max=20, "
                        "return_normalization=false, ...) or hyper.NAME (hyper.entropy_coefficient=0.01); "
                        "repeatable; recorded in results.json")
    p.add_argument("--target-policy", default="agents/policies/target_a2c.pt",
                   help="target policy file (the shipped A2C policy by default; 'scripted': the autopilot)")
    p.add_argument("--threshold-m", type=float, default=150.0, help="tracking threshold (slot distance)")
    p.add_argument("--smooth", type=int, default=3, help="episodes in the trailing mean")
    p.add_argument("--bootstrap", type=int, default=10_000, help="bootstrap resamples")
    p.add_argument("--out", default="runs/delayed_reward")
    p.add_argument("--keep", default=None,
                   help="results.json of an earlier run: its runs of other configurations join the report")
    p.add_argument("--report", nargs="+", default=None, metavar="RESULTS_JSON",
                   help="train nothing: pool these results files (a later file's runs of a mode and "
                        "variant replace all earlier runs of that mode and variant), keep the --modes and "
                        "--variants given, and write the report to --out")
    p.add_argument("--pool-seeds", action="store_true",
                   help="with --report: pool each cell's seeds across the files instead (a later file's "
                        "run of a mode, variant and seed replaces an earlier one), for one configuration "
                        "run in chunks; refused if the files record different learner settings")
    cli = p.parse_args(argv)
    try:
        cli.set = [parse_override(s) for s in cli.set]
        if cli.set and not cli.report:
            from agents.rl.a3c import Args

            with_overrides(Args(), cli.set)  # Args' own checks, before any run starts
    except (TypeError, ValueError) as exc:
        p.error(str(exc))
    if cli.pool_seeds and not cli.report:
        p.error("--pool-seeds pools the files of --report")
    if cli.target_policy == "scripted":
        cli.target_policy = None
    if cli.max_seconds is not None:
        cli.minutes = cli.max_seconds / 60.0
    if cli.minutes <= 0 or cli.budget_steps < 1 or cli.smooth < 1 or cli.bootstrap < 1:
        p.error("--minutes, --budget-steps, --smooth and --bootstrap must be positive")
    if "delayed" in cli.modes:
        from agents.rl.recipes.trackers import TrackerOptions

        try:  # the recipe refuses a delay no longer than its rollouts (or SRCW's longest) or than 5 s
            TrackerOptions(reward_mode="delayed", delay_steps=cli.delay_steps, from_scratch=not cli.classic,
                           t_max=dict(cli.set).get("t_max"))
        except ValueError as exc:
            p.error(str(exc))
    return cli


def main(argv: list[str] | None = None) -> int:
    """Run every configuration, write results.json and the PNG, print the tables and plot commands."""
    argv = sys.argv[1:] if argv is None else argv
    cli = parse(argv)
    out = Path(cli.out)
    out.mkdir(parents=True, exist_ok=True)
    runs: list[dict[str, Any]] = []
    if cli.report:
        return report(cli, argv)
    if cli.keep:
        todo = {(m, v, sd) for m in cli.modes for v in cli.variants for sd in cli.seeds}
        kept = json.loads(Path(cli.keep).read_text())["runs"]
        runs = [r for r in kept if (r["reward_mode"], r["variant"], r["seed"]) not in todo]
    meta = {"command": " ".join(["python", "scripts/delayed_reward_experiment.py", *argv]),
            "machine": f"{platform.node()} {platform.processor() or platform.machine()}",
            "cli": {k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(cli).items()}}
    for mode in cli.modes:
        for seed in cli.seeds:
            for variant in cli.variants:
                r = run_one(mode, variant, seed, cli)
                runs.append(r)
                print(f"{mode:8s} {variant:13s} seed {seed}: {r['env_steps']} steps in {r['wall_s']} s, "
                      f"to threshold: {r['steps_to_threshold']}, best {r['best_smoothed_distance_m']:.0f} m",
                      flush=True)
                (out / "results.json").write_text(json.dumps({"meta": meta, "runs": runs}, indent=1))
    write_report(runs, meta, cli)
    return 0


LEARNER_SETTINGS = ("budget_steps", "workers", "trackers", "episode_s", "delay_steps", "shaping",
                    "curriculum", "reward_scale", "classic", "log_std_max", "srcw", "set", "target_policy")
"""The command-line settings that change what a run learns (``--pool-seeds`` pools only equal ones).
``--minutes`` is not among them: it is a wall-clock cap beside the step budget, and a run it ended
first shows as one with fewer env steps than ``budget_steps`` in its results."""


def learner_settings(meta: dict[str, Any]) -> dict[str, Any] | None:
    """What a results file's runs were trained with: its last command's ``LEARNER_SETTINGS`` (a setting
    that command predates takes today's default), a report's ``settings``, or None if not recorded."""
    if "settings" in meta:
        return dict(meta["settings"])
    if "cli" not in meta:
        return None
    defaults = vars(parse([]))
    return {k: meta["cli"].get(k, defaults[k]) for k in LEARNER_SETTINGS}


def common_settings(docs: list[tuple[str, dict[str, Any]]]) -> dict[str, Any] | None:
    """The learner settings every results file records (ValueError naming the first difference);
    a file that records none is pooled unchecked, with a warning."""
    known: list[tuple[str, dict[str, Any]]] = []
    for path, doc in docs:
        s = learner_settings(doc.get("meta", {}))
        if s is None:
            print(f"--pool-seeds: {path} records no settings; its runs are pooled unchecked", file=sys.stderr)
        else:
            known.append((path, s))
    for path, s in known[1:]:
        first_path, first = known[0]
        differ = [k for k in LEARNER_SETTINGS if s.get(k) != first.get(k)]
        if differ:
            raise ValueError(f"{path} and {first_path} were trained with different settings: "
                             + ", ".join(f"{k} {s.get(k)!r} vs {first.get(k)!r}" for k in differ))
    return known[0][1] if known else None


def report(cli: argparse.Namespace, argv: list[str]) -> int:
    """``--report``: the pooled runs of several results files, filtered by ``--modes`` and ``--variants``;
    each mode x variant cell comes whole from the last file that has it, or with ``--pool-seeds`` each
    run of a mode, variant and seed from the last file that has it (the files' settings must agree)."""
    docs = [(path, json.loads(Path(path).read_text())) for path in cli.report]
    settings: dict[str, Any] | None = None
    if cli.pool_seeds:
        try:
            settings = common_settings(docs)
        except ValueError as exc:
            print(f"--pool-seeds: {exc}", file=sys.stderr)
            return 2
    cells: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for _, doc in docs:
        mine: dict[tuple[str, str], list[dict[str, Any]]] = {}
        for r in doc["runs"]:
            if r["reward_mode"] in cli.modes and r["variant"] in cli.variants:
                mine.setdefault((r["reward_mode"], r["variant"]), []).append(r)
        for cell, rs in mine.items():
            if cli.pool_seeds:  # a later run of a seed replaces an earlier one; other seeds stay
                kept = {r["seed"]: r for r in cells.get(cell, [])} | {r["seed"]: r for r in rs}
                cells[cell] = list(kept.values())
            else:  # a cell this file has replaces the earlier files' runs of it
                cells[cell] = rs
    pooled = {(r["reward_mode"], r["variant"], r["seed"]): r for rs in cells.values() for r in rs}
    if not pooled:
        print(f"no run of modes {cli.modes} and variants {cli.variants} in {' '.join(cli.report)}",
              file=sys.stderr)
        return 2
    meta: dict[str, Any] = {"command": " ".join(["python", "scripts/delayed_reward_experiment.py", *argv]),
                            "pooled": list(cli.report)}
    if settings is not None:
        meta["settings"] = settings
    runs = sorted(pooled.values(), key=lambda r: (r["reward_mode"], r["variant"], r["seed"]))
    write_report(runs, meta, cli)
    return 0


def write_report(runs: list[dict[str, Any]], meta: dict[str, Any], cli: argparse.Namespace) -> None:
    """results.json with the summary, the PNG, the tables and the ``testbed plot`` commands."""
    out = Path(cli.out)
    # report over every configuration present (kept ones included), in the canonical order
    cli.modes = [m for m in MODES if any(r["reward_mode"] == m for r in runs)]
    cli.variants = [v for v in VARIANTS if any(r["variant"] == v for r in runs)]
    summ = summary(runs, cli)
    (out / "results.json").write_text(json.dumps({"meta": meta, "runs": runs, "summary": summ}, indent=1))
    plot(runs, cli, out / "learning_curves.png")
    print(table(summ, cli))
    for mode in cli.modes:
        dirs = " ".join(r["run_dir"] for r in runs if r["reward_mode"] == mode)
        print(f"testbed plot {dirs} --out {out / 'plots' / mode}")


if __name__ == "__main__":
    raise SystemExit(main())
