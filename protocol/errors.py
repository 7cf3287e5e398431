"""One small error tree for the protocol package: whose fault is it?"""


class ProtocolError(Exception):
    """Base of every error the protocol package raises on purpose."""


class LocalProtocolError(ProtocolError):
    """Our side misused a codec: unknown property, value outside its type, bad protocol file."""


class RemoteProtocolError(ProtocolError):
    """The peer sent junk: short or long datagram, NaN where not allowed, bad magic or version."""
