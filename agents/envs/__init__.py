"""Environments over the UDP link: ``TargetEnv`` (Gymnasium), ``SwarmEnv`` (PettingZoo), ``TrackerEnv``.

Module boundaries:

* ``fleet``        -- the link: lockstep fdm_servers started (ephemeral ports) or attached; sends
                      every control, then gathers every state.
* ``observations`` -- observation vectors and action conventions shared by all three (pure).
* ``target_env``   -- one aircraft on a generated course (``TargetEnvConfig``).
* ``swarm_env``    -- target + N trackers as a ``ParallelEnv`` (``SwarmEnvConfig``).
* ``tracker_env``  -- one tracker of a swarm as a Gymnasium env (``TrackerEnvConfig``).
"""

from agents.envs.fleet import Fleet, LinkConfig, StartState
from agents.envs.observations import ActionScales
from agents.envs.swarm_env import SwarmEnv, SwarmEnvConfig
from agents.envs.target_env import TargetEnv, TargetEnvConfig
from agents.envs.tracker_env import TrackerEnv, TrackerEnvConfig

__all__ = [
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
