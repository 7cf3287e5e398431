"""The training runs that made the shipped policies, each a module with ``main(argv)``.

* ``target``   -- A2C for the target on ``TargetEnv``; evaluation against the PID autopilot.
* ``trackers`` -- A3C-ICM-SRCW for the trackers on ``SwarmEnv``; evaluation against the scripted law.
"""
