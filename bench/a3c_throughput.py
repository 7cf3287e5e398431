"""A3C-ICM training throughput (env steps/s, 2 workers) vs Stable-Baselines3's A2C, in one run.

Rows (medians of ``--repeats`` runs of ``--steps`` env steps each, interleaved):

* ``sb3_a2c_jsbgym``: SB3 ``A2C("MlpPolicy")`` with its defaults on jsbgym's in-process C172 heading
  env, 4 envs in a ``DummyVecEnv`` (the A2C throughput baseline of ``bench/a2c_throughput.py``).
* ``a3c_icm_jsbgym``: our A3C with the ICM on (``agents.rl.a3c.train``, mode ``a3c-icm``, 2 worker
  processes, each with its own jsbgym env): like for like on the same environment.
* ``a3c_icm_swarm``: the same on ``SwarmEnv`` (1 target + 2 trackers over UDP, the swarm's 3
  aircraft on one fdm_server process, ``SwarmSpec``'s default): the testbed as the trackers train
  (steps of the swarm, 2 agent-steps each). ``bench/swarm_throughput.py`` sets this against
  JSBSim stepping the same aircraft in-process, with one server per aircraft beside it.

Our rows count from the moment every worker is ready (process start-up excluded, as SB3's
construction is excluded). Each row's ratio is against ``sb3_a2c_jsbgym``.

    python bench/a3c_throughput.py [--steps 12000] [--repeats 3] [--json]

Runs much shorter than 12000 steps understate A3C: its workers take their first rollouts while the
learner is still draining start-up messages (4000-step runs measured 0.88-0.98x where 12000-step
runs in the same minutes gave 1.41x).
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

if __package__ in (None, ""):  # run as a script: make the checkout importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

JSBGYM_ENV = "C172-HeadingControlTask-Shaping.STANDARD-NoFG-v0"


def jsbgym_env(worker_id: int, seed: int) -> Any:
    """A3C env factory (module level, so spawned workers can unpickle it)."""
    import gymnasium as gym
    import jsbgym  # noqa: F401  (registers the envs)

    return gym.make(JSBGYM_ENV)


def a3c_steps_per_s(steps: int, seed: int, factory: Callable[[int, int], Any],
                    envs_per_worker: int = 1) -> float:
    """Our A3C-ICM with 2 workers (each stepping ``envs_per_worker`` environments): env steps/s once
    every worker is ready."""
    from agents.rl.a3c import Args, train

    with tempfile.TemporaryDirectory(prefix="a3c-bench-") as run_dir:
        args = Args(mode="a3c-icm", seed=seed, workers=2, envs_per_worker=envs_per_worker,
                    total_env_steps=steps, run_dir=run_dir, tensorboard=False, checkpoint_every_s=1e9)
        return train(args, factory).env_steps_per_s


def run(steps: int, repeats: int, seed: int) -> list[dict[str, Any]]:
    """Measure every row; ``[{name, value, unit, baseline, baseline_value, ratio, samples}]``."""
    from agents.rl.a3c import SwarmSpec, make_swarm_env
    from bench._rows import interleaved_rows
    from bench.a2c_throughput import sb3_steps_per_s

    swarm = functools.partial(make_swarm_env, spec=SwarmSpec(n_trackers=2, episode_s=60.0))
    cases: dict[str, Callable[[int], float]] = {
        "sb3_a2c_jsbgym": lambda s: sb3_steps_per_s(steps, 5, s),
        "a3c_icm_jsbgym": lambda s: a3c_steps_per_s(steps, s, jsbgym_env),
        "a3c_icm_swarm": lambda s: a3c_steps_per_s(steps, s, swarm),
    }
    return interleaved_rows(cases, repeats, seed, "env_steps/s")


def main(argv: list[str] | None = None) -> int:
    """Print the table (or ``--json``)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=12000, help="env steps per run")
    parser.add_argument("--repeats", type=int, default=3, help="runs per row; the median is reported")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true", help="one JSON document instead of a table")
    opts = parser.parse_args(argv)
    rows = run(opts.steps, opts.repeats, opts.seed)
    if opts.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"{'name':<18} {'env steps/s':>12} {'ratio vs sb3':>13}   samples")
    for row in rows:
        print(f"{row['name']:<18} {row['value']:>12.0f} {row['ratio']:>12.2f}x   {row['samples']}")
    print(f"({opts.steps} steps x {opts.repeats} runs per row, cpus={os.cpu_count()}, "
          f"load avg {os.getloadavg()[0]:.1f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
