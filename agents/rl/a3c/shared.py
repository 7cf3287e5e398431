"""The global state of an ``agents.rl.a3c.learner`` run and its checkpoints.

``Shared`` is what every spawned worker receives (pickled by the spawn start method, so it lives at
module level here): the global actor-critic and ICM in shared memory, their shared optimisers
(``agents.rl.shared_optim``), the live hyperparameters and the step counter. ``save_run`` /
``resume_run`` write and read it as one ``agents.rl.checkpoints`` file (networks, optimiser moments,
SRCW state, step count); ``warm_start`` loads a policy file written by ``save_warm_start``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
import torch.multiprocessing as mp
from torch import nn

from agents.rl import checkpoints
from agents.rl.a3c.agents_view import AgentsView, EnvFactory
from agents.rl.a3c.args import Args, icm_config
from agents.rl.a3c.messages import EpisodeReport
from agents.rl.icm import ICM
from agents.rl.networks import ActorCritic, NetworkConfig
from agents.rl.return_norm import ReturnStats
from agents.rl.shared_optim import (
    flatten_parameters,
    load_state_tensors,
    make_shared_optimiser,
    state_tensors,
)
from agents.rl.srcw import SRCW, Hyperparams, SharedHyperparams

log = logging.getLogger("agents.rl.a3c.learner")


@dataclass
class Shared:
    """What every worker receives: global networks, shared optimisers, live hyperparameters, counters."""

    policy: ActorCritic
    icm: ICM | None
    policy_opt: Any
    icm_opt: Any
    """Shared Adam over the ICM's forward and inverse models, at Table 1's ``icm_learning_rate``."""
    curiosity_opt: Any
    """Shared Adam over the ICM's feature encoder, at Table 1's ``curiosity_learning_rate``."""
    hyper: SharedHyperparams
    env_steps: Any  # mp.Value('q')
    stop: Any  # mp.Event: the learner ends the run
    go: Any  # mp.Event: every worker is ready; nobody spends the step budget before the others start
    return_stats: ReturnStats | None = None
    """Running spread of the discounted returns (``Args.return_normalization``; None: off)."""
    budget_reached: Any = None
    """mp.Array('d', 2): when (monotonic s) the step that reached ``Args.total_env_steps`` was counted,
    and the count then; nan until then. Stamped by the worker that counted it, under ``env_steps``'s
    lock, so it precedes every worker's shutdown (the throughput counts up to here)."""


@dataclass
class TrainResult:
    """What a finished run reports (also the learning curve for plots)."""

    env_steps: int
    updates: int
    wall_s: float
    hyper: Hyperparams
    episodes: list[EpisodeReport] = field(default_factory=list)
    srcw_changes: list[dict[str, Any]] = field(default_factory=list)
    hyper_history: list[tuple[int, dict[str, float]]] = field(default_factory=list)
    env_steps_per_s: float = 0.0
    """Environment steps per second from the moment every worker was ready (start-up excluded)."""


def probe_spaces(env_factory: EnvFactory, seed: int) -> tuple[int, int]:
    """(obs_dim, act_dim) of the env the factory builds (built once in the learner, then closed)."""
    view = AgentsView(env_factory(-1, seed))
    try:
        return view.obs_dim, view.act_dim
    finally:
        view.close()


def build_shared(args: Args, obs_dim: int, act_dim: int, initial: Hyperparams) -> Shared:
    """Global networks in shared memory, their shared optimisers, live hyperparameters, counters.

    Each optimiser's parameters live in one flat shared buffer (the modules' parameters are views of
    it); buffers such as the observation statistics keep their own storage."""
    ctx = mp.get_context("spawn")
    policy = ActorCritic(NetworkConfig(obs_dim, act_dim, tuple(args.hidden), args.log_std_init))
    policy.share_memory()
    # one contiguous buffer per optimiser: its update is then one kernel per operation (shared_optim)
    flatten_parameters(policy.parameters())
    icm = None if args.mode == "a3c" else ICM(obs_dim, act_dim, icm_config(args, initial))
    icm_opt = curiosity_opt = None
    if icm is not None:
        icm.share_memory()
        groups = icm.parameter_groups()
        for group in groups.values():
            flatten_parameters(group)
        icm_opt = make_shared_optimiser("adam", groups["icm_learning_rate"], initial.icm_learning_rate)
        curiosity_opt = make_shared_optimiser("adam", groups["curiosity_learning_rate"],
                                              initial.curiosity_learning_rate)
    policy_opt = make_shared_optimiser(args.optimiser, policy.parameters(), args.learning_rate,
                                       actor_lr_scales(policy, args.actor_lr_scale))
    return_stats = None
    if args.return_normalization:
        return_stats = ReturnStats()
        return_stats.share_memory()
    return Shared(policy, icm, policy_opt, icm_opt, curiosity_opt, SharedHyperparams(initial),
                  ctx.Value("q", 0), ctx.Event(), ctx.Event(), return_stats,
                  ctx.Array("d", [math.nan, math.nan], lock=False))


