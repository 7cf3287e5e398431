"""Scripted pilot: pure sign/limit checks, then real JSBSim c172p flights (in-process, test-only harness).

The harness drives ``fdm_server.sim.Sim`` -- the server's own JSBSim wrapper and FlightGear mapping --
without sockets, so these flights see exactly the numbers an environment gets over UDP (minus the
float32 rounding of the wire) and run in well under a second each.
"""

from __future__ import annotations

import math

import numpy as np
import pymap3d
import pytest
from helpers import ALT0_M, LAT0, LON0, at_ne, at_ned, level_state

from agents.envs.course import Course, Setpoint
from agents.envs.geometry import Slot, default_slots, slot_distance_m
from agents.envs.stabiliser import AttitudeCommand, Stabiliser
from agents.link.aircraft_state import EPISODE, SEQ, AircraftState, Controls
from agents.pilots.guidance import Autopilot, FormationGuidance
from fdm_server.config import InitialConditions
from fdm_server.properties import clamp_controls
from fdm_server.sim import Sim

DT_S = 0.1


class Aircraft:
    """One in-process c172p at 120 Hz, 12 frames per decision."""

    def __init__(self, lat: float, lon: float, alt_m: float, heading_deg: float, speed_mps: float) -> None:
        self.sim = Sim("c172p", 1.0 / 120.0)
        ic = InitialConditions(
            lat_deg=lat,
            lon_deg=lon,
            alt_ft=alt_m / 0.3048,
            heading_deg=heading_deg % 360.0,
            speed_kt=speed_mps * 3600.0 / 1852.0,
            trim=True,
        )
        report = self.sim.reset(ic, seed=0)
        assert report.trimmed, report.trim_error
        self.state = self._read()

    def _read(self) -> AircraftState:
        values = self.sim.read_state()
        values[SEQ] = 0.0
        values[EPISODE] = 0.0
        return AircraftState.from_wire(values)

    def step(self, controls: Controls) -> AircraftState:
        wire = {k: v for k, v in controls.to_wire().items() if k not in (SEQ, EPISODE)}
        self.sim.apply_controls(clamp_controls(wire)[0])
        self.sim.step(12)
        self.state = self._read()
        return self.state


def offset(n: float, e: float, heading_deg: float, speed_mps: float, alt_m: float = ALT0_M) -> Aircraft:
    lat, lon, _ = pymap3d.ned2geodetic(n, e, 0.0, LAT0, LON0, ALT0_M)
    return Aircraft(float(lat), float(lon), alt_m, heading_deg, speed_mps)


# -- pure ---------------------------------------------------------------------------------------


def test_stabiliser_signs_follow_flightgear() -> None:
    st = Stabiliser()
    right_bank = st.command(level_state(), AttitudeCommand(roll_rad=0.3, pitch_rad=0.0), DT_S)
    assert right_bank.aileron > 0.0
    st.reset()
    nose_up = st.command(level_state(), AttitudeCommand(roll_rad=0.0, pitch_rad=0.2), DT_S)
    assert nose_up.elevator < 0.0  # stick back
    st.reset()
    yaw_right = st.command(level_state(), AttitudeCommand(0.0, 0.0, yaw_rate_radps=0.2, throttle=0.4), DT_S)
    assert yaw_right.rudder > 0.0 and yaw_right.throttle == 0.4


def test_stabiliser_clips_and_stops_winding_up_when_saturated() -> None:
    st = Stabiliser()
    cmd = AttitudeCommand(roll_rad=3.0, pitch_rad=-3.0, throttle=7.0)  # absurd: clipped, never raises
    c = Controls()
    for _ in range(200):
        c = st.command(level_state(roll_rad=-1.0), cmd, DT_S)
    assert c.aileron == 1.0 and c.throttle == 1.0 and -1.0 <= c.elevator <= 1.0
    # Saturated all along: the roll integrator stayed where saturation began, so it recovers at once.
    recovered = st.command(level_state(roll_rad=0.0), AttitudeCommand(roll_rad=0.0, pitch_rad=0.0), DT_S)
    assert abs(recovered.aileron) < 0.7


def test_autopilot_turns_the_short_way() -> None:
    ap = Autopilot()
    # Heading 10 deg, asked for 350 deg: turn left (bank left, aileron left).
    cmd = ap.attitude(
        level_state(heading_rad=math.radians(10.0)), Setpoint(math.radians(350.0), ALT0_M, 50.0), DT_S
    )
    assert cmd.roll_rad < 0.0
    # Far below the setpoint and slow: nose up, more throttle, both within limits.
    ap.reset()
    cmd = ap.attitude(level_state(airspeed_mps=40.0), Setpoint(0.0, ALT0_M + 500.0, 60.0), DT_S)
    assert 0.0 < cmd.pitch_rad <= ap.gains.stabiliser.max_pitch_rad and cmd.throttle == 1.0


def test_guidance_aims_at_the_slot() -> None:
    target = level_state()
    g = FormationGuidance(Slot(aft_m=60.0, right_m=0.0))
    # 500 m behind the slot and 200 m to its right (east): head north-west-ish, fast.
    own = at_ne(-560.0, 200.0)
    sp = g.setpoint(own, target)
    assert -math.pi / 2 < sp.heading_rad < 0.0
    assert sp.speed_mps == g.gains.max_speed_mps
    # On the slot, flying with the target: hold the target's heading and speed.
    sp = g.setpoint(at_ne(-60.0, 0.0), target)
    assert sp.heading_rad == pytest.approx(0.0, abs=1e-6)
    assert sp.speed_mps == pytest.approx(50.0, abs=1e-3)
    assert sp.alt_m == pytest.approx(ALT0_M, abs=1e-3)


# -- real JSBSim ----------------------------------------------------------------------------------


