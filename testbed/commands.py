"""The ``testbed`` commands other than ``up``: fdm, protocol, fg, bench, plot, eval, train.

Each command is a thin click shell; the work lives in the module it imports lazily, so
``testbed --help`` stays fast and never imports torch or jsbsim. Long commands show a rich
progress bar on stderr; with ``--json`` stdout carries exactly one JSON document (anything a
benchmark, a server or a library prints meanwhile is sent to stderr).
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import click

# ---------------------------------------------------------------------------------------------- fdm


@click.command("fdm", context_settings={"ignore_unknown_options": True, "allow_extra_args": True,
                                        "help_option_names": []})
@click.pass_context
def fdm_cmd(ctx: click.Context) -> None:
    """Run one flight-dynamics server (the same as ``python -m fdm_server``).

    Every argument is passed on; ``testbed fdm --help`` shows the server's options.

    \b
    Examples:
      testbed fdm --mode lockstep --listen 127.0.0.1:5600
      testbed fdm --mode realtime --state-to 127.0.0.1:5601 --mp-to 127.0.0.1:5000 --callsign T1
    """
    from fdm_server.__main__ import main as fdm_main

    args = list(ctx.args)
    code = fdm_main(args)
    if code == 0 and ("-h" in args or "--help" in args):  # the server's argparse help, then ours
        click.echo("\n" + FDM_EXAMPLES)
    sys.exit(code)


FDM_EXAMPLES = """examples (testbed fdm is python -m fdm_server):
  testbed fdm --mode lockstep --listen 127.0.0.1:5600
  testbed fdm --mode lockstep --listen 127.0.0.1:0 --mgmt 127.0.0.1:0     # ephemeral ports, see READY
  testbed fdm --mode realtime --state-to 127.0.0.1:5601 --mp-to 127.0.0.1:5000 --callsign T1"""


# ----------------------------------------------------------------------------------------- protocol


@click.group("protocol")
def protocol_group() -> None:
    """Inspect FlightGear generic-protocol files: packet layout and FlightGear pitfalls.

    \b
    Examples:
      testbed protocol show protocol/xml/testbed-state.xml
      testbed protocol lint --direction out /usr/share/games/flightgear/Protocol/playback.xml
    """


def _load_protocol(path: Path) -> Any:
    from protocol import ProtocolError, generic

    try:
        return generic.load(path)
    except ProtocolError as exc:
        raise click.ClickException(str(exc)) from exc
    except OSError as exc:
        raise click.ClickException(f"{path}: {exc.strerror}") from exc


@protocol_group.command("show")
@click.argument("file", type=click.Path(path_type=Path, dir_okay=False))
def protocol_show(file: Path) -> None:
    """Print the packet layout of FILE per direction: byte offset, size, type, wire encoding,
    factor, offset and property node of every chunk, then the footer or padding and the record size.

    \b
    Example:
      testbed protocol show protocol/xml/testbed-state.xml
    """
    proto = _load_protocol(file)
    for direction in (proto.output, proto.input):
        if direction is None:
            continue
        click.echo(direction.describe())
        if direction.record_size is not None:
            click.echo(f"record size: {direction.record_size} bytes"
                       + (" (+ 4-byte footer)" if _has_footer(direction) else ""))
        elif direction.binary:
            click.echo("record size: variable (a binary string chunk)")
        click.echo("")


def _has_footer(direction: Any) -> bool:
    return any(row.name == "(footer)" for row in direction.layout())


@protocol_group.command("lint")
@click.argument("file", type=click.Path(path_type=Path, dir_okay=False))
@click.option("--direction", "as_direction", type=click.Choice(["in", "out", "bi"]), default=None,
              help="The channel direction FlightGear would be started with (bi is a no-op in 2020.3).")
def protocol_lint(file: Path, as_direction: str | None) -> None:
    """List the configurations of FILE where FlightGear 2020.3 misbehaves; exit 1 if any.

    \b
    Examples:
      testbed protocol lint protocol/xml/testbed-ctrls.xml
      testbed protocol lint --direction out /usr/share/games/flightgear/Protocol/playback.xml
    """
    from protocol import generic

    proto = _load_protocol(file)
    findings = generic.lint(proto, direction=as_direction)
    for finding in findings:
        click.echo(str(finding))
    if findings:
        click.echo(f"{file}: {len(findings)} finding(s)", err=True)
        sys.exit(1)
    click.echo(f"{file}: no FlightGear pitfalls found")


# ----------------------------------------------------------------------------------------------- fg


@click.group("fg")
def fg_group() -> None:
    """FlightGear helpers: install the protocol files, print a viewer's command line.

    \b
    Examples:
      sudo testbed fg install
      testbed fg command --headless
    """


@fg_group.command("install")
@click.option("--fg-root", type=click.Path(path_type=Path, file_okay=False), default=None,
              help="FlightGear's data directory (default: $FG_ROOT or /usr/share/games/flightgear).")
def fg_install(fg_root: Path | None) -> None:
    """Copy the testbed's protocol files into FG_ROOT/Protocol/, unchanged.

    Says for each file whether it was copied, replaced or already there unchanged.

    \b
    Examples:
      sudo testbed fg install
      testbed fg install --fg-root ~/fgdata     # then: fgfs --data=~/fgdata ...
    """
    from testbed.fg.install import install_protocols, report

    try:
        copied = install_protocols(fg_root)
    except (FileNotFoundError, PermissionError) as exc:
        raise click.ClickException(str(exc)) from exc
    click.echo(report(copied))


@fg_group.command("command")
@click.option("--mp-in-port", type=int, default=5000, show_default=True,
              help="Port the viewer receives the swarm on (give it to `testbed up --viewer`); < 32768.")
@click.option("--mp-out-port", type=int, default=5001, show_default=True,
              help="Port the viewer sends its own position to (nobody needs to listen); < 32768.")
@click.option("--headless", is_flag=True, help="Wrap in dbus-run-session and xvfb-run.")
def fg_command(mp_in_port: int, mp_out_port: int, headless: bool) -> None:
    """Print the exact fgfs command line of a viewer that shows the whole swarm.

    \b
    Example:
      $(testbed fg command) &  testbed up --viewer 127.0.0.1:5000
    """
    import shlex

    from testbed.fg.command import viewer_command

    try:
        argv = viewer_command(mp_in_port, mp_out_port, headless=headless)
    except ValueError as exc:
        raise click.UsageError(str(exc)) from exc
    click.echo(shlex.join(argv))


# ----------------------------------------------------------------------------------------- helpers


@contextlib.contextmanager
def _stdout_to_stderr() -> Iterator[None]:
    """Send everything written to stdout (Python or file descriptor 1, child processes included)
    to stderr meanwhile, so that stdout carries only the JSON document printed afterwards."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        with contextlib.redirect_stdout(sys.stderr):
            yield
    finally:
        sys.stderr.flush()
        os.dup2(saved, 1)
        os.close(saved)


