"""Run the benchmark scripts in ``bench/`` and collect their rows.

Every ``bench/NAME.py`` exposes ``run(...) -> list[dict]`` with rows
``{name, value, unit, baseline, baseline_value, ratio}``; this module finds the scripts beside the
installed packages (the repository checkout), loads them by path and concatenates their rows.
"""

from __future__ import annotations

import importlib.util
import inspect
import sys
from collections.abc import Iterable
from pathlib import Path
from types import ModuleType
from typing import Any

BENCH_DIR = Path(__file__).resolve().parent.parent / "bench"


class BenchError(Exception):
    """A benchmark script is missing or does not follow the ``run() -> list[dict]`` contract."""


def load(name: str) -> ModuleType:
    """Import ``bench/<name>.py`` by path."""
    path = BENCH_DIR / f"{name}.py"
    if not path.is_file():
        raise BenchError(f"no benchmark {name!r}: {path} does not exist")
    spec = importlib.util.spec_from_file_location(f"bench.{name}", path)
    if spec is None or spec.loader is None:
        raise BenchError(f"cannot load {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    if not callable(getattr(module, "run", None)):
        raise BenchError(f"{path} has no run() function")
    return module


def run_benchmarks(names: Iterable[str], *, quick: bool = False, progress: bool = True) -> list[dict[str, Any]]:
    """Run each named benchmark (``quick`` is passed to those whose ``run`` accepts it)."""
    rows: list[dict[str, Any]] = []
    for name in names:
        if progress:
            print(f"bench: running {name} ...", file=sys.stderr, flush=True)
        module = load(name)
        kwargs = {"quick": True} if quick and "quick" in inspect.signature(module.run).parameters else {}
        result = module.run(**kwargs)
        for row in result:
            missing = {"name", "value", "unit"} - set(row)
            if missing:
                raise BenchError(f"bench/{name}.py returned a row without {sorted(missing)}: {row}")
            rows.append({"baseline": None, "baseline_value": None, "ratio": None, **row})
    return rows
