"""A3C-ICM-SRCW on a Ray cluster: the same A3C, with Ray actors for workers (``pip install -e '.[ray]'``).

Every worker is a Ray actor (``WorkerActor``) wrapping ``gradient_worker.GradientWorker``: on the
node Ray placed it, it builds its own environment (for the trackers a ``SwarmEnv`` whose fdm_servers
bind loopback on ephemeral ports there), then runs the embedded backend's worker loop one update at
a time, returning clipped gradients as numpy arrays. The learner (``RayLearner``, in the driver)
holds the global actor-critic and ICM with their optimisers, exactly as ``Learner`` does, and keeps
one update outstanding per worker: ``ray.wait`` returns whichever finishes first, its gradients are
applied, its reports logged and fed to SRCW, and that worker at once gets the fresh parameters for
its next rollout. Workers never wait for each other (asynchronous, as A3C is); as in the embedded
backend a worker's gradients were computed on parameters a few updates old.

Faults. Actors are created with ``max_restarts``: one whose process dies is restarted by Ray (its
``__init__`` builds a fresh environment) and Ray runs the update it had in flight again on the new
process; the learner sees a new incarnation in the packet and counts the restart. One whose
environment raises (its servers were killed, say) is killed by the learner so that Ray restarts it
the same way. Each restart is logged and counted per worker (``summary.json``); a worker that
fails once more after ``max_restarts`` restarts stops the run with ``WorkerError`` (its traceback
in the report), as any worker failure does in the embedded backend. Checkpoints and ``--resume``
are the embedded learner's.

Logs, SRCW and checkpoints come from ``Learner`` itself (this class only replaces its transport),
so TensorBoard tags, the checkpoint format and the hyperparameter schedule are the same.
"""

from __future__ import annotations

import logging
import math
import os
import time
import traceback
from dataclasses import dataclass
from typing import Any

try:
    import ray
    from ray.exceptions import ActorUnavailableError, RayActorError, RayError, RayTaskError
except ImportError:  # the extra is optional; say how to get it in one line
    raise ImportError("the Ray backend needs Ray: pip install -e '.[ray]'") from None

from agents.rl.a3c.agents_view import EnvFactory
from agents.rl.a3c.args import Args
from agents.rl.a3c.gradient_worker import GradientPacket, GradientWorker, Task, apply_packet, make_task
from agents.rl.a3c.learner import Learner
from agents.rl.a3c.messages import EpisodeReport, UpdateReport, WorkerError, WorkerFailed, WorkerMessage
from agents.rl.a3c.metrics import A3CMetrics
from agents.rl.a3c.run_summary import WorkerTally, summary, write_summary
from agents.rl.a3c.shared import TrainResult
from agents.rl.icm import ICMConfig

log = logging.getLogger("agents.rl.a3c.learner")


@dataclass(frozen=True)
class RayOptions:
    """Where and how the workers run."""

    address: str | None = None
    """``None``: start a Ray instance on this machine for the run; ``auto``: join the cluster that
    ``ray start`` made here; ``HOST:PORT``: join that cluster's head. Ignored if Ray is already
    initialised in this process (the caller's connection is used)."""
    max_restarts: int = 3
    """Times a worker is restarted (its process died, or its environment raised) before a further
    failure stops the run."""
    num_cpus_per_worker: float = 1.0
    """CPUs each worker actor reserves (its JSBSim servers run inside that reservation)."""
    spread: bool = True
    """Spread the workers over the nodes (Ray's ``SPREAD`` strategy) rather than packing them."""
    ready_timeout_s: float = 300.0
    """How long the learner waits for every worker to build its environment."""


@dataclass(frozen=True)
class Hello:
    """What a worker actor says when asked where it runs."""

    worker_id: int
    node_id: str
    pid: int
    n_agents: int
    incarnation: str


