"""Frames and formation slots against hand-computed geometry and pymap3d's own inverse."""

from __future__ import annotations

import math

import numpy as np
import pymap3d
import pytest
from helpers import ALT0_M, LAT0, LON0, at_ned, level_state

from agents.envs.geometry import (
    GeodeticPoint,
    Slot,
    body_matrix,
    default_slots,
    heading_frame_to_ned,
    heading_matrix,
    ned_offset_m,
    ned_to_body,
    ned_to_heading_frame,
    relative_ned_m,
    slot_distance_m,
    slot_offset_ned_m,
    slot_position,
    slot_relative_ned_m,
    slot_velocity_ned_mps,
    turn_rate_radps,
    wrap_pi,
)


def test_ned_offset_of_a_point_100m_north_east_and_below() -> None:
    other = at_ned(100.0, -40.0, 25.0)
    np.testing.assert_allclose(relative_ned_m(level_state(), other), [100.0, -40.0, 25.0], atol=1e-6)
    ref = GeodeticPoint(LAT0, LON0, ALT0_M)
    np.testing.assert_allclose(ned_offset_m(ref, LAT0, LON0, ALT0_M + 10.0), [0.0, 0.0, -10.0], atol=1e-6)


def test_ned_offsets_equal_pymap3d_anywhere_on_the_ellipsoid() -> None:
    # The float WGS-84 conversion against pymap3d's, over the globe (poles and the antimeridian
    # included) and up to ~20 km apart.
    rng = np.random.default_rng(5)
    for _ in range(2000):
        lat0, lon0, h0 = rng.uniform(-89.9, 89.9), rng.uniform(-180, 180), rng.uniform(-100, 9000)
        lat = float(np.clip(lat0 + rng.normal(0, 0.1), -90, 90))
        lon, h = lon0 + rng.normal(0, 0.1), rng.uniform(-100, 9000)
        ours = ned_offset_m(GeodeticPoint(lat0, lon0, h0), lat, lon, h)
        theirs = np.array(pymap3d.geodetic2ned(lat, lon, h, lat0, lon0, h0), float)
        np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-6)


def test_heading_frame_rotations_are_the_heading_matrix_and_its_transpose() -> None:
    rng = np.random.default_rng(6)
    for _ in range(200):
        v, heading = rng.normal(size=3) * 300.0, rng.uniform(-10.0, 10.0)
        np.testing.assert_allclose(ned_to_heading_frame(v, heading), heading_matrix(heading) @ v, atol=1e-9)
        np.testing.assert_allclose(heading_frame_to_ned(v, heading), heading_matrix(heading).T @ v, atol=1e-9)


def test_heading_frame_of_east_heading() -> None:
    # Heading east: a vector pointing east is straight ahead, one pointing north is to the left.
    east = math.pi / 2
    np.testing.assert_allclose(
        ned_to_heading_frame(np.array([0.0, 10.0, 0.0]), east), [10.0, 0.0, 0.0], atol=1e-12
    )
    np.testing.assert_allclose(
        ned_to_heading_frame(np.array([10.0, 0.0, 5.0]), east), [0.0, -10.0, 5.0], atol=1e-12
    )
    v = np.array([3.0, -4.0, 7.0])
    np.testing.assert_allclose(heading_frame_to_ned(ned_to_heading_frame(v, 1.1), 1.1), v, atol=1e-12)


def test_body_frame_pitch_and_roll() -> None:
    # Nose 90 deg up: "up" (NED -z) is straight ahead in the body frame.
    np.testing.assert_allclose(
        body_matrix(0.0, math.pi / 2, 0.0) @ [0.0, 0.0, -1.0], [1.0, 0.0, 0.0], atol=1e-12
    )
    # Right wing 90 deg down: "down" is along the right wing (+y).
    np.testing.assert_allclose(
        body_matrix(math.pi / 2, 0.0, 0.0) @ [0.0, 0.0, 1.0], [0.0, 1.0, 0.0], atol=1e-12
    )
    m = body_matrix(0.3, -0.2, 2.0)
    np.testing.assert_allclose(m @ m.T, np.eye(3), atol=1e-12)
    s = level_state(roll_rad=0.0, pitch_rad=0.0, heading_rad=math.pi)
    np.testing.assert_allclose(ned_to_body(np.array([-5.0, 0.0, 0.0]), s), [5.0, 0.0, 0.0], atol=1e-12)


