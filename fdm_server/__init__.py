"""One JSBSim flight-dynamics server per aircraft, over FlightGear's generic UDP protocol.

Module boundaries:

* ``properties``  -- the typed catalogue: every FlightGear property on the wire and every JSBSim
                     property it maps to, declared once with unit and bounds, and the mapping
                     FlightGear's own JSBSim interface applies (rudder sign, geodetic latitude...).
* ``config``      -- ``ServerConfig`` and ``InitialConditions``: frozen dataclasses, built once.
* ``sim``         -- the JSBSim wrapper: load model, set initial conditions, trim, step N frames,
                     read the catalogue; JSBSim's ``False`` returns become exceptions.
* ``protocol_files`` -- the two protocol files through ``protocol.generic``, with the server's own
                     strictness on input (short/long/malformed) and start-up checks of every property.
* ``core``        -- sans-IO server core: ``receive_datagram(data, addr, now)`` and
                     ``datagrams_to_send(now)``; lockstep and realtime clocks; counters. No sockets,
                     no clock of its own: tests drive it with a fake clock. The adapter's lockstep
                     path uses ``lockstep_reply``, which returns the reply instead of queuing it;
                     the reply is then written straight from JSBSim's nodes where the C codec is
                     built (``Sim.state_sources`` + ``Direction.bind_sources``).
* ``collaborators`` -- what the core needs of ``protocol_files``, ``sim`` and ``visual``
                     (structural types) and ``Rejected``, the controls decoder's refusal.
* ``allow``       -- ``AllowList``: which sender addresses may talk to the server.
* ``counters``    -- what the core counts (datagrams, rejections by reason, frames, lateness).
* ``visual``      -- realtime viewer outputs: FGNetFDM and multiplayer position messages.
* ``management``  -- the JSON management channel (initial conditions, seed, reset, pause, counters).
* ``udp``         -- the thin socket adapter that owns the sockets and the wall clock.
* ``app``         -- assembles the above from a ``ServerConfig``; start-up errors.
* ``__main__``    -- ``python -m fdm_server`` (also ``testbed fdm``); ``main(argv) -> int``.

The user-facing contract (options, READY line, exit codes, management ops, lockstep scheme) is in
the README's "fdm_server" section.
"""
