"""The ``testbed`` commands other than ``up``: fdm, protocol, fg, bench, plot, eval, train, doctor.

Each command is a thin click shell in its own ``cmd_*`` module; the work lives in the module it
imports lazily, so ``testbed --help`` stays fast and never imports torch or jsbsim. Long commands
show a rich progress bar on stderr; with ``--json`` stdout carries exactly one JSON document
(anything a benchmark, a server or a library prints meanwhile is sent to stderr): ``cmd_output``.
"""

from __future__ import annotations

from testbed.cli.bench import bench_cmd
from testbed.cli.doctor import doctor_cmd
from testbed.cli.evaluate import eval_cmd
from testbed.cli.fdm import fdm_cmd
from testbed.cli.fg import fg_group
from testbed.cli.plot import plot_cmd
from testbed.cli.protocol import protocol_group
from testbed.cli.train import train_group

ALL_COMMANDS = (fdm_cmd, protocol_group, fg_group, bench_cmd, plot_cmd, eval_cmd, train_group, doctor_cmd)