def test_slot_is_behind_and_right_of_an_east_flying_target() -> None:
    target = level_state(heading_rad=math.pi / 2)
    slot = Slot(aft_m=60.0, right_m=40.0, up_m=10.0)
    # Flying east, "behind" is west (-e) and "right" is south (-n); up is -d.
    np.testing.assert_allclose(slot_offset_ned_m(target, slot), [-40.0, -60.0, -10.0], atol=1e-9)
    pos = slot_position(target, slot)
    n, e, d = pymap3d.geodetic2ned(pos.lat_deg, pos.lon_deg, pos.alt_m, LAT0, LON0, ALT0_M)
    np.testing.assert_allclose([n, e, d], [-40.0, -60.0, -10.0], atol=1e-6)


def test_slot_distance_zero_on_the_slot_and_exact_off_it() -> None:
    target = level_state(heading_rad=0.0)
    slot = Slot(aft_m=50.0, right_m=-30.0)
    on = at_ned(-50.0, -30.0, 0.0)
    assert slot_distance_m(target, on, slot) == pytest.approx(0.0, abs=1e-6)
    off = at_ned(-50.0 - 30.0, -30.0 + 40.0, 0.0)  # 30 m further aft and 40 m right: 50 m away
    assert slot_distance_m(target, off, slot) == pytest.approx(50.0, abs=1e-6)
    np.testing.assert_allclose(slot_relative_ned_m(target, off, slot), [30.0, -40.0, 0.0], atol=1e-6)


def test_slot_velocity_in_a_right_turn() -> None:
    # Target heading north, banked right: the left slot (outside) moves faster than the target.
    target = level_state(roll_rad=math.radians(30.0))
    omega = turn_rate_radps(target)
    assert omega == pytest.approx(9.80665 * math.tan(math.radians(30.0)) / 50.0)
    left = Slot(aft_m=0.0, right_m=-60.0)
    v = slot_velocity_ned_mps(target, left)
    np.testing.assert_allclose(v, [50.0 + omega * 60.0, 0.0, 0.0], atol=1e-9)


def test_default_slots_alternate_sides_and_step_aft() -> None:
    slots = default_slots(5, spacing_m=50.0, aft_m=40.0)
    assert slots[:4] == (Slot(40.0, 50.0), Slot(40.0, -50.0), Slot(80.0, 50.0), Slot(80.0, -50.0))
    assert slots[4] == Slot(120.0, 50.0)
    with pytest.raises(ValueError, match="number of slots"):
        default_slots(-1)


def test_wrap_pi() -> None:
    assert wrap_pi(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_pi(-3 * math.pi / 2) == pytest.approx(math.pi / 2)
    assert wrap_pi(0.25) == pytest.approx(0.25)


def test_slot_geometry_is_what_the_observation_and_the_reward_each_compute_alone() -> None:
    """SwarmEnv hands one ``slot_geometry`` to both; either with it or without it gives the same bits."""
    from agents.envs.geometry import slot_geometry, velocity_ned_mps
    from agents.envs.observations import tracker_observation
    from agents.envs.rewards import measure

    target = at_ned(0.0, 0.0, 0.0, heading_rad=0.4, roll_rad=0.3, v_east_mps=12.0)
    own = at_ned(-80.0, 35.0, -6.0, heading_rad=0.2, v_north_mps=47.0)
    peer = at_ned(-70.0, -60.0, 3.0)
    slot = Slot(aft_m=60.0, right_m=60.0)
    g = slot_geometry(target, own, slot, [peer, None])
    np.testing.assert_array_equal(g.to_slot_ned_m, slot_relative_ned_m(target, own, slot))
    np.testing.assert_array_equal(g.slot_relative_velocity_ned_mps,
                                  slot_velocity_ned_mps(target, slot) - velocity_ned_mps(own))
    assert g.to_others_ned_m[1] is None
    np.testing.assert_array_equal(g.to_others_ned_m[0], relative_ned_m(own, peer))
    alone = tracker_observation(own, target, slot, [peer, None], 3)
    shared = tracker_observation(own, target, slot, [peer, None], 3, g)
    assert alone.tobytes() == shared.tobytes() and alone[-4:].tolist() == [0.0, 0.0, 0.0, 0.0]
    with_g = measure(target, own, slot, [peer], slot_geometry(target, own, slot, [peer]))
    assert measure(target, own, slot, [peer]) == with_g
    assert with_g.slot_distance_m == slot_distance_m(target, own, slot)
