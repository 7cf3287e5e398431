"""The protocol package's speed layer, fenced in one place.

Only the lockstep hot path uses it: the generic codec of the testbed's state and controls
protocols (``protocol.generic._binary_fast`` and the optional C module ``generic/_rawcodec.c``) and
the ``AircraftState`` / controls builders in ``agents.link.aircraft_state``, with the controls check
of ``fdm_server.properties``. Everything else is its readable reference path alone.

* ``codegen`` -- :func:`define_function` (the one place that compiles generated source) and
  :func:`layout_twin` (build a frozen slotted instance with plain attribute stores).
* ``native``  -- :func:`optional_c`, the one loader of the optional C modules; ``TESTBED_PURE_PYTHON=1``
  makes it load none.

Other packages reach this through the public :mod:`protocol.codegen`.
"""
