"""An A3C worker that returns its gradients instead of applying them (the transport-neutral half).

``agents.rl.a3c.worker.Worker`` collects a rollout, forms the A3C(-ICM) update with
``agents.rl.a3c.losses`` (the one loss of every A3C learner here), clips the gradients and hands
them to the global optimisers. Across machines there is no shared memory, so here the
same ``Worker`` runs against a *mirror* of the global state: the mirror's networks hold the last
parameters the learner sent, and its "optimisers" are ``GradientSink``s that keep the clipped
gradients ``Worker`` hands them. ``GradientWorker.compute`` runs one update of the unchanged worker
loop (sync, collect ``t_max`` steps, the one loss, backward, clip) and returns a ``GradientPacket``
of numpy arrays; ``apply_packet`` applies one to the global ``Shared`` state exactly as the
embedded backend's worker would have (policy gradients, the ICM heads' gradients at the live
``icm_learning_rate``, the ICM encoder's at the live ``curiosity_learning_rate``, then the
observation normaliser's statistics).

The learner does this once per update for every worker, so the wire format keeps its work small:
each optimiser's gradients travel as one flat array (``FlatGrads``; the learner copies it once and
its shared optimiser updates its flat parameter buffer with one kernel per operation), the rollout's
observations as their count, mean and variance (the worker computes them with the normaliser's own
``moments``; the learner only folds them in), and the parameters go back as one array per dtype
(``StatePacker``: one ``torch.cat``, no ``state_dict`` per call).

Nothing here imports Ray: the Ray backend (``agents.rl.a3c.ray_backend``) wraps ``GradientWorker``
in an actor, and the tests compare it with the embedded worker without a cluster.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import threading
import time
import uuid
import weakref
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from agents.rl.a3c.agents_view import EnvFactory, worker_view
from agents.rl.a3c.args import Args, icm_config
from agents.rl.a3c.messages import UpdateReport, WorkerMessage
from agents.rl.a3c.shared import Shared
from agents.rl.a3c.worker import Worker
from agents.rl.icm import ICM, ICMConfig
from agents.rl.networks import ActorCritic, NetworkConfig, ObsNormalizer, bound_log_std_
from agents.rl.srcw import Hyperparams

FlatState = dict[str, np.ndarray]
"""A module's ``state_dict`` as one 1-D numpy array per dtype (``"float32"``, ``"float64"``), the
tensors of that dtype back to back in ``state_dict`` order: what travels from learner to workers."""


class StatePacker:
    """Packs a module's ``state_dict`` into a ``FlatState`` and loads one back, in place.

    The layout is fixed when the packer is made; the module's tensors must be updated in place from
    then on (optimisers, ``load_state_dict`` and the observation normaliser all do), so one
    ``torch.cat`` per dtype makes the snapshot, with no ``state_dict`` built per call.
    """

    def __init__(self, module: torch.nn.Module) -> None:
        items = [(k, v.detach()) for k, v in module.state_dict(keep_vars=True).items()]
        self.keys = [k for k, _ in items]
        self.shapes: dict[str, list[tuple[str, torch.Size]]] = {}
        self._flat: dict[str, list[torch.Tensor]] = {}  # 1-D views of the module's tensors, per dtype
        self._dst: dict[str, list[np.ndarray]] = {}  # numpy views of the same, for loading
        for k, t in items:
            dt = str(t.dtype).removeprefix("torch.")
            self.shapes.setdefault(dt, []).append((k, t.shape))
            self._flat.setdefault(dt, []).append(t.view(-1))
            self._dst.setdefault(dt, []).append(t.numpy().reshape(-1))
        self.sizes = {dt: sum(int(v.numel()) for v in vs) for dt, vs in self._flat.items()}

    def pack(self) -> FlatState:
        """A copy of the module's state now."""
        with torch.no_grad():
            return {dt: torch.cat(vs).numpy() for dt, vs in self._flat.items()}

    def load(self, state: FlatState) -> None:
        """Copy ``state`` (same layout: same module shape) into the module in place; read-only arrays
        are fine (one copy, straight into the module's tensors)."""
        if set(state) != set(self.sizes) or any(np.shape(state[dt]) != (n,) for dt, n in self.sizes.items()):
            got = {dt: np.shape(a) for dt, a in state.items()}
            raise ValueError(f"parameter snapshot has arrays {got}; this network needs "
                             f"{ {dt: (n,) for dt, n in self.sizes.items()} }")
        for dt, dsts in self._dst.items():
            src, offset = state[dt], 0
            for d in dsts:
                np.copyto(d, src[offset:offset + d.size])
                offset += d.size


