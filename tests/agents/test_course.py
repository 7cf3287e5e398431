"""Generated courses: reproducible, continuous, inside the c172p's bounds, with evasive segments."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.envs.course import Course, CourseConfig, Segment
from agents.envs.geometry import wrap_pi

DEFAULT = CourseConfig()


def gen(seed: int, duration_s: float = 300.0, config: CourseConfig = DEFAULT) -> Course:
    return Course.generate(
        seed, duration_s, start_heading_deg=90.0, start_alt_m=900.0, start_speed_mps=52.0, config=config
    )


def test_same_seed_same_course_other_seed_other_course() -> None:
    assert gen(7) == gen(7)
    assert gen(7).segments != gen(8).segments


def test_starts_at_the_start_and_covers_the_duration() -> None:
    course = gen(3, duration_s=120.0)
    sp = course.setpoint_at(0.0)
    assert sp.heading_rad == pytest.approx(math.pi / 2)
    assert sp.alt_m == pytest.approx(900.0)
    assert sp.speed_mps == pytest.approx(52.0)
    last = course.segments[-1]
    assert last.start_s + last.duration_s >= 120.0
    # Segments tile time with no gap.
    for a, b in zip(course.segments, course.segments[1:], strict=False):
        assert b.start_s == pytest.approx(a.start_s + a.duration_s)


@pytest.mark.parametrize("seed", range(20))
def test_setpoints_stay_in_bounds_and_move_at_flyable_rates(seed: int) -> None:
    cfg = CourseConfig()
    course = gen(seed, duration_s=600.0)
    dt = 0.1
    t = np.arange(0.0, 600.0, dt)
    sps = [course.setpoint_at(x) for x in t]
    alt = np.array([s.alt_m for s in sps])
    speed = np.array([s.speed_mps for s in sps])
    heading = np.array([s.heading_rad for s in sps])
    assert alt.min() >= cfg.min_alt_m - 1e-9 and alt.max() <= cfg.max_alt_m + 1e-9
    assert speed.min() >= cfg.min_speed_mps - 1e-9 and speed.max() <= cfg.max_speed_mps + 1e-9
    turn = np.abs([wrap_pi(b - a) for a, b in zip(heading, heading[1:], strict=False)]) / dt
    assert turn.max() <= cfg.hard_turn_radps + 1e-6
    assert np.abs(np.diff(alt)).max() / dt <= max(cfg.climb_mps, cfg.dive_mps) + 1e-6
    assert np.abs(np.diff(speed)).max() / dt <= cfg.accel_mps2 + 1e-6


def test_feedforward_rates_match_the_setpoint_motion() -> None:
    course = gen(11, duration_s=600.0)
    checked = 0
    for t in np.arange(0.05, 600.0, 1.3):
        a, b = course.setpoint_at(t), course.setpoint_at(t + 0.01)
        seg = course.segment_at(t)
        if seg is not course.segment_at(t + 0.01) or (a.turn_rate_radps, a.climb_mps) != (
            b.turn_rate_radps,
            b.climb_mps,
        ):
            continue  # a ramp ends inside the window
        checked += 1
        assert wrap_pi(b.heading_rad - a.heading_rad) / 0.01 == pytest.approx(a.turn_rate_radps, abs=1e-6)
        assert (b.alt_m - a.alt_m) / 0.01 == pytest.approx(a.climb_mps, abs=1e-6)
    assert checked > 400


def test_evasive_segments_occur() -> None:
    kinds = {s.kind for seed in range(10) for s in gen(seed, duration_s=600.0).segments}
    assert {"hard_turn", "climb", "dive", "jink", "cruise"} <= kinds
    hard = [s for seed in range(10) for s in gen(seed, 600.0).segments if s.kind == "hard_turn"]
    assert all(abs(s.heading_delta_rad) >= math.radians(90.0) - 1e-9 for s in hard)


def test_segment_ramps_then_holds() -> None:
    seg = Segment(
        "climb", 10.0, 20.0, 0.0, math.radians(30.0), math.radians(3.0), 900.0, 925.0, 2.5, 50.0, 45.0, 0.5
    )
    mid = seg.setpoint(15.0)  # 5 s in: 15 deg turned, 12.5 m climbed, 2.5 m/s slower
    assert mid.heading_rad == pytest.approx(math.radians(15.0))
    assert mid.alt_m == pytest.approx(912.5)
    assert mid.speed_mps == pytest.approx(47.5)
    end = seg.setpoint(29.0)
    assert end.heading_rad == pytest.approx(math.radians(30.0)) and end.alt_m == pytest.approx(925.0)
    assert end.speed_mps == pytest.approx(45.0) and end.turn_rate_radps == 0.0 and end.climb_mps == 0.0


def test_bad_config_and_duration_are_refused() -> None:
    with pytest.raises(ValueError, match="min_alt_m"):
        CourseConfig(min_alt_m=2000.0, max_alt_m=1000.0)
    with pytest.raises(ValueError, match="duration_s"):
        gen(0, duration_s=0.0)
