"""Environments and learners. Agents touch aircraft only through the protocol package over UDP.

Module boundaries:

* ``fdm_client``  -- a client for one fdm_server: lockstep (sequence numbers, timeout and resend,
                     episode reset through the management channel) and realtime (subscribe, latest).
* ``servers``     -- start fdm_server processes on free loopback ports; never orphaned.
* ``geometry``    -- geodetic <-> local NED frames, body frames, formation slots (pure).
* ``course``      -- seeded random courses for the target: heading/altitude/speed schedules with
                     evasive segments (pure).
* ``pilot``       -- the scripted pilot: PID autopilot (heading, altitude, speed) and the
                     pursuit/formation guidance law for trackers (pure).
* ``stabiliser``  -- attitude-command actions -> surface commands, on the agent side.
* ``rewards``     -- tracker rewards (dense, delayed, sparse) and safety penalties (pure).
* ``envs``        -- ``TargetEnv`` (Gymnasium), ``SwarmEnv`` (PettingZoo), ``TrackerEnv``.
* ``rollout``     -- rollout storage, n-step returns and GAE (pure, unit-tested).
* ``networks``    -- actor-critic networks.
* ``a2c``         -- synchronous A2C for the target (``Args`` dataclass, visible loop).
* ``a3c``, ``icm``, ``srcw`` -- asynchronous trackers with curiosity and online tuning.
                     ``a3c`` is the algorithm; beside it ``a3c_swarm_view``, ``a3c_global``,
                     ``a3c_procs``, ``a3c_logging``, ``a3c_env`` and ``policy_io`` (re-exported).
* ``shared_optim`` -- Adam / RMSprop whose statistics *and* step count live in shared memory.
* ``worker_messages`` -- typed dataclass messages between A3C workers and the learner.
* ``checkpoints`` -- atomic save, ``--resume``, ``torch.load(weights_only=True)``.
* ``logging_tb``  -- TensorBoard scalars under the paper's metric names, and a reader.
* ``policies/``   -- the shipped policies (``target_a2c.pt``, ``tracker_a3c.pt``) with their cards,
                     and ``load_target_policy``.
"""
