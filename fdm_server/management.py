"""The management channel: one JSON object per UDP datagram, one JSON reply to the sender.

Requests (an ``"id"`` field, any JSON value, is echoed in the reply):

==========================================================  ==========================================
``{"op": "ping"}``                                          ``{"ok": true, "mode", "aircraft", "pid"}``
``{"op": "set_ic", "ic": {lat_deg, lon_deg, alt_ft,``       initial conditions for the next reset
``heading_deg, speed_kt, trim}}`` (any subset)              (lockstep: the next new episode number)
``{"op": "reset", "owner": "host:port"}``                   reset now; reply has ``trimmed``,
                                                            ``trim_error`` and ``controls`` (the
                                                            FlightGear controls the trim found);
                                                            with ``owner``, the aircraft then belongs
                                                            to that controls sender (``"next"``: to
                                                            whoever starts the next episode)
``{"op": "claim", "owner": "host:port"}``                   the aircraft belongs to that controls
                                                            sender (or ``"next"``) from now on
``{"op": "seed", "seed": N}``                               JSBSim random seed for the next reset
``{"op": "set_control_delay", "frames": K}``                lockstep: fly the first K frames of every
                                                            step on the previous controls (0 = off)
``{"op": "pause"}`` / ``{"op": "resume"}``                  stop / restart physics
``{"op": "counters"}`` (``"reset": true`` zeroes them)      every counter (``Counters.to_dict``)
``{"op": "subscribe", "addr": "host:port"}``                add a state destination (default: the
                                                            sender; at most 4 per sender, 64 in
                                                            all); ``"unsubscribe"`` removes it
``{"op": "shutdown"}``                                      reply, then the server exits 0
==========================================================  ==========================================

Requests that change something (every op but ``ping`` and ``counters``) are applied once per
sender and ``id``: a repeat (the client's resend after a lost reply, or a late duplicate) is
answered with the first reply and not applied again (``mgmt_duplicates``), so a late duplicate of a
``reset`` cannot rewind an episode that has started since. Give every request a fresh ``id``
(``LockstepClient`` counts them); requests without one are applied every time.

Failures reply ``{"ok": false, "error": "..."}`` naming what was wrong (counted in
``mgmt_rejected["bad_request"]``). Datagrams from senders that ``--mgmt-allow`` does not allow
(default: loopback only, whatever ``--allow`` says for controls) get no reply and are counted in
``mgmt_rejected["disallowed"]``. Nothing here raises on bad input: numbers JSON cannot echo
(``1e400`` parses as infinity), nesting deeper than ``MAX_DEPTH`` and invalid UTF-8 are refused
before any op runs, and a reply that cannot be encoded is replaced by an error reply without the
request's ``id``.
"""

from __future__ import annotations

import json
import os
from collections import OrderedDict
from collections.abc import Callable
from typing import Any, Literal

from fdm_server.allow import AllowList
from fdm_server.config import Addr, format_addr, parse_addr
from fdm_server.core import ServerCore
from fdm_server.counters import Counters

MAX_REQUEST_BYTES = 8192
MAX_DEPTH = 16
"""Deepest nesting of arrays and objects a request may have (no op needs more than 3)."""

REPLAY_MEMORY = 256
"""Replies to changing requests remembered (by sender and id) to answer their repeats."""
_READ_ONLY = frozenset({"ping", "counters"})

Reply = dict[str, Any]


class BadRequest(Exception):
    """A request that is understood but wrong; the text goes back to the sender."""


