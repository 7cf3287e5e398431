"""Swarm training throughput against its in-process ceiling, in one run.

The trackers train on ``SwarmEnv`` (1 target + 2 trackers, every aircraft its own lockstep
fdm_server over UDP, 12 physics frames per step), two A3C workers. What would the same aircraft
allow if nothing but JSBSim ran? Rows, in swarm steps per second (one step moves all 3 aircraft):

* ``ceiling: JSBSim in-process``: the baseline. Two processes (one per worker), each stepping the
  swarm's 3 aircraft in-process with ``fdm_server.sim.Sim`` (c172p, 120 Hz, 12 frames a step: set
  controls, step, read the state file's properties), no sockets, no learning. Both start together;
  the row is all their steps over the span from the first start to the last end.
* ``swarm env, 2 processes``: two processes each stepping a ``SwarmEnv`` with random actions (its
  servers, the UDP link, observations and rewards, no learning): the price of the process boundary.
* ``A3C-ICM on the swarm``: ``agents.rl.a3c.train`` (mode ``a3c-icm``, 2 workers) on the same
  ``SwarmEnv``, counted from the moment every worker is ready (``bench.a3c_throughput``'s row).
* the last two again with each swarm's 3 aircraft served by one fdm_server process
  (``--aircraft-count 3``, ``SwarmSpec.aircraft_per_server``): the same flight bit for bit, one
  process wake-up per step instead of three.
* those two again with two swarms per process (``Args.envs_per_worker``, ``SwarmsView``): each
  swarm is sent its next controls as soon as its states are in, so one swarm's server integrates
  while the process works on the other's states and actions.

Each row's ratio is against the ceiling; rows interleave over ``--repeats`` runs and the medians
are reported. Goal: A3C at >= 0.6 of the ceiling (``GOAL_RATIO``).

    python -m bench.swarm_throughput [--steps 12000] [--repeats 3] [--json]
    python -m bench.swarm_throughput --cpu-split [--repeats 2]   # one process, a core to spare
    python -m bench.swarm_throughput --training-split [--repeats 5]   # every process, training load

``--training-split`` gives the CPU per swarm step of every process under the training load and the
``bound``: the ratio A3C would reach if its env and servers cost nothing beyond JSBSim's CPU.

Runs much shorter than 12000 steps understate A3C (see ``bench.a3c_throughput``).
"""

from __future__ import annotations

import argparse
import functools
import json
import multiprocessing as mp
import os
import queue
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

if __package__ in (None, ""):  # run as a script: make the checkout importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

GOAL_RATIO = 0.6
N_AIRCRAFT = 3  # the swarm: 1 target + 2 trackers
FRAMES_PER_STEP = 12
WORKERS = 2


def _ceiling_process(steps: int, start: Any, out: Any) -> None:
    """One worker's share of the ceiling: step the swarm's aircraft in-process (``_report``)."""
    os.environ["OMP_NUM_THREADS"] = "1"
    from bench._rows import quiet_stdout
    from bench.lockstep import _state_keys
    from fdm_server.config import InitialConditions
    from fdm_server.sim import Sim

    with quiet_stdout():  # JSBSim's banner and trim report
        sims = [Sim("c172p", 1.0 / 120.0) for _ in range(N_AIRCRAFT)]
        controls = []
        for sim in sims:
            sim.select_state(_state_keys())
            controls.append(dict(sim.reset(InitialConditions(), 0).controls))
    start.wait()
    t0, c0 = time.perf_counter(), time.process_time()
    for i in range(steps):
        for sim, c in zip(sims, controls, strict=True):
            c["/controls/flight/aileron"] = 0.01 * (i % 7)
            sim.apply_controls(c)
            sim.step(FRAMES_PER_STEP)
            sim.read_state()
    out.put(_report(steps, t0, c0, 0.0))


def _report(steps: int, t0: float, c0: float, servers_s: float) -> dict[str, float]:
    """A process's share of a row: its swarm steps, when it started and ended them (the system-wide
    monotonic clock, comparable across processes), and its and its servers' CPU per swarm step."""
    return {"steps": float(steps), "t0": t0, "t1": time.perf_counter(),
            "process_us": (time.process_time() - c0) / steps * 1e6, "servers_us": servers_s / steps * 1e6}


def _combined_rate(reports: list[dict[str, float]]) -> float:
    """Swarm steps/s of processes that ran together: all their steps over the span from the first
    start to the last end (a process that ends early does not make the others' time count twice)."""
    span = max(r["t1"] for r in reports) - min(r["t0"] for r in reports)
    return sum(r["steps"] for r in reports) / span


