"""Several seeds of one tracker recipe side by side: the evaluation each policy card records, the
mean over seeds with a 95 % Student-t interval, and the scripted law on the same courses.

Each ``CARD`` is the JSON card the recipe writes beside its policy (``RUN_DIR/tracker_a3c.json``; the
policy file's own path names the same card).
The recipe's own evaluation (``card["evaluation"]``, courses 900000-...) is summarised; with
``--more`` the card's ``evaluation_more`` block of that name instead (the shipped card carries
``seeds_901000_901009``). Every card must have been evaluated on the same courses, or the averages
would mix tasks: a card on other courses is refused, by name. The law's figures come from the first
card (every card evaluates the law on the same courses; they are printed once).

    python scripts/seed_summary.py runs/recipe_anneal_s1/tracker_a3c.json \\
        runs/recipe_anneal_s2/tracker_a3c.json runs/recipe_anneal_s3/tracker_a3c.json

The interval is mean +- t(0.975, n-1) s / sqrt(n) over the seeds: with 3 seeds it is wide (t = 4.30)
and says where the recipe's mean lies, not where one more run will land.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
from pathlib import Path
from typing import Any

from agents.policies import PolicyFileError, policy_card

METRICS = (
    ("mean_slot_distance_m", "mean slot distance, m", 1.0),
    ("time_within_150m_frac", "within 150 m, %", 100.0),
    ("steady_mean_slot_distance_m", "from 30 s: mean, m", 1.0),
    ("median_join_time_s", "median join, s", 1.0),
)
"""(card key, column label, factor to the printed unit)."""

T_975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
         2.201, 2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086)
"""Student-t 0.975 quantiles for 1..20 degrees of freedom; past 20 the table's last value (a little
wide: 2.04 at 30 dof), never the normal's 1.96."""


def t_975(dof: int) -> float:
    """The two-sided 95 % Student-t quantile for ``dof`` degrees of freedom."""
    if dof < 1:
        raise ValueError("an interval needs at least 2 seeds")
    return T_975[min(dof, len(T_975)) - 1]


def interval(values: list[float]) -> tuple[float, float, float]:
    """(mean, low, high) of the 95 % Student-t interval of the mean of ``values``."""
    mean = statistics.fmean(values)
    half = t_975(len(values) - 1) * statistics.stdev(values) / math.sqrt(len(values))
    return mean, mean - half, mean + half


def evaluation_of(card: dict[str, Any], path: Path,
                  more: str | None) -> tuple[Any, dict[str, Any], dict[str, Any]]:
    """(the courses, the policy's figures, the law's figures) of one card."""
    if more is None:
        block = card.get("evaluation")
        courses = None if block is None else block.get("seeds")
    else:
        block = card.get("evaluation_more", {}).get(more)
        courses = more
    if not block or "a3c_policy" not in block or "scripted_guidance" not in block:
        where = "evaluation" if more is None else f"evaluation_more.{more}"
        raise SystemExit(f"{path}: no {where} with a3c_policy and scripted_guidance figures")
    return courses, block["a3c_policy"], block["scripted_guidance"]


def summary(paths: list[Path], more: str | None) -> str:
    """The Markdown table: one row per card, the law, and the mean with its interval."""
    rows, law, courses = [], None, None
    for path in paths:
        try:
            card = policy_card(path)
        except PolicyFileError as e:
            raise SystemExit(f"{path}: not a readable policy card ({e})") from None
        got, policy, scripted = evaluation_of(card, path, more)
        if courses is None:
            courses, law = got, scripted
        elif got != courses:
            raise SystemExit(f"{path}: evaluated on {got}, the first card on {courses}: not comparable")
        missing = [k for k, _, _ in METRICS if not isinstance(policy.get(k), (int, float))]
        if missing:
            raise SystemExit(f"{path}: the evaluation lacks {', '.join(missing)}")
        rows.append((card.get("seed", "?"), path, policy))
    assert law is not None
    head = "| seed | card | " + " | ".join(label for _, label, _ in METRICS) + " |"
    lines = [f"courses: {courses}", "", head, "|" + "---|" * (len(METRICS) + 2)]
    for seed, path, policy in rows:
        figures = " | ".join(f"{policy[k] * f:.1f}" for k, _, f in METRICS)
        lines.append(f"| {seed} | {path} | {figures} |")
    if len(rows) >= 2:
        cells = []
        for k, _, f in METRICS:
            mean, low, high = interval([policy[k] * f for _, _, policy in rows])
            cells.append(f"{mean:.1f} ({low:.1f}-{high:.1f})")
        lines.append(f"| mean (95 % t-interval), {len(rows)} seeds | | " + " | ".join(cells) + " |")
    law_cells = " | ".join("-" if not isinstance(law.get(k), (int, float)) else f"{law[k] * f:.1f}"
                           for k, _, f in METRICS)
    lines.append(f"| scripted law | {paths[0]} | {law_cells} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    p.add_argument("cards", nargs="+", type=Path, metavar="CARD", help="policy cards (tracker_a3c.json)")
    p.add_argument("--more", metavar="NAME", default=None,
                   help="summarise the cards' evaluation_more block NAME (e.g. seeds_901000_901009)")
    args = p.parse_args(argv)
    print(summary(args.cards, args.more))
    return 0


if __name__ == "__main__":
    sys.exit(main())
