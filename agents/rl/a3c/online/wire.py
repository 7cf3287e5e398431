"""The learner link of ``testbed up --learn``: gradient and parameter messages (sans-IO codec).

Transport: **TCP on loopback**, length-prefixed frames. A tracker's gradient message is about
250 kB (actor-critic + ICM, float32), far above a UDP datagram's 65 507-byte limit; over UDP it
would be ~4 chunks, and one lost chunk loses the whole gradient, so we would be rebuilding TCP's
reassembly, retransmission and flow control by hand. TCP gives ordered whole frames, and its
back-pressure (a full send buffer) is exactly the "learner is slow" signal on which an agent drops
its oldest queued gradient. The realtime decision loop never touches the socket (a link thread
does, ``agents.rl.a3c.online.tracker.LearnLink``).

Frame: ``"TBLN"``, version (u8), kind (u8), two zero bytes, payload length (u32, big-endian), then
the payload: a u32 length, a UTF-8 JSON object (the *meta*), and the tensors back to back, raw
little-endian, in the order ``meta["tensors"]`` lists them as ``[name, dtype, shape]``
(dtype ``<f4`` or ``<f8``). Kinds:

* ``HELLO`` (agent -> learner): ``{callsign, pid}``; the learner answers with ``PARAMS``.
* ``GRADS`` (agent -> learner): ``{callsign, version, steps, stats, episode}``, tensors
  ``policy/<param>`` and ``icm/<param>`` (clipped gradients) and ``obs_batch`` (the rollout's
  observations, for the shared observation normaliser). ``version`` is the update count of the
  parameters the gradient was computed on.
* ``PARAMS`` (learner -> agent): ``{version, config, hyper}``, tensors ``policy/<key>`` and
  ``icm/<key>`` (full state dicts).
* ``REJECT`` (learner -> agent): ``{reason, version}``: a message was refused (and logged).

``FrameReader.feed(bytes) -> list[Message]`` raises ``WireError`` on junk; a byte stream cannot be
resynchronised after that, so the peer closes the connection (and keeps serving the others).
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

import numpy as np

from protocol.errors import RemoteProtocolError

MAGIC = b"TBLN"
VERSION = 1
HEADER = struct.Struct("!4sBBxxI")
META_LEN = struct.Struct("!I")
MAX_PAYLOAD = 16 * 1024 * 1024
"""Far above any message of the testbed's networks (~250 kB); a bigger length is junk."""
MAX_META = 1024 * 1024
MAX_TENSORS = 256
DTYPES = ("<f4", "<f8")


class WireError(RemoteProtocolError):
    """The peer sent something that is not a valid learner-link frame (the message says what)."""


class Kind(IntEnum):
    """Message kinds."""

    HELLO = 1
    GRADS = 2
    PARAMS = 3
    REJECT = 4


REQUIRED_META: dict[Kind, dict[str, type | tuple[type, ...]]] = {
    Kind.HELLO: {"callsign": str, "pid": int},
    Kind.GRADS: {"callsign": str, "version": int, "steps": int, "stats": dict},
    Kind.PARAMS: {"version": int, "config": dict, "hyper": dict},
    Kind.REJECT: {"reason": str, "version": int},
}


@dataclass(frozen=True)
class Message:
    """One decoded message: its kind, JSON meta and named arrays."""

    kind: Kind
    meta: dict[str, Any]
    tensors: dict[str, np.ndarray] = field(default_factory=dict)


def encode(kind: Kind, meta: Mapping[str, Any], tensors: Mapping[str, np.ndarray] | None = None) -> bytes:
    """One frame. Arrays are sent as float32 unless they are float64 (the normaliser's statistics)."""
    specs, blobs = [], []
    for name, arr in (tensors or {}).items():
        a = np.asarray(arr)
        dtype = "<f8" if a.dtype == np.float64 else "<f4"
        a = a.astype(dtype, copy=False)  # tobytes() is C order; ascontiguousarray would make 0-d 1-d
        specs.append([name, dtype, list(a.shape)])
        blobs.append(a.tobytes())
    meta_bytes = json.dumps({**meta, "tensors": specs}, allow_nan=True).encode("utf-8")
    payload = b"".join([META_LEN.pack(len(meta_bytes)), meta_bytes, *blobs])
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"learner-link message of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    return HEADER.pack(MAGIC, VERSION, int(kind), len(payload)) + payload


def _check_meta(kind: Kind, meta: Any) -> None:
    if not isinstance(meta, dict):
        raise WireError(f"{kind.name}: meta is not a JSON object")
    for key, typ in REQUIRED_META[kind].items():
        value = meta.get(key)
        if not isinstance(value, typ) or isinstance(value, bool):
            raise WireError(f"{kind.name}: meta[{key!r}] missing or not {getattr(typ, '__name__', typ)}")


