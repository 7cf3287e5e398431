"""``testbed plot``: PNG plots of a run folder or of one or more training runs."""

from __future__ import annotations

from pathlib import Path

import click

from testbed.cli.output import progress


@click.command("plot")
@click.argument("runs", nargs=-1, required=True,
                type=click.Path(path_type=Path, file_okay=False, exists=True))
@click.option("--out", type=click.Path(path_type=Path, file_okay=False), default=None,
              help="Where to write the PNGs (default: the (first) run folder).")
@click.option("--algorithm", default=None,
              help="Name the curves carry (default: the run's mode from checkpoint.json, or what its "
                   "TensorBoard tags show: A2C, A3C, A3C-ICM, A3C-ICM-SRCW).")
def plot_cmd(runs: tuple[Path, ...], out: Path | None, algorithm: str | None) -> None:
    """Plot run folders: 3D trajectories, slot distance over time, training curves (Figs. 7-8).

    RUNS is one `testbed up` run folder (flight/<callsign>.csv, scenario.json) or one or more
    training run folders (TensorBoard events below each). Several training folders -- seeds of
    one algorithm, or different algorithms -- are overlaid in one training.png: the seeds of one
    algorithm as their mean with a +-1 standard-deviation band. The PNG paths are printed.

    \b
    Examples:
      testbed plot runs/20261212T150000Z
      testbed plot runs/target_a2c --out /tmp/plots
      testbed plot runs/trackers_seed1 runs/trackers_seed2 runs/trackers_seed3 --out /tmp/fig7-8
    """
    from testbed.run.plot import PlotError, plot_runs

    try:
        with progress("plot", None):
            paths = plot_runs(list(runs), out, algorithm)
    except PlotError as exc:
        raise click.ClickException(str(exc)) from exc
    for path in paths:
        click.echo(str(path))
