"""Training recipes: the runs that made the shipped policies, callable from ``testbed train``.

Module boundaries:

* ``target``   -- the target's A2C policy on ``TargetEnv``: train, evaluate against the scripted
                  autopilot, ship with ``--ship``.
* ``trackers`` -- the trackers' A3C-ICM-SRCW policy on ``SwarmEnv``: optional warm start, train,
                  evaluate against the scripted guidance, ship with ``--ship``.

Each recipe has a frozen options dataclass (its defaults are the recipe's), ``run(options) -> int``
(what ``testbed train`` calls), and ``parse(argv)`` / ``main(argv)`` for ``python -m``.
``command_argv`` turns options back into the ``python -m`` arguments that reproduce them (the
policy cards record it).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import fields
from typing import Any


def command_argv(options: Any, flags: Mapping[str, str]) -> list[str]:
    """The arguments that ``parse`` turns back into ``options``: every field that differs from its
    default, under its flag in ``flags`` (booleans as bare flags, ``--no-`` ones for a ``False`` that is
    not the default; sequences as several values).
    Fields not in ``flags`` must be given there by the caller."""
    argv: list[str] = []
    default = type(options)()
    for f in fields(options):
        value = getattr(options, f.name)
        if f.name not in flags or value == getattr(default, f.name) or value is None:
            continue
        flag = flags[f.name]
        if isinstance(value, bool):
            argv += [flag if value else "--no-" + flag.removeprefix("--")]
        elif isinstance(value, tuple | list):
            argv += [flag, *(str(v) for v in value)]
        else:
            argv += [flag, str(value)]
    return argv
