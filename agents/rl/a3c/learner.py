"""The A3C learner (Mnih et al. 2016) for the trackers, with the ICM and SRCW, over torch.multiprocessing.

``Learner`` is the parent process of a run: it builds the global networks in shared memory
(``agents.rl.a3c.shared``), starts ``Args.workers`` worker processes (``agents.rl.a3c.procs``, each
running an ``agents.rl.a3c.worker.Worker``), reads their messages, logs (``agents.rl.a3c.metrics``),
tunes the hyperparameters with SRCW from the episode reports, checkpoints, and stops the run at the
step budget, the time limit or the first failed worker. ``train`` and ``train_with_spec`` are the
one-call forms.

Process model. Workers are started with the **spawn** method: each is a fresh interpreter, which is
what a process that goes on to start JSBSim servers and open sockets needs (forking a parent that
holds torch's thread pool can deadlock) and what works the same on every OS. A worker that raises
sends ``WorkerFailed`` (its id and traceback); one that dies without a word is noticed by its exit
code. Either way the learner **stops the run cleanly** (signals the others, waits for them to close
their environments, writes a final checkpoint) and ``train`` raises ``WorkerError`` with the report.
We stop rather than restart: a restarted worker would hide a bug in the environment or the maths,
and the checkpoint makes ``--resume`` one command.
"""

from __future__ import annotations

import functools
import logging
import math
import os
import queue as queue_mod
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch
import torch.multiprocessing as mp

from agents.rl.a3c.agents_view import EnvFactory
from agents.rl.a3c.args import Args, fixed_hyper
from agents.rl.a3c.envs import SwarmSpec, make_swarm_env
from agents.rl.a3c.messages import (
    EpisodeReport,
    UpdateReport,
    WorkerError,
    WorkerFailed,
    WorkerFinished,
    WorkerMessage,
    WorkerStarted,
)
from agents.rl.a3c.metrics import A3CMetrics, episode_metrics
from agents.rl.a3c.procs import died_silently, queue_may_hold, stop_workers, worker_main
from agents.rl.a3c.run_summary import WorkerTally, local_node_id, summary, write_summary
from agents.rl.a3c.shared import (
    TrainResult,
    build_shared,
    probe_spaces,
    resume_run,
    save_run,
    scale_value_head,
    warm_start,
)
from agents.rl.run_guard import Stopped, stop_requested
from agents.rl.srcw import make_srcw

__all__ = ["Learner", "train", "train_with_spec"]

log = logging.getLogger(__name__)


