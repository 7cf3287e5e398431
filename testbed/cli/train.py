"""``testbed train target|trackers``: the recipes in ``agents.rl.recipes``, called directly.

Each command builds the recipe's options dataclass (``TargetOptions``, ``TrackerOptions``) from its
click options and calls the recipe's ``run``. The defaults, also those its ``--help`` shows, are read
from that dataclass (whose defaults in turn come from the learner's ``Args``) when the command runs
or shows its help: ``testbed --help`` imports no recipe, hence no torch.

Unlike ``python -m agents.rl.recipes.trackers --out``, the trackers' policy goes into the run folder
unless ``--ship`` is given, and the recipe refuses to write the shipped file without it.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import click

from testbed.cli.output import time_progress

SRCW_CHOICES = ["paper", "multiplicative", "warm-start", "paper-entropy-0", "off"]
"""``agents.rl.srcw.PRESET_CHOICES``, written out so that ``--help`` need not import torch (a test
keeps the two equal)."""


def _options(recipe: str) -> Any:
    """The options dataclass of ``agents.rl.recipes.<recipe>`` (imported on first use)."""
    module = importlib.import_module(f"agents.rl.recipes.{recipe}")
    return module.TargetOptions if recipe == "target" else module.TrackerOptions


class RecipeOption(click.Option):
    """A click option whose default is a recipe's: ``default`` is a callable, called (importing the
    recipe) both when the command runs and when its help is shown; ``shown`` replaces the default
    the help shows where the option's own default is None (the recipe decides later)."""

    def __init__(self, *args: Any, shown: Callable[[], str] | None = None, **kwargs: Any) -> None:
        kwargs.setdefault("show_default", True)
        super().__init__(*args, **kwargs)
        self.shown = shown

    def get_default(self, ctx: click.Context, call: bool = True) -> Any:
        return super().get_default(ctx, call=True)

    def get_help_extra(self, ctx: click.Context) -> Any:
        extra = super().get_help_extra(ctx)
        if self.shown is not None:
            extra["default"] = self.shown()
        return extra


def _default(recipe: str, pick: Callable[[Any], Any]) -> Callable[[], Any]:
    return lambda: pick(_options(recipe))


_F = TypeVar("_F", bound=Callable[..., Any])


def _opt(*decls: str, recipe: str, pick: Callable[[Any], Any] | None = None,
         **kwargs: Any) -> Callable[[_F], _F]:
    """An option whose default is ``pick(options class)`` (or None, shown by ``shown``)."""
    default = _default(recipe, pick) if pick is not None else None
    return click.option(*decls, cls=RecipeOption, default=default, **kwargs)


@click.group("train")
def train_group() -> None:
    """Train the target (A2C) or the trackers (A3C-ICM-SRCW) for a wall-clock budget.

    Each runs its recipe (agents/rl/recipes/target.py, agents/rl/recipes/trackers.py): train,
    checkpoint into the run folder (RUN_DIR/checkpoint.pt, TensorBoard events), evaluate on unseen
    courses and write a policy file with a JSON card.

    \b
    Examples:
      testbed train target --budget-s 840 --ship
      testbed train trackers --budget-s 1800 --warm-start-steps 6000
      testbed train target --run-dir runs/t1 --resume
    """


def _run(kind: str, build: Callable[[], Any]) -> None:
    """Build the options (a bad combination is a usage error), run the recipe, exit with its code."""
    try:
        opts = build()
    except ValueError as exc:
        raise click.UsageError(str(exc)) from exc
    module = importlib.import_module(f"agents.rl.recipes.{kind}")
    with time_progress(f"train {kind} (budget {opts.budget_s:g} s, then evaluation)", opts.budget_s):
        code = int(module.run(opts))
    sys.exit(code)


_positive = click.FloatRange(min=0.0, min_open=True)
_resume = click.option("--resume", is_flag=True, help="Continue from RUN_DIR/checkpoint.pt.")


@train_group.command("target")
@_opt("--budget-s", recipe="target", pick=lambda o: o.budget_s, type=_positive,
      help="Wall-clock training budget in seconds (evaluation comes after it).")
@_opt("--run-dir", recipe="target", pick=lambda o: o.run_dir,
      type=click.Path(path_type=Path, file_okay=False),
      help="Checkpoints, TensorBoard events and the policy go here.")
@_resume
@_opt("--seed", recipe="target", pick=lambda o: o.seed, type=int,
      help="Seeds torch and the training courses.")
@_opt("--num-envs", recipe="target", pick=lambda o: o.num_envs, type=click.IntRange(min=1),
      help="TargetEnvs (fdm_servers) stepped together.")
