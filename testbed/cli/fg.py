"""``testbed fg install|command``: FlightGear protocol install and a viewer's command line."""

from __future__ import annotations

from pathlib import Path

import click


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
