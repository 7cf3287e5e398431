"""Where a tracker policy holds its slot once it has joined, and how hard it works its controls.

Flies 120 s evaluation courses (``SwarmEnv``, 2 trackers, the shipped A2C target) with a tracker
policy file, deterministic (``clip(mean)``), or the scripted guidance law (``law``). From 30 s on it
reports the mean and spread of the vector from each tracker to its slot in the target's heading
frame (forward, right, down: a mean far from zero is a systematic offset, not scatter), the
airspeed gap to the target, and for a policy the fraction of steps each action component sits on
its bound (+-1: bank, pitch, yaw rate, throttle -- a policy at its bounds flies bang-bang).

    python scripts/slot_offsets.py agents/policies/tracker_a3c.pt --seeds 900000 900001
    python scripts/slot_offsets.py law --seeds 900000 900001
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace

import numpy as np


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("policy", help="tracker policy file, or 'law' for the scripted guidance")
    p.add_argument("--seeds", nargs="+", type=int, default=[900000, 900001])
    p.add_argument("--target-policy", default="agents/policies/target_a2c.pt")
    p.add_argument("--from-s", type=float, default=30.0, help="steady state starts here (episode time)")
    cli = p.parse_args(argv)

    from agents.envs import SwarmEnv
    from agents.envs.geometry import ned_to_heading_frame, slot_relative_ned_m
    from agents.rl.a3c import swarm_config
    from agents.rl.a3c.envs import SwarmSpec
    from agents.rl.a3c.policy_files import load_tracker_policy

    spec = SwarmSpec(n_trackers=2, target_policy=cli.target_policy, episode_s=120.0)
    env = SwarmEnv(replace(swarm_config(spec), episode_s=120.0, curriculum=None))
    policy = None if cli.policy == "law" else load_tracker_policy(cli.policy)
    offsets, speed_gap, actions = [], [], []
    try:
        for seed in cli.seeds:
            obs, _ = env.reset(seed=seed)
            while env.agents:
                flying = list(env.agents)  # this step's states are these trackers' actions
                acts = {} if policy is None else {a: policy(obs[a]) for a in flying}
                obs, _, _, _, _ = env.step(acts)
                if env.elapsed_s() < cli.from_s:
                    continue
                t = env.target_state
                for i, s in enumerate(env.tracker_states):
                    if env.possible_agents[i] not in flying:
                        continue  # ended (lost) earlier: the env's scripted law flies it, not the policy
                    to_slot = slot_relative_ned_m(t, s, env.slots[i])
                    offsets.append(ned_to_heading_frame(to_slot, t.heading_rad))
                    speed_gap.append(s.airspeed_mps - t.airspeed_mps)
                actions += [np.asarray(a, float) for a in acts.values()]
    finally:
        env.close()
    o = np.asarray(offsets)
    axes = ("forward", "right", "down")
    gap = np.asarray(speed_gap)
    out = {"policy": cli.policy, "seeds": cli.seeds, "from_s": cli.from_s, "samples": len(o),
           "to_slot_mean_m": dict(zip(axes, o.mean(0).round(1).tolist(), strict=True)),
           "to_slot_std_m": dict(zip(axes, o.std(0).round(1).tolist(), strict=True)),
           "mean_slot_distance_m": round(float(np.linalg.norm(o, axis=1).mean()), 1),
           "airspeed_gap_mps": {"mean": round(float(gap.mean()), 2), "std": round(float(gap.std()), 2)}}
    if actions:
        a = np.abs(np.asarray(actions))
        out["at_bound_frac"] = dict(zip(("bank", "pitch", "yaw_rate", "throttle"),
                                        (a >= 0.999).mean(0).round(3).tolist(), strict=True))
        out["mean_action"] = np.asarray(actions).mean(0).round(2).tolist()
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
