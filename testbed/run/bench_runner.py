"""Run the benchmarks of the ``bench`` package and collect their rows (``testbed bench``).

Every ``bench/NAME.py`` is a runnable script and a module of the installed ``bench`` package; it
exposes ``run(...) -> list[dict]`` with rows ``{name, value, unit, baseline, baseline_value,
ratio}`` (extra keys are kept). This module imports them by name, so ``testbed bench`` works from
an installed wheel as from a checkout, and concatenates their rows, each tagged with ``bench``
(the script's name).

``quick``: a script whose ``run`` takes ``quick`` gets ``quick=True``; otherwise the smaller
arguments in ``QUICK_ARGS`` are passed, keeping only the parameters its ``run`` really has (so a
script that renames one still runs, with its own default). ``REQUIRED_ARGS`` fills parameters that
a ``run`` declares without a default (the values of that script's own ``main``).
"""

from __future__ import annotations

import importlib
import inspect
import math
import pkgutil
from collections.abc import Callable, Iterable, Mapping
from types import ModuleType
from typing import Any

BENCHMARKS = ("codec", "lockstep", "realtime", "a2c_throughput", "a3c_throughput", "swarm_throughput")
"""Every benchmark, in the order ``testbed bench`` runs them (cheap first)."""
CONTRACT_KEYS = ("name", "value", "unit", "baseline", "baseline_value", "ratio")

QUICK_ARGS: Mapping[str, Mapping[str, Any]] = {
    "codec": {"repeats": 3, "number": 500},
    "lockstep": {"runs": 2, "steps": 300, "fleet": 2},
    "realtime": {"samples": 50, "max_servers": 10, "step": 5, "window_s": 1.0},
    "a2c_throughput": {"steps": 800, "repeats": 1},
    "a3c_throughput": {"steps": 600, "repeats": 1},
    "swarm_throughput": {"steps": 400, "repeats": 1},
}
"""Smaller workloads for ``--quick`` (a smoke test of the wiring, not a measurement)."""
REQUIRED_ARGS: Mapping[str, Mapping[str, Any]] = {
    "a3c_throughput": {"steps": 6000, "repeats": 3, "seed": 0},
}


class BenchError(Exception):
    """A benchmark script is missing or does not follow the ``run() -> list[dict]`` contract."""


def available() -> list[str]:
    """Names of the benchmark modules in the ``bench`` package."""
    import bench

    return sorted(m.name for m in pkgutil.iter_modules(bench.__path__) if not m.name.startswith("_"))


def load(name: str) -> ModuleType:
    """Import ``bench.<name>``; ``BenchError`` if there is no such benchmark or it has no ``run``."""
    if name not in available():
        raise BenchError(f"no benchmark {name!r}; there are: {', '.join(available())}")
    module = importlib.import_module(f"bench.{name}")
    if not callable(getattr(module, "run", None)):
        raise BenchError(f"bench/{name}.py has no run() function")
    return module


def run_arguments(name: str, run: Callable[..., Any], quick: bool) -> dict[str, Any]:
    """The keyword arguments to call ``run`` with (see the module docstring)."""
    params = inspect.signature(run).parameters
    wanted: dict[str, Any] = {}
    for key, value in REQUIRED_ARGS.get(name, {}).items():
        if key in params and params[key].default is inspect.Parameter.empty:
            wanted[key] = value
    if quick:
        if "quick" in params:
            wanted["quick"] = True
        else:
            wanted |= {k: v for k, v in QUICK_ARGS.get(name, {}).items() if k in params}
    return wanted


def check_rows(name: str, result: object) -> list[dict[str, Any]]:
    """The rows of one script, checked against the contract (``ratio`` etc. may be None)."""
    if not isinstance(result, list) or not all(isinstance(r, dict) for r in result):
        raise BenchError(f"bench/{name}.py run() returned {type(result).__name__}, not a list of dicts")
    rows = []
    for row in result:
        missing = {"name", "value", "unit"} - set(row)
        if missing:
            raise BenchError(f"bench/{name}.py returned a row without {sorted(missing)}: {row}")
        ordered = {key: row.get(key) for key in CONTRACT_KEYS} | row | {"bench": name}
        rows.append({k: _json_number(v) for k, v in ordered.items()})
    return rows


def _json_number(value: Any) -> Any:
    """NaN and infinities are not JSON: they become None."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def run_benchmarks(names: Iterable[str], *, quick: bool = False,
                   on_start: Callable[[str], None] = lambda _name: None,
                   on_done: Callable[[str, list[dict[str, Any]]], None] = lambda _name, _rows: None,
                   ) -> list[dict[str, Any]]:
    """Run each named benchmark in turn and return every row."""
    rows: list[dict[str, Any]] = []
    for name in names:
        on_start(name)
        module = load(name)
        mine = check_rows(name, module.run(**run_arguments(name, module.run, quick)))
        rows += mine
        on_done(name, mine)
    return rows