class Management:
    """Handles management datagrams for one ``ServerCore``."""

    def __init__(self, core: ServerCore, aircraft: str) -> None:
        self._core = core
        self._aircraft = aircraft
        self.allowed = AllowList(core.config.mgmt_allow)
        """The management allow list (``--mgmt-allow``), independent of the controls' ``--allow``."""
        self._replies: OrderedDict[tuple[Addr, str], bytes] = OrderedDict()
        self._ops: dict[str, Callable[[dict[str, Any], Addr, float], Reply]] = {
            "ping": self._ping,
            "set_ic": self._set_ic,
            "reset": self._reset,
            "claim": self._claim,
            "seed": self._seed,
            "set_control_delay": self._set_control_delay,
            "pause": self._pause,
            "resume": self._resume,
            "counters": self._counters,
            "subscribe": self._subscribe,
            "unsubscribe": self._unsubscribe,
            "shutdown": self._shutdown,
        }

    def handle(self, data: bytes, addr: Addr, now: float) -> bytes | None:
        """Reply bytes for one request datagram (None: drop without reply)."""
        counters = self._core.counters
        counters.mgmt_in += 1
        if not self.allowed(addr[0]):
            counters.mgmt_rejected["disallowed"] += 1
            return None
        sender = (addr[0], addr[1])
        request, reply = self._parse(data)
        key = _replay_key(request, sender)
        if key is not None:
            earlier = self._replies.get(key)
            if earlier is not None:
                counters.mgmt_duplicates += 1
                return earlier
        if request is not None:
            reply = self._dispatch(request, sender, now)
        if not reply.get("ok"):
            counters.mgmt_rejected["bad_request"] += 1
        if isinstance(request, dict) and "id" in request:
            reply["id"] = request["id"]
        try:
            out = json.dumps(reply, separators=(",", ":"), allow_nan=False).encode()
        except (ValueError, TypeError, UnicodeEncodeError) as exc:  # a value the reply cannot carry
            if reply.get("ok"):
                counters.mgmt_rejected["bad_request"] += 1
            fallback = _error(f"the reply cannot be encoded as JSON: {exc}")
            return json.dumps(fallback, separators=(",", ":")).encode()
        if key is not None and reply.get("ok"):
            self._replies[key] = out
            if len(self._replies) > REPLAY_MEMORY:
                self._replies.popitem(last=False)
        return out

    @staticmethod
    def _parse(data: bytes) -> tuple[dict[str, Any] | None, Reply]:
        if len(data) > MAX_REQUEST_BYTES:
            return None, _error(f"request of {len(data)} bytes is longer than {MAX_REQUEST_BYTES}")
        depth = _nesting(data) if data.count(b"[") + data.count(b"{") > MAX_DEPTH else 0
        if depth > MAX_DEPTH:
            return None, _error(f"request nests {depth} levels deep; at most {MAX_DEPTH} are allowed")
        try:
            text = data.decode("utf-8")
            request = json.loads(text, parse_constant=_no_constant, parse_float=_finite_float,
                                 parse_int=_bounded_int)
        except (UnicodeError, ValueError, RecursionError) as exc:
            return None, _error(f"request is not JSON: {exc}")
        if not isinstance(request, dict):
            return None, _error("request must be a JSON object")
        return request, {}

    def _dispatch(self, request: dict[str, Any], addr: Addr, now: float) -> Reply:
        op = request.get("op")
        handler = self._ops.get(op) if isinstance(op, str) else None
        if handler is None:
            return _error(f"unknown op {op!r}; known: {sorted(self._ops)}")
        try:
            return handler(request, addr, now)
        except BadRequest as exc:
            return _error(f"{op}: {exc}")
        except (ValueError, TypeError, KeyError, OverflowError, RecursionError) as exc:
            # A request shape no check above foresaw: an error reply, never the end of the server.
            return _error(f"{op}: cannot serve this request: {type(exc).__name__}: {exc}")

    # --------------------------------------------------------------- ops
    def _ping(self, request: dict[str, Any], addr: Addr, now: float) -> Reply:
        return {"ok": True, "mode": self._core.config.mode, "aircraft": self._aircraft, "pid": os.getpid()}

    def _set_ic(self, request: dict[str, Any], addr: Addr, now: float) -> Reply:
        changes = request.get("ic")
        if not isinstance(changes, dict):
            raise BadRequest('"ic" must be an object like {"lat_deg": 37.6, "alt_ft": 3000}')
        for key, value in changes.items():
            wanted_bool = key == "trim"
            if wanted_bool != isinstance(value, bool) or not isinstance(value, int | float):
                kind = "true or false" if wanted_bool else "a number"
                raise BadRequest(f"ic.{key} = {value!r} must be {kind}")
        try:
            ic = self._core.ic.updated(changes)
        except (ValueError, TypeError) as exc:
            raise BadRequest(str(exc)) from None
        self._core.set_ic(ic)
        return {"ok": True, "ic": ic.to_dict()}

    def _reset(self, request: dict[str, Any], addr: Addr, now: float) -> Reply:
        owner = self._owner(request, required=False)
        report = self._core.reset(now)
        if owner != "unchanged":
            self._core.claim(owner, now)
        return {"ok": True, **report.to_dict(), "ic": self._core.ic.to_dict(), "episode": self._core.episode,
                "owner": _owner_text(self._core.owner)}

    def _claim(self, request: dict[str, Any], addr: Addr, now: float) -> Reply:
        owner = self._owner(request, required=True)
        self._core.claim(None if owner == "unchanged" else owner, now)
        return {"ok": True, "owner": _owner_text(self._core.owner), "episode": self._core.episode}

    def _owner(self, request: dict[str, Any], *, required: bool) -> Addr | None | Literal["unchanged"]:
        """The ``owner`` field: a controls sender, None for ``"next"`` (whoever starts the next
        episode), or "unchanged" when the field is absent and not required."""
        text = request.get("owner")
        if text is None and not required:
            return "unchanged"
        if text == "next":
            return None
        if not isinstance(text, str):
            raise BadRequest(f'"owner" = {text!r} must be the controls sender as "host:port", or "next"')
        try:
            owner = parse_addr(text)
        except ValueError as exc:
            raise BadRequest(str(exc)) from None
        if owner[1] == 0 or not self._core.allowed(owner[0]):
            raise BadRequest(f'"owner" {text!r} is not a controls sender --allow admits')
        return owner

    def _seed(self, request: dict[str, Any], addr: Addr, now: float) -> Reply:
        seed = request.get("seed")
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**31:
            raise BadRequest(f'"seed" = {seed!r} must be a whole number in 0..2147483647')
        self._core.set_seed(seed)
        return {"ok": True, "seed": seed}

    def _set_control_delay(self, request: dict[str, Any], addr: Addr, now: float) -> Reply:
        if self._core.config.mode != "lockstep":
            raise BadRequest("a control delay exists in lockstep mode only (realtime links have their own)")
        try:
            self._core.set_control_delay(request.get("frames"))  # type: ignore[arg-type]
        except ValueError as exc:
            raise BadRequest(str(exc)) from None
        return {"ok": True, "frames": self._core.control_delay_frames}

    def _pause(self, request: dict[str, Any], addr: Addr, now: float) -> Reply:
        self._core.pause()
        return {"ok": True, "paused": True}

    def _resume(self, request: dict[str, Any], addr: Addr, now: float) -> Reply:
        self._core.resume(now)
        return {"ok": True, "paused": False}

    def _counters(self, request: dict[str, Any], addr: Addr, now: float) -> Reply:
        reply: Reply = {"ok": True, **self._core.status()}
        if request.get("reset") is True:
            self._core.counters = Counters()
        return reply

    def _target(self, request: dict[str, Any], addr: Addr) -> Addr:
        text = request.get("addr")
        if text is None:
            return addr
        if not isinstance(text, str):
            raise BadRequest(f'"addr" = {text!r} must be "host:port"')
        try:
            target = parse_addr(text)
        except ValueError as exc:
            raise BadRequest(str(exc)) from None
        if target[1] == 0:
            raise BadRequest(f'"addr" {text!r}: port 0 cannot receive')
        if not self.allowed(target[0]):
            raise BadRequest(f'"addr" {text!r} is not an allowed address')
        return target

    def _subscribe(self, request: dict[str, Any], addr: Addr, now: float) -> Reply:
        target = self._target(request, addr)
        refused = self._core.subscribe(target, addr)
        if refused is not None:
            raise BadRequest(refused)
        return {"ok": True, "addr": format_addr(target), "subscribers": len(self._core.subscribers)}

    def _unsubscribe(self, request: dict[str, Any], addr: Addr, now: float) -> Reply:
        target = self._target(request, addr)
        if not self._core.unsubscribe(target):
            raise BadRequest(f"{format_addr(target)} is not subscribed")
        return {"ok": True, "addr": format_addr(target), "subscribers": len(self._core.subscribers)}

    def _shutdown(self, request: dict[str, Any], addr: Addr, now: float) -> Reply:
        self._core.shutdown_requested = True
        return {"ok": True, "shutdown": True}