_packers: weakref.WeakKeyDictionary[torch.nn.Module, StatePacker] = weakref.WeakKeyDictionary()


def packer(module: torch.nn.Module) -> StatePacker:
    """The ``StatePacker`` of ``module`` (made on first use, then reused)."""
    p = _packers.get(module)
    if p is None:
        p = _packers[module] = StatePacker(module)
    return p


@dataclass(frozen=True)
class FlatGrads:
    """One optimiser's gradients as one float32 array: the present ones back to back in parameter order."""

    values: np.ndarray
    present: tuple[bool, ...] | None = None
    """Which parameters have a gradient (None: every one)."""

    @staticmethod
    def of(grads: Sequence[torch.Tensor | None]) -> FlatGrads:
        """Pack ``grads`` (``None``: that parameter has no gradient)."""
        live = [g.detach().reshape(-1) for g in grads if g is not None]
        values = torch.cat(live).numpy() if live else np.zeros(0, np.float32)
        present = None if len(live) == len(grads) else tuple(g is not None for g in grads)
        return FlatGrads(values, present)

    def for_optimiser(self, params: Sequence[torch.Tensor]) -> torch.Tensor | list[torch.Tensor | None]:
        """What ``apply`` takes: one flat tensor when every parameter has a gradient, else a list with
        ``None`` for the missing ones. Read-only arrays (Ray's) are copied once; writable ones are used
        as they are."""
        values = self.values if self.values.flags.writeable else self.values.copy()
        flat = torch.from_numpy(values)
        if self.present is None:
            return flat
        if len(self.present) != len(params):
            raise ValueError(f"gradient packet covers {len(self.present)} parameters, the optimiser "
                             f"has {len(params)}")
        out: list[torch.Tensor | None] = []
        offset = 0
        for p, has in zip(params, self.present, strict=True):
            if has:
                out.append(flat[offset:offset + p.numel()].view(p.shape))
                offset += p.numel()
            else:
                out.append(None)
        if offset != flat.numel():
            raise ValueError(f"gradient packet holds {flat.numel()} values, its parameters {offset}")
        return out


@dataclass(frozen=True)
class Task:
    """What the learner sends a worker for one update: fresh parameters and the live settings."""

    policy: FlatState
    icm: FlatState | None
    hyper: Hyperparams
    updates: int
    """The global optimiser's step count (the critic warm-up reads it)."""
    env_steps: int
    """Global environment steps when the task was sent (episode reports count on from it)."""
    elapsed_s: float = 0.0
    """The learner's run clock when the task was sent: ``Args.lr_anneal``'s time budget reads it, so
    a restarted worker anneals on from where the run is, not from its own start."""


