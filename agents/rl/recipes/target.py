"""Train the target's A2C policy on TargetEnv for a wall-clock budget, evaluate it, ship it.

    # what made the shipped policy (agents/policies/target_a2c.json has the figures):
    python -m agents.rl.recipes.target --budget-min 14.5 --run-dir runs/target_d --num-steps 5 \
        --wide-weight 0.5 --episode-s 30 --start-alt-m 900 750 1050 1250 --seed 2 --ship
    python -m agents.rl.recipes.target --eval-only agents/policies/target_a2c.pt   # re-evaluate, PID beside

Short training episodes (30 s) and spread start altitudes mattered most: with the default 120 s a
fresh policy loses the course within seconds and spends the rest of the episode where the reward is
~0; 30 s episodes keep most experience near the course, and the critic bootstraps the time limit.

Training: ``agents.rl.a2c.train`` on ``--num-envs`` TargetEnvs (each its own fdm_server, lockstep).
Evaluation: the deterministic policy and the scripted PID ``Autopilot`` fly the same unseen
course seeds (``--eval-seeds``, never used in training: training envs are seeded from ``--seed``),
both through TargetEnv in attitude mode (the same agent-side stabiliser), so only the outer loop
differs. Figures (errors are absolute; a "change" is the start of a course segment):

* ``steady_heading_err_deg`` / ``steady_alt_err_m``: mean error over samples at least
  ``--steady-after-s`` (10 s) into their segment, i.e. once the transient of a change is over;
* ``heading_err_deg`` / ``alt_err_m`` (mean) and ``..._p95``: over every sample after the first 10 s;
* ``settled_frac``: share of changes after which heading is within 5 deg and altitude within 15 m
  within 30 s and stays so to the end of the segment; ``settle_median_s``: median time to do so
  over the changes that settle;
* ``terminated``: episodes ended early (crash, stall, lost altitude).

``--ship`` writes ``agents/policies/target_a2c.pt`` and ``target_a2c.json`` (command, seed,
metrics, provenance without git).
"""

from __future__ import annotations

import argparse
import hashlib
import math
import os
import platform
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from agents.envs import TargetEnv, TargetEnvConfig
from agents.envs.geometry import GRAVITY_MPS2
from agents.envs.rewards import TargetRewardConfig, target_reward
from agents.pilots.guidance import Autopilot
from agents.policies import TARGET_POLICY_PATH, load_target_policy, save_policy
from agents.rl.a2c import Args as A2CArgs
from agents.rl.a2c import config_dict, train
from agents.rl.recipes import command_argv
from agents.rl.run_guard import guarded, json_line

HEADING_BAND_DEG = 5.0
ALT_BAND_M = 15.0
SETTLE_WITHIN_S = 30.0

Pilot = Callable[[TargetEnv, np.ndarray], np.ndarray]


def pid_pilot() -> Pilot:
    """The scripted Autopilot as a TargetEnv (attitude-mode) action: outer loops only."""
    ap = Autopilot()
    last_course: list[object] = [None]

    def act(env: TargetEnv, obs: np.ndarray) -> np.ndarray:
        if env.course is not last_course[0]:  # a new episode
            ap.reset()
            last_course[0] = env.course
        cmd = ap.attitude(env.state, env.setpoint(), env.config.link.dt_s)
        s = env.config.action_scales
        return np.array([cmd.roll_rad / s.max_roll_rad, cmd.pitch_rad / s.max_pitch_rad,
                         cmd.yaw_rate_radps / s.max_yaw_rate_radps, 2.0 * cmd.throttle - 1.0], np.float32)

    return act


def policy_pilot(path: Path) -> Pilot:
    """A policy file as a pilot (deterministic mean action)."""
    policy = load_target_policy(path)
    return lambda env, obs: policy(obs)


def fly(env: TargetEnv, pilot: Pilot, seed: int,
        handling: list[tuple[float, float]] | None = None) -> tuple[np.ndarray, bool]:
    """One episode; rows of (time s, |heading err| deg, |alt err| m, segment index). ``handling``
    collects (|aileron surface position|, airspeed m/s) per step when given."""
    obs, info = env.reset(seed=seed)
    starts = [seg.start_s for seg in env.course.segments]
    rows = []
    done = terminated = False
    while not done:
        obs, _, terminated, truncated, info = env.step(pilot(env, obs))
        t = info["time_s"]
        seg = int(np.searchsorted(starts, t, side="right")) - 1
        rows.append((t, abs(info["heading_error_deg"]), abs(info["alt_error_m"]), seg))
        if handling is not None:
            handling.append((abs(env.state.aileron_pos_norm), env.state.airspeed_mps))
        done = terminated or truncated
    return np.asarray(rows), terminated


