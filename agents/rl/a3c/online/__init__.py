"""Online A3C: the learner process of ``testbed up --learn`` and the tracker side that feeds it.

Module boundaries:

* ``learner`` -- ``python -m agents.rl.a3c.online.learner``: options, start, the process.
* ``model``   -- the global networks, optimisers, SRCW and checkpoints (no sockets).
* ``server``  -- the TCP loop: accept agents, read gradient frames, apply, answer with parameters.
* ``wire``    -- the learner link's frames (sans-IO codec of gradients and parameters).
* ``tracker`` -- ``LearningTracker`` (a pilot that learns while it flies) and ``LearnLink`` (its
                 non-blocking link thread).
"""
