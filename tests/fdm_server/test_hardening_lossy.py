"""Lockstep over a lossy link: a real relay on loopback drops 20 % of the datagrams each way.

The run must complete (no ``FdmTimeout`` with the client's default budget) and fly bit-identically
to the same run over a clean link. Nothing here asserts on speed (bench/ measures that).
"""

from __future__ import annotations

import dataclasses
import math
import random
import select
import socket
import threading
from collections.abc import Iterator

import pytest

from agents.link.aircraft_state import AircraftState, Controls
from agents.link.fdm_client import DEFAULT_RETRIES, LockstepClient, ResendTimer
from agents.link.servers import start_server

pytestmark = pytest.mark.process

LOSS = 0.2
STEPS = 400


class LossyRelay:
    """Forwards datagrams between one client and ``target``, dropping each with probability ``loss``
    (a seeded generator per direction); runs in a thread until ``close``."""

    def __init__(self, target: tuple[str, int], loss: float, seed: int) -> None:
        self._front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._front.bind(("127.0.0.1", 0))
        self._back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._back.bind(("127.0.0.1", 0))
        self._back.connect(target)
        self.addr: tuple[str, int] = self._front.getsockname()[:2]
        self._loss = loss
        self._rng_up, self._rng_down = random.Random(seed), random.Random(seed + 1)
        self.dropped = [0, 0]
        self.forwarded = [0, 0]
        self._client: tuple[str, int] | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self._front, self._back], [], [], 0.05)
            for sock in ready:
                try:
                    if sock is self._front:
                        data, self._client = self._front.recvfrom(65535)
                        if self._keep(0, self._rng_up):
                            self._back.send(data)
                    else:
                        data = self._back.recv(65535)
                        if self._client is not None and self._keep(1, self._rng_down):
                            self._front.sendto(data, self._client)
                except OSError:  # ICMP echoes of an earlier send: nothing to forward
                    continue

    def _keep(self, way: int, rng: random.Random) -> bool:
        if rng.random() < self._loss:
            self.dropped[way] += 1
            return False
        self.forwarded[way] += 1
        return True

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self._front.close()
        self._back.close()


@pytest.fixture
def relays() -> Iterator[list[LossyRelay]]:
    made: list[LossyRelay] = []
    yield made
    for relay in made:
        relay.close()


def controls(k: int) -> Controls:
    return Controls(aileron=0.3 * math.sin(k / 15.0), elevator=-0.1 + 0.05 * math.cos(k / 20.0),
                    rudder=0.05 * math.sin(k / 7.0), throttle=0.8)


def fly(client: LockstepClient) -> list[AircraftState]:
    states = [client.reset({"alt_ft": 4000.0})]
    states += [client.step(controls(k)) for k in range(STEPS)]
    return states


def test_lockstep_over_a_link_losing_20_percent_each_way_is_complete_and_bit_identical(
    relays: list[LossyRelay],
) -> None:
    with start_server(["--seed", "3"]) as srv:
        with LockstepClient(srv.ctrl_addr, srv.mgmt_addr) as clean:
            reference = fly(clean)
        relays += [LossyRelay(srv.ctrl_addr, LOSS, seed=11), LossyRelay(srv.mgmt_addr, LOSS, seed=23)]
        with LockstepClient(relays[0].addr, relays[1].addr) as lossy:  # the default retry budget
            assert lossy.retries == DEFAULT_RETRIES
            flown = fly(lossy)
            assert lossy.resends > 0 and lossy.timer.srtt_s is not None
    assert min(relays[0].dropped) > 0.1 * STEPS  # the link did lose, both ways
    assert [s.episode for s in flown] != [s.episode for s in reference]  # a new episode of the server's
    assert [physics(s) for s in flown] == [physics(s) for s in reference]


def physics(state: AircraftState) -> tuple[object, ...]:
    """Every field but the episode number (the two runs are two episodes of one server)."""
    return dataclasses.astuple(dataclasses.replace(state, episode=0))


def test_the_resend_timer_follows_rfc_6298() -> None:
    timer = ResendTimer(initial_s=0.5, floor_s=0.01, ceiling_s=0.5)
    assert timer.timeout_s(0) == 0.5  # nothing measured yet
    timer.sample(0.02)
    assert (timer.srtt_s, timer.rttvar_s) == (0.02, 0.01)
    assert timer.timeout_s(0) == pytest.approx(0.02 + 4 * 0.01)
    timer.sample(0.04)
    assert timer.rttvar_s == pytest.approx(0.75 * 0.01 + 0.25 * 0.02)
    assert timer.srtt_s == pytest.approx(0.875 * 0.02 + 0.125 * 0.04)
    rto = timer.timeout_s(0)
    assert timer.timeout_s(1) == pytest.approx(2 * rto) and timer.timeout_s(10) == 0.5  # backoff, ceiling
    for _ in range(200):
        timer.sample(1e-5)
    assert timer.timeout_s(0) == 0.01  # the floor
    with pytest.raises(ValueError, match="floor"):
        ResendTimer(initial_s=0.5, floor_s=0.0, ceiling_s=0.5)
