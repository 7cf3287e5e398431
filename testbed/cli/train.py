"""``testbed train target|trackers``: the recipes in ``agents.rl.recipes``."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

import click

from testbed.cli.output import time_progress


@click.group("train")
def train_group() -> None:
    """Train the target (A2C) or the trackers (A3C-ICM-SRCW) for a wall-clock budget.

    Thin wrappers around agents/rl/recipes/target.py and agents/rl/recipes/trackers.py: they train,
    checkpoint into the run folder (RUN_DIR/checkpoint.pt, TensorBoard events), evaluate on unseen
    courses and write a policy file with a JSON card.

    \b
    Examples:
      testbed train target --budget-s 840 --ship
      testbed train trackers --budget-s 1800 --warm-start-steps 6000
      testbed train target --run-dir runs/t1 --resume
    """


def _run_training(kind: str, budget_s: float | None, default_budget_s: float, job: Callable[[], int]) -> None:
    from testbed.cli.training import TrainError

    budget = budget_s if budget_s is not None else default_budget_s
    try:
        with time_progress(f"train {kind} (budget {budget:g} s, then evaluation)", budget):
            code = job()
    except TrainError as exc:
        raise click.UsageError(str(exc)) from exc
    sys.exit(code)


_budget = click.option("--budget-s", type=click.FloatRange(min=0.0, min_open=True), default=None,
                       help="Wall-clock training budget in seconds (evaluation comes after it).")
_run_dir = click.option("--run-dir", type=click.Path(path_type=Path, file_okay=False), default=None,
                        help="Checkpoints, TensorBoard events and the policy go here.")
_resume = click.option("--resume", is_flag=True, help="Continue from RUN_DIR/checkpoint.pt.")
_seed = click.option("--seed", type=int, default=None,
                     help="Seeds torch and the training courses (default 1).")
_episode = click.option("--episode-s", type=click.FloatRange(min=0.0, min_open=True), default=None,
                        help="Training episode length, simulated seconds.")
_eval_eps = click.option("--eval-episodes", type=click.IntRange(min=1), default=None,
                         help="Episodes of the evaluation after training (unseen seeds).")
_ship = click.option("--ship", is_flag=True,
                     help="Also write the policy to agents/policies/ (the shipped one).")


@train_group.command("target")
@_budget
@_run_dir
@_resume
@_seed
@click.option("--num-envs", type=click.IntRange(min=1), default=None,
              help="TargetEnvs (fdm_servers) stepped together (default 4).")
@click.option("--num-steps", type=click.IntRange(min=1), default=None,
              help="Rollout length per env (default 16).")
@click.option("--lr", "learning_rate", type=click.FloatRange(min=0.0, min_open=True), default=None,
              help="Initial learning rate (default 7e-4, linearly annealed).")
@_episode
@_eval_eps
@_ship
def train_target_cmd(budget_s: float | None, run_dir: Path | None, resume: bool, seed: int | None,
                     num_envs: int | None, num_steps: int | None, learning_rate: float | None,
                     episode_s: float | None, eval_episodes: int | None, ship: bool) -> None:
    """Train the target's A2C policy on TargetEnv (agents/rl/recipes/target.py).

    Writes RUN_DIR/checkpoint.pt (resumable) and RUN_DIR/policy.pt with its card, then prints the
    evaluation of the policy against the scripted autopilot on unseen courses.

    \b
    Examples:
      testbed train target --budget-s 840 --ship
      testbed train target --budget-s 60 --num-envs 2 --eval-episodes 2 --run-dir runs/try
    """
    from testbed.cli.training import TargetTraining, train_target

    opts = TargetTraining(budget_s=budget_s, run_dir=run_dir, resume=resume, seed=seed, num_envs=num_envs,
                          num_steps=num_steps, learning_rate=learning_rate, episode_s=episode_s,
                          eval_episodes=eval_episodes, ship=ship)
    _run_training("target", budget_s, 14 * 60.0, lambda: train_target(opts))


@train_group.command("trackers")
@_budget
@_run_dir
@_resume
@_seed
@click.option("--mode", type=click.Choice(["a3c", "a3c-icm", "a3c-icm-srcw"]), default=None,
              help="Plain A3C, with the ICM, or ICM tuned online by SRCW (default a3c-icm-srcw).")
@click.option("--workers", type=click.IntRange(min=1), default=None, help="Asynchronous workers (default 2).")
@click.option("--reward-mode", type=click.Choice(["dense", "delayed", "sparse"]), default=None,
              help="Tracker reward (default dense).")
@_episode
@click.option("--warm-start-steps", type=click.IntRange(min=0), default=None,
              help="Swarm steps of scripted-guidance demonstrations to clone first (default 0: off).")
@click.option("--lr", "learning_rate", type=click.FloatRange(min=0.0, min_open=True), default=None,
              help="Actor-critic learning rate.")
@_eval_eps
@click.option("--out", type=click.Path(path_type=Path, dir_okay=False), default=None,
              help="Policy file to write (default: RUN_DIR/tracker_a3c.pt).")
@click.option("--ship", is_flag=True,
              help="Write the policy to agents/policies/tracker_a3c.pt (the shipped one) instead.")
def train_trackers_cmd(budget_s: float | None, run_dir: Path | None, resume: bool, seed: int | None,
                       mode: str | None, workers: int | None, reward_mode: str | None,
                       episode_s: float | None, warm_start_steps: int | None, learning_rate: float | None,
                       eval_episodes: int | None, out: Path | None, ship: bool) -> None:
    """Train the trackers' shared policy with A3C-ICM-SRCW on SwarmEnv (agents/rl/recipes/trackers.py).

    The budget includes the optional warm start; the evaluation of the policy against the
    scripted guidance on unseen courses follows it.

    \b
    Examples:
      testbed train trackers --budget-s 1800 --warm-start-steps 6000 --ship
      testbed train trackers --budget-s 300 --mode a3c --reward-mode sparse --run-dir runs/sparse
    """
    from testbed.cli.training import TrackerTraining, train_trackers

    opts = TrackerTraining(budget_s=budget_s, run_dir=run_dir, resume=resume, seed=seed, mode=mode,
                           workers=workers, reward_mode=reward_mode, episode_s=episode_s,
                           warm_start_steps=warm_start_steps, learning_rate=learning_rate,
                           eval_episodes=eval_episodes, out=out, ship=ship)
    _run_training("trackers", budget_s, 30 * 60.0, lambda: train_trackers(opts))

