"""Everything that flies or learns. Agents touch aircraft only through ``protocol`` over UDP.

Module boundaries, one sub-package per concept:

* ``link``     -- the wire to the servers: ``fdm_client`` (lockstep and realtime clients),
                  ``servers`` (start fdm_server processes on ephemeral loopback ports, never
                  orphaned), ``aircraft_state`` (``AircraftState`` / ``Controls``, built straight
                  from datagrams), ``process_lifetime`` (children die with their parent).
* ``envs``     -- the environments (Gymnasium ``TargetEnv`` / ``TrackerEnv``, PettingZoo
                  ``SwarmEnv``) and what they are made of: fleet, observations, rewards, courses,
                  geometry, stabiliser (all but the fleet pure).
* ``pilots``   -- the scripted pilots: ``guidance`` (PID autopilot, formation guidance law; the
                  baseline and the fallback) and ``live`` (the pilots an agent process of
                  ``testbed up`` flies: scripted or from a policy file).
* ``rl``       -- the learners on one shared, unit-tested core: rollout/GAE, networks, shared
                  optimisers, checkpoints, TensorBoard; ``a2c`` (target), ``icm``, ``srcw``,
                  ``a3c`` (trackers; offline workers and the online learner of ``testbed up
                  --learn``) and ``recipes`` (the runs behind ``testbed train``).
* ``policies`` -- the shipped policy files with their cards, and their loaders.
"""