def settle_times(rows: np.ndarray, seg_starts: list[float]) -> list[float]:
    """Per change: seconds until both errors are in band and stay so to the segment's end (inf: never)."""
    out = []
    for k, start in enumerate(seg_starts):
        mine = rows[rows[:, 3] == k]
        if len(mine) == 0:
            continue
        inside = (mine[:, 1] <= HEADING_BAND_DEG) & (mine[:, 2] <= ALT_BAND_M)
        if not inside[-1]:
            out.append(math.inf)
            continue
        first_of_last_run = len(inside) - int(np.argmin(inside[::-1])) if not inside.all() else 0
        out.append(float(mine[first_of_last_run, 0] - start))
    return out


def evaluate(pilot: Pilot, seeds: list[int], env_config: TargetEnvConfig,
             steady_after_s: float = 10.0) -> dict[str, float]:
    """Fly every seed and summarise (see the module docstring)."""
    env = TargetEnv(env_config)
    rows_all, settles, terminated = [], [], 0
    handling: list[tuple[float, float]] = []
    try:
        for seed in seeds:
            rows, term = fly(env, pilot, seed, handling)
            terminated += int(term)
            starts = [seg.start_s for seg in env.course.segments]
            since = rows[:, 0] - np.asarray(starts)[rows[:, 3].astype(int)]
            rows_all.append(np.column_stack([rows, since]))
            settles += settle_times(rows, starts)
    finally:
        env.close()
    rows = np.concatenate(rows_all)
    late = rows[rows[:, 0] >= 10.0]
    steady = rows[rows[:, 4] >= steady_after_s]
    ok = [s for s in settles if s <= SETTLE_WITHIN_S]
    return {
        "steady_heading_err_deg": float(steady[:, 1].mean()), "steady_alt_err_m": float(steady[:, 2].mean()),
        "heading_err_deg": float(late[:, 1].mean()), "alt_err_m": float(late[:, 2].mean()),
        "heading_err_p95_deg": float(np.percentile(late[:, 1], 95)),
        "alt_err_p95_m": float(np.percentile(late[:, 2], 95)),
        "settled_frac": len(ok) / max(len(settles), 1),
        "settle_median_s": float(np.median(ok)) if ok else math.inf,
        "changes": float(len(settles)), "episodes": float(len(seeds)), "terminated": float(terminated),
        "flown_s": float(len(rows) * env_config.link.dt_s),
        # how hard it flies: ailerons at full deflection (a limit cycle shows here first), slowest speed
        "full_aileron_frac": float(np.mean([a >= 0.98 for a, _ in handling])),
        "min_airspeed_mps": float(min(v for _, v in handling)),
    }


def print_table(results: dict[str, dict[str, float]]) -> None:
    """The evaluation as a table, one column per pilot."""
    keys = list(next(iter(results.values())))
    print(f"{'metric':<24}" + "".join(f"{name:>14}" for name in results))
    for key in keys:
        print(f"{key:<24}" + "".join(f"{r[key]:>14.3f}" for r in results.values()))


DEFAULT_EVAL_SEEDS = tuple(range(1_000_000, 1_000_008))
"""Unseen course seeds of the evaluation (training envs are seeded from ``seed``, far below)."""


