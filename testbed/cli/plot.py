"""``testbed plot``: PNG plots of a run folder or a training run."""

from __future__ import annotations

from pathlib import Path

import click

from testbed.cli.output import progress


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
    from testbed.run.plot import PlotError, plot_run

    try:
        with progress("plot", None):
            paths = plot_run(run, out)
    except PlotError as exc:
        raise click.ClickException(str(exc)) from exc
    for path in paths:
        click.echo(str(path))
