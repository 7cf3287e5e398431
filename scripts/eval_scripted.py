"""Fly the scripted formation guidance against an evasive course and print slot-keeping figures.

Every aircraft is a real ``python -m fdm_server`` (JSBSim c172p, 120 Hz, lockstep, 10 Hz decisions)
reached over UDP through ``SwarmEnv``: the target flies a generated evasive course with the PID
``Autopilot``; every tracker is left out of the actions, so ``FormationGuidance`` flies it. The
trackers start ``--start-aft-m`` behind their slots (give or take 10 m) and 5 m/s faster.

    python scripts/eval_scripted.py --seeds 0 1 2 3 4 --trackers 2 --duration 120

Prints one row per seed and tracker (mean and 95th-percentile slot distance, fraction of time
within 150 m, and the mean after the first 30 s), then the mean over all rows. ``--json`` prints
one JSON document instead.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

from agents.envs import SwarmEnv, SwarmEnvConfig


def fly(env: SwarmEnv, seed: int) -> tuple[np.ndarray, list[float], list[float]]:
    """One episode; slot distances (steps x trackers; nan once a tracker has ended: lost), target
    heading and altitude errors."""
    env.reset(seed=seed)
    distances, heading_err, alt_err = [], [], []
    while env.agents:
        _, _, _, _, infos = env.step({})
        distances.append([infos[a]["slot_distance_m"] if a in infos else math.nan
                          for a in env.possible_agents])
        sp, t = env.setpoint(), env.target_state
        heading_err.append(abs(math.degrees(math.remainder(sp.heading_rad - t.heading_rad, 2 * math.pi))))
        alt_err.append(abs(sp.alt_m - t.alt_m))
    return np.asarray(distances), heading_err, alt_err


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--trackers", type=int, default=2)
    parser.add_argument("--duration", type=float, default=120.0, help="episode length, simulated seconds")
    parser.add_argument(
        "--start-aft-m", type=float, default=240.0, help="trackers start this far behind their slots"
    )
    parser.add_argument("--capture-s", type=float, default=30.0, help="'after capture' statistics start here")
    parser.add_argument("--json", action="store_true", help="print one JSON document")
    args = parser.parse_args(argv)

    config = SwarmEnvConfig(n_trackers=args.trackers, episode_s=args.duration, start_aft_m=args.start_aft_m)
    env = SwarmEnv(config)
    rows = []
    try:
        for seed in args.seeds:
            d, herr, aerr = fly(env, seed)
            after = d[int(args.capture_s / config.link.dt_s) :]
            for i, agent in enumerate(env.possible_agents):
                rows.append(
                    {
                        "seed": seed,
                        "tracker": agent,
                        "steps": int(d.shape[0]),
                        # over the steps it flew; a lost tracker's remaining time counts as outside 150 m
                        "lost": bool(np.isnan(d[:, i]).any()),
                        "mean_slot_distance_m": float(np.nanmean(d[:, i])),
                        "p95_slot_distance_m": float(np.nanpercentile(d[:, i], 95)),
                        "time_within_150m_frac": float((d[:, i] <= 150.0).mean()),
                        "mean_after_capture_m": float(np.nanmean(after[:, i]))
                        if np.isfinite(after[:, i]).any() else float("nan"),
                        "target_heading_error_deg": float(np.mean(herr)),
                        "target_alt_error_m": float(np.mean(aerr)),
                    }
                )
    finally:
        env.close()
    keys = [
        "mean_slot_distance_m",
        "p95_slot_distance_m",
        "time_within_150m_frac",
        "mean_after_capture_m",
        "target_heading_error_deg",
        "target_alt_error_m",
    ]
    summary = {k: float(np.mean([r[k] for r in rows])) for k in keys}
    if args.json:
        json.dump({"config": vars(args), "rows": rows, "mean": summary}, sys.stdout, indent=1)
        print()
        return 0
    print(
        f"{'seed':>4} {'tracker':>10} {'mean m':>8} {'p95 m':>8} {'<=150m':>7} {'after m':>8} "
        f"{'tgt hdg':>8} {'tgt alt':>8}"
    )
    for r in rows:
        print(
            f"{r['seed']:>4} {r['tracker']:>10} {r['mean_slot_distance_m']:8.1f} "
            f"{r['p95_slot_distance_m']:8.1f} "
            f"{r['time_within_150m_frac']:7.3f} {r['mean_after_capture_m']:8.1f} "
            f"{r['target_heading_error_deg']:8.2f} {r['target_alt_error_m']:8.2f}"
        )
    s = summary
    print(
        f"{'all':>4} {'mean':>10} {s['mean_slot_distance_m']:8.1f} {s['p95_slot_distance_m']:8.1f} "
        f"{s['time_within_150m_frac']:7.3f} {s['mean_after_capture_m']:8.1f} "
        f"{s['target_heading_error_deg']:8.2f} {s['target_alt_error_m']:8.2f}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