@contextlib.contextmanager
def _progress(description: str, total: float | None) -> Iterator[Callable[..., None]]:
    """A rich progress bar on stderr; yields ``update(advance=1, description=None)``."""
    from rich import progress as rp
    from rich.console import Console

    console = Console(stderr=True)
    columns = [rp.SpinnerColumn(), rp.TextColumn("{task.description}"), rp.BarColumn(),
               rp.TaskProgressColumn(), rp.TimeElapsedColumn(), rp.TimeRemainingColumn()]
    # Lines printed meanwhile go above the bar when stdout is the same terminal; else leave them be.
    with rp.Progress(*columns, console=console, redirect_stdout=sys.stdout.isatty()) as bar:
        task = bar.add_task(description, total=total)

        def update(advance: float = 1.0, description: str | None = None) -> None:
            bar.update(task, advance=advance, description=description or bar.tasks[0].description)

        yield update


@contextlib.contextmanager
def _time_progress(description: str, budget_s: float) -> Iterator[None]:
    """A bar that fills with wall-clock time over ``budget_s`` (for trainers that print their own log)."""
    with _progress(description, budget_s) as update:
        stop = threading.Event()
        start = time.monotonic()

        def tick() -> None:
            done = 0.0
            while not stop.wait(0.5):
                now = min(time.monotonic() - start, budget_s)
                update(now - done)
                done = now

        thread = threading.Thread(target=tick, name="train-progress", daemon=True)
        thread.start()
        try:
            yield
        finally:
            stop.set()
            thread.join()


# -------------------------------------------------------------------------------------------- bench


@click.command("bench")
@click.argument("names", nargs=-1, type=click.Choice(
    ("codec", "lockstep", "realtime", "a2c_throughput", "a3c_throughput")))
@click.option("--json", "as_json", is_flag=True, help="Print one JSON document (a list of rows) on stdout.")
@click.option("--quick", is_flag=True, help="Much smaller workloads (a smoke test, not a measurement).")
def bench_cmd(names: tuple[str, ...], as_json: bool, quick: bool) -> None:
    """Run the benchmarks in bench/ (all by default, cheap first) and print one table.

    Each row: name, value, unit, the baseline measured in the same run (or the goal), and the ratio.
    The JSON rows are {name, value, unit, baseline, baseline_value, ratio, bench, ...}.

    \b
    Examples:
      testbed bench codec lockstep
      testbed bench --quick codec --json
      testbed bench --json > bench.json
    """
    from testbed.bench_runner import BENCHMARKS, BenchError, run_benchmarks

    chosen = names or BENCHMARKS
    redirect = _stdout_to_stderr() if as_json else contextlib.nullcontext()
    try:
        with redirect, _progress("bench", len(chosen)) as update:
            rows = run_benchmarks(chosen, quick=quick,
                                  on_start=lambda name: update(0, description=f"bench {name}"),
                                  on_done=lambda name, _rows: update(1))
    except BenchError as exc:
        raise click.ClickException(str(exc)) from exc
    if as_json:
        click.echo(json.dumps(rows, indent=1))
        return
    click.echo(_bench_table(rows))


