"""FlightGear 2020.3's generic protocol, byte-exact and pure (no sockets, no clocks).

``load(path)`` / ``loads(text)`` read a protocol file into a :class:`Protocol` whose ``output`` and
``input`` are :class:`Direction` objects (or None):

* ``output.encode(values)`` is exactly the datagram FlightGear sends for those property values;
  ``output.decode(data)`` recovers the values from it (inverse factor/offset, footer checked,
  wrapper removed). ``output.preamble`` / ``output.postamble`` are FlightGear's separate
  open/close datagrams (ASCII).
* ``input.decode(data, current)`` is what FlightGear sets from a datagram it reads (forward
  factor/offset, clip, wrap, relative, typed setters, ASCII parse rules); ``input.encode(values)``
  builds a datagram that it reads back as those values; ``input.reader()`` keeps FlightGear's ASCII
  line buffer across datagrams.
* ``layout()`` / ``record_size`` describe the packet; :func:`lint` lists FlightGear's pitfalls.
* Speed is chosen explicitly: ``load(path, speed=...)`` (:data:`Speed`) builds directions on the
  readable ``"reference"`` path, on functions ``"generated"`` from the chunk list, or (the
  default, ``"fastest"``) with the C codec in front where the section is raw and
  :data:`HAS_C_CODEC`; every path gives the same values and errors (the tests compare them).
  ``encoder()`` / ``decoder()`` are the chosen functions, to bind once in a loop.
* For loops that run every lockstep step, where the C codec fronts a section (raw chunks, see
  ``_rawcodec.c``): ``output.bind_sources(sources)`` encodes values read from getters with no
  dict in between, and ``output.tuple_decoder()`` decodes into a tuple in chunk order; both are
  None without the C module, and give what ``encode`` / ``decode`` give.

Values are keyed by each chunk's ``<node>`` text. Our misuse raises ``LocalProtocolError``;
decoding bytes raises nothing but ``RemoteProtocolError``. Every rule cites FlightGear's source
(``src/Network/generic.cxx``) or a [RUN] check in ``shared/reference/flightgear-protocols.md``.
Where FlightGear's C++ is undefined behaviour (``%d`` with a double, an int conversion out of
range) the docstrings say what we do instead; the ``word`` and ``carriagereturn`` quirks are
reproduced, not fixed.
"""

from protocol.errors import LocalProtocolError, RemoteProtocolError
from protocol.generic._ascii import LineReader
from protocol.generic._binary_fast import RawCodec as _RawCodec
from protocol.generic._config import Chunk, ChunkType, FooterKind, Section
from protocol.generic._layout import LayoutEntry
from protocol.generic._lint import LintFinding, lint
from protocol.generic._protocol import Direction, Protocol, Source, Speed, load, loads
from protocol.generic._values import Value

HAS_C_CODEC: bool = _RawCodec is not None
"""True where the C codec is loaded (built, and ``TESTBED_PURE_PYTHON`` unset)."""

__all__ = [
    "Chunk",
    "ChunkType",
    "Direction",
    "FooterKind",
    "HAS_C_CODEC",
    "LayoutEntry",
    "LineReader",
    "LintFinding",
    "LocalProtocolError",
    "Protocol",
    "RemoteProtocolError",
    "Section",
    "Source",
    "Speed",
    "Value",
    "lint",
    "load",
    "loads",
]
