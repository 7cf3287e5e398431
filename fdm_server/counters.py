"""What the server counts: datagrams in and out, rejections by reason, frames, realtime lateness.

Read over the management channel (``{"op": "counters"}``); the reply is ``Counters.to_dict()``.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

REJECT_REASONS = (
    "disallowed", "short", "long", "malformed", "nan", "bad_number", "not_owner", "old", "paused",
)
"""Why a control datagram was dropped:

* ``disallowed`` -- the sender's address is not in ``--allow`` (default: loopback only);
* ``short`` / ``long`` -- a binary datagram shorter / longer than the protocol's record;
* ``malformed`` -- the codec refused it (bad ASCII field, wrong field count, ...);
* ``nan`` -- a value is NaN or infinite;
* ``bad_number`` -- a sequence or episode number that is not a whole number in 0..2^53-1;
* ``not_owner`` -- the aircraft belongs to another controls sender (see ``core``: ownership);
* ``old`` -- lockstep: a sequence number below the last applied one in the same episode;
* ``paused`` -- lockstep: the server is paused (management ``pause``), nothing is applied.
"""


class LatenessStats:
    """Histogram of realtime frame lateness (how long after its due time a frame ran).

    Fixed 50 microsecond bins up to 100 ms plus an overflow bin: constant memory over any run
    length, percentiles exact to one bin.
    """

    BIN_S = 50e-6
    BINS = 2000

    def __init__(self) -> None:
        self._bins = [0] * (self.BINS + 1)
        self.count = 0
        self.max_s = 0.0
        self.sum_s = 0.0

    def record(self, lateness_s: float) -> None:
        """Add one frame's lateness (negative values, frames run early, count as 0)."""
        late = lateness_s if lateness_s > 0.0 else 0.0
        index = int(late / self.BIN_S)
        self._bins[index if index < self.BINS else self.BINS] += 1
        self.count += 1
        self.sum_s += late
        if late > self.max_s:
            self.max_s = late

    def percentile_s(self, q: float) -> float:
        """Upper edge of the bin holding quantile ``q`` (0..1); 0 with no samples."""
        if self.count == 0:
            return 0.0
        rank = q * self.count
        seen = 0
        for index, n in enumerate(self._bins):
            seen += n
            if seen >= rank and n:
                return min((index + 1) * self.BIN_S, self.max_s)
        return self.max_s

    def over_s(self, threshold_s: float) -> int:
        """Frames later than ``threshold_s`` (to one bin)."""
        first = int(threshold_s / self.BIN_S)
        return sum(self._bins[first:])

    def to_dict(self, frame_s: float) -> dict[str, float | int]:
        """Summary in milliseconds; ``late_frames`` are those more than one frame period late."""
        return {
            "frames": self.count,
            "p50_ms": self.percentile_s(0.50) * 1e3,
            "p99_ms": self.percentile_s(0.99) * 1e3,
            "max_ms": self.max_s * 1e3,
            "mean_ms": (self.sum_s / self.count * 1e3) if self.count else 0.0,
            "late_frames": self.over_s(frame_s),
        }


@dataclass
class Counters:
    """Every counter the server keeps (mutable, owned by the core)."""

    datagrams_in: int = 0
    datagrams_out: int = 0
    rejected: Counter[str] = field(default_factory=Counter)
    frames: int = 0
    steps: int = 0
    duplicates: int = 0
    resets: int = 0
    takeovers: int = 0
    """Times the aircraft passed from one controls sender to another (see ``core``: ownership)."""
    controls_clamped: int = 0
    sim_errors: int = 0
    send_errors: int = 0
    visual_errors: int = 0
    """Viewer datagrams (FGNetFDM, multiplayer) that could not be encoded (non-finite position)."""
    """Outgoing datagrams the operating system refused (no listener is not an error on UDP)."""
    mgmt_in: int = 0
    mgmt_rejected: Counter[str] = field(default_factory=Counter)
    mgmt_duplicates: int = 0
    """Management requests answered from memory (a repeated sender and id), not applied again."""
    mgmt_deferred: int = 0
    """Wake-ups after which management waited (its per-wake-up bound was reached)."""
    frames_skipped: int = 0
    """Realtime: frames dropped because the backlog exceeded ``max_lag_s`` (the clock re-anchored)."""
    stalls: int = 0
    """Realtime: how often the clock re-anchored after a stall."""
    state_ticks_skipped: int = 0
    """Realtime: state ticks not sent because the loop was late (one datagram, never a burst)."""
    silence_events: int = 0
    native_ctrls_in: int = 0
    """FGNetCtrls datagrams received on ``--native-ctrls-listen`` (also in ``datagrams_in``)."""
    lateness: LatenessStats = field(default_factory=LatenessStats)

    def reject(self, reason: str) -> None:
        """Count one dropped datagram."""
        self.rejected[reason] += 1

    def to_dict(self, frame_s: float) -> dict[str, object]:
        """Plain dict for JSON (every reason listed, zero or not)."""
        return {
            "datagrams_in": self.datagrams_in,
            "datagrams_out": self.datagrams_out,
            "rejected": {reason: self.rejected.get(reason, 0) for reason in REJECT_REASONS},
            "rejected_total": sum(self.rejected.values()),
            "frames": self.frames,
            "steps": self.steps,
            "duplicates": self.duplicates,
            "resets": self.resets,
            "takeovers": self.takeovers,
            "controls_clamped": self.controls_clamped,
            "sim_errors": self.sim_errors,
            "send_errors": self.send_errors,
            "visual_errors": self.visual_errors,
            "mgmt_in": self.mgmt_in,
            "mgmt_rejected": dict(self.mgmt_rejected),
            "mgmt_deferred": self.mgmt_deferred,
            "mgmt_duplicates": self.mgmt_duplicates,
            "frames_skipped": self.frames_skipped,
            "stalls": self.stalls,
            "state_ticks_skipped": self.state_ticks_skipped,
            "silence_events": self.silence_events,
            "native_ctrls_in": self.native_ctrls_in,
            "lateness": self.lateness.to_dict(frame_s),
        }
