"""The property catalogue against the real JSBSim 1.3 c172p, and FlightGear's mapping rules."""

from __future__ import annotations

import pytest

from fdm_server import properties as P
from fdm_server.sim import Sim


def test_every_jsbsim_property_exists_in_the_c172p(shared_sim: Sim) -> None:
    catalog = {line.split(" ")[0] for line in shared_sim._fdm.query_property_catalog("").splitlines()}
    needed = set(P.jsbsim_state_sources()) | {t.jsb for t in P.JSB_TARGETS}
    assert needed - catalog == set()


def test_state_protocol_paths_are_all_catalogued(wires: tuple[object, object]) -> None:
    state = wires[1]
    assert set(state.keys) <= set(P.STATE_BY_PATH) | set(P.LOCKSTEP_PATHS)  # type: ignore[attr-defined]


def full(**changes: float) -> dict[str, float]:
    controls = P.neutral_controls()
    for short, value in changes.items():
        path = next(c.fg for c in P.CONTROLS if c.fg.endswith("/" + short.replace("_", "-")))
        controls[path] = value
    return controls


def test_rudder_is_negated_and_steering_is_not() -> None:
    out = P.controls_to_jsbsim(full(rudder=0.4, rudder_trim=0.1))
    assert out["fcs/rudder-cmd-norm"] == -0.4
    assert out["fcs/steer-cmd-norm"] == 0.4
    assert out["fcs/yaw-trim-cmd-norm"] == -0.1


def test_brakes_are_max_of_wheel_and_parking() -> None:
    out = P.controls_to_jsbsim(full(brake_left=0.2, brake_right=0.9, brake_parking=0.5))
    assert (out["fcs/left-brake-cmd-norm"], out["fcs/right-brake-cmd-norm"]) == (0.5, 0.9)
    assert out["fcs/center-brake-cmd-norm"] == 0.0


def test_controls_round_trip_through_the_inverse() -> None:
    controls = full(aileron=0.3, elevator=-0.2, rudder=0.5, rudder_trim=-0.1, throttle=0.6)
    jsb = P.controls_to_jsbsim(controls)
    assert P.controls_from_jsbsim(jsb.__getitem__) == controls


def test_clamping_counts_out_of_range_values() -> None:
    clamped, n = P.clamp_controls({"/controls/flight/aileron": 3.0, "/controls/flight/flaps": -1.0,
                                   "/testbed/lockstep/seq": 1e9})
    assert n == 2
    assert clamped == {"/controls/flight/aileron": 1.0, "/controls/flight/flaps": 0.0,
                       "/testbed/lockstep/seq": 1e9}


@pytest.mark.parametrize("lat", [-89.0, -45.0, 0.0, 37.6189, 60.0, 89.9])
def test_geodetic_conversion_matches_jsbsim(shared_sim: Sim, lat: float) -> None:
    from fdm_server.config import InitialConditions

    shared_sim.reset(InitialConditions(lat_deg=lat, alt_ft=8000.0, trim=False), 0)
    geod, alt = P.geocentric_to_geodetic(shared_sim.get("position/lat-gc-deg"),
                                         shared_sim.get("position/radius-to-vehicle-ft"))
    assert geod == pytest.approx(shared_sim.get("position/lat-geod-deg"), abs=1e-9)
    assert alt == pytest.approx(shared_sim.get("position/geod-alt-ft"), abs=1e-2)


def test_state_rudder_position_is_negated_like_flightgear() -> None:
    values = {src: 0.0 for src in P.jsbsim_state_sources()}
    values["fcs/rudder-pos-norm"] = 0.25
    values["position/vrp-radius-ft"] = 20_000_000.0
    state = P.state_from_jsbsim(values.__getitem__)
    assert state["/surface-positions/rudder-pos-norm"] == -0.25