def _swarm_env_process(steps: int, seed: int, per_server: int, n_envs: int, start: Any, out: Any) -> None:
    """One worker's share of the env row: ``n_envs`` ``SwarmEnv`` stepped with random actions through
    a worker's view (``agents.rl.a3c.agents_view.worker_view``), as an A3C worker steps them."""
    os.environ["OMP_NUM_THREADS"] = "1"
    from agents.rl.a3c import SwarmSpec, make_swarm_env
    from agents.rl.a3c.agents_view import worker_view

    spec = SwarmSpec(n_trackers=2, episode_s=60.0, aircraft_per_server=per_server)
    from bench._proc import children_cpu_s

    view = worker_view(functools.partial(make_swarm_env, spec=spec), 0, seed, n_envs)
    stepper = _RandomPipeline(view, seed)
    try:
        start.wait()
        t0, c0, s0 = time.perf_counter(), time.process_time(), children_cpu_s(os.getpid())
        done = stepper.run(steps)
        out.put(_report(done, t0, c0, children_cpu_s(os.getpid()) - s0))
    finally:
        stepper.close()


class _RandomPipeline:
    """Random actions on a worker's view in the worker's schedule (``Worker._collect``): each swarm
    is sent its next actions as soon as its states are in, before the next swarm's are read."""

    def __init__(self, view: Any, seed: int) -> None:
        import numpy as np

        self.view, self.rng = view, np.random.default_rng(seed)
        view.reset(seed=seed)
        for part in view.parts:
            part.step_async(self._actions(part))

    def _actions(self, part: Any) -> Any:
        import numpy as np

        return self.rng.uniform(-1, 1, (part.n, part.act_dim)).astype(np.float32)

    def run(self, steps: int) -> int:
        """About ``steps`` swarm steps (a whole number per swarm); returns how many were taken."""
        n = len(self.view.parts)
        for _ in range(steps // n):
            for part in self.view.parts:
                if part.step_wait().episode_over:
                    part.reset()
                part.step_async(self._actions(part))
        return steps // n * n

    def close(self) -> None:
        """Collect the steps in flight, then close the view and its servers (even if collecting
        fails: that error then follows the one that ended the run, which stays in its context)."""
        try:
            for part in self.view.parts:
                part.step_wait()
        finally:
            self.view.close()


def cpu_split(steps: int, n_envs: int, seed: int = 0) -> dict[str, float]:
    """CPU per swarm step (us) of one process stepping ``n_envs`` swarms (3 aircraft on one
    fdm_server each, random actions) and of its servers, and the wall time per swarm step."""
    from agents.rl.a3c import SwarmSpec, make_swarm_env
    from agents.rl.a3c.agents_view import worker_view
    from bench._proc import children_cpu_s

    spec = SwarmSpec(n_trackers=2, episode_s=60.0, aircraft_per_server=N_AIRCRAFT)
    view = worker_view(functools.partial(make_swarm_env, spec=spec), 0, seed, n_envs)
    stepper = _RandomPipeline(view, seed)
    try:
        stepper.run(300)  # past start-up
        c0, s0, w0 = time.process_time(), children_cpu_s(os.getpid()), time.perf_counter()
        done = stepper.run(steps)
        c1, s1, w1 = time.process_time(), children_cpu_s(os.getpid()), time.perf_counter()
    finally:
        stepper.close()
    return {"swarms": n_envs, "process_us": (c1 - c0) / done * 1e6, "servers_us": (s1 - s0) / done * 1e6,
            "wall_us": (w1 - w0) / done * 1e6}


def _two_processes(target: Callable[..., None], *args: Any) -> list[dict[str, float]]:
    """Run ``target(*args, start, out)`` in ``WORKERS`` spawned processes started together; their
    reports (``_report``)."""
    ctx = mp.get_context("spawn")
    start, out = ctx.Barrier(WORKERS), ctx.Queue()
    procs = [ctx.Process(target=target, args=(*args, start, out)) for _ in range(WORKERS)]
    for p in procs:
        p.start()
    try:
        reports: list[dict[str, float]] = []
        deadline = time.monotonic() + 600.0
        while len(reports) < len(procs):
            try:
                reports.append(dict(out.get(timeout=1.0)))
            except queue.Empty:
                failed = [p.exitcode for p in procs if p.exitcode not in (None, 0)]
                if failed:  # its sibling would wait at the barrier for ever
                    raise RuntimeError(f"a bench process exited with code {failed[0]} before reporting") \
                        from None
                if time.monotonic() > deadline:
                    raise TimeoutError("the bench processes did not report within 600 s") from None
        return reports
    finally:
        for p in procs:
            p.join(timeout=30)
            if p.is_alive():
                p.kill()


def ceiling_steps_per_s(steps: int) -> float:
    """The in-process ceiling: two processes stepping 3 aircraft each."""
    return _combined_rate(_two_processes(_ceiling_process, steps))


def swarm_env_steps_per_s(steps: int, seed: int, per_server: int, n_envs: int = 1) -> float:
    """Two processes stepping ``n_envs`` ``SwarmEnv`` each (no learning)."""
    reports = _two_processes(_swarm_env_process, steps // WORKERS, seed, per_server, n_envs)
    return _combined_rate(reports)


def a3c_swarm_steps_per_s(steps: int, seed: int, per_server: int, n_envs: int = 1) -> float:
    """A3C-ICM, 2 workers, each on ``n_envs`` ``SwarmEnv`` (``bench.a3c_throughput``)."""
    from agents.rl.a3c import SwarmSpec, make_swarm_env
    from bench.a3c_throughput import a3c_steps_per_s

    spec = SwarmSpec(n_trackers=2, episode_s=60.0, aircraft_per_server=per_server)
    return a3c_steps_per_s(steps, seed, functools.partial(make_swarm_env, spec=spec), n_envs)


def a3c_cpu_split(steps: int, seed: int = 0, window: tuple[float, float] = (0.25, 0.85)) -> dict[str, float]:
    """CPU per swarm step of an A3C-ICM run (2 workers, one fdm_server per swarm): its worker processes
    (acting, learning and their env's Python), their servers, and the parent (the learner's loop),
    between ``window[0]`` and ``window[1]`` of the step budget (past start-up, before shutdown)."""
    import tempfile
    import threading

    from agents.rl.a3c import Args, Learner, SwarmSpec, make_swarm_env
    from bench._proc import tree_cpu_s

    factory = functools.partial(make_swarm_env, spec=SwarmSpec(n_trackers=2, episode_s=60.0))
    marks: list[tuple[float, dict[str, float]]] = []
    finished = threading.Event()
    with tempfile.TemporaryDirectory(prefix="a3c-split-") as run_dir:
        args = Args(mode="a3c-icm", seed=seed, workers=WORKERS, total_env_steps=steps, run_dir=run_dir,
                    tensorboard=False, checkpoint_every_s=1e9, progress_every_s=0.0)
        learner = Learner(args, factory)
        counter = learner.g.env_steps

        def watch() -> None:
            for fraction in window:
                while counter.value < fraction * steps:
                    if finished.wait(0.02):
                        return
                marks.append((float(counter.value), tree_cpu_s(os.getpid())))

        watcher = threading.Thread(target=watch, daemon=True)
        watcher.start()
        try:
            learner.run()
        finally:
            finished.set()
            watcher.join()
    if len(marks) < 2:
        raise RuntimeError(f"the A3C run ended before {window[1]:.0%} of its {steps} steps")
    (n0, a), (n1, b) = marks
    per_step = {k: (b[k] - a[k]) / (n1 - n0) * 1e6 for k in a}
    return {"workers_us": per_step["children"], "servers_us": per_step["grandchildren"],
            "parent_us": per_step["parent"]}


def training_cpu_split(steps: int, seed: int = 0) -> dict[str, float]:
    """Where a swarm step's CPU goes under the training load (two processes on two cores), in us
    per swarm step: JSBSim alone (the ceiling's processes), ``SwarmEnv`` with random actions (the
    processes, their servers) and A3C-ICM (``a3c_cpu_split``). ``learning_us`` is the A3C workers'
    CPU beyond the random-action processes' (acting, the ICM, the updates); ``bound`` is the
    fraction of the ceiling A3C would reach if its env and servers cost nothing beyond JSBSim."""
    ceiling = _two_processes(_ceiling_process, steps // WORKERS)
    env = _two_processes(_swarm_env_process, steps // WORKERS, seed, N_AIRCRAFT, 1)
    a3c = a3c_cpu_split(steps, seed)

    def mean(rows: list[dict[str, float]], key: str) -> float:
        return sum(r[key] for r in rows) / len(rows)

    jsbsim, learning = mean(ceiling, "process_us"), a3c["workers_us"] - mean(env, "process_us")
    return {"jsbsim_us": jsbsim, "env_process_us": mean(env, "process_us"),
            "env_servers_us": mean(env, "servers_us"), **{f"a3c_{k}": v for k, v in a3c.items()},
            "learning_us": learning, "bound": jsbsim / (jsbsim + learning)}


def run(steps: int = 12000, repeats: int = 3, seed: int = 0) -> list[dict[str, Any]]:
    """Measure every row; ``[{name, value, unit, baseline, baseline_value, ratio, samples}]``."""
    from bench._rows import interleaved_rows

    cases: dict[str, Callable[[int], float]] = {
        "ceiling: JSBSim in-process": lambda s: ceiling_steps_per_s(steps // WORKERS),
        "swarm env, 2 processes": lambda s: swarm_env_steps_per_s(steps, s, 1),
        "A3C-ICM on the swarm": lambda s: a3c_swarm_steps_per_s(steps, s, 1),
        "swarm env, 3 aircraft/server": lambda s: swarm_env_steps_per_s(steps, s, N_AIRCRAFT),
        "A3C-ICM, 3 aircraft/server": lambda s: a3c_swarm_steps_per_s(steps, s, N_AIRCRAFT),
        "swarm env, 2 swarms/process": lambda s: swarm_env_steps_per_s(steps, s, N_AIRCRAFT, 2),
        "A3C-ICM, 2 swarms/worker": lambda s: a3c_swarm_steps_per_s(steps, s, N_AIRCRAFT, 2),
    }
    return interleaved_rows(cases, repeats, seed, "swarm_steps/s")


def main(argv: list[str] | None = None) -> int:
    """Print the table (or ``--json``)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=12000, help="swarm steps per run (all processes)")
    parser.add_argument("--repeats", type=int, default=3, help="runs per row; the median is reported")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true", help="one JSON document instead of a table")
    parser.add_argument("--cpu-split", action="store_true",
                        help="instead: CPU per swarm step of one process stepping 1 and 2 swarms and of "
                             "its fdm_servers (3000 steps each, --repeats times)")
    parser.add_argument("--training-split", action="store_true",
                        help="instead: CPU per swarm step under the training load (2 processes): JSBSim "
                             "alone, the random-action env and its servers, A3C-ICM's workers and servers, "
                             "and the ratio A3C could reach if the env cost nothing beyond JSBSim")
    opts = parser.parse_args(argv)
    if opts.training_split:
        return _print_training_split(opts.steps, opts.repeats, opts.seed)
    if opts.cpu_split:
        print(f"{'swarms':>6} {'process us':>11} {'servers us':>11} {'wall us':>8}   per swarm step")
        for _ in range(opts.repeats):
            for n_envs in (1, 2):
                r = cpu_split(3000, n_envs, opts.seed)
                print(f"{n_envs:>6} {r['process_us']:>11.0f} {r['servers_us']:>11.0f} {r['wall_us']:>8.0f}")
        print(f"cpus={os.cpu_count()}, load avg {os.getloadavg()[0]:.1f}")
        return 0
    rows = run(opts.steps, opts.repeats, opts.seed)
    if opts.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"{'name':<28} {'swarm steps/s':>14} {'vs ceiling':>11}   samples")
    for row in rows:
        print(f"{row['name']:<28} {row['value']:>14.0f} {row['ratio']:>10.2f}x   {row['samples']}")
    a3c = max(r["ratio"] for r in rows if r["name"].startswith("A3C"))
    print(f"goal: A3C >= {GOAL_RATIO:.1f} of the ceiling: {'met' if a3c >= GOAL_RATIO else 'not met'} "
          f"(best {a3c:.2f}); {opts.steps} steps x {opts.repeats} runs per row, cpus={os.cpu_count()}, "
          f"load avg {os.getloadavg()[0]:.1f}")
    return 0


def _print_training_split(steps: int, repeats: int, seed: int) -> int:
    columns = ("jsbsim_us", "env_process_us", "env_servers_us", "a3c_workers_us", "a3c_servers_us",
               "a3c_parent_us", "learning_us", "bound")
    print("CPU per swarm step, us, 2 processes on 2 cores (bound: the fraction of the ceiling A3C would "
          "reach if its env and servers cost only JSBSim's CPU)")
    print(" ".join(f"{c.removesuffix('_us'):>14}" for c in columns))
    runs = [training_cpu_split(steps, seed + r) for r in range(repeats)]

    def line(r: dict[str, float]) -> str:
        return " ".join(f"{r[c]:>14.0f}" if c != "bound" else f"{r[c]:>14.2f}" for c in columns)

    for r in runs:
        print(line(r))
    print(line({c: statistics.median(r[c] for r in runs) for c in columns}), " median")
    print(f"{steps} swarm steps per run, cpus={os.cpu_count()}, load avg {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
