"""FlightGear helpers: headless launch, viewer command lines, protocol-file install.

* ``headless`` -- ``FlightGear``: start a real ``fgfs`` under Xvfb in its own process group with a
                  private ``FG_HOME``, wait until it is ready, read and write properties through its
                  telnet property server, take screenshots, and stop it with no orphans.
* ``ports``    -- free loopback ports (FlightGear multiplayer needs ports below 32768).
* ``command``  -- ``viewer_command(...)``: the exact ``fgfs`` command line for a multiplayer viewer.
* ``install``  -- copy the testbed's protocol files into ``$FG_ROOT/Protocol``.

Nothing here is imported by the protocol package; these are the adapters that own real processes.
"""

from testbed.fg.headless import FlightGear, FlightGearConfig, FlightGearError, FlightGearNotFound

__all__ = ["FlightGear", "FlightGearConfig", "FlightGearError", "FlightGearNotFound"]
