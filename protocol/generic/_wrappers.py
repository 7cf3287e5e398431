"""FlightGear's binary output wrappers (``<wrapper>kiss</wrapper>`` / ``stxetx``).

FlightGear wraps output only; its input never unwraps (``FGSTXETXWrapper::unwrap`` is a no-op and
neither is called). The unwrap functions here are for a receiver of FlightGear's output.
"""

from __future__ import annotations

from protocol.errors import RemoteProtocolError

FEND, FESC, TFEND, TFESC = 0xC0, 0xDB, 0xDC, 0xDD
DLE, STX, ETX = 0x00, 0x02, 0x03


def kiss_wrap(payload: bytes) -> bytes:
    """KISS frame as FGKissWrapper::wrap builds it: C0 00 (command 0), escaped payload, C0."""
    body = payload.replace(b"\xdb", b"\xdb\xdd").replace(b"\xc0", b"\xdb\xdc")
    return b"\xc0\x00" + body + b"\xc0"


def stxetx_wrap(payload: bytes) -> bytes:
    """DLE STX, payload with every DLE (00) doubled, DLE ETX (FGSTXETXWrapper::wrap)."""
    return b"\x00\x02" + payload.replace(b"\x00", b"\x00\x00") + b"\x00\x03"


def kiss_unwrap(frame: bytes) -> bytes:
    """Inverse of :func:`kiss_wrap`; anything else is the peer's fault."""
    if len(frame) < 3 or frame[:2] != b"\xc0\x00" or frame[-1] != FEND:
        raise RemoteProtocolError(f"not a KISS frame (C0 00 … C0): {frame[:8].hex(' ')}…")
    body = frame[2:-1]
    if FEND in body:
        raise RemoteProtocolError("KISS frame holds an unescaped C0 before its end")
    out = bytearray()
    it = iter(body)
    for byte in it:
        if byte != FESC:
            out.append(byte)
            continue
        nxt = next(it, None)
        if nxt == TFEND:
            out.append(FEND)
        elif nxt == TFESC:
            out.append(FESC)
        else:
            raise RemoteProtocolError(f"KISS frame has a bad escape DB {nxt!r}")
    return bytes(out)


def stxetx_unwrap(frame: bytes) -> bytes:
    """Inverse of :func:`stxetx_wrap`; anything else is the peer's fault."""
    if len(frame) < 4 or frame[:2] != b"\x00\x02" or frame[-2:] != b"\x00\x03":
        raise RemoteProtocolError(f"not an STX/ETX frame (00 02 … 00 03): {frame[:8].hex(' ')}…")
    body = frame[2:-2]
    out = bytearray()
    i = 0
    while i < len(body):
        byte = body[i]
        if byte == DLE:
            if i + 1 >= len(body) or body[i + 1] != DLE:
                raise RemoteProtocolError(f"STX/ETX frame has an undoubled 00 at payload byte {i}")
            i += 1
        out.append(byte)
        i += 1
    return bytes(out)


WRAP = {"kiss": kiss_wrap, "stxetx": stxetx_wrap}
UNWRAP = {"kiss": kiss_unwrap, "stxetx": stxetx_unwrap}
