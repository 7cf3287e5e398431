"""The ``testbed`` commands other than ``up``: fdm, protocol, fg, bench, plot, eval, train.

Each command is a thin click shell; the work lives in the module it imports lazily, so
``testbed --help`` stays fast and never imports torch or jsbsim.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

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

    sys.exit(fdm_main(list(ctx.args)))


# ----------------------------------------------------------------------------------------- protocol


@click.group("protocol")
def protocol_group() -> None:
    """Inspect FlightGear generic-protocol files: packet layout and FlightGear pitfalls."""


def _load_protocol(path: Path):  # type: ignore[no-untyped-def]
    from protocol import ProtocolError
    from protocol import generic

    try:
        return generic.load(path)
    except ProtocolError as exc:
        raise click.ClickException(str(exc)) from exc
    except OSError as exc:
        raise click.ClickException(f"{path}: {exc.strerror}") from exc


@protocol_group.command("show")
@click.argument("file", type=click.Path(path_type=Path, dir_okay=False))
def protocol_show(file: Path) -> None:
    """Print the packet layout of FILE (offset, size, type, factor, offset, node), per direction.

    \b
    Example:
      testbed protocol show protocol/xml/testbed-state.xml
    """
    proto = _load_protocol(file)
    for name in ("input", "output"):
        direction = getattr(proto, name)
        if direction is None:
            continue
        click.echo(f"{name}:")
        click.echo(f"  {'offset':>6} {'size':>4} {'type':<7} {'factor':>10} {'offset':>10}  node")
        for entry in direction.layout():
            click.echo(f"  {_cell(entry, 'offset'):>6} {_cell(entry, 'size'):>4} {_cell(entry, 'type'):<7} "
                       f"{_cell(entry, 'factor'):>10} {_cell(entry, 'value_offset'):>10}  {entry.node}")
        size = getattr(direction, "record_size", None)
        if size is not None:
            click.echo(f"  record size: {size} bytes")


def _cell(entry: object, attr: str) -> str:
    value = getattr(entry, attr, None)
    if value is None:
        return "-"
    return value.value if hasattr(value, "value") else str(value)


@protocol_group.command("lint")
@click.argument("file", type=click.Path(path_type=Path, dir_okay=False))
@click.option("--direction", "as_direction", type=click.Choice(["in", "out", "bi"]), default=None,
              help="The channel direction FlightGear would be started with (bi is a no-op in 2020.3).")
def protocol_lint(file: Path, as_direction: str | None) -> None:
    """List the configurations of FILE where FlightGear 2020.3 misbehaves; exit 1 if any.

    \b
    Example:
      testbed protocol lint /usr/share/games/flightgear/Protocol/playback.xml
    """
    from protocol import generic

    proto = _load_protocol(file)
    findings = generic.lint(proto, direction=as_direction) if as_direction else generic.lint(proto)
    for finding in findings:
        click.echo(str(finding))
    if findings:
        sys.exit(1)
    click.echo(f"{file}: no FlightGear pitfalls found")


# ----------------------------------------------------------------------------------------------- fg


@click.group("fg")
def fg_group() -> None:
    """FlightGear helpers: install the protocol files, print a viewer's command line."""


@fg_group.command("install")
@click.option("--fg-root", type=click.Path(path_type=Path, file_okay=False), default=None,
              help="FlightGear's data directory (default: $FG_ROOT or /usr/share/games/flightgear).")
def fg_install(fg_root: Path | None) -> None:
    """Copy the testbed's protocol files into FG_ROOT/Protocol/, unchanged."""
    from testbed.fg.install import install_protocols, report

    try:
        copied = install_protocols(fg_root)
    except (FileNotFoundError, PermissionError) as exc:
        raise click.ClickException(str(exc)) from exc
    click.echo(report(copied))


@fg_group.command("command")
@click.option("--mp-in-port", type=int, default=5000, show_default=True,
              help="Port the viewer receives the swarm on (give it to `testbed up --viewer`).")
@click.option("--mp-out-port", type=int, default=5001, show_default=True,
              help="Port the viewer sends its own position to (nobody needs to listen).")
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
        raise click.ClickException(str(exc)) from exc
    click.echo(shlex.join(argv))


# -------------------------------------------------------------------------------------------- bench

BENCHMARKS = ("codec", "lockstep", "realtime", "a2c_throughput")


@click.command("bench")
@click.argument("names", nargs=-1, type=click.Choice(BENCHMARKS))
@click.option("--json", "as_json", is_flag=True, help="Print one JSON document (a list of rows).")
@click.option("--quick", is_flag=True, help="Fewer repetitions (for a smoke test).")
def bench_cmd(names: tuple[str, ...], as_json: bool, quick: bool) -> None:
    """Run the benchmarks in bench/ (all by default) and print one table.

    Each row: name, value, unit, the baseline measured in the same run, and the ratio.

    \b
    Examples:
      testbed bench codec
      testbed bench --json > bench.json
    """
    from testbed.bench_runner import run_benchmarks

    rows = run_benchmarks(names or BENCHMARKS, quick=quick, progress=not as_json)
    if as_json:
        click.echo(json.dumps(rows, indent=1))
        return
    click.echo(f"{'name':<46} {'value':>12} {'unit':<10} {'baseline':<28} {'ratio':>7}")
    for row in rows:
        base = f"{row.get('baseline') or '-'}"
        ratio = row.get("ratio")
        ratio_s = f"{ratio:.2f}" if isinstance(ratio, int | float) else "-"
        click.echo(f"{row['name']:<46} {row['value']:>12.4g} {row['unit']:<10} {base:<28} {ratio_s:>7}")


# --------------------------------------------------------------------------------------------- plot


@click.command("plot")
@click.argument("run", type=click.Path(path_type=Path, file_okay=False, exists=True))
@click.option("--out", type=click.Path(path_type=Path, file_okay=False), default=None,
              help="Where to write the PNGs (default: the run folder).")
def plot_cmd(run: Path, out: Path | None) -> None:
    """Plot a run folder: 3D trajectories, slot distance over time, training curves.

    \b
    Example:
      testbed plot runs/20261212T150000Z
    """
    from testbed.plot import PlotError, plot_run

    try:
        paths = plot_run(run, out)
    except PlotError as exc:
        raise click.ClickException(str(exc)) from exc
    for path in paths:
        click.echo(str(path))


ALL_COMMANDS = (fdm_cmd, protocol_group, fg_group, bench_cmd, plot_cmd)
