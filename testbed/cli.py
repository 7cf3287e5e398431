"""The ``testbed`` command line (click). Thin and lazy: heavy imports live inside commands."""

from __future__ import annotations

import click


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="swarm-testbed")
def main() -> None:
    """Swarm-UAV reinforcement-learning testbed: JSBSim servers speaking FlightGear's protocols."""


if __name__ == "__main__":
    main()
