"""A2C training throughput (env steps/s): this testbed's A2C vs Stable-Baselines3's A2C, in one run.

Rows (medians of ``--repeats`` runs of ``--steps`` env steps each, 4 envs, one torch thread each):

* ``sb3_a2c_jsbgym``: SB3 2.x ``A2C("MlpPolicy")`` with its defaults (n_steps 5) on jsbgym's
  in-process C172 heading env (``C172-HeadingControlTask-Shaping.STANDARD-NoFG-v0``) in a
  ``DummyVecEnv`` -- the baseline the issue names.
* ``a2c_jsbgym``: our A2C (``agents.rl.a2c.train``, default ``Args``: n_steps 5 as SB3, 64-64 MLPs as
  SB3's ``MlpPolicy``) on the same jsbgym env: the learner's own overhead, like for like.
* ``a2c_target_env``: our A2C on ``TargetEnv`` (each env its own fdm_server over UDP, lockstep;
  ``Args.pipeline``, the default: the learner acts for one half of the envs and sends their
  controls, then reads the other half's states, so each half's servers integrate while it works on
  the other): the testbed as it trains.
* ``a2c_target_env_threads``: the same with each env stepped whole in its own worker thread (how
  ``EnvSet`` stepped TargetEnvs before the split step), for comparison.

Each row's ratio is against ``sb3_a2c_jsbgym``. Needs the ``bench`` extra (stable-baselines3, jsbgym).

    python bench/a2c_throughput.py [--steps 8000] [--repeats 3] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

JSBGYM_ENV = "C172-HeadingControlTask-Shaping.STANDARD-NoFG-v0"
NUM_ENVS = 4


def _jsbgym_factory() -> Callable[[], Any]:
    import gymnasium as gym
    import jsbgym  # noqa: F401  (registers the envs)

    return lambda: gym.make(JSBGYM_ENV)


def sb3_steps_per_s(steps: int, n_steps: int, seed: int) -> float:
    """SB3 A2C ``learn`` throughput on jsbgym (construction and the first reset excluded, as for ours:
    ``agents.rl.a2c.train`` starts its clock after resetting its envs)."""
    import numpy as np
    import torch
    from stable_baselines3 import A2C
    from stable_baselines3.common.vec_env import DummyVecEnv

    torch.set_num_threads(1)
    venv = DummyVecEnv([_jsbgym_factory()] * NUM_ENVS)
    model = A2C("MlpPolicy", venv, n_steps=n_steps, seed=seed, device="cpu", verbose=0)
    # the reset learn() would do (a jsbgym reset reloads the model), done before the clock; learn()
    # keeps an observation it is given when told not to reset
    model._last_obs = venv.reset()  # type: ignore[assignment]  # (as SB3 itself assigns it)
    model._last_episode_starts = np.ones((NUM_ENVS,), dtype=bool)
    start = time.perf_counter()
    model.learn(total_timesteps=steps, reset_num_timesteps=False)
    elapsed = time.perf_counter() - start
    venv.close()
    return float(model.num_timesteps) / elapsed


def ours_steps_per_s(steps: int, seed: int, factory: Callable[[], Any], threads: bool,
                     split: bool = True) -> float:
    """Our A2C's training-loop throughput (env construction excluded, as for SB3)."""
    from agents.rl.a2c import Args, train

    with tempfile.TemporaryDirectory(prefix="a2c-bench-") as run_dir:
        args = replace(Args(), seed=seed, total_timesteps=steps, run_dir=run_dir, log_every=10**9,
                       checkpoint_every_s=float("inf"), num_envs=NUM_ENVS, env_threads=threads,
                       env_split=split)
        result = train(args, [factory] * NUM_ENVS, log=lambda _: None)
    return (result.global_step) / result.elapsed_s


def _target_factory() -> Callable[[], Any] | None:
    try:
        from agents.envs import TargetEnv
    except ImportError:
        return None
    return TargetEnv


def run(steps: int = 8000, repeats: int = 3, seed: int = 0) -> list[dict[str, Any]]:
    """Measure every row; returns ``[{name, value, unit, baseline, baseline_value, ratio}, ...]``."""
    from bench._rows import interleaved_rows

    jsbgym = _jsbgym_factory()
    target = _target_factory()
    cases: dict[str, Callable[[int], float]] = {
        "sb3_a2c_jsbgym": lambda s: sb3_steps_per_s(steps, 5, s),
        "a2c_jsbgym": lambda s: ours_steps_per_s(steps, s, jsbgym, False),
    }
    if target is not None:
        cases["a2c_target_env"] = lambda s: ours_steps_per_s(steps, s, target, True)
        cases["a2c_target_env_threads"] = lambda s: ours_steps_per_s(steps, s, target, True, split=False)
    return interleaved_rows(cases, repeats, seed, "env_steps/s")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=8000, help="env steps per run (default 8000)")
    parser.add_argument("--repeats", type=int, default=3, help="runs per row; the median is reported")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true", help="print one JSON document instead of a table")
    opts = parser.parse_args(argv)
    rows = run(opts.steps, opts.repeats, opts.seed)
    if opts.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"{'name':<22} {'env steps/s':>12} {'ratio vs sb3':>13}   samples")
    for row in rows:
        print(f"{row['name']:<22} {row['value']:>12.0f} {row['ratio']:>12.2f}x   {row['samples']}")
    print(f"({opts.steps} steps x {opts.repeats} runs per row, {NUM_ENVS} envs, cpus={os.cpu_count()}, "
          f"load avg {os.getloadavg()[0]:.1f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
