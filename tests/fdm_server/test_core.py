"""The sans-IO core with a fake clock and no sockets (real JSBSim, real codecs)."""

from __future__ import annotations

import math
import random
import struct
from collections.abc import Callable
from pathlib import Path

import pytest

import protocol.generic as generic
from agents.link.aircraft_state import Controls
from fdm_server.config import InitialConditions
from fdm_server.core import ServerCore
from fdm_server.protocol_files import GenericControls, GenericState
from fdm_server.sim import Sim

from .conftest import CLIENT

Core = Callable[..., ServerCore]
Enc = Callable[..., bytes]


def one_reply(core: ServerCore, now: float = 100.0) -> bytes:
    out = core.datagrams_to_send(now)
    assert len(out) == 1 and out[0][1] == CLIENT
    return out[0][0]


def decoded(state_codec: generic.Direction, data: bytes) -> dict[str, float]:
    return {k: float(v) for k, v in state_codec.decode(data).items()}


# ------------------------------------------------------------------ lockstep
def test_new_seq_steps_exactly_n_frames_and_echoes(make_core: Core, encode_ctrl: Enc,
                                                    state_codec: generic.Direction) -> None:
    core = make_core(frames_per_step=12)
    core.receive_datagram(encode_ctrl(1), CLIENT, 100.0)
    first = decoded(state_codec, one_reply(core))
    core.receive_datagram(encode_ctrl(2), CLIENT, 100.0)
    second = decoded(state_codec, one_reply(core))
    assert first["/sim/time/elapsed-sec"] == pytest.approx(12 / 120)
    assert second["/sim/time/elapsed-sec"] == pytest.approx(24 / 120)
    assert (second["/testbed/lockstep/seq"], second["/testbed/lockstep/episode"]) == (2.0, 1.0)
    assert core.counters.frames == 24 and core.counters.steps == 2


def test_control_delay_flies_the_first_frames_on_the_previous_controls(
        make_core: Core, encode_ctrl: Enc, state_codec: generic.Direction) -> None:
    """With a delay of k frames a step runs k frames on the previous controls, then 12 - k on its own."""
    left, right = Controls(aileron=-1.0, throttle=0.7), Controls(aileron=1.0, throttle=0.7)

    def second_step(delay: int, second: Controls) -> dict[str, float]:
        core = make_core(frames_per_step=12)
        core.set_control_delay(delay)
        for seq, c in ((1, left), (2, second)):
            core.receive_datagram(encode_ctrl(seq, controls=c), CLIENT, 100.0)
            state = decoded(state_codec, one_reply(core))
        assert core.counters.frames == 24  # still 12 frames a step
        return state

    roll = "/orientation/roll-deg"
    # a whole step of delay: step 2 flies on step 1's controls, whatever step 2 sends
    assert second_step(12, right) == second_step(12, left)
    # no delay, or part of a step: step 2's own controls act within step 2
    assert second_step(0, right)[roll] > second_step(0, left)[roll]
    assert second_step(5, right)[roll] > second_step(5, left)[roll]
    # ...and later with the delay: less of the right stick shows by the end of step 2
    gain = {k: second_step(k, right)[roll] - second_step(k, left)[roll] for k in (0, 5)}
    assert 0.0 < gain[5] < gain[0]
    with pytest.raises(ValueError, match="0..12"):
        make_core(frames_per_step=12).set_control_delay(13)


def test_repeated_seq_resends_last_state_without_physics(make_core: Core, encode_ctrl: Enc) -> None:
    core = make_core()
    core.receive_datagram(encode_ctrl(1), CLIENT, 100.0)
    reply = one_reply(core)
    core.receive_datagram(encode_ctrl(1, controls=Controls(aileron=1.0)), CLIENT, 100.0)
    assert one_reply(core) == reply
    assert core.counters.duplicates == 1 and core.counters.frames == 12


def test_old_seq_is_dropped_and_counted(make_core: Core, encode_ctrl: Enc) -> None:
    core = make_core()
    for seq in (1, 2, 3):
        core.receive_datagram(encode_ctrl(seq), CLIENT, 100.0)
        one_reply(core)
    core.receive_datagram(encode_ctrl(2), CLIENT, 100.0)
    assert core.datagrams_to_send(100.0) == []
    assert core.counters.rejected["old"] == 1 and core.counters.frames == 36


def test_new_episode_resets_to_the_current_ic(make_core: Core, encode_ctrl: Enc,
                                              state_codec: generic.Direction) -> None:
    core = make_core()
    for seq in range(1, 6):
        core.receive_datagram(encode_ctrl(seq, episode=1), CLIENT, 100.0)
        one_reply(core)
    core.set_ic(InitialConditions(alt_ft=5000.0, heading_deg=90.0))
    core.receive_datagram(encode_ctrl(1, episode=2), CLIENT, 100.0)
    state = decoded(state_codec, one_reply(core))
    assert state["/sim/time/elapsed-sec"] == pytest.approx(0.1)
    assert state["/position/altitude-ft"] == pytest.approx(5000.0, abs=5.0)
    assert state["/orientation/heading-deg"] == pytest.approx(90.0, abs=1.0)
    assert state["/testbed/lockstep/episode"] == 2.0
    assert core.counters.resets == 2  # the one at construction plus episode 2


