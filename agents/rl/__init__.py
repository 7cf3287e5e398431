"""The learners and their shared core.

Module boundaries:

* ``rollout``      -- rollout storage, n-step returns and GAE (pure, unit-tested).
* ``networks``     -- the actor-critic (Gaussian policy, observation normaliser) and ``FastActor``.
* ``shared_optim`` -- Adam / RMSprop whose statistics and step count live in shared memory.
* ``checkpoints``  -- atomic save, resume, ``torch.load(weights_only=True)``.
* ``tensorboard``  -- TensorBoard scalars under the paper's and Stable-Baselines3's names, a reader.
* ``a2c``          -- synchronous A2C for the target (``Args`` dataclass, visible loop).
* ``icm``          -- the Intrinsic Curiosity Module (feature encoder, inverse and forward models).
* ``srcw``         -- SRCW, the online hyperparameter tuner.
* ``a3c/``         -- A3C-ICM-SRCW for the trackers, offline (local processes) and online.
* ``recipes/``     -- the training runs that made the shipped policies (``testbed train``).
"""