@dataclass(frozen=True)
class GradientPacket:
    """One update's result: clipped gradients (None: not finite, not applied) and the reports."""

    worker_id: int
    incarnation: str
    """Unique per start of the worker: a change means the worker was restarted."""
    node_id: str
    pid: int
    env_steps: int
    """Environment steps this rollout took."""
    policy_grads: FlatGrads | None
    icm_grads: FlatGrads | None
    """The ICM's forward and inverse heads."""
    icm_lr: float | None
    curiosity_grads: FlatGrads | None
    """The ICM's feature encoder."""
    curiosity_lr: float | None
    obs_moments: tuple[float, np.ndarray, np.ndarray] | None
    """Count, mean and variance of the rollout's active observations (``ObsNormalizer.moments``),
    for the global normaliser to fold in (None when it is frozen)."""
    messages: list[WorkerMessage] = field(default_factory=list)
    """The ``UpdateReport`` of this update and any ``EpisodeReport``s, in order."""
    policy_lr: float | None = None
    """The actor-critic's learning rate the worker computed for this update
    (``Args.policy_learning_rate``) and reported; the learner applies this one."""

    @property
    def nbytes(self) -> int:
        """Bytes of array payload (gradients and observation moments)."""
        grads = (self.policy_grads, self.icm_grads, self.curiosity_grads)
        obs = self.obs_moments[1].nbytes + self.obs_moments[2].nbytes if self.obs_moments is not None else 0
        return sum(g.values.nbytes for g in grads if g is not None) + obs


class GradientSink:
    """Stands in for a shared optimiser inside a remote worker: keeps what ``Worker`` hands ``apply``."""

    def __init__(self) -> None:
        self.steps = 0
        self.lock = contextlib.nullcontext()
        self.grads: FlatGrads | None = None
        self.lr: float | None = None

    def apply(self, grads: list[torch.Tensor | None], lr: float | None = None) -> int:
        """Record (a flat copy of) the clipped gradients; the learner applies them."""
        self.grads = FlatGrads.of(grads)
        self.lr = lr
        return self.steps


class _Counter:
    """The part of ``multiprocessing.Value`` the worker loop uses (one process, no lock needed)."""

    def __init__(self) -> None:
        self.value = 0

    def get_lock(self) -> contextlib.nullcontext[None]:
        return contextlib.nullcontext()


class _Hyper:
    """The part of ``SharedHyperparams`` the worker loop uses."""

    def __init__(self, hp: Hyperparams) -> None:
        self.hp = hp

    def read(self) -> Hyperparams:
        return self.hp

    def write(self, hp: Hyperparams) -> None:
        self.hp = hp


class _Messages:
    """The worker's message queue, as a list drained after every update."""

    def __init__(self) -> None:
        self.items: list[WorkerMessage] = []

    def put(self, msg: WorkerMessage) -> None:
        self.items.append(msg)

    def drain(self) -> list[WorkerMessage]:
        out, self.items = self.items, []
        return out


