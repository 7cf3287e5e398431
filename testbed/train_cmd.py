"""``testbed train target|trackers``: thin wrappers around ``scripts/train_target.py`` (A2C) and
``scripts/train_trackers.py`` (A3C-ICM-SRCW).

Only the argument lists are built here; the scripts' own ``main(argv)`` do the training, the
evaluation and the writing of checkpoints and policy cards. An option left as None is not passed,
so the script's default applies (and stays the single source of truth).

Unlike the scripts, the trackers' policy goes into the run folder unless ``ship`` is set, so that
a trial run never overwrites the shipped ``agents/policies/tracker_a3c.pt``; the target's script
already ships only with ``--ship``.
"""

from __future__ import annotations

import importlib.util
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

SCRIPTS_DIR = Path(__file__).resolve().parent.parent / "scripts"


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
        """``scripts/train_target.py`` arguments; ``default_eval_seeds`` are the script's own."""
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
        """``scripts/train_trackers.py`` arguments (``default_run_dir`` is the script's own)."""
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
    """Import ``scripts/<name>.py`` by path (the scripts are not a package)."""
    path = SCRIPTS_DIR / f"{name}.py"
    if not path.is_file():
        raise TrainError(f"{path} does not exist: is this a checkout of the repository?")
    spec = importlib.util.spec_from_file_location(f"testbed_scripts.{name}", path)
    if spec is None or spec.loader is None:
        raise TrainError(f"cannot load {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def train_target(opts: TargetTraining) -> int:
    """Run ``scripts/train_target.py`` with ``opts``; its exit code."""
    script = load_script("train_target")
    argv = opts.argv(list(script.parse([]).eval_seeds))
    return int(script.main(argv))


def train_trackers(opts: TrackerTraining) -> int:
    """Run ``scripts/train_trackers.py`` with ``opts``; its exit code."""
    script = load_script("train_trackers")
    defaults = script.parse([])
    shipped = Path(__file__).resolve().parent.parent / defaults.out
    return int(script.main(opts.argv(defaults.run_dir, shipped)))


def checkpoint_path(kind: str, run_dir: Path | None) -> Path:
    """Where a run's resumable checkpoint is written (both learners: RUN_DIR/checkpoint.pt)."""
    script = load_script("train_target" if kind == "target" else "train_trackers")
    return Path(run_dir or script.parse([]).run_dir) / "checkpoint.pt"
