"""Episode ownership, lockstep numbers and repeated management requests, sans-IO against real JSBSim."""

from __future__ import annotations

import json
from collections.abc import Callable

import pytest

from agents.link.aircraft_state import Controls
from fdm_server.core import ServerCore
from fdm_server.management import Management

Core = Callable[..., ServerCore]
Enc = Callable[..., bytes]
OWNER = ("127.0.0.1", 40000)
STRANGER = ("127.0.0.1", 40001)
MGMT = ("127.0.0.1", 45000)


def step(core: ServerCore, data: bytes, addr: tuple[str, int], now: float = 100.0) -> bytes | None:
    return core.lockstep_reply(data, addr, now)


def test_a_strangers_new_episodes_do_not_reset_the_owners_aircraft(make_core: Core, encode_ctrl: Enc) -> None:
    core = make_core()
    assert step(core, encode_ctrl(1, 1), OWNER) is not None
    second = step(core, encode_ctrl(2, 1, Controls(aileron=0.3)), OWNER)
    resets, frames = core.counters.resets, core.counters.frames
    for episode in range(2, 42):  # 40 would-be resets from one stray sender
        assert step(core, encode_ctrl(1, episode), STRANGER, 100.0 + episode * 0.025) is None
    assert core.counters.rejected["not_owner"] == 40
    assert (core.counters.resets, core.counters.frames, core.owner) == (resets, frames, OWNER)
    assert step(core, encode_ctrl(2, 1, Controls(aileron=0.3)), OWNER, 101.0) == second  # nothing moved


@pytest.mark.parametrize("number", [2.0**53, 2.0**53 + 2, 1e300, -1.0, 0.5, 7.25])
@pytest.mark.parametrize("which", ["seq", "episode"])
def test_lockstep_numbers_outside_the_exact_whole_numbers_are_rejected(
    make_core: Core, encode_ctrl: Enc, number: float, which: str
) -> None:
    core = make_core()
    step(core, encode_ctrl(1, 1), OWNER)
    seq, episode = (number, 1.0) if which == "seq" else (1.0, number)
    assert step(core, encode_ctrl(seq, episode), OWNER) is None
    assert core.counters.rejected["bad_number"] == 1 and core.counters.resets == 1
    assert core.episode == 1.0
    assert step(core, encode_ctrl(2, 1), OWNER) is not None  # the owner carries on


def test_the_largest_exact_episode_still_counts(make_core: Core, encode_ctrl: Enc) -> None:
    core = make_core()
    assert step(core, encode_ctrl(1, 2**53 - 1), OWNER) is not None
    assert step(core, encode_ctrl(1, 2), OWNER) is not None and core.episode == 2.0


def test_takeover_after_the_owner_is_silent_starts_a_new_episode(make_core: Core, encode_ctrl: Enc) -> None:
    core = make_core(owner_timeout_s=5.0)
    step(core, encode_ctrl(1, 1), OWNER, 100.0)
    step(core, encode_ctrl(2, 1), OWNER, 100.1)
    assert step(core, encode_ctrl(1, 2), STRANGER, 104.0) is None  # the owner may just be thinking
    assert step(core, encode_ctrl(3, 1), STRANGER, 106.0) is None  # gone, but its episode is not taken
    assert core.counters.rejected["not_owner"] == 2
    assert step(core, encode_ctrl(1, 2), STRANGER, 106.1) is not None  # a new episode takes it
    assert core.owner == STRANGER and core.counters.takeovers == 1 and core.counters.resets == 2
    assert step(core, encode_ctrl(3, 1), OWNER, 106.2) is None  # the old owner is now the stranger


def test_claim_and_reset_hand_the_aircraft_over_at_once(make_core: Core, encode_ctrl: Enc) -> None:
    core = make_core()
    mgmt = Management(core, "c172p")
    step(core, encode_ctrl(1, 1), OWNER)
    claim = json.loads(mgmt.handle(b'{"op": "claim", "owner": "127.0.0.1:40001"}', MGMT, 100.0) or b"{}")
    assert claim == {"ok": True, "owner": "127.0.0.1:40001", "episode": 1.0}
    assert step(core, encode_ctrl(2, 1), STRANGER) is not None  # carries on the same episode
    assert step(core, encode_ctrl(3, 1), OWNER) is None
    reset = json.loads(mgmt.handle(b'{"op": "reset", "owner": "next", "id": 1}', MGMT, 100.0) or b"{}")
    assert reset["ok"] and reset["owner"] is None
    assert step(core, encode_ctrl(1, 5), OWNER) is not None and core.owner == OWNER
    bad = json.loads(mgmt.handle(b'{"op": "claim", "owner": "192.0.2.1:5"}', MGMT, 100.0) or b"{}")
    assert bad["ok"] is False and "--allow" in bad["error"] and core.owner == OWNER


def test_an_ipv4_mapped_sender_is_the_same_owner(make_core: Core, encode_ctrl: Enc) -> None:
    core = make_core()
    step(core, encode_ctrl(1, 1), ("::ffff:127.0.0.1", 40000))
    assert core.owner == OWNER
    assert step(core, encode_ctrl(2, 1), OWNER) is not None


def test_a_late_duplicate_of_a_reset_does_not_rewind_the_episode(make_core: Core, encode_ctrl: Enc) -> None:
    core = make_core()
    mgmt = Management(core, "c172p")
    request = b'{"op": "reset", "owner": "next", "id": 17}'
    first = mgmt.handle(request, MGMT, 100.0)
    for seq in (1, 2, 3):
        step(core, encode_ctrl(seq, 1, Controls(aileron=0.5)), OWNER)
    frames, resets = core.counters.frames, core.counters.resets
    assert mgmt.handle(request, MGMT, 101.0) == first  # answered as before, not applied again
    assert (core.counters.frames, core.counters.resets, core.counters.mgmt_duplicates) == (frames, resets, 1)
    assert step(core, encode_ctrl(4, 1), OWNER) is not None  # the episode goes on, from the owner
    again = json.loads(mgmt.handle(b'{"op": "reset", "id": 18}', MGMT, 101.0) or b"{}")
    assert again["ok"] and core.counters.resets == resets + 1  # a new id is a new request


def test_realtime_strangers_do_not_fly_the_aircraft(make_core: Core, encode_ctrl: Enc) -> None:
    core = make_core(now=0.0, mode="realtime", owner_timeout_s=2.0)
    core.receive_datagram(encode_ctrl(1, 0, Controls(aileron=0.2)), OWNER, 0.0)
    core.datagrams_to_send(0.1)
    core.receive_datagram(encode_ctrl(2, 0, Controls(aileron=-1.0)), STRANGER, 0.2)
    core.datagrams_to_send(0.3)
    assert core.counters.rejected["not_owner"] == 1 and core.status()["seq"] == 1.0
    core.receive_datagram(encode_ctrl(3, 0, Controls(aileron=-1.0)), STRANGER, 2.5)  # the owner went quiet
    core.datagrams_to_send(2.6)
    assert core.owner == STRANGER and core.status()["seq"] == 3.0 and core.counters.takeovers == 1