def actor_lr_scales(policy: ActorCritic, actor_scale: float) -> list[float]:
    """Learning-rate multiplier per trainable parameter: ``actor_scale`` for the actor and its log-std,
    1 for the critic (same order as ``policy.parameters()``)."""
    return [actor_scale if name.startswith(("actor.", "log_std")) else 1.0
            for name, p in policy.named_parameters() if p.requires_grad]


def scale_value_head(policy: ActorCritic, factor: float) -> None:
    """Multiply the critic's output by ``factor`` exactly (its last layer's weight and bias).

    A warm-start critic was fitted to unscaled returns; with ``Args.reward_scale`` the returns the
    run regresses are ``reward_scale`` times those, so the head is rescaled to match from step one.
    """
    head = policy.critic[-1]
    if not isinstance(head, nn.Linear):
        raise TypeError(f"critic ends in {type(head).__name__}, expected Linear")
    with torch.no_grad():
        head.weight.mul_(factor)
        head.bias.mul_(factor)


def _model(g: Shared) -> nn.Module:
    parts: dict[str, nn.Module] = {"policy": g.policy}
    if g.icm is not None:
        parts["icm"] = g.icm
    if g.return_stats is not None:
        parts["return_stats"] = g.return_stats
    return nn.ModuleDict(parts)


def save_run(path: Path, g: Shared, srcw: SRCW | None, config: dict[str, Any]) -> None:
    """Atomically write networks, optimiser statistics, SRCW state and counters."""
    extra: dict[str, Any] = {"policy_opt": state_tensors(g.policy_opt),
                             "hyper": g.hyper.read().as_dict(),
                             "network": g.policy.config.to_dict()}
    if g.icm_opt is not None:
        extra["icm_opt"] = state_tensors(g.icm_opt)
        extra["curiosity_opt"] = state_tensors(g.curiosity_opt)
    if srcw is not None:
        extra["srcw"] = srcw.state_dict()
    checkpoints.save_checkpoint(path, model=_model(g), optimizer=None,
                                step=int(g.env_steps.value), config=config, extra=extra)


def resume_run(path: Path, g: Shared, srcw: SRCW | None) -> int:
    """Load what ``save_run`` wrote into ``g`` and ``srcw``; returns the step count it resumes at."""
    ck = checkpoints.load_checkpoint(path)
    _model(g).load_state_dict(ck.model_state)
    load_state_tensors(g.policy_opt, ck.extra["policy_opt"])
    if g.icm_opt is not None:
        load_state_tensors(g.icm_opt, ck.extra["icm_opt"])
        load_state_tensors(g.curiosity_opt, ck.extra["curiosity_opt"])
    if srcw is not None and "srcw" in ck.extra:
        srcw.load_state_dict(ck.extra["srcw"])
    g.hyper.write(Hyperparams.from_mapping(ck.extra["hyper"]))
    g.env_steps.value = ck.step
    log.info("resumed from %s at %d environment steps", path, ck.step)
    return ck.step


def warm_start(path: str, policy: ActorCritic) -> None:
    """Load the global actor-critic from a ``save_warm_start`` file with the same network shape."""
    ck = checkpoints.load_checkpoint(path)
    mine = policy.config.to_dict()
    if ck.config.get("network") != mine:
        raise checkpoints.CheckpointError(f"{path}: network {ck.config.get('network')} does not match "
                                          f"this run's {mine}")
    policy.load_state_dict(ck.model_state)
    log.info("warm start: global policy loaded from %s", path)
