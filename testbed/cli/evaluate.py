"""``testbed eval``: seeded lockstep episodes of the swarm on unseen courses, slot keeping reported."""

from __future__ import annotations

import contextlib
import json

import click

from testbed.cli.output import progress, stdout_to_stderr


def _policy_spec(value: str | None) -> str:
    return "auto" if value is None else value


@click.command("eval")
@click.option("--episodes", type=click.IntRange(1, 1000), default=5, show_default=True,
              help="Seeded episodes to fly.")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="Seed set: episode k flies course seed 900000 + 1000*SEED + k (never used in training).")
@click.option("--trackers", type=click.IntRange(1, 8), default=2, show_default=True,
              help="Trackers in the swarm.")
@click.option("--duration", "duration_s", type=click.FloatRange(min=0.0, min_open=True), default=120.0,
              show_default=True, help="Episode length, simulated seconds.")
@click.option("--tracker-policy", default=None, metavar="scripted|PATH",
              help="Tracker policy file, or 'scripted' (FormationGuidance). "
                   "Default: agents/policies/tracker_a3c.pt if present, else scripted.")
@click.option("--target-policy", default=None, metavar="scripted|PATH",
              help="Target policy file, or 'scripted' (Autopilot). "
                   "Default: agents/policies/target_a2c.pt if present, else scripted.")
@click.option("--reward-mode", type=click.Choice(["dense", "delayed", "sparse"]), default="dense",
              show_default=True, help="Tracker reward whose episode sums are reported.")
@click.option("--json", "as_json", is_flag=True,
              help="Print one JSON document on stdout (progress on stderr).")
def eval_cmd(episodes: int, seed: int, trackers: int, duration_s: float, tracker_policy: str | None,
             target_policy: str | None, reward_mode: str, as_json: bool) -> None:
    """Fly N seeded lockstep episodes of the swarm on unseen evasive courses and report slot keeping.

    Every aircraft is a lockstep fdm_server over UDP. Reported per tracker and overall: mean and
    95th-percentile distance to the formation slot, fraction of time within 150 m of it, mean
    episode reward. Which pilot flies the trackers and the target is said on stderr.

    \b
    Examples:
      testbed eval                                   # 5 x 120 s, 2 trackers, shipped policies
      testbed eval --episodes 10 --trackers 4 --json > eval.json
      testbed eval --tracker-policy scripted --target-policy scripted
      testbed eval --tracker-policy runs/trackers/tracker_a3c.pt --reward-mode sparse
    """
    from testbed.run import evaluate as ev

    try:
        opts = ev.EvalOptions(episodes=episodes, seed=seed, trackers=trackers, duration_s=duration_s,
                           tracker_policy=_policy_spec(tracker_policy),
                           target_policy=_policy_spec(target_policy), reward_mode=reward_mode)
        total = episodes * ev.steps_per_episode(duration_s, ev.decision_dt_s())
        redirect = stdout_to_stderr() if as_json else contextlib.nullcontext()
        with redirect, progress(f"eval {episodes} episode(s)", total) as update:
            result = ev.evaluate(opts, on_step=update, say=lambda msg: click.echo(msg, err=True))
    except ev.EvalError as exc:
        raise click.UsageError(str(exc)) from exc
    if as_json:
        click.echo(json.dumps(result, indent=1))
    else:
        click.echo(ev.format_table(result))
