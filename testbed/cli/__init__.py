"""The ``testbed`` command line (click). Thin and lazy: heavy imports live inside commands."""

from __future__ import annotations

import sys
from pathlib import Path

import click


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="swarm-testbed")
def main() -> None:
    """Swarm-UAV reinforcement-learning testbed: JSBSim servers speaking FlightGear's protocols."""


@main.command("up")
@click.option("--scenario", "scenario_path", type=click.Path(path_type=Path), default=None,
              help="Scenario file (TOML). Default: the built-in one (target + 2 trackers over KSFO).")
@click.option("--trackers", type=click.IntRange(min=0, max=64), default=None,
              help="Fly N trackers in two columns behind the target instead of the scenario's.")
@click.option("--duration", "duration_s", type=click.FloatRange(min=0.0, min_open=True), default=None,
              help="Stop after SECONDS (default: run until Ctrl-C / SIGTERM).")
@click.option("--run-dir", type=click.Path(path_type=Path), default=None,
              help="Run folder (default: runs/<UTC timestamp>/).")
@click.option("--viewer", metavar="HOST:PORT", default=None,
              help="Also send every aircraft as FlightGear multiplayer traffic to this viewer.")
@click.option("--server", type=click.Choice(["fdm", "flightgear"]), default=None,
              help="Server for every aircraft (default: each aircraft's `server` key).")
@click.option("--learn", is_flag=True,
              help="Trackers keep learning online (A3C-ICM-SRCW); checkpoints go to RUN/learn/.")
@click.option("--learn-from", type=click.Path(path_type=Path), default=None, metavar="FILE",
              help="With --learn: resume from a learner checkpoint (e.g. an earlier RUN/learn/checkpoint.pt) "
                   "or warm-start from a tracker policy file.")
@click.option("--base-port", type=click.IntRange(min=0, max=65535), default=None,
              help="Override the scenario's ports.base (0: automatic free ports).")
@click.option("--cockpit", metavar="CALLSIGN", default=None,
              help="Fly this aircraft yourself from FlightGear's cockpit: no agent for it; prints the fgfs "
                   "command (overrides the scenario's `cockpit` key).")
@click.option("--cockpit-start", is_flag=True,
              help="With a cockpit aircraft: also start that FlightGear (headless, under Xvfb).")
@click.option("--quiet", "-q", is_flag=True, help="Print nothing but a final JSON line naming summary.json.")
def up_cmd(scenario_path: Path | None, trackers: int | None, duration_s: float | None, run_dir: Path | None,
           viewer: str | None, server: str | None, learn: bool, learn_from: Path | None,
           base_port: int | None, cockpit: str | None, cockpit_start: bool, quiet: bool) -> None:
    """Fly a scenario in realtime: one fdm_server per aircraft, the target and tracker agents.

    Shows a live table (position, speed, distance to slot, packet rates, restarts) and writes a run
    folder with flight logs, process logs and summary.json.

    \b
    Examples:
      testbed up                                  # the built-in scenario, until Ctrl-C
      testbed up --trackers 4 --duration 60       # a bigger swarm for a minute
      testbed up --viewer 127.0.0.1:5000 --quiet  # watch in FlightGear; print only the summary path
      testbed up --learn --duration 600           # trackers learn online; see RUN/learn/
      testbed up --learn --learn-from runs/X/learn/checkpoint.pt   # continue that learning
      testbed up --cockpit TRK1                   # fly TRK1 yourself: prints the fgfs command
    """
    from testbed.run.up import UpError, UpOptions, up

    opts = UpOptions(scenario_path=scenario_path, trackers=trackers, duration_s=duration_s, run_dir=run_dir,
                     viewer=viewer, server=server, learn=learn, quiet=quiet, base_port=base_port,
                     learn_from=learn_from, cockpit=cockpit, cockpit_start=cockpit_start)
    try:
        code = up(opts)
    except UpError as exc:
        click.echo(f"testbed up: error: {exc}", err=True)
        sys.exit(2)
    sys.exit(code)


def _register_tools() -> None:
    from testbed.cli.commands import ALL_COMMANDS

    for command in ALL_COMMANDS:
        main.add_command(command)


_register_tools()


if __name__ == "__main__":
    main()