class Learner:
    """The parent process: owns the workers, reads their messages, runs SRCW, logs and checkpoints."""

    def __init__(self, args: Args, env_factory: EnvFactory) -> None:
        torch.set_num_threads(1)
        torch.manual_seed(args.seed)
        self.args, self.env_factory = args, env_factory
        obs_dim, act_dim = probe_spaces(env_factory, args.seed)
        with_srcw = args.mode == "a3c-icm-srcw"
        self.srcw = make_srcw(args.srcw, args.seed, args.srcw_thresholds) if with_srcw else None
        initial = self.srcw.current if self.srcw is not None else fixed_hyper(args)
        if self.srcw is not None:
            log.info("SRCW (%s preset) starts from %s", args.srcw, initial.as_dict())
        self.g = build_shared(args, obs_dim, act_dim, initial)
        self.run_dir = Path(args.run_dir)
        self.ckpt_path = self.run_dir / "checkpoint.pt"
        self.result = TrainResult(0, 0, 0.0, initial)
        self._window: list[UpdateReport] = []
        self._failures: list[WorkerFailed] = []
        self._started: set[int] = set()
        self._t_go = math.nan  # when every worker was ready: throughput is measured from here ...
        self._t_end, self._steps_end = math.nan, 0  # ... to the budget reached or the stop (collection_end)
        self._tb: Any = None
        self._metrics = A3CMetrics(None)
        self._start_steps = 0
        self.tallies = {i: WorkerTally(i, local_node_id()) for i in range(args.workers)}
        """Per worker: where it ran and what it did (``summary.json``)."""
        if args.resume:
            self._start_steps = resume_run(self.ckpt_path, self.g, self.srcw)
        elif args.init_policy is not None:
            warm_start(args.init_policy, self.g.policy)
            if args.reward_scale != 1.0:
                scale_value_head(self.g.policy, args.reward_scale)

    def checkpoint(self) -> None:
        """Atomically write networks, optimiser statistics, SRCW state and counters."""
        save_run(self.ckpt_path, self.g, self.srcw, self.args.to_dict())

    # -- the run -------------------------------------------------------------------------------------
    def run(self) -> TrainResult:
        """Train until the step budget or the time limit; raise ``WorkerError`` if a worker failed."""
        ctx = mp.get_context("spawn")
        out = ctx.Queue()
        if self.args.tensorboard:
            from agents.rl.tensorboard import TensorBoardLogger
            self._tb = TensorBoardLogger(self.run_dir / "tb", purge_step=self._start_steps or None)
            self._metrics = A3CMetrics(self._tb)
        os.environ["OMP_NUM_THREADS"] = "1"  # inherited by the spawned interpreters before torch loads
        # each process runs a Worker inside worker_main, which reports start, failure and finish
        procs = [ctx.Process(target=worker_main, args=(i, self.args, self.env_factory, self.g, out),
                             name=f"a3c-worker-{i}", daemon=True) for i in range(self.args.workers)]
        t0 = time.monotonic()
        for p in procs:
            p.start()
        gave_up = False
        try:
            gave_up = self._watch(procs, out, t0)
        finally:
            self._shutdown(procs, out, gave_up)
            self.result.wall_s = time.monotonic() - t0
            self.result.env_steps = int(self.g.env_steps.value)
            self.result.updates = self.g.policy_opt.steps
            self.result.hyper = self.g.hyper.read()
            self.result.env_steps_per_s = self._collection_rate()
            self.checkpoint()
            write_summary(self.run_dir, summary("local", list(self.tallies.values()), self.result.env_steps,
                                                self.result.updates, self.result.wall_s,
                                                self.result.env_steps_per_s))
            if self._tb is not None:
                self._tb.close()
        if self._failures and not stop_requested():
            raise WorkerError(self._failures)
        if stop_requested():
            raise Stopped(self.result.env_steps, str(self.ckpt_path))
        return self.result

    def _watch(self, procs: list[Any], out: Any, t0: float) -> bool:
        """Serve the workers' messages until all have finished (False) or, once the run is stopping,
        until ``stop_grace_s`` has passed with some still running (True: they are stuck)."""
        finished: set[int] = set()
        last_ckpt = last_progress = time.monotonic()
        stopping_since: float | None = None
        while len(finished) < len(procs):
            self._check_stop()
            if self.g.stop.is_set():
                stopping_since = stopping_since or time.monotonic()
                if time.monotonic() - stopping_since > self.args.stop_grace_s:
                    waiting = [p.name for i, p in enumerate(procs) if i not in finished]
                    log.warning("workers %s did not finish within %.0f s of the stop; ending the run",
                                waiting, self.args.stop_grace_s)
                    return True
            try:
                self._handle(out.get(timeout=0.5), finished)
            except queue_mod.Empty:
                pass
            for i, p in enumerate(procs):
                if i not in finished and p.exitcode is not None and not queue_may_hold(out):
                    finished.add(i)
                    if p.exitcode != 0:
                        self._fail(died_silently(i, p.exitcode))
            if time.monotonic() - t0 > self.args.max_seconds:
                self.g.stop.set()
            if time.monotonic() - last_ckpt > self.args.checkpoint_every_s:
                self.checkpoint()
                last_ckpt = time.monotonic()
            every = self.args.progress_every_s
            if every > 0.0 and time.monotonic() - last_progress > every:
                print(self.progress_line(time.monotonic() - t0), flush=True)
                last_progress = time.monotonic()
        return False

    def _check_stop(self) -> None:
        """SIGINT/SIGTERM (``agents.rl.run_guard``) start the clean stop (final checkpoint); a stop
        ends the collecting the throughput counts (the budget's end is stamped by the workers)."""
        if stop_requested():
            self.g.stop.set()
        if self.g.stop.is_set():
            self._collection_ended()

    def _collection_ended(self) -> None:
        """Note (once) that collecting is over here: the stop begun, or (the Ray backend, which counts
        steps as it applies them) the step budget reached."""
        if math.isnan(self._t_end):
            self._t_end, self._steps_end = time.monotonic(), int(self.g.env_steps.value)

    def collection_end(self) -> tuple[float, int]:
        """When collecting ended and the env steps then: the earlier of the budget reached (stamped
        by the worker that counted the step, ``Shared.budget_reached``) and ``_collection_ended``;
        now and the count now if neither happened. The throughput counts up to here, so the
        workers' shutdown (closing their servers) is left out as their start-up is."""
        ends = [(self._t_end, self._steps_end)] if not math.isnan(self._t_end) else []
        reached = self.g.budget_reached
        if reached is not None:
            with self.g.env_steps.get_lock():  # the lock its stamp was written under: both numbers or none
                at, steps = float(reached[0]), float(reached[1])
            if not math.isnan(at):
                ends.append((at, int(steps)))
        return min(ends) if ends else (time.monotonic(), int(self.g.env_steps.value))

    def _collection_rate(self) -> float:
        """Env steps per second from every worker ready to ``collection_end``; nan if the workers
        never all started."""
        end, steps = self.collection_end()
        collecting_s = end - self._t_go
        return (steps - self._start_steps) / collecting_s if collecting_s > 0 else math.nan

    def progress_line(self, elapsed_s: float, recent: int = 10) -> str:
        """One line of progress: env steps and their rate, episodes, the mean slot distance and time
        within 150 m of the last ``recent`` episodes, the live hyperparameters (SRCW's current values
        when it tunes) and the return statistics' spread."""
        steps = int(self.g.env_steps.value)
        rate = (steps - self._start_steps) / elapsed_s if elapsed_s > 0 else math.nan
        eps = self.result.episodes[-recent:]
        dist = sum(e.mean_slot_distance_m for e in eps) / len(eps) if eps else math.nan
        within = sum(e.time_within_150m_frac for e in eps) / len(eps) if eps else math.nan
        hp = self.g.hyper.read()
        hyper = (f"entropy {hp.entropy_coefficient:.3g} clip {hp.gradient_clipping_norm:.3g} "
                 f"rollout {hp.rollout_length}")
        if self.args.lr_anneal:
            hyper += f" lr {self.args.policy_learning_rate(steps, elapsed_s):.2g}"
        if self.args.mode != "a3c":
            hyper += f" icm_beta {hp.icm_beta:.3g} icm_lr {hp.icm_learning_rate:.2g}"
        if self.srcw is not None:
            hyper = f"SRCW {hyper} reward_norm {hp.reward_normalization}"
        line = (f"[{elapsed_s:6.0f} s] env steps {steps} ({rate:.0f}/s), updates {self.g.policy_opt.steps}, "
                f"episodes {len(self.result.episodes)}, last {len(eps)}: slot distance {dist:.0f} m, "
                f"within 150 m {within:.0%}; {hyper}")
        if self.g.return_stats is not None:
            line += f"; return std {self.g.return_stats.std:.3g}"
        return line

    def _fail(self, msg: WorkerFailed) -> None:
        log.error("worker %d failed: %s: %s\n%s", msg.worker_id, msg.exc_type, msg.message, msg.traceback)
        self._failures.append(msg)
        self.g.stop.set()

    def _count(self, u: UpdateReport) -> None:
        t = self.tallies[u.worker_id]
        t.updates += 1
        t.env_steps += self.args.t_max  # every update is one full rollout

    def _handle(self, msg: WorkerMessage, finished: set[int]) -> None:
        if isinstance(msg, UpdateReport):
            self._count(msg)
            self._window.append(msg)
            self._metrics.update(msg)
        elif isinstance(msg, EpisodeReport):
            self._on_episode(msg)
        elif isinstance(msg, WorkerFailed):
            self._fail(msg)
        elif isinstance(msg, WorkerFinished):
            finished.add(msg.worker_id)
        elif isinstance(msg, WorkerStarted):
            log.info("worker %d started (pid %d, %d agents)", msg.worker_id, msg.pid, msg.n_agents)
            self._started.add(msg.worker_id)
            if len(self._started) == self.args.workers:
                self.g.go.set()
                self._t_go = time.monotonic()

    def _on_episode(self, e: EpisodeReport) -> None:
        self.result.episodes.append(e)
        hp = self.g.hyper.read()
        if self.srcw is not None:
            changes = self.srcw.observe(episode_metrics(self._window, e))
            if changes:
                self.g.hyper.write(self.srcw.current)  # the workers read it before their next update
                hp = self.srcw.current
                for c in changes:
                    self.result.srcw_changes.append({**asdict(c), "env_steps": e.env_steps})
                    self._metrics.change(c, e.env_steps, f"worker {e.worker_id} episode")
        self._window.clear()
        self.result.hyper_history.append((e.env_steps, hp.as_dict()))
        self._metrics.episode(e, hp, self.srcw.last if self.srcw is not None else None)

    def _shutdown(self, procs: list[Any], out: Any, gave_up: bool) -> None:
        """Stop every worker; failures and episodes they report while closing still count."""

        def late(msg: WorkerMessage) -> None:
            if isinstance(msg, WorkerFailed):
                self._fail(msg)
            elif isinstance(msg, EpisodeReport):
                self.result.episodes.append(msg)
            elif isinstance(msg, UpdateReport):
                self._count(msg)

        # After the grace the stragglers are stuck: terminate them at once rather than wait again.
        stop_workers(procs, out, self.g.stop, late, timeout_s=1.0 if gave_up else 30.0)


def train(args: Args, env_factory: EnvFactory) -> TrainResult:
    """Run A3C (plain, with ICM, or with ICM and SRCW) as ``args`` says; see the module docstring."""
    return Learner(args, env_factory).run()


def train_with_spec(args: Args, spec: SwarmSpec, factory: Callable[..., Any] = make_swarm_env) -> TrainResult:
    """``train`` on the swarm ``spec`` describes."""
    return train(args, functools.partial(factory, spec=spec))