def test_late_datagram_of_the_previous_episode_is_old(make_core: Core, encode_ctrl: Enc) -> None:
    core = make_core()
    for episode, seq in ((1, 1), (1, 2), (2, 1)):
        core.receive_datagram(encode_ctrl(seq, episode), CLIENT, 100.0)
        one_reply(core)
    core.receive_datagram(encode_ctrl(2, episode=1), CLIENT, 100.0)  # a resend that arrived late
    assert core.datagrams_to_send(100.0) == [] and core.counters.rejected["old"] == 1
    assert core.counters.resets == 2 and core.episode == 2.0


def test_episodes_with_same_controls_give_identical_bytes(make_core: Core, encode_ctrl: Enc) -> None:
    core = make_core()
    runs = []
    for episode in (1, 2):
        replies = []
        for seq in range(1, 11):
            controls = Controls(aileron=0.05 * seq, rudder=-0.3, throttle=0.9)
            core.receive_datagram(encode_ctrl(seq, episode, controls), CLIENT, 100.0)
            replies.append(one_reply(core)[:-20])  # everything but the echoed numbers and footer
        runs.append(replies)
    assert runs[0] == runs[1]


def test_replies_written_from_the_nodes_equal_the_dict_path(
        make_core: Core, encode_ctrl: Enc, shared_sim: Sim, wires: tuple[GenericControls, GenericState],
) -> None:
    """The lockstep reply is written straight from JSBSim's nodes (where the C codec is built,
    which tests/protocol/test_rawcodec.py insists on); after every step it equals the state read
    into a dict and encoded, across resets (each loads a fresh FGFDMExec, so the node getters
    must be bound again) and after another core re-selected the shared sim."""
    state_wire = wires[1]
    rng = random.Random(7)
    core = make_core(frames_per_step=3)
    for episode in (1, 2, 3):
        if episode == 3:
            make_core(mode="realtime", frames_per_step=3)  # shares the sim: reselects and resets it
        for seq in range(1, 40):
            controls = Controls(aileron=rng.uniform(-1, 1), elevator=rng.uniform(-1, 1),
                                rudder=rng.uniform(-1, 1), throttle=rng.random())
            core.receive_datagram(encode_ctrl(seq, episode, controls), CLIENT, 100.0)
            expected = state_wire.encode({**shared_sim.read_state(), "/testbed/lockstep/seq": float(seq),
                                          "/testbed/lockstep/episode": float(episode)})
            assert one_reply(core) == expected


def test_a_source_the_c_path_cannot_write_falls_back_to_the_dict_path(
        make_core: Core, encode_ctrl: Enc, shared_sim: Sim, wires: tuple[GenericControls, GenericState],
        monkeypatch: pytest.MonkeyPatch) -> None:
    real = shared_sim.state_sources

    def odd_sources() -> dict[str, object]:
        sources: dict[str, object] = dict(real())
        sources["/sim/time/elapsed-sec"] = (lambda: 7, 1.0)  # an int: encode_sources refuses it
        return sources

    monkeypatch.setattr(shared_sim, "state_sources", odd_sources)
    core = make_core(frames_per_step=2)
    for seq in (1, 2, 3):
        core.receive_datagram(encode_ctrl(seq), CLIENT, 100.0)
        expected = wires[1].encode({**shared_sim.read_state(), "/testbed/lockstep/seq": float(seq),
                                    "/testbed/lockstep/episode": 1.0})
        assert one_reply(core) == expected  # the real time, from the dict path, every step


def test_fan_out_to_state_to_and_subscribers(make_core: Core, encode_ctrl: Enc) -> None:
    core = make_core(state_to=(("127.0.0.1", 41000),))
    core.subscribe(("127.0.0.1", 42000))
    core.receive_datagram(encode_ctrl(1), CLIENT, 100.0)
    out = core.datagrams_to_send(100.0)
    assert [addr for _, addr in out] == [CLIENT, ("127.0.0.1", 41000), ("127.0.0.1", 42000)]
    assert len({data for data, _ in out}) == 1


def test_paused_lockstep_drops_controls(make_core: Core, encode_ctrl: Enc) -> None:
    core = make_core()
    core.pause()
    core.receive_datagram(encode_ctrl(1), CLIENT, 100.0)
    assert core.datagrams_to_send(100.0) == [] and core.counters.rejected["paused"] == 1
    core.resume(100.0)
    core.receive_datagram(encode_ctrl(1), CLIENT, 100.0)
    assert len(core.datagrams_to_send(100.0)) == 1


