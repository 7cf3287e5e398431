"""Slot-keeping metrics of a formation (pure): how close, how often, how soon, how steady.

One tracker's episode is a ``SlotTrace``: the slot distance after every decision step and the
episode time it was measured at (``SwarmEnv``'s ``info["time_s"]``). Over any set of traces:

* ``slot_stats``: mean and 95th percentile of the slot distance, and the fraction of samples within
  ``WITHIN_M`` (150 m) of the slot -- over every sample of the episodes;
* the same over the **steady state** only, the samples from ``STEADY_FROM_S`` (30 s) on: the slot
  error once the join is over, which the whole-episode mean mixes with the join;
* the **join time** of each trace, the first time the tracker was within ``JOIN_M`` (50 m, the sparse
  reward's capture radius) of its slot; its median over the traces that joined, and how many did.

``testbed eval`` (``testbed.run.evaluate``) and the tracker recipe's evaluation
(``agents.rl.recipes.trackers.evaluate``) both report these.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

WITHIN_M = 150.0
"""A tracker this close to its slot counts as holding it (``time_within_150m_frac``)."""
STEADY_FROM_S = 30.0
"""Samples from this episode time on make the steady state (the trackers start 240 m behind their
slots; the scripted guidance law has joined by then)."""
JOIN_M = 50.0
"""A tracker has joined when it is first this close to its slot (the sparse reward's capture radius)."""


@dataclass
class SlotTrace:
    """One tracker over one episode: slot distance (m) after each step, and the episode time (s)."""

    times_s: list[float] = field(default_factory=list)
    distances_m: list[float] = field(default_factory=list)

    def add(self, time_s: float, distance_m: float) -> None:
        """One decision step's sample."""
        self.times_s.append(float(time_s))
        self.distances_m.append(float(distance_m))

    def steady_m(self) -> list[float]:
        """The slot distances from ``STEADY_FROM_S`` on."""
        return [d for t, d in zip(self.times_s, self.distances_m, strict=True) if t >= STEADY_FROM_S]

    def join_time_s(self) -> float | None:
        """The first time within ``JOIN_M`` of the slot; None if the tracker never got there."""
        return next((t for t, d in zip(self.times_s, self.distances_m, strict=True) if d <= JOIN_M), None)


def slot_stats(distances_m: Sequence[float] | np.ndarray) -> dict[str, float | int | None]:
    """Mean, p95 and fraction within ``WITHIN_M`` of a set of slot distances (None when empty)."""
    d = np.asarray(distances_m, dtype=float)
    if d.size == 0:
        return {"samples": 0, "mean_slot_distance_m": None, "p95_slot_distance_m": None,
                "time_within_150m_frac": None}
    return {"samples": int(d.size), "mean_slot_distance_m": float(d.mean()),
            "p95_slot_distance_m": float(np.percentile(d, 95.0)),
            "time_within_150m_frac": float((d <= WITHIN_M).mean())}


def join_stats(traces: Iterable[SlotTrace]) -> dict[str, float | int | None]:
    """How many traces joined (``JOIN_M``), and the median and worst join time of those that did."""
    traces = list(traces)
    times = [t for t in (tr.join_time_s() for tr in traces) if t is not None]
    return {"traces": len(traces), "joined": len(times),
            "median_join_time_s": float(np.median(times)) if times else None,
            "max_join_time_s": float(max(times)) if times else None}


def formation_metrics(traces: Iterable[SlotTrace]) -> dict[str, Any]:
    """Every metric of the module docstring over ``traces``: the whole-episode ``slot_stats`` at the
    top level, ``steady_state`` (from ``STEADY_FROM_S``) and ``join`` beside them."""
    traces = list(traces)
    steady = [d for tr in traces for d in tr.steady_m()]
    return {**slot_stats([d for tr in traces for d in tr.distances_m]),
            "steady_state": {"from_s": STEADY_FROM_S, **slot_stats(steady)},
            "join": {"within_m": JOIN_M, **join_stats(traces)}}
