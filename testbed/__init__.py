"""The ``testbed`` command line: scenarios, supervision, FlightGear viewing, plots.

Module boundaries:

* ``cli``         -- the click group; thin and lazy (torch and jsbsim imported inside commands).
* ``commands``, ``cmd_*`` -- the commands other than ``up`` (fdm, protocol, fg, bench, plot, eval, train),
                     one small module per group; ``evaluate``, ``train_cmd``, ``bench_runner`` do their work.
* ``scenario``    -- scenario files (TOML) -> frozen ``Scenario`` dataclasses, with clear errors.
* ``scenarios/``  -- the built-in scenario(s).
* ``supervisor``  -- start, watch, restart with back-off and stop every process of a run.
* ``agent_proc``  -- the realtime agent processes (target and trackers) that ``testbed up`` starts.
* ``learner``     -- ``testbed up --learn``: the global A3C-ICM-SRCW learner process (TCP server).
                     Its parts: ``learner_model`` (networks, apply, checkpoints), ``learner_server``.
* ``learn_wire``  -- the learner link's frames: gradients, parameters (sans-IO codec).
* ``learn_tracker`` -- the learning tracker pilot and its non-blocking link thread (agent side).
* ``runfolder``   -- flight logs (CSV), resolved scenario, process logs, ``summary.json``.
* ``status``      -- the live status view (rich) and the quiet mode.
* ``fg``          -- FlightGear: headless launch, command lines for viewers, protocol install.
* ``plot``        -- PNG plots of runs and training.
"""
