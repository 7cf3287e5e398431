"""Generated hot-path functions for the testbed's other packages (the public face of the speed layer).

``agents.link.aircraft_state`` builds ``AircraftState`` and the controls dict with generated
functions, and ``fdm_server.properties`` its controls check: they use these helpers rather than
compiling source text of their own (see ``protocol._speedups``).

* :func:`define_function` -- ``def name(params): body`` compiled with no builtins.
* :func:`layout_twin` -- a method-less twin of a frozen slotted class, for builders that fill an
  instance with plain stores and then give it the real class.
"""

from protocol._speedups.codegen import define_function, layout_twin

__all__ = ["define_function", "layout_twin"]