class WorkerActor:
    """The Ray actor around ``GradientWorker`` (decorated by ``ray.remote`` in ``RayLearner``)."""

    def __init__(self, worker_id: int, args: Args, env_factory: EnvFactory, icm: ICMConfig | None) -> None:
        node = ray.get_runtime_context().get_node_id()
        self.w = GradientWorker(worker_id, args, env_factory, node_id=node, icm=icm)

    def hello(self) -> Hello:
        """Where this worker runs (a fresh incarnation after each restart)."""
        w = self.w
        return Hello(w.id, w.node_id, os.getpid(), w.n_agents, w.incarnation)

    def compute(self, task: Task) -> GradientPacket:
        """One rollout and its gradients."""
        return self.w.compute(task)

    def close(self) -> int:
        """Close the environment and its servers; returns this worker's pid."""
        self.w.close()
        return os.getpid()


class RayLearner(Learner):
    """``Learner`` whose workers are Ray actors (see the module docstring)."""

    def __init__(self, args: Args, env_factory: EnvFactory, options: RayOptions | None = None) -> None:
        super().__init__(args, env_factory)
        self.options = options or RayOptions()
        self.tallies = {i: WorkerTally(i, "") for i in range(args.workers)}
        self._incarnation: dict[int, str] = {}
        self.pids: dict[int, int] = {}
        """Each worker's current process id (as its last packet said)."""
        self._restarting: set[int] = set()  # failed, restart counted, new incarnation not yet seen
        self._actors: list[Any] = []

    # -- connecting -----------------------------------------------------------------------------------
    def _connect(self) -> bool:
        """Initialise Ray unless the caller did; True when this run owns the Ray instance."""
        if ray.is_initialized():
            return False
        if self.options.address is None:
            need = math.ceil(self.args.workers * self.options.num_cpus_per_worker)
            ray.init(num_cpus=max(os.cpu_count() or 1, need), include_dashboard=False,
                     log_to_driver=False)
        else:
            ray.init(address=self.options.address, log_to_driver=False)
        return True

    def _start_actors(self) -> None:
        o = self.options
        remote_cls = ray.remote(WorkerActor).options(
            num_cpus=o.num_cpus_per_worker, max_restarts=o.max_restarts, max_task_retries=-1,
            scheduling_strategy="SPREAD" if o.spread else "DEFAULT")
        icm = self.g.icm.config if self.g.icm is not None else None
        self._actors = [remote_cls.remote(i, self.args, self.env_factory, icm)
                        for i in range(self.args.workers)]
        hellos: list[Hello] = ray.get([a.hello.remote() for a in self._actors], timeout=o.ready_timeout_s)
        for h in hellos:
            self._seen(h.worker_id, h.incarnation, h.node_id, h.pid)
            log.info("worker %d started on node %s (pid %d, %d agents)", h.worker_id, h.node_id, h.pid,
                     h.n_agents)
            self._event(f"worker {h.worker_id} started on node {h.node_id} (pid {h.pid})")

    def _seen(self, i: int, incarnation: str, node_id: str, pid: int) -> None:
        """Note where worker ``i`` runs; a new incarnation after the first is a restart."""
        t = self.tallies[i]
        old = self._incarnation.get(i)
        if old is not None and old != incarnation:
            if i in self._restarting:  # counted when it failed
                self._restarting.discard(i)
            else:  # died between two updates, unseen
                t.restarts += 1
            log.warning("worker %d is back on node %s, pid %d (restart %d)", i, node_id, pid, t.restarts)
            self._event(f"worker {i} is back on node {node_id}, pid {pid} (restart {t.restarts})")
        self._incarnation[i] = incarnation
        self.pids[i] = pid
        t.node_id = node_id

    # -- the run --------------------------------------------------------------------------------------
    def run(self) -> TrainResult:
        """Train until the step budget or the time limit; raise ``WorkerError`` if a worker failed."""
        owns_ray = self._connect()
        if self.args.tensorboard:
            from agents.rl.tensorboard import TensorBoardLogger
            self._tb = TensorBoardLogger(self.run_dir / "tb", purge_step=self._start_steps or None)
            self._metrics = A3CMetrics(self._tb)
        t0 = time.monotonic()
        try:
            self._start_actors()
            self._t_go = time.monotonic()
            self._serve(t0)
        finally:
            self._stop_actors()
            self.result.wall_s = time.monotonic() - t0
            self.result.env_steps = int(self.g.env_steps.value)
            self.result.updates = self.g.policy_opt.steps
            self.result.hyper = self.g.hyper.read()
            self.result.env_steps_per_s = self._collection_rate()
            self.checkpoint()
            write_summary(self.run_dir, summary("ray", list(self.tallies.values()), self.result.env_steps,
                                                self.result.updates, self.result.wall_s,
                                                self.result.env_steps_per_s))
            if self._tb is not None:
                self._tb.close()
            if owns_ray:
                ray.shutdown()
        if self._failures:
            raise WorkerError(self._failures)
        return self.result

    def _done(self, t0: float) -> bool:
        return (self.g.stop.is_set() or self.g.env_steps.value >= self.args.total_env_steps
                or time.monotonic() - t0 > self.args.max_seconds)

    def _serve(self, t0: float) -> None:
        """Keep one update in flight per worker; apply each as it arrives; stop on budget or failure.

        After a worker fails the learner asks it ``hello`` (not for an update) until a new
        incarnation answers: a call sent before Ray's kill took effect would otherwise reach the old
        process and be counted as a second failure."""
        pending: dict[Any, tuple[int, str]] = {}

        def submit(i: int) -> None:
            pending[self._actors[i].compute.remote(make_task(self.g, time.monotonic() - t0))] = (i, "compute")

        def ask_hello(i: int) -> None:
            pending[self._actors[i].hello.remote()] = (i, "hello")

        for i in range(self.args.workers):
            submit(i)
        last_ckpt = last_progress = time.monotonic()
        stopping_since: float | None = None
        while pending:
            if stopping_since is None and self._done(t0):
                stopping_since = time.monotonic()
                self._collection_ended()
            if stopping_since is not None and time.monotonic() - stopping_since > self.args.stop_grace_s:
                log.warning("workers %s did not return within %.0f s of the stop; ending the run",
                            sorted(i for i, _ in pending.values()), self.args.stop_grace_s)
                return
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
            for ref in ready:
                i, call = pending.pop(ref)
                following = self._next_call(i, call, ref)
                if following is not None and not self._done(t0):
                    (ask_hello if following == "hello" else submit)(i)
            if time.monotonic() - last_ckpt > self.args.checkpoint_every_s:
                self.checkpoint()
                last_ckpt = time.monotonic()
            every = self.args.progress_every_s
            if every > 0.0 and time.monotonic() - last_progress > every:
                print(self.progress_line(time.monotonic() - t0), flush=True)
                last_progress = time.monotonic()

    def _next_call(self, i: int, call: str, ref: Any) -> str | None:
        """Handle worker ``i``'s finished ``call``; the call to send it next (None: none)."""
        if call == "hello":
            return {"again": "hello", "back": "compute"}.get(self._receive_hello(i, ref))
        return {"restarting": "hello", "applied": "compute"}.get(self._receive(i, ref))

    def _receive(self, i: int, ref: Any) -> str:
        """Apply worker ``i``'s finished update: ``applied``, ``restarting`` (it failed and Ray is
        starting it again) or ``given_up``."""
        try:
            packet: GradientPacket = ray.get(ref)
        except ActorUnavailableError:  # restarting (Ray retries the call on the new process): ask again
            time.sleep(0.1)
            return "applied"
        except RayActorError as exc:  # dead for good: Ray used up max_restarts
            self._fail(WorkerFailed(i, "ActorDied", f"worker {i} is dead after {self.options.max_restarts} "
                                    "restarts", "".join(traceback.format_exception(exc))))
            return "given_up"
        except RayTaskError as exc:  # its environment or loop raised: restart it with a fresh env
            kind = type(exc.cause).__name__ if exc.cause else "RayTaskError"
            return "restarting" if self._failed(i, kind, exc) else "given_up"
        self._seen(i, packet.incarnation, packet.node_id, packet.pid)
        t = self.tallies[i]
        t.env_steps += packet.env_steps
        if packet.policy_grads is not None:
            t.updates += 1
        for msg in apply_packet(self.g, packet, self.args.freeze_obs_norm, self.args.log_std_max):
            self._on_message(msg)
        return "applied"

    def _receive_hello(self, i: int, ref: Any) -> str:
        """Worker ``i``'s answer while it restarts: ``back`` (a new incarnation), ``again`` (still the
        old one, or not up yet) or ``given_up``."""
        try:
            h: Hello = ray.get(ref)
        except ActorUnavailableError:
            time.sleep(0.1)
            return "again"
        except RayActorError as exc:
            self._fail(WorkerFailed(i, "ActorDied", f"worker {i} is dead after {self.options.max_restarts} "
                                    "restarts", "".join(traceback.format_exception(exc))))
            return "given_up"
        except RayTaskError as exc:  # the new incarnation could not even build its environment
            kind = type(exc.cause).__name__ if exc.cause else "RayTaskError"
            return "again" if self._failed(i, kind, exc) else "given_up"
        if h.incarnation == self._incarnation.get(i):
            time.sleep(0.05)  # Ray's kill has not reached the old process yet
            return "again"
        self._seen(i, h.incarnation, h.node_id, h.pid)
        return "back"

    def _on_message(self, msg: WorkerMessage) -> None:
        if isinstance(msg, UpdateReport):
            self._window.append(msg)
            self._metrics.update(msg)
            if self._tb is not None:
                t = self.tallies[msg.worker_id]
                self._tb.scalars({f"workers/{msg.worker_id}/env_steps": t.env_steps,
                                  f"workers/{msg.worker_id}/restarts": t.restarts}, msg.env_steps)
        elif isinstance(msg, EpisodeReport):
            self._on_episode(msg)

    def _failed(self, i: int, kind: str, exc: BaseException) -> bool:
        """Worker ``i`` raised: have Ray restart it or, once it used up ``max_restarts``, stop the run."""
        cause = getattr(exc, "cause", None) or exc  # a RayTaskError carries the worker's own exception
        log.warning("worker %d failed: %s: %s", i, kind, cause)
        if self.tallies[i].restarts >= self.options.max_restarts:
            self._fail(WorkerFailed(i, kind, f"failed again after {self.tallies[i].restarts} restarts",
                                    "".join(traceback.format_exception(exc))))
            return False
        ray.kill(self._actors[i], no_restart=False)
        if i not in self._restarting:  # Ray is starting it again; one restart however many calls fail
            self._restarting.add(i)
            self.tallies[i].restarts += 1
            self._event(f"worker {i} failed ({kind}); Ray restarts it (restart {self.tallies[i].restarts})")
        return True

    def _event(self, text: str) -> None:
        if self._tb is not None:
            self._tb.text("cluster/events", text)

    def _stop_actors(self) -> None:
        """Close every worker's environment, then end the actors for good."""
        closing = [a.close.remote() for a in self._actors]
        if closing:
            ray.wait(closing, num_returns=len(closing), timeout=30.0)
        for a in self._actors:
            try:
                ray.kill(a, no_restart=True)
            except RayError as exc:  # already gone
                log.debug("killing a worker actor: %s", exc)


def train_on_ray(args: Args, env_factory: EnvFactory, options: RayOptions | None = None) -> TrainResult:
    """``train`` with Ray actors for workers."""
    return RayLearner(args, env_factory, options).run()