class GradientWorker:
    """``Worker`` (the embedded backend's loop, unchanged) over a mirror of the global state."""

    def __init__(self, worker_id: int, args: Args, env_factory: EnvFactory, node_id: str = "local",
                 icm: ICMConfig | None = None) -> None:
        """``icm``: the global ICM's shape (its ``feature_dim`` may be SRCW's draw); default: the one
        ``build_shared`` makes from ``args.hyper``."""
        seed = args.seed * 1000 + worker_id
        os.environ["OMP_NUM_THREADS"] = "1"
        torch.set_num_threads(1)
        torch.manual_seed(seed)  # as the embedded backend's worker_main does
        self.id, self.args, self.node_id = worker_id, args, node_id
        self.incarnation = uuid.uuid4().hex
        self.view = worker_view(env_factory, worker_id, seed, args.envs_per_worker)
        cfg = NetworkConfig(self.view.obs_dim, self.view.act_dim, tuple(args.hidden), args.log_std_init)
        icm_shape = icm if icm is not None else icm_config(args, args.hyper)
        icm_net = None if args.mode == "a3c" else ICM(self.view.obs_dim, self.view.act_dim, icm_shape)
        icm_sink = GradientSink() if icm_net is not None else None
        curiosity_sink = GradientSink() if icm_net is not None else None
        hyper: Any = _Hyper(args.hyper)  # the read/write part of SharedHyperparams, in one process
        self.mirror = Shared(ActorCritic(cfg), icm_net, GradientSink(), icm_sink, curiosity_sink, hyper,
                             _Counter(), threading.Event(), threading.Event())
        self.out = _Messages()
        self.worker = Worker(worker_id, args, self.view, self.mirror, self.out)

    @property
    def n_agents(self) -> int:
        """Agents in this worker's environment."""
        return self.view.n

    def compute(self, task: Task) -> GradientPacket:
        """One update of the worker loop on ``task``'s parameters; the gradients are returned."""
        g, w = self.mirror, self.worker
        packer(g.policy).load(task.policy)
        if g.icm is not None and task.icm is not None:
            packer(g.icm).load(task.icm)
        g.hyper.write(task.hyper)
        policy_sink, icm_sink, curiosity_sink = g.policy_opt, g.icm_opt, g.curiosity_opt
        policy_sink.steps, policy_sink.grads = task.updates, None
        for sink in (icm_sink, curiosity_sink):
            if sink is not None:
                sink.grads, sink.lr = None, None
        g.env_steps.value = task.env_steps
        w._t_run = time.monotonic() - task.elapsed_s  # Args.lr_anneal's clock: the learner's
        steps_before = w.local_steps
        w._sync()
        roll = w._collect(task.hyper.rollout_length)
        w._learn(roll, task.hyper)
        moments = None
        if not self.args.freeze_obs_norm:  # the rows the embedded worker folds in, summarised here
            d = self.view.obs_dim
            rows = roll.storage.obs.reshape(-1, d)[roll.active.reshape(-1)]
            moments = ObsNormalizer.moments(torch.from_numpy(rows), d)
        return GradientPacket(
            self.id, self.incarnation, self.node_id, os.getpid(), w.local_steps - steps_before,
            policy_sink.grads, icm_sink.grads if icm_sink is not None else None,
            icm_sink.lr if icm_sink is not None else None,
            curiosity_sink.grads if curiosity_sink is not None else None,
            curiosity_sink.lr if curiosity_sink is not None else None, moments, self.out.drain(),
            policy_lr=policy_sink.lr)

    def close(self) -> None:
        """Close the environment (and its servers)."""
        self.view.close()


def apply_packet(g: Shared, p: GradientPacket, freeze_obs_norm: bool,
                 log_std_max: float | None = None) -> list[WorkerMessage]:
    """Apply ``p`` to the global state as the embedded worker would (at the rate it computed;
    ``log_std_max``: ``Args.log_std_max``); count its steps; return its messages with the
    ``UpdateReport`` stamped with the global update number and step count."""
    if p.policy_grads is not None:
        g.policy_opt.apply(p.policy_grads.for_optimiser(g.policy_opt.params), lr=p.policy_lr)
        bound_log_std_(g.policy, log_std_max)
    if g.icm_opt is not None and p.icm_grads is not None:
        g.icm_opt.apply(p.icm_grads.for_optimiser(g.icm_opt.params), lr=p.icm_lr)
    if g.curiosity_opt is not None and p.curiosity_grads is not None:
        g.curiosity_opt.apply(p.curiosity_grads.for_optimiser(g.curiosity_opt.params), lr=p.curiosity_lr)
    if not freeze_obs_norm and p.obs_moments is not None:
        with g.policy_opt.lock:
            g.policy.obs_norm.fold(*p.obs_moments)
    with g.env_steps.get_lock():
        g.env_steps.value += p.env_steps
    stamped: list[WorkerMessage] = []
    for m in p.messages:
        if isinstance(m, UpdateReport):
            m = dataclasses.replace(m, update=g.policy_opt.steps, env_steps=int(g.env_steps.value))
        stamped.append(m)
    return stamped


def make_task(g: Shared, elapsed_s: float = 0.0) -> Task:
    """The task a worker gets next: the global networks now, the live hyperparameters, counters and
    the run's clock (``elapsed_s``, seconds since the learner started)."""
    return Task(packer(g.policy).pack(), packer(g.icm).pack() if g.icm is not None else None,
                g.hyper.read(), g.policy_opt.steps, int(g.env_steps.value), elapsed_s)


__all__ = ["FlatGrads", "FlatState", "GradientPacket", "GradientSink", "GradientWorker", "StatePacker",
           "Task", "apply_packet", "make_task", "packer"]
