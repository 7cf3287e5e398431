"""A3C-ICM scale: env steps/s with 1, 2, 4 workers under both backends; learner capacity; projection.

Rows (medians of ``--repeats`` runs of ``--steps`` env steps each, the backends interleaved):

* ``local_<N>w`` / ``ray_<N>w``: training throughput (env steps/s from the moment every worker is
  ready) of ``agents.rl.a3c.learner`` (torch.multiprocessing) and ``agents.rl.a3c.ray_backend``
  (Ray actors, a Ray instance on this machine) with N workers, each on its own ``SwarmEnv``
  (1 target + 2 trackers on one fdm_server over UDP, ``SwarmSpec``'s default). ``ray_<N>w``'s ratio is against
  ``local_<N>w`` (goal: >= 0.9); ``local_<N>w``'s against ``local_1w`` (scaling).
* ``learner_applications_per_s``: gradient packets of the trackers' network shapes (synthetic,
  random, read-only arrays as Ray delivers them) that one learner applies per second, each followed
  by the parameter snapshot it sends back (``apply_packet`` + ``make_task``: the learner's whole
  per-update work except Ray's RPC).
* ``gradient_bytes`` / ``broadcast_bytes``: one packet's array payload (flat gradients and the
  rollout's observation moments), and one parameter broadcast pickled (what travels per update each
  way).
* ``learner_applications_per_cpu_s``: the same per CPU-second of the learner's process (what a
  learner with a core of its own would do; on a shared machine the wall-clock rate is lower).
* ``projected_workers_per_learner``: learner applications/s divided by the updates/s one worker
  makes (``local_1w`` env steps/s / ``t_max``): how many workers one learner serves before it is
  the bottleneck (goal: >= 64; the ratio is against 64). ``..._core``: the same from the CPU-time
  rate (the learner on its own core, each worker as fast as here).

    python bench/a3c_scale.py [--steps 600] [--repeats 3] [--workers 1,2,4] [--json]

On a machine with fewer cores than workers the throughput rows measure interleaving, not scaling.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import pickle
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

if __package__ in (None, ""):  # run as a script: make the checkout importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

GOAL_WORKERS = 64


def _args(workers: int, steps: int, seed: int, run_dir: str) -> Any:
    from agents.rl.a3c.args import Args

    return Args(mode="a3c-icm", seed=seed, workers=workers, total_env_steps=steps, run_dir=run_dir,
                tensorboard=False, checkpoint_every_s=1e9)


def steps_per_s(backend: str, workers: int, steps: int, seed: int,
                factory: Callable[[int, int], Any]) -> float:
    """One run's env steps/s (start-up excluded) on ``backend`` (``local`` or ``ray``)."""
    with tempfile.TemporaryDirectory(prefix="a3c-scale-") as run_dir:
        args = _args(workers, steps, seed, run_dir)
        if backend == "local":
            from agents.rl.a3c.learner import Learner
            return Learner(args, factory).run().env_steps_per_s
        from agents.rl.a3c.ray_backend import RayLearner
        return RayLearner(args, factory).run().env_steps_per_s