def test_autopilot_captures_heading_altitude_and_speed() -> None:
    ac = Aircraft(LAT0, LON0, ALT0_M, 0.0, 51.4)
    ap = Autopilot()
    sp = Setpoint(heading_rad=math.radians(120.0), alt_m=ALT0_M + 100.0, speed_mps=56.0)
    for _ in range(int(60.0 / DT_S)):
        s = ac.step(ap.command(ac.state, sp, DT_S))
    assert abs(math.degrees(math.remainder(sp.heading_rad - s.heading_rad, 2 * math.pi))) < 2.0
    assert abs(sp.alt_m - s.alt_m) < 5.0
    assert abs(sp.speed_mps - s.airspeed_mps) < 1.5
    assert abs(math.degrees(s.roll_rad)) < 3.0


def test_autopilot_flies_an_evasive_course() -> None:
    ac = Aircraft(LAT0, LON0, ALT0_M, 45.0, 51.4)
    course = Course.generate(5, 120.0, 45.0, ALT0_M, 51.4)
    assert {s.kind for s in course.segments} - {"cruise"}, "the course should hold an evasive segment"
    ap = Autopilot()
    herr, aerr, t0 = [], [], ac.state.time_s
    for _ in range(int(120.0 / DT_S)):
        sp = course.setpoint_at(ac.state.time_s - t0)
        s = ac.step(ap.command(ac.state, sp, DT_S))
        sp = course.setpoint_at(s.time_s - t0)
        herr.append(abs(math.degrees(math.remainder(sp.heading_rad - s.heading_rad, 2 * math.pi))))
        aerr.append(abs(sp.alt_m - s.alt_m))
    assert np.mean(herr) < 3.0 and np.percentile(herr, 95) < 8.0
    assert np.mean(aerr) < 5.0 and max(aerr) < 25.0


@pytest.mark.parametrize("seed", [0, 3])
def test_two_trackers_hold_their_slots_behind_an_evasive_target(seed: int) -> None:
    heading = 30.0 + 70.0 * seed
    target = Aircraft(LAT0, LON0, ALT0_M, heading, 51.4)
    course = Course.generate(seed, 120.0, heading, ALT0_M, 51.4)
    slots = default_slots(2)
    h = math.radians(heading)
    trackers = [
        offset(
            -300.0 * math.cos(h) - side * 80.0 * math.sin(h),
            -300.0 * math.sin(h) + side * 80.0 * math.cos(h),
            heading,
            56.0,
        )
        for side in (1, -1)
    ]
    guidance = [FormationGuidance(slot) for slot in slots]
    ap = Autopilot()
    distances, t0 = [], target.state.time_s
    for _ in range(int(120.0 / DT_S)):
        controls = [g.command(t.state, target.state, DT_S) for g, t in zip(guidance, trackers, strict=True)]
        target.step(ap.command(target.state, course.setpoint_at(target.state.time_s - t0), DT_S))
        for t, c in zip(trackers, controls, strict=True):
            t.step(c)
        distances.append(
            [slot_distance_m(target.state, t.state, s) for t, s in zip(trackers, slots, strict=True)]
        )
    d = np.asarray(distances)
    assert d[0].min() > 150.0, "the trackers should start well away from their slots"
    assert (d <= 150.0).mean() >= 0.85
    assert d[400:].mean() < 40.0  # after the first 40 s
    assert d[400:].max() < 150.0
    assert min(t.state.agl_m for t in trackers) > 300.0


def test_guidance_recovers_from_a_head_on_start() -> None:
    # Tracker 600 m ahead of the target, flying straight at it: it must turn round and join.
    target = Aircraft(LAT0, LON0, ALT0_M, 0.0, 51.4)
    tracker = offset(600.0, 50.0, 180.0, 51.4, alt_m=ALT0_M + 50.0)
    g, ap = FormationGuidance(Slot(aft_m=60.0, right_m=60.0)), Autopilot()
    sp = Setpoint(0.0, ALT0_M, 51.4)
    distances = []
    for _ in range(int(150.0 / DT_S)):
        c = g.command(tracker.state, target.state, DT_S)
        assert all(-1.0 <= v <= 1.0 for v in (c.aileron, c.elevator, c.rudder)) and 0.0 <= c.throttle <= 1.0
        target.step(ap.command(target.state, sp, DT_S))
        tracker.step(c)
        distances.append(slot_distance_m(target.state, tracker.state, g.slot))
    assert max(distances[-300:]) < 60.0
    assert tracker.state.agl_m > 300.0


def test_guidance_steps_away_from_a_close_neighbour() -> None:
    target = level_state()
    g = FormationGuidance(Slot(aft_m=60.0, right_m=0.0))
    own = at_ne(-60.0, 0.0)
    alone = g.setpoint(own, target)
    # A neighbour 15 m to our right (east) and 5 m above: turn left, go down.
    neighbour = at_ned(-60.0, 15.0, -5.0)
    crowded = g.setpoint(own, target, [neighbour])
    assert crowded.heading_rad < alone.heading_rad - math.radians(5.0)
    assert crowded.alt_m < alone.alt_m - 10.0
    # Outside the avoidance radius nothing changes.
    assert g.setpoint(own, target, [at_ne(-60.0, 80.0)]) == alone


def test_controls_with_trims_takes_only_the_three_trims() -> None:
    from dataclasses import fields, replace

    from agents.link.aircraft_state import Controls

    values = {f.name: 0.01 * (i + 1) for i, f in enumerate(fields(Controls))}
    c, trim = Controls(**values), Controls(aileron_trim=-0.3, elevator_trim=0.2, rudder_trim=0.1)
    assert c.with_trims(trim) == replace(c, aileron_trim=-0.3, elevator_trim=0.2, rudder_trim=0.1)