# ---------------------------------------------------------------- bad input
def _nan_datagram(ctrls_codec: generic.Direction) -> bytes:
    good = ctrls_codec.encode(Controls().to_wire(1, 1))
    return struct.pack(">f", math.nan) + good[4:]  # aileron is the first chunk (float)


@pytest.mark.parametrize(
    ("reason", "make"),
    [
        ("short", lambda good, codec: good[:-1]),
        ("long", lambda good, codec: good + b"\x00"),
        ("short", lambda good, codec: b""),
        ("nan", lambda good, codec: _nan_datagram(codec)),
    ],
    ids=["short", "long", "empty", "nan"],
)
def test_bad_datagrams_are_counted_and_change_nothing(
    make_core: Core, encode_ctrl: Enc, ctrls_codec: generic.Direction, reason: str,
    make: Callable[[bytes, generic.Direction], bytes],
) -> None:
    core = make_core()
    core.receive_datagram(encode_ctrl(1), CLIENT, 100.0)
    before = one_reply(core)
    core.receive_datagram(make(encode_ctrl(2), ctrls_codec), CLIENT, 100.0)
    assert core.datagrams_to_send(100.0) == []
    assert core.counters.rejected[reason] == 1 and core.counters.frames == 12
    core.receive_datagram(encode_ctrl(1), CLIENT, 100.0)  # the aircraft did not move
    assert one_reply(core) == before


def test_disallowed_sender_is_dropped(make_core: Core, encode_ctrl: Enc) -> None:
    core = make_core()
    core.receive_datagram(encode_ctrl(1), ("192.0.2.7", 5000), 100.0)
    assert core.datagrams_to_send(100.0) == [] and core.counters.rejected["disallowed"] == 1
    allowing = make_core(allow=("192.0.2.0/24",))
    allowing.receive_datagram(encode_ctrl(1), ("192.0.2.7", 5000), 100.0)
    allowing.receive_datagram(encode_ctrl(1), ("127.0.0.1", 5000), 100.0)
    assert len(allowing.datagrams_to_send(100.0)) == 1
    assert allowing.counters.rejected["disallowed"] == 1
    # An allowed sender, then a stranger, then the allowed one again: each judged on its own.
    core.receive_datagram(encode_ctrl(1), CLIENT, 100.0)
    core.receive_datagram(encode_ctrl(2), ("192.0.2.7", 5000), 100.0)
    core.receive_datagram(encode_ctrl(2), CLIENT, 100.0)
    assert [addr for _, addr in core.datagrams_to_send(100.0)] == [CLIENT, CLIENT]
    assert core.counters.rejected["disallowed"] == 2


def test_out_of_range_controls_are_clamped(make_core: Core, ctrls_codec: generic.Direction,
                                          shared_sim: Sim) -> None:
    # The shipped file clips to min/max itself; a file without min/max relies on the catalogue.
    text = Path(ctrls_codec.section.source).read_text()
    stripped = "\n".join(line for line in text.splitlines() if "<min>" not in line and "<max>" not in line)
    loose = generic.loads(stripped, "loose").input
    assert loose is not None
    core = make_core(ctrls=GenericControls(loose))  # the file under test, as the server would load it
    core.receive_datagram(loose.encode(Controls(aileron=5.0, throttle=-3.0).to_wire(1, 1)), CLIENT, 100.0)
    assert len(core.datagrams_to_send(100.0)) == 1
    assert core.counters.controls_clamped == 2
    assert shared_sim.get("fcs/aileron-cmd-norm") == 1.0  # what JSBSim was given
    assert shared_sim.get("fcs/throttle-cmd-norm[0]") == 0.0


# ----------------------------------------------------------------- realtime
def rt_core(make_core: Core, **changes: object) -> ServerCore:
    defaults: dict[str, object] = {"mode": "realtime", "state_to": (("127.0.0.1", 41000),)}
    return make_core(now=0.0, **{**defaults, **changes})


def test_realtime_is_paced_by_the_clock(make_core: Core) -> None:
    core = rt_core(make_core, state_hz=30.0)
    sent = 0
    t = 0.0
    while t <= 2.0:
        sent += len(core.datagrams_to_send(t))
        deadline = core.next_deadline()
        assert deadline is not None and deadline > t
        t = deadline
    assert core.counters.frames == 240  # 2 s at 120 Hz, drift-free
    assert sent == 61  # 30 Hz: t = 0, 1/30, ... 2.0
    assert core.counters.lateness.max_s == 0.0


