"""Scripted pilots: the baseline every learner is measured against, and the fallback.

Module boundaries:

* ``guidance`` -- the PID ``Autopilot`` (heading, altitude, speed) and ``FormationGuidance``, the
                  pursuit law that flies a tracker to its slot behind the target (pure).
* ``live``     -- the ``Pilot`` an agent process of ``testbed up`` flies: scripted target and
                  trackers, or policies loaded from policy files (``PolicyTarget``, ``PolicyTracker``).
"""
