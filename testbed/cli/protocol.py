"""``testbed protocol show|lint``: FlightGear generic-protocol files, packet layout and pitfalls."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import click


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
