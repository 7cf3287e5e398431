"""The ``testbed`` command line and the orchestration of a run. Nothing here trains.

Module boundaries, one sub-package per concept:

* ``cli``        -- the click group and one module per command (``up``, ``train``, ``eval``, ``plot``,
                    ``fdm``, ``bench``, ``fg``, ``protocol``); thin and lazy: torch and jsbsim are
                    imported inside commands, the work is done by ``run``, ``fg`` or ``agents``.
* ``run``        -- one run: ``scenario`` (TOML -> frozen dataclasses, clear errors), ``wiring``
                    (ports and command lines of every process), ``supervisor`` (start, watch,
                    restart, stop), ``up`` (the run itself), ``agent_proc`` (the realtime agent
                    processes), ``recorder``, ``standin``, ``status``, ``runfolder``, ``compose``
                    (docker-compose.yml), ``codecs`` (the two wire formats as the processes use
                    them); ``evaluate``, ``plot`` and ``bench_runner`` behind their commands.
* ``fg``         -- FlightGear: headless launcher, the server swap-in, protocol install, viewer
                    command, port rules.
* ``scenarios/`` -- the built-in scenario(s); ``schemas/`` -- JSON schemas of the run folder files.
"""
