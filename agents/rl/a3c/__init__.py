"""A3C for the trackers (Mnih et al. 2016) with the ICM (Pathak et al. 2017) and SRCW.

Two learners share one update. Offline, ``train`` starts ``Args.workers`` processes that collect
``t_max``-step rollouts and apply their gradients asynchronously to global networks in shared memory
(``testbed train trackers``). Online, the ``online`` package is the learner of ``testbed up --learn``:
tracker agents fly in realtime and send gradients over TCP to one learner process. Both compute the
loss with ``losses``.

Module boundaries:

* ``args``         -- ``Args``: every setting of a run, documented; ``Mode``.
* ``losses``       -- the update of one rollout: intrinsic reward, actor-critic loss, backward, clip.
* ``worker``       -- ``Worker``: one asynchronous actor-learner (collect, compute the update, apply).
* ``learner``      -- ``Learner``, ``train``, ``train_with_spec``: the parent process of a run (start the
                      workers, log, tune with SRCW, checkpoint, stop).
* ``procs``        -- the spawned worker process: entry point, silent deaths, shutdown.
* ``shared``       -- ``Shared``, the global state every worker receives, and its checkpoints.
* ``agents_view``  -- one worker's environment as N parameter-shared agents (PettingZoo or Gymnasium);
                      several environments of one worker as one view (``Args.envs_per_worker``).
* ``envs``         -- ``SwarmSpec`` and ``make_swarm_env``: the trackers' ``SwarmEnv`` per worker.
* ``messages``     -- typed messages from the workers to the learner; ``WorkerError``.
* ``metrics``      -- TensorBoard scalars and the per-episode metrics SRCW judges.
* ``policy_files`` -- writing and loading tracker policies and warm starts.
* ``online/``      -- the online learner of ``testbed up --learn`` and its tracker side.

The public names below are re-exported here and imported on first use, so that importing a
submodule (the realtime tracker agent imports ``online.tracker``) does not load torch.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from agents.rl.a3c.agents_view import SLOT_DISTANCE_KEYS, AgentsView, EnvFactory, StepResult
    from agents.rl.a3c.args import MODES, Args, Mode
    from agents.rl.a3c.envs import SwarmSpec, make_swarm_env, swarm_config
    from agents.rl.a3c.learner import Learner, train, train_with_spec
    from agents.rl.a3c.losses import actor_critic_loss, intrinsic_reward, update_loss
    from agents.rl.a3c.messages import WorkerError
    from agents.rl.a3c.policy_files import (
        json_safe,
        load_tracker_policy,
        save_tracker_policy,
        save_warm_start,
    )
    from agents.rl.a3c.shared import Shared, TrainResult, build_shared, probe_spaces
    from agents.rl.a3c.worker import Worker

_HOMES = {
    "SLOT_DISTANCE_KEYS": "agents_view", "AgentsView": "agents_view", "EnvFactory": "agents_view",
    "StepResult": "agents_view", "MODES": "args", "Args": "args", "Mode": "args", "SwarmSpec": "envs",
    "make_swarm_env": "envs", "swarm_config": "envs", "Learner": "learner", "train": "learner",
    "train_with_spec": "learner", "actor_critic_loss": "losses", "intrinsic_reward": "losses",
    "update_loss": "losses", "WorkerError": "messages", "json_safe": "policy_files",
    "load_tracker_policy": "policy_files", "save_tracker_policy": "policy_files",
    "save_warm_start": "policy_files", "Shared": "shared", "TrainResult": "shared",
    "build_shared": "shared", "probe_spaces": "shared", "Worker": "worker",
}

__all__ = [
    "MODES", "SLOT_DISTANCE_KEYS", "AgentsView", "Args", "EnvFactory", "Learner", "Mode", "Shared",
    "StepResult", "SwarmSpec", "TrainResult", "Worker", "WorkerError", "actor_critic_loss", "build_shared",
    "intrinsic_reward", "json_safe", "load_tracker_policy", "make_swarm_env", "probe_spaces",
    "save_tracker_policy", "save_warm_start", "swarm_config", "train", "train_with_spec", "update_loss",
]


def __getattr__(name: str) -> Any:
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{home}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_HOMES))