@dataclass(frozen=True)
class TargetOptions:
    """Every setting of the recipe (``python -m agents.rl.recipes.target --help`` lists the flags)."""

    budget_s: float = 14 * 60.0
    """Training wall-clock budget, seconds (``--budget-min`` on the command line); evaluation follows."""
    num_envs: int = A2CArgs.num_envs
    num_steps: int = A2CArgs.num_steps
    lr: float = A2CArgs.learning_rate
    optimizer: str = A2CArgs.optimizer
    log_std_init: float = A2CArgs.log_std_init
    gamma: float = A2CArgs.gamma
    gae_lambda: float = A2CArgs.gae_lambda
    normalize_advantage: bool = False
    heading_scale_deg: float | None = None
    """Training reward's heading scale (None: ``TargetRewardConfig``'s)."""
    alt_scale_m: float | None = None
    """Training reward's altitude scale (None: ``TargetRewardConfig``'s)."""
    wide_weight: float = 0.0
    """Weight of the wide-scale reward blend (0: off; ``BlendedReward``)."""
    wide_heading_deg: float = 30.0
    wide_alt_m: float = 60.0
    episode_s: tuple[float, ...] = (120.0,)
    """Training episode lengths (s), cycled over the envs."""
    start_alt_m: tuple[float, ...] = (TargetEnvConfig().start_alt_m,)
    """Training start altitudes (m), cycled over the envs."""
    seed: int = 1
    control_delay_frames: tuple[int, int] = (0, 0)
    """Simulated control latency per training episode, physics frames drawn from LOW..HIGH."""
    eval_delay_frames: int = 0
    run_dir: str = "runs/target_a2c"
    resume: bool = False
    eval_seeds: tuple[int, ...] = DEFAULT_EVAL_SEEDS
    ship: bool = False
    """Also write the shipped ``agents/policies/target_a2c.pt`` and its card."""
    eval_only: Path | None = None
    """Evaluate this policy file against the scripted autopilot; no training."""

    def __post_init__(self) -> None:
        if not (self.budget_s > 0.0 and math.isfinite(self.budget_s)):
            raise ValueError(f"budget must be a positive number of seconds, got {self.budget_s}")
        if self.num_envs < 1 or self.num_steps < 1:
            raise ValueError(f"num_envs and num_steps must be >= 1, got {self.num_envs}, {self.num_steps}")
        if not (self.eval_seeds and self.episode_s and self.start_alt_m):
            raise ValueError("eval_seeds, episode_s and start_alt_m need at least one value each")

    def a2c_args(self) -> A2CArgs:
        """The learner's settings."""
        return A2CArgs(num_envs=self.num_envs, num_steps=self.num_steps, learning_rate=self.lr,
                       optimizer=self.optimizer, log_std_init=self.log_std_init, gamma=self.gamma,
                       gae_lambda=self.gae_lambda, normalize_advantage=self.normalize_advantage,
                       seed=self.seed, run_dir=self.run_dir, resume=self.resume, budget_s=self.budget_s,
                       total_timesteps=10**9)


_FLAGS = {f: "--" + f.replace("_", "-") for f in (
    "num_envs", "num_steps", "lr", "optimizer", "log_std_init", "gamma", "gae_lambda", "normalize_advantage",
    "heading_scale_deg", "alt_scale_m", "wide_weight", "wide_heading_deg", "wide_alt_m", "episode_s",
    "start_alt_m", "seed", "control_delay_frames", "eval_delay_frames", "run_dir", "resume", "eval_seeds",
    "ship", "eval_only")}


def command(opts: TargetOptions) -> str:
    """The command line that runs ``opts``."""
    budget = [] if opts.budget_s == TargetOptions.budget_s else ["--budget-min", repr(opts.budget_s / 60.0)]
    return " ".join(["python -m agents.rl.recipes.target", *budget, *command_argv(opts, _FLAGS)])