def _tensor_specs(kind: Kind, meta: dict[str, Any]) -> list[tuple[str, str, tuple[int, ...], int]]:
    raw = meta.pop("tensors", None)
    if not isinstance(raw, list) or len(raw) > MAX_TENSORS:
        raise WireError(f"{kind.name}: meta['tensors'] must be a list of at most {MAX_TENSORS} entries")
    out, seen = [], set()
    for entry in raw:
        ok = (isinstance(entry, list) and len(entry) == 3 and isinstance(entry[0], str)
              and 0 < len(entry[0]) <= 200 and entry[1] in DTYPES and isinstance(entry[2], list)
              and len(entry[2]) <= 8 and all(isinstance(d, int) and not isinstance(d, bool) and 0 <= d
                                             for d in entry[2]))
        if not ok:
            raise WireError(f"{kind.name}: bad tensor spec {str(entry)[:80]}")
        if entry[0] in seen:
            raise WireError(f"{kind.name}: tensor {entry[0]!r} appears twice")
        seen.add(entry[0])
        shape = tuple(entry[2])
        nbytes = math.prod(shape) * (4 if entry[1] == "<f4" else 8)
        out.append((entry[0], entry[1], shape, nbytes))
    return out


def decode_payload(kind_byte: int, payload: bytes) -> Message:
    """A message from a frame's kind byte and payload; ``WireError`` naming what is wrong."""
    try:
        kind = Kind(kind_byte)
    except ValueError:
        raise WireError(f"unknown message kind {kind_byte}") from None
    if len(payload) < META_LEN.size:
        raise WireError(f"{kind.name}: payload of {len(payload)} bytes has no meta length")
    (meta_len,) = META_LEN.unpack_from(payload)
    if meta_len > min(MAX_META, len(payload) - META_LEN.size):
        raise WireError(f"{kind.name}: meta length {meta_len} does not fit the payload")
    try:
        meta = json.loads(payload[META_LEN.size:META_LEN.size + meta_len].decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise WireError(f"{kind.name}: meta is not UTF-8 JSON: {exc}") from None
    _check_meta(kind, meta)
    specs = _tensor_specs(kind, meta)
    offset = META_LEN.size + meta_len
    expected = offset + sum(s[3] for s in specs)
    if expected != len(payload):
        raise WireError(f"{kind.name}: tensors need {expected - offset} bytes, payload carries "
                        f"{len(payload) - offset}")
    tensors = {}
    for name, dtype, shape, nbytes in specs:
        flat = np.frombuffer(payload, dtype=dtype, count=math.prod(shape), offset=offset)
        tensors[name] = flat.reshape(shape)
        offset += nbytes
    return Message(kind, meta, tensors)


def decode(frame: bytes) -> Message:
    """Decode exactly one whole frame."""
    reader = FrameReader()
    messages = reader.feed(frame)
    if len(messages) != 1 or reader.buffered:
        raise WireError(f"expected one whole frame, got {len(messages)} and {reader.buffered} stray bytes")
    return messages[0]


class FrameReader:
    """Reassembles frames from a byte stream (``feed`` what ``recv`` returned)."""

    def __init__(self) -> None:
        self._buf = bytearray()

    @property
    def buffered(self) -> int:
        """Bytes of an incomplete frame held."""
        return len(self._buf)

    def feed(self, data: bytes) -> list[Message]:
        """Every whole message now available; raises ``WireError`` on a bad header or payload."""
        self._buf += data
        out = []
        while len(self._buf) >= HEADER.size:
            magic, version, kind, length = HEADER.unpack_from(self._buf)
            if magic != MAGIC:
                raise WireError(f"bad magic {bytes(magic)!r} (expected {MAGIC!r}): not a learner-link peer")
            if version != VERSION:
                raise WireError(f"learner-link version {version}, this side speaks {VERSION}")
            if length > MAX_PAYLOAD:
                raise WireError(f"payload length {length} exceeds {MAX_PAYLOAD}")
            if len(self._buf) < HEADER.size + length:
                break
            payload = bytes(self._buf[HEADER.size:HEADER.size + length])
            del self._buf[:HEADER.size + length]
            out.append(decode_payload(kind, payload))
        return out


def hello(callsign: str, pid: int) -> bytes:
    """The first message of an agent on a new connection."""
    return encode(Kind.HELLO, {"callsign": callsign, "pid": pid})


def reject(reason: str, version: int) -> bytes:
    """The learner refuses a message."""
    return encode(Kind.REJECT, {"reason": reason, "version": version})


def prefixed(prefix: str, arrays: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """``{prefix/name: array}``."""
    return {f"{prefix}/{k}": v for k, v in arrays.items()}


def unprefixed(prefix: str, tensors: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The tensors under ``prefix/``, with the prefix removed."""
    cut = len(prefix) + 1
    return {k[cut:]: v for k, v in tensors.items() if k.startswith(prefix + "/")}
