"""The JSBSim wrapper: trim, fallback, frame counting, engine, and FlightGear's rudder sign in flight."""

from __future__ import annotations

import pytest

from fdm_server.config import InitialConditions
from fdm_server.properties import STATE_BY_PATH
from fdm_server.sim import Sim


@pytest.fixture
def sim(shared_sim: Sim) -> Sim:
    shared_sim.select_state(STATE_BY_PATH)  # a core may have narrowed it to its wire
    return shared_sim


def test_trimmed_reset_reports_the_trim_controls(sim: Sim) -> None:
    report = sim.reset(InitialConditions(alt_ft=3000.0, speed_kt=100.0), 0)
    assert report.trimmed and report.trim_error is None
    assert 0.3 < report.controls["/controls/engines/engine/throttle"] < 1.0
    assert report.controls["/controls/flight/elevator-trim"] != 0.0
    sim.apply_controls(report.controls)
    sim.step(600)  # 5 s
    state = sim.read_state()
    assert state["/velocities/vertical-speed-fps"] == pytest.approx(0.0, abs=1.0)
    assert state["/velocities/airspeed-kt"] == pytest.approx(100.0, abs=1.0)
    assert state["/engines/engine/running"] == 1.0 and state["/engines/engine/rpm"] > 1500


def test_failed_trim_falls_back_to_the_documented_state(sim: Sim) -> None:
    report = sim.reset(InitialConditions(speed_kt=25.0), 0)  # far below the stall
    assert not report.trimmed and report.trim_error and "trim failed" in report.trim_error
    assert report.controls["/controls/engines/engine/throttle"] == 0.8
    state = sim.read_state()
    assert state["/sim/time/elapsed-sec"] == 0.0
    assert state["/velocities/airspeed-kt"] == pytest.approx(25.0, abs=0.5)
    assert state["/orientation/roll-deg"] == pytest.approx(0.0, abs=1e-6)


def test_step_runs_exactly_n_frames(sim: Sim) -> None:
    sim.reset(InitialConditions(trim=False), 0)
    before = sim.frames
    sim.step(12)
    assert sim.frames - before == 12
    assert sim.sim_time_s == pytest.approx(12 / 120)


@pytest.mark.parametrize("pedal", [1.0, -1.0])
def test_right_pedal_yaws_right(sim: Sim, pedal: float) -> None:
    """FlightGear's +rudder is right pedal: the nose goes right (JSBSim sees -rudder)."""
    report = sim.reset(InitialConditions(heading_deg=180.0), 0)
    controls = dict(report.controls)
    controls["/controls/flight/rudder"] = pedal
    sim.apply_controls(controls)
    sim.step(240)
    state = sim.read_state()
    turned = state["/orientation/heading-deg"] - 180.0
    assert turned * pedal > 5.0
    assert state["/surface-positions/rudder-pos-norm"] == pytest.approx(pedal, abs=0.01)


def test_unknown_aircraft_is_refused() -> None:
    from fdm_server.sim import UnknownAircraft

    with pytest.raises(UnknownAircraft, match="no_such"):
        Sim("no_such", 1 / 120)
