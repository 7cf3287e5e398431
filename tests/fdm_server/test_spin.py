"""Lockstep ``--spin-us``: busy-polling changes when the server wakes up, never what it answers."""

from __future__ import annotations

from typing import Any

import pytest

from agents.link.aircraft_state import Controls
from agents.link.fdm_client import LockstepClient
from agents.link.servers import start_server


def _fly(spin_us: float, steps: int = 60) -> tuple[list[tuple[float, ...]], dict[str, Any]]:
    with start_server(["--frames-per-step", "12", "--spin-us", str(spin_us), "--seed", "3"]) as server:
        client = LockstepClient(server.ctrl_addr, server.mgmt_addr, timeout_s=1.0, spin_s=spin_us * 1e-6)
        try:
            client.reset({"heading_deg": 45.0})
            trace: list[tuple[float, ...]] = []
            for k in range(steps):
                s = client.step(Controls(aileron=0.2 if k % 20 < 10 else -0.2, throttle=0.7))
                trace.append((s.time_s, s.lat_deg, s.lon_deg, s.alt_m, s.roll_rad, s.heading_rad))
            # the management channel is served between steps even while the server spins
            counters = client.mgmt("counters")
        finally:
            client.close()
    return trace, counters


def test_spinning_server_and_client_fly_exactly_the_same_flight() -> None:
    plain, _ = _fly(0.0)
    spun, counters = _fly(500.0)
    assert spun == plain
    assert counters["steps"] >= 60


def test_spin_is_bounded() -> None:
    from fdm_server.config import ServerConfig

    with pytest.raises(ValueError, match="spin_s"):
        ServerConfig(spin_s=0.5)