def learner_capacity(obs_dim: int, act_dim: int, n_agents: int, seconds: float) -> dict[str, float]:
    """Applications/s of synthetic gradient packets, and the bytes per packet and per broadcast."""
    import torch

    from agents.rl.a3c.gradient_worker import FlatGrads, GradientPacket, apply_packet, make_task
    from agents.rl.a3c.messages import UpdateReport
    from agents.rl.a3c.shared import build_shared
    from agents.rl.networks import ObsNormalizer

    torch.set_num_threads(1)  # as the learner runs (``Learner.__init__``)
    with tempfile.TemporaryDirectory(prefix="a3c-scale-") as run_dir:
        args = _args(1, 1, 0, run_dir)
    g = build_shared(args, obs_dim, act_dim, args.hyper)
    rng = np.random.default_rng(0)

    def read_only(a: np.ndarray) -> np.ndarray:
        a.flags.writeable = False  # as Ray hands a packet's arrays to the learner (zero-copy)
        return a

    def grads(params: Any) -> FlatGrads:
        packed = FlatGrads.of([torch.from_numpy(rng.normal(0, 1e-3, tuple(p.shape)).astype(np.float32))
                               for p in params if p.requires_grad])
        return FlatGrads(read_only(packed.values), packed.present)

    report = UpdateReport(0, 0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    rows = torch.from_numpy(rng.normal(0, 1, (args.t_max * n_agents, obs_dim)).astype(np.float32))
    n, mean, var = ObsNormalizer.moments(rows, obs_dim)  # as the worker summarises its rollout
    moments = (n, read_only(mean), read_only(var))
    assert g.icm is not None
    groups = g.icm.parameter_groups()
    packet = GradientPacket(0, "bench", "bench", os.getpid(), args.t_max, grads(g.policy.parameters()),
                            grads(groups["icm_learning_rate"]), 1e-3,
                            grads(groups["curiosity_learning_rate"]), 1e-3, moments, [report])
    n, t0, c0 = 0, time.perf_counter(), time.process_time()
    while time.perf_counter() - t0 < seconds:
        apply_packet(g, packet, freeze_obs_norm=False)
        make_task(g)
        n += 1
    rate, cpu_rate = n / (time.perf_counter() - t0), n / max(time.process_time() - c0, 1e-9)
    return {"applications_per_s": rate, "applications_per_cpu_s": cpu_rate,
            "gradient_bytes": float(packet.nbytes),
            "broadcast_bytes": float(len(pickle.dumps(make_task(g), protocol=5)))}


def _row(name: str, value: float, unit: str, baseline: str | None, base: float | None,
         samples: Sequence[float] | None = None) -> dict[str, Any]:
    ratio = round(value / base, 3) if base else None
    row: dict[str, Any] = {"name": name, "value": round(value, 1), "unit": unit, "baseline": baseline,
                           "baseline_value": None if base is None else round(base, 1), "ratio": ratio}
    if samples is not None:
        row["samples"] = [round(x, 1) for x in samples]
    return row


def run(steps: int = 600, repeats: int = 3, workers: Sequence[int] = (1, 2, 4), seed: int = 0,
        capacity_s: float = 3.0, quick: bool = False) -> list[dict[str, Any]]:
    """Measure every row (see the module docstring); ``quick``: a smoke test of the wiring (200 steps,
    one run, 1 and 2 workers), not a measurement."""
    if quick:
        steps, repeats, workers, capacity_s = 200, 1, (1, 2), 1.0
    import ray

    from agents.rl.a3c.agents_view import AgentsView
    from agents.rl.a3c.args import Args
    from agents.rl.a3c.envs import SwarmSpec, make_swarm_env

    factory = functools.partial(make_swarm_env, spec=SwarmSpec(n_trackers=2, episode_s=60.0))
    view = AgentsView(factory(-1, seed))
    try:
        obs_dim, act_dim, n_agents = view.obs_dim, view.act_dim, view.n
    finally:
        view.close()
    ray.init(num_cpus=max(max(workers), os.cpu_count() or 1), include_dashboard=False, log_to_driver=False)
    samples: dict[str, list[float]] = {f"{b}_{w}w": [] for w in workers for b in ("local", "ray")}
    try:
        for r in range(repeats):  # interleaved: a noisy neighbour hurts every row alike
            for w in workers:
                for backend in ("local", "ray"):
                    samples[f"{backend}_{w}w"].append(steps_per_s(backend, w, steps, seed + r, factory))
    finally:
        ray.shutdown()
    med = {k: statistics.median(v) for k, v in samples.items()}
    rows = []
    first = f"local_{workers[0]}w"
    for w in workers:
        rows.append(_row(f"local_{w}w", med[f"local_{w}w"], "env_steps/s", first, med[first],
                         samples[f"local_{w}w"]))
        rows.append(_row(f"ray_{w}w", med[f"ray_{w}w"], "env_steps/s", f"local_{w}w", med[f"local_{w}w"],
                         samples[f"ray_{w}w"]))
    cap = learner_capacity(obs_dim, act_dim, n_agents, capacity_s)
    rows.append(_row("learner_applications_per_s", cap["applications_per_s"], "updates/s", None, None))
    rows.append(_row("learner_applications_per_cpu_s", cap["applications_per_cpu_s"], "updates/cpu-s",
                     None, None))
    rows.append(_row("gradient_bytes", cap["gradient_bytes"], "bytes", None, None))
    rows.append(_row("broadcast_bytes", cap["broadcast_bytes"], "bytes", None, None))
    per_worker_updates = med[first] / workers[0] / Args().t_max
    projected = cap["applications_per_s"] / per_worker_updates
    rows.append(_row("projected_workers_per_learner", projected, "workers", "goal", float(GOAL_WORKERS)))
    on_own_core = cap["applications_per_cpu_s"] / per_worker_updates
    rows.append(_row("projected_workers_per_learner_core", on_own_core, "workers", "goal",
                     float(GOAL_WORKERS)))
    return rows


def main(argv: list[str] | None = None) -> int:
    """Print the table (or ``--json``)."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--steps", type=int, default=600, help="env steps per run")
    parser.add_argument("--repeats", type=int, default=3, help="runs per row; the median is reported")
    parser.add_argument("--workers", default="1,2,4", help="comma-separated worker counts")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true", help="one JSON document instead of a table")
    opts = parser.parse_args(argv)
    rows = run(opts.steps, opts.repeats, [int(x) for x in opts.workers.split(",")], opts.seed)
    if opts.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"{'name':<30} {'value':>12} {'unit':<12} {'ratio':>7}  vs            samples")
    for row in rows:
        ratio = "" if row["ratio"] is None else f"{row['ratio']:.2f}"
        print(f"{row['name']:<30} {row['value']:>12.1f} {row['unit']:<12} {ratio:>7}  "
              f"{row['baseline'] or '':<13} {row.get('samples', '')}")
    print(f"({opts.steps} steps x {opts.repeats} runs per row, cpus={os.cpu_count()}, "
          f"load avg {os.getloadavg()[0]:.1f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