def _replay_key(request: dict[str, Any] | None, sender: Addr) -> tuple[Addr, str] | None:
    if request is None or "id" not in request or request.get("op") in _READ_ONLY:
        return None
    return sender, json.dumps(request["id"], sort_keys=True)


def _owner_text(owner: Addr | None) -> str | None:
    return None if owner is None else format_addr(owner)


def _error(text: str) -> Reply:
    return {"ok": False, "error": text}


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not allowed")


def _finite_float(text: str) -> float:
    value = float(text)
    if value - value != 0.0:  # 1e400 and its kin overflow to infinity, which JSON cannot echo
        raise ValueError(f"number {text[:40]} does not fit a double")
    return value


def _bounded_int(text: str) -> int:
    if len(text.lstrip("-")) > 20:  # beyond any count, seed or port; keeps int() cheap
        raise ValueError(f"integer {text[:40]}... has more than 20 digits")
    return int(text)


def _nesting(data: bytes) -> int:
    """Deepest bracket nesting outside strings (a bound on what ``json.loads`` would recurse)."""
    depth = deepest = 0
    in_string = escaped = False
    for byte in data:
        if in_string:
            if escaped:
                escaped = False
            elif byte == 0x5C:  # backslash
                escaped = True
            elif byte == 0x22:
                in_string = False
        elif byte == 0x22:
            in_string = True
        elif byte in (0x5B, 0x7B):
            depth += 1
            deepest = max(deepest, depth)
        elif byte in (0x5D, 0x7D):
            depth -= 1
    return deepest