def parse(argv: list[str] | None) -> TargetOptions:
    """Options from a command line (``None``: ``sys.argv``); argparse errors exit 2."""
    d = TargetOptions()
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--budget-min", type=float, default=d.budget_s / 60.0,
                   help="training wall-clock budget (minutes)")
    p.add_argument("--num-envs", type=int, default=d.num_envs)
    p.add_argument("--num-steps", type=int, default=d.num_steps)
    p.add_argument("--lr", type=float, default=d.lr)
    p.add_argument("--optimizer", default=d.optimizer, choices=["rmsprop", "adam"])
    p.add_argument("--log-std-init", type=float, default=d.log_std_init)
    p.add_argument("--gamma", type=float, default=d.gamma)
    p.add_argument("--gae-lambda", type=float, default=d.gae_lambda)
    p.add_argument("--normalize-advantage", action="store_true")
    p.add_argument("--heading-scale-deg", type=float, default=None,
                   help="training reward's heading scale (default: TargetRewardConfig's)")
    p.add_argument("--alt-scale-m", type=float, default=None, help="training reward's altitude scale")
    p.add_argument("--wide-weight", type=float, default=d.wide_weight,
                   help="weight of the wide-scale reward (0: off)")
    p.add_argument("--wide-heading-deg", type=float, default=d.wide_heading_deg,
                   help="heading scale of the wide reward")
    p.add_argument("--wide-alt-m", type=float, default=d.wide_alt_m, help="altitude scale of the wide reward")
    p.add_argument("--episode-s", type=float, nargs="+", default=list(d.episode_s),
                   help="training episode lengths (s), cycled over the envs")
    p.add_argument("--start-alt-m", type=float, nargs="+", default=list(d.start_alt_m),
                   help="training start altitudes (m), cycled over the envs")
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--control-delay-frames", type=int, nargs=2, default=list(d.control_delay_frames),
                   metavar=("LOW", "HIGH"),
                   help="simulated control latency per episode, physics frames drawn from LOW..HIGH "
                        "(120 Hz: 3 frames = 25 ms); the servers fly that many frames of each step "
                        "on the previous controls")
    p.add_argument("--eval-delay-frames", type=int, default=d.eval_delay_frames,
                   help="evaluate with this simulated control latency (frames of each step flown on "
                        "the previous controls; 0: none)")
    p.add_argument("--run-dir", default=d.run_dir)
    p.add_argument("--resume", action="store_true")
    p.add_argument("--eval-seeds", type=int, nargs="+", default=list(d.eval_seeds))
    p.add_argument("--ship", action="store_true", help=f"write {TARGET_POLICY_PATH} and its card")
    p.add_argument("--eval-only", type=Path, default=None, help="evaluate this policy file, no training")
    ns = p.parse_args(argv)
    values: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in vars(ns).items()
                              if k != "budget_min"}
    try:
        return TargetOptions(budget_s=ns.budget_min * 60.0, **values)
    except ValueError as exc:
        p.error(str(exc))


class BlendedReward(gym.Wrapper[np.ndarray, np.ndarray, np.ndarray, np.ndarray]):
    """Training only: ``(1 - w) * env reward + w * the same score at wider scales``.

    The env's score (5 deg, 15 m scales) is ~0 once the aircraft is 30 deg or 60 m off, so a fresh
    policy that has lost the course gets no gradient back to it; the wide score (``wide`` scales)
    still slopes there. Evaluation always uses the plain env and its true errors.
    """

    def __init__(self, env: TargetEnv, wide: TargetRewardConfig, weight: float) -> None:
        super().__init__(env)
        self.wide, self.weight = wide, weight

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        return self._blend(*self.env.step(action))

    # The split step (agents.rl.a2c.EnvSet sends to every env before it reads any reply), blended too.
    def step_send(self, action: np.ndarray) -> None:
        self.env.unwrapped.step_send(action)  # type: ignore[attr-defined]

    def step_receive(self) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        return self._blend(*self.env.unwrapped.step_receive())  # type: ignore[attr-defined]

    def _blend(self, obs: np.ndarray, reward: SupportsFloat, term: bool, trunc: bool,
               info: dict[str, Any]) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        env: TargetEnv = self.env.unwrapped  # type: ignore[assignment]
        sp, s = env.setpoint(), env.state
        bank_ff = math.atan(sp.turn_rate_radps * max(s.groundspeed_mps, 1.0) / GRAVITY_MPS2)
        wide = target_reward(self.wide, math.radians(info["heading_error_deg"]), info["alt_error_m"],
                             info["speed_error_mps"], s.roll_rad - bank_ff)
        return obs, (1.0 - self.weight) * float(reward) + self.weight * wide, term, trunc, info


def make_train_envs(opts: TargetOptions) -> list[Callable[[], gym.Env[np.ndarray, np.ndarray]]]:
    """One factory per training env: env ``i`` takes the ``i``-th (cycled) ``--episode-s`` and
    ``--start-alt-m``, so the batch mixes fresh starts with late-course states and covers altitudes
    the courses wander to; blended reward when ``--wide-weight`` > 0."""
    wide = TargetRewardConfig(heading_scale_rad=math.radians(opts.wide_heading_deg),
                              alt_scale_m=opts.wide_alt_m)

    def factory(i: int) -> Callable[[], gym.Env[np.ndarray, np.ndarray]]:
        cfg = replace(train_env_config(opts), episode_s=opts.episode_s[i % len(opts.episode_s)],
                      start_alt_m=opts.start_alt_m[i % len(opts.start_alt_m)])

        def make() -> gym.Env[np.ndarray, np.ndarray]:
            env = TargetEnv(cfg)
            return BlendedReward(env, wide, opts.wide_weight) if opts.wide_weight > 0 else env

        return make

    return [factory(i) for i in range(opts.num_envs)]


