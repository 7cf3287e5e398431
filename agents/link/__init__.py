"""The link between an agent and its fdm_servers.

Module boundaries:

* ``aircraft_state``   -- ``AircraftState`` (SI units, built from a state datagram's values) and
                          ``Controls`` (normalised surfaces, to a controls datagram's values).
* ``fdm_client``       -- ``LockstepClient`` (sequence and episode numbers, timeout and resend,
                          reset through the management channel) and the realtime client.
* ``servers``          -- ``start_server``: an fdm_server process on ephemeral loopback ports, its
                          READY line read, stopped with the agent.
* ``process_lifetime`` -- parent-death signals and stop flags for child processes.
"""
