"""``testbed fdm``: one flight-dynamics server, the same as ``python -m fdm_server``."""

from __future__ import annotations

import sys

import click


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