def train_env_config(opts: TargetOptions) -> TargetEnvConfig:
    """The training envs' config: reward scales and simulated latency from ``opts``."""
    reward = TargetRewardConfig()
    if opts.heading_scale_deg is not None:
        reward = replace(reward, heading_scale_rad=math.radians(opts.heading_scale_deg))
    if opts.alt_scale_m is not None:
        reward = replace(reward, alt_scale_m=opts.alt_scale_m)
    return TargetEnvConfig(reward=reward, control_delay_frames=opts.control_delay_frames)


def main(argv: list[str] | None = None) -> int:
    """``python -m agents.rl.recipes.target``: ``run`` with the options of the command line."""
    return run(parse(argv))


@guarded("testbed train target")
def run(opts: TargetOptions) -> int:
    """Train (or, with ``eval_only``, only evaluate), evaluate against the autopilot, write the policy
    and its card to ``run_dir`` (and the shipped files with ``ship``); the exit code."""
    eval_config = TargetEnvConfig(control_delay_frames=(opts.eval_delay_frames, opts.eval_delay_frames))
    seeds = list(opts.eval_seeds)
    if opts.eval_only is not None:
        results = {"a2c": evaluate(policy_pilot(opts.eval_only), seeds, eval_config),
                   "pid": evaluate(pid_pilot(), seeds, eval_config)}
        print_table(results)
        return 0
    args = opts.a2c_args()
    cfg = train_env_config(opts)
    env_desc = {"name": "TargetEnv", "reward": {k: getattr(cfg.reward, k) for k in cfg.reward.__slots__},
                "episode_s": list(opts.episode_s), "start_alt_m": list(opts.start_alt_m),
                "action_mode": cfg.action_mode,
                "wide_reward": {"weight": opts.wide_weight, "heading_deg": opts.wide_heading_deg,
                                "alt_m": opts.wide_alt_m},
                "control_delay_frames": list(cfg.control_delay_frames)}
    started = datetime.now(UTC)
    result = train(args, make_train_envs(opts), env_config=env_desc)
    policy_path = Path(opts.run_dir) / "policy.pt"
    save_policy(policy_path, result.model)
    results = {"a2c": evaluate(policy_pilot(policy_path), seeds, eval_config),
               "pid": evaluate(pid_pilot(), seeds, eval_config)}
    print_table(results)
    card = {
        "command": command(opts),
        "seed": opts.seed, "eval_seeds": seeds, "metrics": results,
        "training": {"env_steps": result.global_step, "updates": result.updates,
                     "train_s": round(result.elapsed_s, 1),
                     "steps_per_s": round(result.global_step / result.elapsed_s, 1)},
        "config": config_dict(args, result.model.config, env_desc),
        "observation": "agents.envs.observations.target_observation (18 floats)",
        "action": "attitude mode: bank, pitch, yaw rate, throttle in [-1, 1] (agents.envs.observations)",
        "provenance": provenance(started),
    }
    save_policy(policy_path, result.model, card=card)
    if opts.ship:
        save_policy(TARGET_POLICY_PATH, result.model, card=card)
        print(f"shipped {TARGET_POLICY_PATH} ({TARGET_POLICY_PATH.stat().st_size} bytes)")
    print(json_line(results))  # the last line: strict JSON (a NaN metric is null)
    return 0


def provenance(started: datetime) -> dict[str, Any]:
    """Where and from what this policy came, without git: hashes of the source files that shaped it."""
    import torch

    root = Path(__file__).resolve().parents[3]  # the tree that holds agents/
    files = ["agents/rl/a2c.py", "agents/rl/rollout.py", "agents/rl/networks.py", "agents/envs/target_env.py",
             "agents/envs/observations.py", "agents/envs/rewards.py", "agents/envs/course.py",
             "agents/envs/stabiliser.py",
             "agents/rl/recipes/target.py"]
    hashes = {f: hashlib.sha256((root / f).read_bytes()).hexdigest()[:16]
              for f in files if (root / f).exists()}
    return {"started_utc": started.isoformat(timespec="seconds"),
            "finished_utc": datetime.now(UTC).isoformat(timespec="seconds"),
            "host": {"cpus": os.cpu_count(), "machine": platform.machine(),
                     "python": platform.python_version(), "torch": torch.__version__,
                     "load_avg_1m": round(os.getloadavg()[0], 2)},
            "source_sha256_16": hashes, "unix_time": round(time.time())}


if __name__ == "__main__":
    sys.exit(main())
