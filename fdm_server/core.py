"""The sans-IO server core: datagrams and times in, datagrams out. No sockets, no clock of its own.

The adapter (``udp``) or a test calls, with its own idea of ``now`` (seconds, monotonic):

* ``receive_datagram(data, addr, now)`` for every control datagram;
* ``datagrams_to_send(now)`` after that and whenever ``next_deadline()`` passes: it runs whatever is
  due (realtime physics frames, state ticks, the silence check) and returns ``[(bytes, addr)]``;
* ``next_deadline()``: when to call again at the latest (``None``: only when a datagram arrives).

**Lockstep** (``mode="lockstep"``): the scheme documented in ``protocol/xml/testbed-ctrls.xml``.
A datagram whose episode number differs from the current one resets to the current initial
conditions, then (like a new sequence number) applies its controls, advances exactly
``frames_per_step`` frames and queues one state datagram for the sender, every ``--state-to`` and
every subscriber. A repeated sequence number re-sends the last state datagram to its sender only
(counted in ``duplicates``); a lower one is dropped (``rejected["old"]``), and so is any datagram
of the episode that just ended (a late duplicate must not reset the new episode). While paused, control
datagrams are dropped (``rejected["paused"]``). The very first reset happens at construction; a new
episode right after a reset with nothing flown since does not reset a second time (resets are
deterministic, so the state is the same either way). With a control delay of k frames
(``set_control_delay``, management op ``set_control_delay``; 0 by default) a step first runs k frames
on the previous controls, then applies the new ones for the remaining ``frames_per_step - k``: the
control latency of a real link, inside a deterministic lockstep step (for training policies that
must survive FlightGear's ~1-3 frames of latency).

**Realtime** (``mode="realtime"``): frame k of the current anchor is due at ``anchor + k * dt``, so
the clock does not drift. Each call runs the overdue frames, at most ``max_catchup_frames`` at a
time (I/O is served between chunks, no burst); a backlog longer than ``max_lag_s`` is dropped and
counted (``frames_skipped``, ``stalls``) instead of replayed. Each frame's lateness (``now`` minus
its due time) goes into ``counters.lateness``. The latest control datagram wins; it is applied at the
next frame, and the sequence and episode numbers it carries are echoed from then on (so a state
datagram echoing seq k was computed with controls k). State goes out at ``state_hz`` on its own
drift-free grid to every ``--state-to`` and subscriber; missed ticks are skipped, not sent in a
burst. After ``silence_timeout_s`` without controls the aircraft holds the last controls
(``on_silence="hold"``) or goes to neutral (``"neutral"``: aileron, elevator, rudder and brakes
centred, throttle, mixture, flaps and trims as the last reset set them), counted in
``silence_events``.

**Ownership** (both modes): the aircraft belongs to one controls sender (host, port), its owner.
The first accepted datagram makes its sender the owner; in lockstep, only a datagram that starts a
new episode can do so. Datagrams from anyone else are dropped (``rejected["not_owner"]``) before
they are decoded, and change nothing. A new client takes over a server whose owner has gone in one
of two ways: at once, with the management op ``reset`` or ``claim`` naming its controls address
(``"owner": "host:port"``) or releasing the aircraft to whoever starts the next episode (``"owner":
"next"``; ``LockstepClient.reset`` does this, which works through relays and NAT too), or by
sending after the owner has been silent for ``config.owner_timeout`` (5 s in lockstep, 0.25 s in
realtime, unless set). A lockstep takeover must start a new episode, so it
always begins from a reset. In realtime, FlightGear's FGNetCtrls (``receive_native_ctrls``,
``--native-ctrls-listen``) is one more controls sender under the same rule: whichever input holds
the aircraft keeps it, the two never mix. IPv4-mapped IPv6 senders are the IPv4 address they map.

Sequence and episode numbers must be whole numbers in 0..2^53-1 (``rejected["bad_number"]``): a
larger double cannot be counted past (2^53 + 1 rounds back to 2^53).

Bad input never raises: each rejected datagram is counted by reason (``counters.REJECT_REASONS``)
and changes nothing else.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

from fdm_server import native_ctrls, properties
from fdm_server.allow import AllowList, canonical_host
from fdm_server.collaborators import ControlsWire, Datagram, Rejected, SimLike, StateWire, VisualWire
from fdm_server.config import Addr, InitialConditions, ServerConfig
from fdm_server.counters import Counters
from fdm_server.sim import ResetReport, SimError
from protocol.errors import ProtocolError

_SEQ, _EPISODE = properties.SEQ, properties.EPISODE
MAX_SUBSCRIBERS = 64
MAX_SUBSCRIPTIONS_PER_SENDER = 4
"""Subscriptions one management sender (host, port) may hold, so no one sender takes every slot."""
_PRIMARY = (
    "/controls/flight/aileron",
    "/controls/flight/elevator",
    "/controls/flight/rudder",
    "/controls/gear/brake-left",
    "/controls/gear/brake-right",
    "/controls/gear/brake-parking",
)


class ServerCore:
    """One aircraft's server state machine (see the module docstring)."""

    def __init__(
        self,
        config: ServerConfig,
        sim: SimLike,
        ctrls: ControlsWire,
        state: StateWire,
        now: float,
        visual: VisualWire | None = None,
    ) -> None:
        self.config = config
        self.counters = Counters()
        self.ic = config.ic
        self.seed = config.seed
        self.paused = False
        self.shutdown_requested = False
        self.allowed = AllowList(config.allow)
        self._sim = sim
        # Read only what goes on the wire; the viewer outputs need the whole catalogue.
        sim.select_state(properties.STATE_BY_PATH if visual is not None else state.keys)
        self._ctrls = ctrls
        self._state = state
        # Bound once: the lockstep path calls these on every step.
        self._decode = ctrls.decode
        self._relative = ctrls.relative
        self._bounds = properties.control_bounds(ctrls.bounds)
        self._lockstep_mode = config.mode == "lockstep"
        self._visual = visual
        self._outbox: list[Datagram] = []
        self._subscribers: list[Addr] = []
        self._subscribed_by: dict[Addr, Addr] = {}  # subscriber -> the management sender that added it
        self._controls: dict[str, float] = {}
        self._control_keys: frozenset[str] = frozenset()
        self._controls_check: Callable[[Mapping[str, float]], bool] | None = None
        self._echo = {_SEQ: 0.0, _EPISODE: 0.0}
        self.owner: Addr | None = None
        """The controls sender the aircraft belongs to (None: the next accepted sender)."""
        self._owner_seen = now  # when the owner last sent an accepted datagram
        self._last_owner: Addr | None = None  # the owner before a release (for counting takeovers)
        self._owner_timeout = config.owner_timeout
        # Where the C codec is built and the state file carries both echoed numbers, the lockstep
        # reply is written straight from JSBSim's property nodes, no dict in between (the same
        # bytes: tests/fdm_server/test_core.py). Bound again whenever the sim's reader changed
        # (every reset loads a fresh FGFDMExec).
        self._pack_exact = set(self._echo) <= set(state.keys)
        self._pack_state: Callable[[tuple[float, ...]], bytes] | None = None
        self._pack_generation = -1
        self._read_derived = sim.read_derived
        self._halted = False
        self._pristine = False
        self.control_delay_frames = 0
        """Lockstep: frames of each step flown on the previous controls (``set_control_delay``)."""
        self.last_reset = self._reset_sim()
        # lockstep
        self._episode: float | None = None
        self._retired: float | None = None  # the episode before the current one
        self._last_reply: bytes | None = None
        # realtime
        self._dt = config.dt_s
        self._anchor = now
        self._done = 0
        self._pending: dict[str, float] | None = None
        self._last_control_at = now
        self._silent = False
        self._state_period = 1.0 / config.state_hz
        self._state_anchor = now
        self._state_ticks = 0  # index of the next state tick on the grid state_anchor + k * period
        self._next_state_at = now

    # ----------------------------------------------------------------- input
    def receive_datagram(self, data: bytes, addr: Addr, now: float) -> None:
        """Take one control datagram from ``addr``; never raises for bad input."""
        reply = self._receive(data, addr, now)
        if reply is not None:
            self._outbox.append((reply, (addr[0], addr[1])))

    def lockstep_reply(self, data: bytes, addr: Addr, now: float) -> bytes | None:
        """``receive_datagram``, but a lockstep reply that goes to the sender alone (the usual
        case: no ``--state-to``, no subscriber) is returned for the caller to send to ``addr``
        at once instead of being queued; None when there is no such reply (anything else to
        send is queued for ``datagrams_to_send``, as ever). The adapter's lockstep path."""
        reply = self._receive(data, addr, now)
        if reply is not None:
            self.counters.datagrams_out += 1
        return reply

    def _receive(self, data: bytes, addr: Addr, now: float) -> bytes | None:
        # Runs for every control datagram; in lockstep, on the critical path of every step.
        counters = self.counters
        counters.datagrams_in += 1
        if not self.allowed(addr[0]):
            counters.reject("disallowed")
            return None
        sender = (addr[0], addr[1])
        owner = self.owner
        if sender != owner:
            sender = (canonical_host(addr[0]), addr[1])
            if owner is not None and sender != owner and now - self._owner_seen < self._owner_timeout:
                counters.reject("not_owner")  # before decoding: a stranger's bytes are not even read
                return None
        try:
            values = self._decode(data, {**self._controls, **self._echo} if self._relative else None)
        except Rejected as exc:
            counters.reject(exc.reason)
            return None
        check = self._controls_check
        if check is None:  # compiled once, for the paths this server's controls file carries
            check = self._controls_check = properties.compile_controls_check(list(values), self._bounds)
        if not check(values):  # something non-finite or out of bounds: the full checks
            if not all(map(math.isfinite, values.values())):
                counters.reject("nan")
                return None
            if not properties.lockstep_numbers_valid(values):
                counters.reject("bad_number")
                return None
            values, clamped = properties.clamp_controls(values, self._bounds)
            counters.controls_clamped += clamped
        if self._lockstep_mode:
            return self._lockstep(values, sender, now)
        self._hold_realtime(values, sender, now)
        return None

    def _hold_realtime(self, values: dict[str, float], sender: Addr, now: float) -> None:
        """Realtime: ``values`` from ``sender`` (already checked) are the controls from the next
        frame on; a sender other than the owner takes the aircraft over."""
        if sender != self.owner:
            self._take_over(sender)
        self._owner_seen = now
        self._pending = values
        self._last_control_at = now
        self._silent = False

    def receive_native_ctrls(self, data: bytes, addr: Addr, now: float) -> None:
        """Realtime: take one FGNetCtrls datagram (``--native-ctrls-listen``) from ``addr``.

        The same rules as a generic control datagram (allow list, ownership, non-finite rejected,
        out of range clamped, each counted): its sender is just another controls sender, so
        whichever input holds the aircraft keeps it until it goes silent for ``owner_timeout`` or
        management hands it on. Never raises for bad input."""
        counters = self.counters
        counters.datagrams_in += 1
        counters.native_ctrls_in += 1
        if not self.allowed(addr[0]):
            counters.reject("disallowed")
            return
        sender = (canonical_host(addr[0]), addr[1])
        owner = self.owner
        if owner is not None and sender != owner and now - self._owner_seen < self._owner_timeout:
            counters.reject("not_owner")
            return
        try:
            values = native_ctrls.decode(data)
        except Rejected as exc:
            counters.reject(exc.reason)
            return
        values, clamped = properties.clamp_controls(values, self._bounds)
        counters.controls_clamped += clamped
        self._hold_realtime(values, sender, now)

    def _take_over(self, sender: Addr) -> None:
        if self._last_owner is not None and sender != self._last_owner:
            self.counters.takeovers += 1
        self.owner = self._last_owner = sender

    def _lockstep(self, values: dict[str, float], addr: Addr, now: float) -> bytes | None:
        if self.paused:
            self.counters.reject("paused")
            return None
        episode = values.get(_EPISODE, 0.0)
        seq = values.get(_SEQ, 0.0)
        if episode == self._retired:  # a late datagram of the episode that just ended
            self.counters.reject("old")
            return None
        if addr != self.owner:  # allowed by _receive: no owner yet, or the owner has gone
            if episode == self._episode:  # another client's episode is not continued, only replaced
                self.counters.reject("not_owner")
                return None
            self._take_over(addr)
        self._owner_seen = now
        if episode != self._episode:  # also the very first datagram (self._episode is None)
            if not self._pristine:
                self._reset_sim()
            self._retired, self._episode = self._episode, episode
        elif seq <= self._echo[_SEQ]:  # values are finite here: no NaN comparison
            if seq == self._echo[_SEQ] and self._last_reply is not None:
                self.counters.duplicates += 1
                return self._last_reply  # to its sender only
            self.counters.reject("old")
            return None
        self._echo = {_SEQ: seq, _EPISODE: episode}
        delay = self.control_delay_frames
        if delay:
            self._run_frames(delay)  # still on the previous step's controls
        self._apply(values)
        self._run_frames(self.config.frames_per_step - delay)
        reply = self._last_reply = self._encode_reply()
        self.counters.steps += 1
        if self.config.state_to or self._subscribers:
            self._send(reply, [addr, *self._destinations()])
            return None
        return reply  # the sender alone (the usual case): no destination list to build

    # ---------------------------------------------------------------- output
    def datagrams_to_send(self, now: float) -> list[Datagram]:
        """Run what is due by ``now`` and hand over every queued datagram."""
        if self.config.mode == "realtime":
            self._realtime(now)
        out, self._outbox = self._outbox, []
        self.counters.datagrams_out += len(out)
        return out

    def next_deadline(self) -> float | None:
        """Latest time to call ``datagrams_to_send`` again; None: only when a datagram arrives."""
        if self.config.mode == "lockstep":
            return None
        deadline = self._next_state_at
        if not self.paused and not self._halted:
            deadline = min(deadline, self._anchor + (self._done + 1) * self._dt)
        if not self._silent:
            deadline = min(deadline, self._last_control_at + self.config.silence_timeout_s)
        return deadline

    # -------------------------------------------------------------- realtime
    def _realtime(self, now: float) -> None:
        self._check_silence(now)
        if not self.paused and not self._halted:
            self._advance(now)
        if now >= self._next_state_at:
            self._send_state_tick()
            due = int((now - self._state_anchor) / self._state_period + 1e-6)  # ticks due by now
            self.counters.state_ticks_skipped += due - self._state_ticks
            self._state_ticks = due + 1
            self._next_state_at = self._state_anchor + self._state_ticks * self._state_period

    def _advance(self, now: float) -> None:
        # The epsilon keeps a call made exactly at a frame's due time (anchor + k*dt, computed the
        # same way by next_deadline) from rounding down to k - 1.
        backlog = int((now - self._anchor) / self._dt + 1e-6) - self._done
        if backlog <= 0:
            return
        limit = max(int(self.config.max_lag_s / self._dt), self.config.max_catchup_frames)
        if backlog > limit:
            skipped = backlog - self.config.max_catchup_frames
            self._done += skipped
            self.counters.frames_skipped += skipped
            self.counters.stalls += 1
            backlog -= skipped
        if self._pending is not None:
            pending, self._pending = self._pending, None
            self._echo = {p: pending.get(p, self._echo[p]) for p in properties.LOCKSTEP_PATHS}
            self._apply(pending)
        lateness = self.counters.lateness
        for _ in range(min(backlog, self.config.max_catchup_frames)):
            self._done += 1
            lateness.record(now - (self._anchor + self._done * self._dt))
            self._run_frames(1)
            if self._halted:
                break

    def _check_silence(self, now: float) -> None:
        if self._silent or now - self._last_control_at < self.config.silence_timeout_s:
            return
        self._silent = True
        self.counters.silence_events += 1
        if self.config.on_silence == "neutral":
            self._pending = None
            self._apply(self.neutral_controls())

    def _send_state_tick(self) -> None:
        destinations = self._destinations()
        if not destinations and self._visual is None:
            return
        values = self._state_values()
        if destinations:
            self._send(self._state.encode(values), destinations)
        if self._visual is not None:
            try:
                self._outbox.extend(self._visual.datagrams(values, self._sim.frames * self._dt))
            except ProtocolError:  # e.g. a diverged (NaN) position the viewer formats refuse
                self.counters.visual_errors += 1

    # ------------------------------------------------------------ management
    def set_ic(self, ic: InitialConditions) -> None:
        """Initial conditions for the next reset (episode or ``reset``)."""
        self.ic = ic
        self._pristine = False

    def set_control_delay(self, frames: int) -> None:
        """Lockstep: fly the first ``frames`` frames of every step on the previous controls
        (0 <= frames <= frames_per_step; ValueError otherwise). Kept across resets."""
        limit = self.config.frames_per_step
        if isinstance(frames, bool) or not isinstance(frames, int) or not 0 <= frames <= limit:
            raise ValueError(f"control delay {frames!r} must be a whole number of frames in "
                             f"0..{self.config.frames_per_step} (frames_per_step)")
        self.control_delay_frames = frames

    def set_seed(self, seed: int) -> None:
        """Random seed for the next reset."""
        self.seed = seed
        self._pristine = False

    def reset(self, now: float) -> ResetReport:
        """Reset now to the current initial conditions (realtime: the clock re-anchors at ``now``)."""
        report = self._reset_sim()
        self._last_reply = None
        self._anchor, self._done = now, 0
        self._pending = None
        return report

    def claim(self, owner: Addr | None, now: float) -> None:
        """Hand the aircraft to controls sender ``owner`` (management ``claim``, ``reset``); None:
        to whoever sends the next accepted datagram (in lockstep: the next that starts an episode)."""
        if owner is None:
            self.owner = None
            return
        owner = (canonical_host(owner[0]), owner[1])
        if owner != self.owner:
            self._take_over(owner)
        self._owner_seen = now

    def pause(self) -> None:
        """Stop physics (realtime: state keeps streaming; lockstep: controls are dropped)."""
        self.paused = True

    def resume(self, now: float) -> None:
        """Restart physics; realtime re-anchors so the pause is not replayed."""
        if self.paused:
            self.paused = False
            self._anchor, self._done = now, 0

    def subscribe(self, addr: Addr, sender: Addr | None = None) -> str | None:
        """Add a state destination on behalf of management sender ``sender`` (default: ``addr``);
        None when done (or already subscribed), else why not (the list is full, or the sender
        holds ``MAX_SUBSCRIPTIONS_PER_SENDER`` already)."""
        if addr in self._subscribers:
            return None
        if len(self._subscribers) >= MAX_SUBSCRIBERS:
            return f"the subscriber list is full ({MAX_SUBSCRIBERS})"
        sender = addr if sender is None else sender
        held = sum(1 for by in self._subscribed_by.values() if by == sender)
        if held >= MAX_SUBSCRIPTIONS_PER_SENDER:
            return (f"this sender holds {held} subscriptions already, the most one sender may hold "
                    f"(unsubscribe one first)")
        self._subscribers.append(addr)
        self._subscribed_by[addr] = sender
        return None

    def unsubscribe(self, addr: Addr) -> bool:
        """Remove a state destination; False when it was not subscribed."""
        if addr not in self._subscribers:
            return False
        self._subscribers.remove(addr)
        self._subscribed_by.pop(addr, None)
        return True

    @property
    def episode(self) -> float:
        """Lockstep: the current episode number (0 before the first control datagram)."""
        return self._episode if self._episode is not None else 0.0

    @property
    def subscribers(self) -> tuple[Addr, ...]:
        """Current subscriber addresses."""
        return tuple(self._subscribers)

    def status(self) -> dict[str, object]:
        """Counters plus the server's current situation, for the ``counters`` reply."""
        out = self.counters.to_dict(self._dt)
        out.update(
            mode=self.config.mode,
            paused=self.paused,
            halted=self._halted,
            episode=self._echo[_EPISODE],
            seq=self._echo[_SEQ],
            owner=None if self.owner is None else f"{self.owner[0]}:{self.owner[1]}",
            subscribers=[f"{h}:{p}" for h, p in self._subscribers],
            ic=self.ic.to_dict(),
            seed=self.seed,
            last_reset=self.last_reset.to_dict(),
        )
        return out

    def neutral_controls(self) -> dict[str, float]:
        """The ``on_silence="neutral"`` controls: primary controls centred, the rest as reset set them."""
        neutral = dict(self.last_reset.controls)
        for path in _PRIMARY:
            neutral[path] = properties.CONTROLS_BY_PATH[path].neutral
        return neutral

    # --------------------------------------------------------------- helpers
    def _reset_sim(self) -> ResetReport:
        report = self._sim.reset(self.ic, self.seed)
        self.counters.resets += 1
        self.last_reset = report
        self._controls = dict(report.controls)
        self._control_keys = frozenset(self._controls)
        # Every datagram sets every control the reset set (the shipped file does): no merge needed.
        self._apply_direct = not self._relative and self._control_keys <= self._ctrls.keys
        self._halted = False
        self._pristine = True
        return report

    def _encode_reply(self) -> bytes:
        """This step's state datagram, echoing the lockstep numbers."""
        if self._pack_generation != self._sim.generation:
            self._bind_state_encoder()
        pack = self._pack_state
        if pack is not None:
            try:
                return pack((*self._read_derived(), self._echo[_SEQ], self._echo[_EPISODE]))
            except (TypeError, IndexError):  # a value the C path does not write: the dict path says
                self._pack_state = None
        return self._state.encode(self._state_values())

    def _bind_state_encoder(self) -> None:
        sim = self._sim
        self._pack_generation = sim.generation
        if self._pack_exact:
            sources = sim.state_sources()
            extras = len(sim.read_derived())
            sources.update({_SEQ: extras, _EPISODE: extras + 1})
            try:
                self._pack_state = self._state.bind_sources(sources)
            except KeyError:  # a chunk no source covers: the dict path encodes (and names it)
                self._pack_state = None

    def _apply(self, values: dict[str, float]) -> None:
        if self._apply_direct:  # the sim reads the controls it maps and ignores the other keys
            self._sim.apply_controls(values)
            self._controls = values  # the last applied (no copy: nothing else holds it)
            return
        # Only the controls the reset set are taken (not the lockstep numbers): one C-level
        # update, then the extra keys dropped, costs less than a lookup per control every step.
        controls = self._controls
        controls.update(values)
        pop = controls.pop
        pop(_SEQ, None)
        pop(_EPISODE, None)
        keys = self._control_keys
        if len(controls) != len(keys):  # a control the reset did not set: drop it, as before
            for path in [p for p in controls if p not in keys]:
                del controls[path]
        self._sim.apply_controls(controls)

    def _run_frames(self, frames: int) -> None:
        if self._halted:
            return
        before = self._sim.frames
        try:
            self._sim.step(frames)
        except SimError:
            self.counters.sim_errors += 1
            self._halted = True
        self.counters.frames += self._sim.frames - before
        self._pristine = False

    def _state_values(self) -> dict[str, float]:
        values = self._sim.read_state()
        values.update(self._echo)
        return values


    def _destinations(self) -> list[Addr]:
        return [*self.config.state_to, *self._subscribers]

    def _send(self, data: bytes, destinations: list[Addr]) -> None:
        seen: set[Addr] = set()
        for addr in destinations:
            if addr not in seen:
                seen.add(addr)
                self._outbox.append((data, addr))
