"""One ingredient of a learner changed at a time, against the unchanged learner: a table.

Each ``RESULTS_JSON`` is a ``results.json`` of ``scripts/delayed_reward_experiment.py`` run with one
change (``--set FIELD=VALUE``, ``--episode-s``, ``--curriculum``, ...) into its own ``--out``
folder; the folder's name labels the row. ``--baseline`` is a results file holding the unchanged
learner's runs of the same ``--mode`` and ``--variant``. Per row: the seeds, how many reached the
threshold, the environment steps to it and the closest approach (best trailing mean) per seed, and
the two-sided exact Mann-Whitney test of the row against the baseline on each (the experiment's own
statistics: a run that never reached the threshold counts as slower than every run that did).

    # the from-scratch learner's ingredients, each changed on dense plain A3C (docs/results.md)
    python scripts/ablation_table.py --baseline runs/delayed_reward/results.json --mode dense \\
        --variant a3c runs/ablation/*/results.json
    # a change whose seeds ran in several folders: pool them first, the pooled folder names the row
    python scripts/delayed_reward_experiment.py --report runs/ablation/X/results.json \\
        runs/more/X/results.json --pool-seeds --out runs/pooled/X
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
import delayed_reward_experiment as exp  # noqa: E402  (the experiment's scores and tests)


def cell(path: Path, mode: str, variant: str) -> list[dict[str, Any]]:
    """The runs of ``mode`` x ``variant`` in one results file, by seed."""
    runs = json.loads(path.read_text())["runs"]
    out = [r for r in runs if r["reward_mode"] == mode and r["variant"] == variant]
    return sorted(out, key=lambda r: r["seed"])


def change_of(path: Path) -> str:
    """What the results file's command changed, from its recorded settings (a training command's, or
    those a ``--report --pool-seeds`` of several chunks carries)."""
    meta = json.loads(path.read_text()).get("meta", {})
    cli = exp.learner_settings(meta) or {}
    parts = [f"{k}={v}" for k, v in cli.get("set", [])]
    if cli.get("episode_s", 120.0) != 120.0:
        parts.append(f"episode_s={cli['episode_s']:g}")
    if cli.get("curriculum"):
        parts.append("curriculum")
    if cli.get("shaping", 0.0):
        parts.append(f"shaping={cli['shaping']:g}")
    return ", ".join(parts) or "(none)"


def row(label: str, change: str, runs: list[dict[str, Any]], base: list[dict[str, Any]] | None) -> str:
    """One Markdown row."""
    steps = [r["steps_to_threshold"] for r in runs]
    best = [r["best_smoothed_distance_m"] for r in runs]
    reached = sum(s is not None for s in steps)
    step_txt = ", ".join("not reached" if s is None else f"{s:,}" for s in steps)
    best_txt = ", ".join(f"{b:.0f}" for b in best)
    med = statistics.median(exp.censored(steps).tolist())
    med_txt = "not reached" if math.isinf(med) else f"{med:,.0f}"
    if base is None:
        tests = "--"
    else:
        _, p_steps = exp.mann_whitney(steps, [r["steps_to_threshold"] for r in base])
        _, p_best = exp.mann_whitney(best, [r["best_smoothed_distance_m"] for r in base])
        tests = f"{p_steps:.3f} / {p_best:.3f}"
    seeds = ", ".join(str(r["seed"]) for r in runs)
    return (f"| {label} | {change} | {seeds} | {reached}/{len(runs)} | {med_txt} | {step_txt} | {best_txt} | "
            f"{tests} |")


def table(baseline: Path, files: list[Path], mode: str, variant: str) -> str:
    """The Markdown table, the baseline first."""
    base = cell(baseline, mode, variant)
    if not base:
        raise SystemExit(f"{baseline}: no runs of {mode} {variant}")
    lines = ["| row | change | seeds | reached | median steps to it | env steps to the threshold | "
             "closest approach, m | p (steps / closest) vs baseline |",
             "|---|---|---|---|---|---|---|---|",
             row("baseline", "(none)", base, None)]
    for f in files:
        runs = cell(f, mode, variant)
        if not runs:
            print(f"{f}: no runs of {mode} {variant}; left out", file=sys.stderr)
            continue
        lines.append(row(f.parent.name, change_of(f), runs, base))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("files", nargs="+", type=Path, metavar="RESULTS_JSON")
    p.add_argument("--baseline", required=True, type=Path)
    p.add_argument("--mode", default="dense", choices=list(exp.MODES))
    p.add_argument("--variant", default="a3c", choices=list(exp.VARIANTS))
    cli = p.parse_args(argv)
    for f in [cli.baseline, *cli.files]:
        if not f.is_file():
            p.error(f"{f}: no such results file")
    print(table(cli.baseline, cli.files, cli.mode, cli.variant))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
