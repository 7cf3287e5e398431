"""What the benchmarks share: silencing JSBSim's console, and rows of interleaved runs.

``interleaved_rows`` runs every case once per repeat, case after case, so that a noisy neighbour
hurts every row alike, and reports each row's median against the first case's (the baseline) in
the ``testbed bench`` row contract ``{name, value, unit, baseline, baseline_value, ratio, samples}``.
"""

from __future__ import annotations

import contextlib
import os
import statistics
import sys
from collections.abc import Callable, Iterator, Mapping
from typing import Any


@contextlib.contextmanager
def quiet_stdout() -> Iterator[None]:
    """Silence fd 1 (JSBSim prints its banner from C++ on every new FDMExec), keep Python's stdout."""
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def interleaved_rows(cases: Mapping[str, Callable[[int], float]], repeats: int, seed: int,
                     unit: str) -> list[dict[str, Any]]:
    """Run each case ``repeats`` times (``case(seed + r)``, interleaved, fd 1 silenced); one row per
    case, its median against the first case's median."""
    samples: dict[str, list[float]] = {name: [] for name in cases}
    for r in range(repeats):
        for name, case in cases.items():
            with quiet_stdout():
                samples[name].append(case(seed + r))
    base_name = next(iter(cases))
    base = statistics.median(samples[base_name])
    return [{"name": name, "value": round(statistics.median(v), 1), "unit": unit, "baseline": base_name,
             "baseline_value": round(base, 1), "ratio": round(statistics.median(v) / base, 3),
             "samples": [round(x, 1) for x in v]}
            for name, v in samples.items()]
