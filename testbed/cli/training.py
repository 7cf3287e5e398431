"""``testbed train target|trackers``: thin wrappers around ``agents/rl/recipes/target.py`` (A2C) and
``agents/rl/recipes/trackers.py`` (A3C-ICM-SRCW).

Only the argument lists are built here; the scripts' own ``main(argv)`` do the training, the
evaluation and the writing of checkpoints and policy cards. An option left as None is not passed,
so the script's default applies (and stays the single source of truth).

Unlike the scripts, the trackers' policy goes into the run folder unless ``ship`` is set, so that
a trial run never overwrites the shipped ``agents/policies/tracker_a3c.pt``; the target's script
already ships only with ``--ship``.
"""

from __future__ import annotations

import importlib
import math
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType


class TrainError(Exception):
    """Bad options, or a training script missing from the checkout."""


def _flag(argv: list[str], name: str, value: object) -> None:
    if value is not None:
        argv += [name, str(value)]


def _check_budget(budget_s: float | None) -> None:
    if budget_s is not None and not (budget_s > 0.0 and math.isfinite(budget_s)):
        raise TrainError(f"--budget-s must be a positive number of seconds, got {budget_s}")


@dataclass(frozen=True)
class TargetTraining:
    """Options of ``testbed train target`` (None: the script's default)."""

    budget_s: float | None = None
    run_dir: Path | None = None
    resume: bool = False
    seed: int | None = None
    num_envs: int | None = None
    num_steps: int | None = None
    learning_rate: float | None = None
    episode_s: float | None = None
    eval_episodes: int | None = None
    """Evaluate on the first N of the script's unseen evaluation seeds (default: all of them)."""
    ship: bool = False

    def argv(self, default_eval_seeds: list[int]) -> list[str]:
        """``agents/rl/recipes/target.py`` arguments; ``default_eval_seeds`` are the script's own."""
        _check_budget(self.budget_s)
        argv: list[str] = []
        _flag(argv, "--budget-min", None if self.budget_s is None else repr(self.budget_s / 60.0))
        _flag(argv, "--run-dir", self.run_dir)
        _flag(argv, "--seed", self.seed)
        _flag(argv, "--num-envs", self.num_envs)
        _flag(argv, "--num-steps", self.num_steps)
        _flag(argv, "--lr", self.learning_rate)
        _flag(argv, "--episode-s", self.episode_s)
        if self.eval_episodes is not None:
            if self.eval_episodes < 1:
                raise TrainError(f"--eval-episodes must be >= 1, got {self.eval_episodes}")
            first = default_eval_seeds[0] if default_eval_seeds else 1_000_000
            argv += ["--eval-seeds", *(str(first + k) for k in range(self.eval_episodes))]
        if self.resume:
            argv.append("--resume")
        if self.ship:
            argv.append("--ship")
        return argv


@dataclass(frozen=True)
class TrackerTraining:
    """Options of ``testbed train trackers`` (None: the script's default)."""

    budget_s: float | None = None
    run_dir: Path | None = None
    resume: bool = False
    seed: int | None = None
    mode: str | None = None
    workers: int | None = None
    reward_mode: str | None = None
    episode_s: float | None = None
    warm_start_steps: int | None = None
    learning_rate: float | None = None
    eval_episodes: int | None = None
    out: Path | None = None
    """Where the policy goes (default: RUN_DIR/tracker_a3c.pt; with ``ship``: the shipped file)."""
    ship: bool = False

    def argv(self, default_run_dir: str, shipped: Path) -> list[str]:
        """``agents/rl/recipes/trackers.py`` arguments (``default_run_dir`` is the script's own)."""
        _check_budget(self.budget_s)
        if self.ship and self.out is not None:
            raise TrainError("give --ship or --out, not both")
        if self.eval_episodes is not None and self.eval_episodes < 1:
            raise TrainError(f"--eval-episodes must be >= 1, got {self.eval_episodes}")
        out = shipped if self.ship else self.out or Path(self.run_dir or default_run_dir) / "tracker_a3c.pt"
        argv: list[str] = []
        _flag(argv, "--minutes", None if self.budget_s is None else repr(self.budget_s / 60.0))
        _flag(argv, "--run-dir", self.run_dir)
        _flag(argv, "--seed", self.seed)
        _flag(argv, "--mode", self.mode)
        _flag(argv, "--workers", self.workers)
        _flag(argv, "--reward-mode", self.reward_mode)
        _flag(argv, "--episode-s", self.episode_s)
        _flag(argv, "--warm-start-steps", self.warm_start_steps)
        _flag(argv, "--learning-rate", self.learning_rate)
        _flag(argv, "--eval-episodes", self.eval_episodes)
        argv += ["--out", str(out)]
        if self.resume:
            argv.append("--resume")
        return argv


def load_script(name: str) -> ModuleType:
    """The training recipe ``agents.rl.recipes.<name>`` (``target`` or ``trackers``)."""
    return importlib.import_module(f"agents.rl.recipes.{name}")


def train_target(opts: TargetTraining) -> int:
    """Run ``agents/rl/recipes/target.py`` with ``opts``; its exit code."""
    script = load_script("target")
    argv = opts.argv(list(script.parse([]).eval_seeds))
    return int(script.main(argv))


def train_trackers(opts: TrackerTraining) -> int:
    """Run ``agents/rl/recipes/trackers.py`` with ``opts``; its exit code."""
    script = load_script("trackers")
    defaults = script.parse([])
    from agents.policies import POLICY_DIR

    shipped = POLICY_DIR / Path(defaults.out).name
    return int(script.main(opts.argv(defaults.run_dir, shipped)))


def checkpoint_path(kind: str, run_dir: Path | None) -> Path:
    """Where a run's resumable checkpoint is written (both learners: RUN_DIR/checkpoint.pt)."""
    script = load_script(kind)
    return Path(run_dir or script.parse([]).run_dir) / "checkpoint.pt"
