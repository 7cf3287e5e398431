"""Environments over the UDP link: ``TargetEnv`` (Gymnasium), ``SwarmEnv`` (PettingZoo), ``TrackerEnv``.

Module boundaries:

* ``fleet``        -- the link: lockstep fdm_servers started (ephemeral ports) or attached; sends
                      every control, then gathers every state.
* ``observations`` -- observation vectors and action conventions shared by all three (pure).
* ``target_env``   -- one aircraft on a generated course (``TargetEnvConfig``).
* ``swarm_env``    -- target + N trackers as a ``ParallelEnv`` (``SwarmEnvConfig``).
* ``tracker_env``  -- one tracker of a swarm as a Gymnasium env (``TrackerEnvConfig``).
* ``swarm_v0``     -- the swarm under PettingZoo's module convention (``parallel_env``, ``env``).
* ``render``       -- what ``render_mode`` draws or sends (top view, FlightGear multiplayer viewer).
* ``vector``       -- ``TargetVectorEnv``: N target envs as one Gymnasium ``VectorEnv`` (split step).

Importing this package registers ``testbed/Target-v0`` and ``testbed/Tracker-v0`` with Gymnasium
(``gymnasium.make("testbed/Target-v0")``; without the import: ``gymnasium.make("agents.envs:testbed/
Target-v0")``). ``make`` passes ``config=``, ``render_mode=`` and ``viewer=`` to the constructor;
``gymnasium.make_vec("testbed/Target-v0", num_envs=N)`` builds a ``TargetVectorEnv``.
"""

import gymnasium

from agents.envs.fleet import Fleet, LinkConfig, StartState
from agents.envs.observations import ActionScales
from agents.envs.swarm_env import SwarmEnv, SwarmEnvConfig
from agents.envs.target_env import TargetEnv, TargetEnvConfig
from agents.envs.tracker_env import TrackerEnv, TrackerEnvConfig

ENV_IDS = {
    "testbed/Target-v0": "agents.envs.target_env:TargetEnv",
    "testbed/Tracker-v0": "agents.envs.tracker_env:TrackerEnv",
}
"""Gymnasium ids and their entry points (the envs end their own episodes: no TimeLimit)."""

VECTOR_ENTRY_POINTS = {"testbed/Target-v0": "agents.envs.vector:TargetVectorEnv"}
"""The ids with a vector env of their own (``gymnasium.make_vec``); the others use Gymnasium's."""

for _env_id, _entry_point in ENV_IDS.items():
    if _env_id not in gymnasium.registry:  # importing twice (e.g. reload) must not warn
        gymnasium.register(id=_env_id, entry_point=_entry_point,
                           vector_entry_point=VECTOR_ENTRY_POINTS.get(_env_id))

__all__ = [
    "ENV_IDS",
    "VECTOR_ENTRY_POINTS",
    "ActionScales",
    "Fleet",
    "LinkConfig",
    "StartState",
    "SwarmEnv",
    "SwarmEnvConfig",
    "TargetEnv",
    "TargetEnvConfig",
    "TrackerEnv",
    "TrackerEnvConfig",
]