def _bench_table(rows: list[dict[str, Any]]) -> str:
    lines = [f"{'name':<52} {'value':>11} {'unit':<11} {'baseline':>11} {'ratio':>7}  baseline is"]
    for row in rows:
        lines.append(f"{row['name']:<52} {_cell(row['value'], '11.4g')} {row['unit']:<11} "
                     f"{_cell(row.get('baseline_value'), '11.4g')} {_cell(row.get('ratio'), '7.2f')}  "
                     f"{row.get('baseline') or '-'}")
    return "\n".join(lines)


def _cell(value: object, fmt: str) -> str:
    width = int(fmt.split(".")[0])
    if isinstance(value, int | float) and not isinstance(value, bool):
        return format(value, fmt)
    return f"{'-' if value is None else value!s:>{width}}"


# --------------------------------------------------------------------------------------------- plot


@click.command("plot")
@click.argument("run", type=click.Path(path_type=Path, file_okay=False, exists=True))
@click.option("--out", type=click.Path(path_type=Path, file_okay=False), default=None,
              help="Where to write the PNGs (default: the run folder).")
def plot_cmd(run: Path, out: Path | None) -> None:
    """Plot a run folder: 3D trajectories, slot distance over time, training curves.

    RUN is a `testbed up` run folder (flight/<callsign>.csv, scenario.json) or a training run
    folder (TensorBoard events below it); the PNG paths are printed.

    \b
    Examples:
      testbed plot runs/20261212T150000Z
      testbed plot runs/target_a2c --out /tmp/plots
    """
    from testbed.plot import PlotError, plot_run

    try:
        with _progress("plot", None):
            paths = plot_run(run, out)
    except PlotError as exc:
        raise click.ClickException(str(exc)) from exc
    for path in paths:
        click.echo(str(path))


# --------------------------------------------------------------------------------------------- eval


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
    from testbed import evaluate as ev

    try:
        opts = ev.EvalOptions(episodes=episodes, seed=seed, trackers=trackers, duration_s=duration_s,
                           tracker_policy=_policy_spec(tracker_policy),
                           target_policy=_policy_spec(target_policy), reward_mode=reward_mode)
        total = episodes * ev.steps_per_episode(duration_s, ev.decision_dt_s())
        redirect = _stdout_to_stderr() if as_json else contextlib.nullcontext()
        with redirect, _progress(f"eval {episodes} episode(s)", total) as update:
            result = ev.evaluate(opts, on_step=update, say=lambda msg: click.echo(msg, err=True))
    except ev.EvalError as exc:
        raise click.UsageError(str(exc)) from exc
    if as_json:
        click.echo(json.dumps(result, indent=1))
    else:
        click.echo(ev.format_table(result))


# -------------------------------------------------------------------------------------------- train


@click.group("train")
def train_group() -> None:
    """Train the target (A2C) or the trackers (A3C-ICM-SRCW) for a wall-clock budget.

    Thin wrappers around scripts/train_target.py and scripts/train_trackers.py: they train,
    checkpoint into the run folder (RUN_DIR/checkpoint.pt, TensorBoard events), evaluate on unseen
    courses and write a policy file with a JSON card.

    \b
    Examples:
      testbed train target --budget-s 840 --ship
      testbed train trackers --budget-s 1800 --warm-start-steps 6000
      testbed train target --run-dir runs/t1 --resume
    """


def _run_training(kind: str, budget_s: float | None, default_budget_s: float, job: Callable[[], int]) -> None:
    from testbed.train_cmd import TrainError

    budget = budget_s if budget_s is not None else default_budget_s
    try:
        with _time_progress(f"train {kind} (budget {budget:g} s, then evaluation)", budget):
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
    """Train the target's A2C policy on TargetEnv (scripts/train_target.py).

    Writes RUN_DIR/checkpoint.pt (resumable) and RUN_DIR/policy.pt with its card, then prints the
    evaluation of the policy against the scripted autopilot on unseen courses.

    \b
    Examples:
      testbed train target --budget-s 840 --ship
      testbed train target --budget-s 60 --num-envs 2 --eval-episodes 2 --run-dir runs/try
    """
    from testbed.train_cmd import TargetTraining, train_target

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
    """Train the trackers' shared policy with A3C-ICM-SRCW on SwarmEnv (scripts/train_trackers.py).

    The budget includes the optional warm start; the evaluation of the policy against the
    scripted guidance on unseen courses follows it.

    \b
    Examples:
      testbed train trackers --budget-s 1800 --warm-start-steps 6000 --ship
      testbed train trackers --budget-s 300 --mode a3c --reward-mode sparse --run-dir runs/sparse
    """
    from testbed.train_cmd import TrackerTraining, train_trackers

    opts = TrackerTraining(budget_s=budget_s, run_dir=run_dir, resume=resume, seed=seed, mode=mode,
                           workers=workers, reward_mode=reward_mode, episode_s=episode_s,
                           warm_start_steps=warm_start_steps, learning_rate=learning_rate,
                           eval_episodes=eval_episodes, out=out, ship=ship)
    _run_training("trackers", budget_s, 30 * 60.0, lambda: train_trackers(opts))


ALL_COMMANDS = (fdm_cmd, protocol_group, fg_group, bench_cmd, plot_cmd, eval_cmd, train_group)