@_opt("--num-steps", recipe="target", pick=lambda o: o.num_steps, type=click.IntRange(min=1),
      help="Rollout length per env.")
@_opt("--lr", "learning_rate", recipe="target", pick=lambda o: o.lr, type=_positive,
      help="Initial learning rate (linearly annealed).")
@_opt("--episode-s", recipe="target", pick=lambda o: o.episode_s[0], type=_positive,
      help="Training episode length, simulated seconds.")
@_opt("--eval-episodes", recipe="target", pick=lambda o: len(o.eval_seeds), type=click.IntRange(min=1),
      help="Episodes of the evaluation after training (unseen seeds).")
@click.option("--ship", is_flag=True, help="Also write the policy to agents/policies/ (the shipped one).")
def train_target_cmd(budget_s: float, run_dir: Path, resume: bool, seed: int, num_envs: int, num_steps: int,
                     learning_rate: float, episode_s: float, eval_episodes: int, ship: bool) -> None:
    """Train the target's A2C policy on TargetEnv (agents/rl/recipes/target.py).

    Writes RUN_DIR/checkpoint.pt (resumable) and RUN_DIR/policy.pt with its card, then prints the
    evaluation of the policy against the scripted autopilot on unseen courses.

    \b
    Examples:
      testbed train target --budget-s 840 --ship
      testbed train target --budget-s 60 --num-envs 2 --eval-episodes 2 --run-dir runs/try
    """
    _run("target", lambda: target_options(budget_s=budget_s, run_dir=run_dir, resume=resume, seed=seed,
                                          num_envs=num_envs, num_steps=num_steps, learning_rate=learning_rate,
                                          episode_s=episode_s, eval_episodes=eval_episodes, ship=ship))


def target_options(*, budget_s: float, run_dir: Path, resume: bool, seed: int, num_envs: int, num_steps: int,
                   learning_rate: float, episode_s: float, eval_episodes: int, ship: bool) -> Any:
    """``TargetOptions`` of ``testbed train target``: the evaluation flies the first ``eval_episodes``
    of the recipe's own unseen seeds (continued past them if more are asked for)."""
    from agents.rl.recipes.target import DEFAULT_EVAL_SEEDS, TargetOptions

    first = DEFAULT_EVAL_SEEDS[0]
    return TargetOptions(budget_s=budget_s, run_dir=str(run_dir), resume=resume, seed=seed, num_envs=num_envs,
                         num_steps=num_steps, lr=learning_rate, episode_s=(episode_s,),
                         eval_seeds=tuple(first + k for k in range(eval_episodes)), ship=ship)


def _lr_shown() -> str:
    from agents.rl.a3c import Args

    return f"Args.learning_rate, {Args.learning_rate:g}; 7e-4 with --from-scratch; 1e-4 after a warm start"


@train_group.command("trackers")
@_opt("--budget-s", recipe="trackers", pick=lambda o: o.budget_s, type=_positive,
      help="Wall-clock budget in seconds, warm start included (evaluation comes after it).")
@_opt("--run-dir", recipe="trackers", pick=lambda o: o.run_dir,
      type=click.Path(path_type=Path, file_okay=False),
      help="Checkpoints, TensorBoard events and the policy go here.")
@_resume
@_opt("--seed", recipe="trackers", pick=lambda o: o.seed, type=int,
      help="Seeds torch and the training courses.")
@_opt("--mode", recipe="trackers", pick=lambda o: o.mode,
      type=click.Choice(["a3c", "a3c-icm", "a3c-icm-srcw"]),
      help="Plain A3C, with the ICM, or ICM tuned online by SRCW.")
@click.option("--srcw", type=click.Choice(SRCW_CHOICES), default=None,
              help="SRCW preset (agents.rl.srcw.PRESETS): paper = Table 1 and the paper's four rules "
                   "(default from scratch); warm-start (default after a warm start), multiplicative "
                   "and paper-entropy-0 (the paper's rules, entropy range reaching 0) are this "
                   "project's, not the paper's; off = mode a3c-icm.")
@_opt("--workers", recipe="trackers", pick=lambda o: o.workers, type=click.IntRange(min=1),
      help="Asynchronous workers.")
@_opt("--envs-per-worker", recipe="trackers", pick=lambda o: o.envs_per_worker, type=click.IntRange(min=1),
      help="Swarms each worker steps together: one swarm's servers integrate while the worker reads "
           "another's states. Each update then holds every swarm's rows; on the 2-core machine of "
           "docs/results.md 2 learned slower than 1.")
@_opt("--reward-mode", recipe="trackers", pick=lambda o: o.reward_mode,
      type=click.Choice(["dense", "delayed", "sparse"]), help="Tracker reward.")