def test_realtime_catch_up_is_capped_and_lateness_counted(make_core: Core) -> None:
    core = rt_core(make_core, max_catchup_frames=4, max_lag_s=0.25)
    core.datagrams_to_send(0.0)
    core.datagrams_to_send(0.1)  # 12 frames due after a 100 ms stall
    assert core.counters.frames == 4
    deadline = core.next_deadline()
    assert deadline is not None and deadline <= 0.1  # overdue: call again at once
    core.datagrams_to_send(0.1)
    core.datagrams_to_send(0.1)
    assert core.counters.frames == 12 and core.counters.frames_skipped == 0
    assert core.counters.lateness.max_s == pytest.approx(0.1 - 1 / 120, abs=1e-9)
    assert core.counters.lateness.over_s(1 / 120) > 0


def test_realtime_long_stall_is_dropped_not_replayed(make_core: Core) -> None:
    core = rt_core(make_core, max_catchup_frames=4, max_lag_s=0.25)
    core.datagrams_to_send(0.0)
    out = core.datagrams_to_send(5.0)  # a 5 s stall: 600 frames overdue
    assert core.counters.frames == 4
    assert core.counters.frames_skipped == 596 and core.counters.stalls == 1
    assert len(out) == 1  # one state datagram, not a burst of 150
    assert core.counters.state_ticks_skipped > 100


def test_realtime_latest_control_wins_and_is_echoed(make_core: Core, encode_ctrl: Enc,
                                                    state_codec: generic.Direction) -> None:
    core = rt_core(make_core, state_hz=120.0)
    core.datagrams_to_send(0.0)
    core.receive_datagram(encode_ctrl(7, controls=Controls(aileron=0.2)), CLIENT, 0.001)
    core.receive_datagram(encode_ctrl(8, controls=Controls(aileron=0.4)), CLIENT, 0.002)
    out = core.datagrams_to_send(1 / 120 + 1e-6)
    state = decoded(state_codec, out[-1][0])
    assert state["/testbed/lockstep/seq"] == 8.0
    assert core._controls["/controls/flight/aileron"] == pytest.approx(0.4, abs=1e-6)


@pytest.mark.parametrize("policy", ["hold", "neutral"])
def test_silence_holds_or_neutralises(make_core: Core, encode_ctrl: Enc, policy: str) -> None:
    core = rt_core(make_core, on_silence=policy, silence_timeout_s=0.5)
    core.receive_datagram(encode_ctrl(1, controls=Controls(aileron=0.5, elevator=-0.2)), CLIENT, 0.0)
    t = 0.0
    while t < 0.4:
        core.datagrams_to_send(t)
        t = core.next_deadline() or t
    assert core.counters.silence_events == 0
    while t < 0.7:
        core.datagrams_to_send(t)
        t = core.next_deadline() or t
    assert core.counters.silence_events == 1
    aileron = core._controls["/controls/flight/aileron"]
    if policy == "hold":
        assert aileron == pytest.approx(0.5, abs=1e-6)
    else:
        assert aileron == 0.0
        assert core._controls["/controls/engines/engine/throttle"] == pytest.approx(
            core.last_reset.controls["/controls/engines/engine/throttle"])


def test_realtime_pause_stops_physics_but_not_state(make_core: Core) -> None:
    core = rt_core(make_core)
    core.datagrams_to_send(0.0)
    core.pause()
    sent = sum(len(core.datagrams_to_send(t / 100)) for t in range(1, 101))
    assert core.counters.frames == 0 and sent >= 29
    core.resume(1.0)
    core.datagrams_to_send(1.0 + 1 / 120)
    assert core.counters.frames == 1  # the pause is not replayed


def test_the_compiled_controls_check_agrees_with_the_full_checks() -> None:
    # True only where the NaN rejection and the clamp would change nothing.
    from fdm_server import properties

    paths = [*properties._BOUNDS, "/testbed/lockstep/seq", "/testbed/lockstep/episode"]
    check = properties.compile_controls_check(paths)
    base = {p: (lo + hi) / 2 for p, (lo, hi) in properties._BOUNDS.items()}
    base |= {"/testbed/lockstep/seq": 3.0, "/testbed/lockstep/episode": 1.0}
    assert check(base)
    aileron = "/controls/flight/aileron"
    lo, hi = properties._BOUNDS[aileron]
    for value, ok in ((lo, True), (hi, True), (hi + 1e-9, False), (lo - 1.0, False), (math.nan, False),
                      (math.inf, False), (-math.inf, False)):
        assert check({**base, aileron: value}) is ok
        assert ok == (properties.clamp_controls({**base, aileron: value})[1] == 0 and math.isfinite(value))
    for seq in (math.nan, math.inf):
        assert not check({**base, "/testbed/lockstep/seq": seq})
    assert not check({k: v for k, v in base.items() if k != aileron})  # a path missing
    assert not check({**base, "/x": 1.0})  # an extra one
    assert not check({**base, aileron: "0.5"})  # type: ignore[dict-item]  # not a number