@_opt("--episode-s", recipe="trackers", pick=lambda o: o.episode_s, type=_positive,
      help="Training episode length, simulated seconds.")
@_opt("--warm-start-steps", recipe="trackers", pick=lambda o: o.warm_start_steps, type=click.IntRange(min=0),
      help="Swarm steps of scripted-guidance demonstrations to clone first (0: off).")
@_opt("--lr", "learning_rate", recipe="trackers", type=_positive, shown=_lr_shown,
      help="Actor-critic learning rate.")
@click.option("--from-scratch", is_flag=True,
              help="The recipe's from-scratch settings (agents.rl.recipes.trackers.FROM_SCRATCH): GAE 0.95, "
                   "rollouts of 32, rewards divided by the running std of the return, entropy 0, clip 0.5, "
                   "lr 7e-4 annealed to 0, log-std -1.0, the action-bound loss.")
@click.option("--log-std-max", type=float, default=None,
              help="Keep the policy's log-std <= this after every update (Args.log_std_max; a departure "
                   "from the paper; default: unbounded).")
@click.option("--no-obs-norm", is_flag=True,
              help="Hold the observation normaliser at mean 0, variance 1 (Args.freeze_obs_norm): the "
                   "network sees the env's own scaling. Default: running statistics.")
@click.option("--lr-anneal/--no-lr-anneal", default=None,
              help="Decay the actor-critic's learning rate linearly to 0 over the budget (Args.lr_anneal). "
                   "Default: on with --from-scratch, else constant.")
@click.option("--target-policy", type=click.Path(path_type=Path, dir_okay=False, exists=True), default=None,
              help="Target policy file (e.g. agents/policies/target_a2c.pt; default: scripted autopilot).")
@_opt("--eval-episodes", recipe="trackers", pick=lambda o: o.eval_episodes, type=click.IntRange(min=1),
      help="Episodes of the evaluation after training (unseen seeds).")
@click.option("--out", type=click.Path(path_type=Path, dir_okay=False), default=None,
              help="Policy file to write (default: RUN_DIR/tracker_a3c.pt; never the shipped one).")
@click.option("--ship", is_flag=True,
              help="Write the policy to agents/policies/tracker_a3c.pt (the shipped one) instead.")
@click.option("--backend", type=click.Choice(["local", "ray"]), default="local", show_default=True,
              help="local: worker processes on this machine; ray: Ray actors on a cluster "
                   "(pip install -e '.[ray]').")
@click.option("--ray-address", default=None,
              help="With --backend ray: auto (the cluster `ray start` made here) or the head's HOST:PORT; "
                   "default: a private Ray on this machine.")
def train_trackers_cmd(budget_s: float, run_dir: Path, resume: bool, seed: int, mode: str, srcw: str | None,
                       workers: int, envs_per_worker: int,
                       reward_mode: str, episode_s: float, warm_start_steps: int, learning_rate: float | None,
                       from_scratch: bool, log_std_max: float | None, no_obs_norm: bool,
                       lr_anneal: bool | None, target_policy: Path | None,
                       eval_episodes: int, out: Path | None,
                       ship: bool, backend: str,
                       ray_address: str | None) -> None:
    """Train the trackers' shared policy with A3C-ICM-SRCW on SwarmEnv (agents/rl/recipes/trackers.py).

    The budget includes the optional warm start; the evaluation of the policy against the
    scripted guidance on unseen courses follows it.

    \b
    Examples:
      testbed train trackers --budget-s 3600 --mode a3c --from-scratch --episode-s 120 \\
          --target-policy agents/policies/target_a2c.pt
      testbed train trackers --budget-s 1800 --warm-start-steps 6000 --ship   # behaviour-cloning warm start
      testbed train trackers --budget-s 300 --mode a3c --reward-mode sparse --run-dir runs/sparse
      testbed train trackers --backend ray --ray-address auto --workers 12   # on a Ray cluster
    """
    from agents.rl.recipes.trackers import TrackerOptions

    _run("trackers", lambda: TrackerOptions(
        budget_s=budget_s, run_dir=str(run_dir), resume=resume, seed=seed, mode=mode,  # type: ignore[arg-type]
        srcw=srcw, workers=workers, envs_per_worker=envs_per_worker, reward_mode=reward_mode,
        episode_s=episode_s,
        warm_start_steps=warm_start_steps,
        learning_rate=learning_rate, from_scratch=from_scratch, log_std_max=log_std_max,
        no_obs_norm=no_obs_norm, lr_anneal=lr_anneal,
        target_policy=None if target_policy is None else str(target_policy),
        eval_episodes=eval_episodes, out=None if out is None else str(out),
        ship=ship, backend=backend, ray_address=ray_address))
