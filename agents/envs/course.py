"""Seeded random courses for the target: heading, altitude and speed schedules with evasive segments.

A course is a list of segments. Each segment moves the setpoint from where the previous one left
it, at a rate a c172p can follow (standard-rate or hard turns, climbs, dives, speed changes), then
holds it. ``setpoint_at(t_s)`` is pure and exact: the same seed gives the same course, always.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agents.envs.geometry import wrap_pi

KINDS = ("cruise", "hard_turn", "climb", "dive", "jink")


@dataclass(frozen=True, slots=True)
class Setpoint:
    """What the aircraft should fly now: true heading, altitude above sea level, airspeed."""

    heading_rad: float
    alt_m: float
    speed_mps: float
    turn_rate_radps: float = 0.0
    """Feedforward: rate at which the heading setpoint is moving (positive turning right)."""
    climb_mps: float = 0.0
    """Feedforward: rate at which the altitude setpoint is moving (positive up)."""


@dataclass(frozen=True, slots=True)
class CourseConfig:
    """Bounds of a generated course (defaults: what a c172p flies comfortably)."""

    min_alt_m: float = 600.0
    """Lowest altitude a segment may command (well above the ground at sea level)."""
    max_alt_m: float = 1500.0
    """Highest altitude a segment may command."""
    min_speed_mps: float = 45.0
    """Slowest commanded airspeed (c172p stall is ~25 m/s clean; keep a margin for 2 g turns)."""
    max_speed_mps: float = 58.0
    """Fastest commanded airspeed; below the c172p's ~68 m/s full-throttle speed so trackers can catch up."""
    segment_s: tuple[float, float] = (10.0, 25.0)
    """Range of segment durations (s)."""
    cruise_turn_radps: float = math.radians(3.0)
    """Standard-rate turn for cruise segments."""
    hard_turn_radps: float = math.radians(6.0)
    """Evasive turn rate: twice standard rate, about 30 degrees of bank at 50 m/s."""
    hard_turn_max_speed_mps: float = 53.0
    """Hard turns and jinks are flown no faster than this, so a tracker on the outside of the turn
    (faster, more bank) stays inside the c172p's envelope: 60 m outside at 6 deg/s and 53 m/s it
    needs ~59 m/s and ~32 degrees of bank."""
    climb_mps: float = 2.5
    """Climb rate of climb segments (a c172p near 50 m/s sustains ~3 m/s at full power)."""
    dive_mps: float = 5.0
    """Descent rate of dive segments."""
    accel_mps2: float = 0.5
    """Rate at which the speed setpoint moves."""
    evasive_prob: float = 0.5
    """Probability that a segment is evasive (hard turn, climb, dive or jink) rather than cruise."""

    def __post_init__(self) -> None:
        if not self.min_alt_m < self.max_alt_m:
            raise ValueError(f"min_alt_m {self.min_alt_m} must be below max_alt_m {self.max_alt_m}")
        if not 0.0 < self.min_speed_mps < self.max_speed_mps:
            raise ValueError(f"speed band ({self.min_speed_mps}, {self.max_speed_mps}) is not valid")
        if not 0.0 < self.segment_s[0] <= self.segment_s[1]:
            raise ValueError(f"segment_s {self.segment_s} must be 0 < low <= high")
        if not 0.0 <= self.evasive_prob <= 1.0:
            raise ValueError(f"evasive_prob {self.evasive_prob} must be within [0, 1]")


@dataclass(frozen=True, slots=True)
class Segment:
    """One leg: from the start values, move by the deltas at the given rates, then hold."""

    kind: str
    start_s: float
    duration_s: float
    heading_start_rad: float
    heading_delta_rad: float
    turn_rate_radps: float
    alt_start_m: float
    alt_end_m: float
    climb_rate_mps: float
    speed_start_mps: float
    speed_end_mps: float
    accel_mps2: float

    def setpoint(self, t_s: float) -> Setpoint:
        """The setpoint ``t_s`` seconds into the course (clamped to this segment)."""
        tau = min(max(t_s - self.start_s, 0.0), self.duration_s)
        turned = min(abs(self.heading_delta_rad), self.turn_rate_radps * tau)
        heading = wrap_pi(self.heading_start_rad + math.copysign(turned, self.heading_delta_rad))
        turning = turned < abs(self.heading_delta_rad) and tau < self.duration_s
        alt = _ramp(self.alt_start_m, self.alt_end_m, self.climb_rate_mps, tau)
        climbing = alt != self.alt_end_m and tau < self.duration_s
        return Setpoint(
            heading_rad=heading,
            alt_m=alt,
            speed_mps=_ramp(self.speed_start_mps, self.speed_end_mps, self.accel_mps2, tau),
            turn_rate_radps=math.copysign(self.turn_rate_radps, self.heading_delta_rad) if turning else 0.0,
            climb_mps=math.copysign(self.climb_rate_mps, self.alt_end_m - self.alt_start_m)
            if climbing
            else 0.0,
        )


def _ramp(start: float, end: float, rate: float, tau: float) -> float:
    step = min(abs(end - start), rate * tau)
    return start + math.copysign(step, end - start)


@dataclass(frozen=True, slots=True)
class Course:
    """A generated schedule; ``setpoint_at(t_s)`` is what the target should fly at time ``t_s``."""

    seed: int
    duration_s: float
    segments: tuple[Segment, ...]

    @classmethod
    def generate(
        cls,
        seed: int,
        duration_s: float,
        start_heading_deg: float,
        start_alt_m: float,
        start_speed_mps: float,
        config: CourseConfig = CourseConfig(),
    ) -> Course:
        """A random course of at least ``duration_s`` seconds starting from the given flight state."""
        if duration_s <= 0.0:
            raise ValueError(f"duration_s must be positive, got {duration_s}")
        rng = np.random.default_rng(seed)
        heading = wrap_pi(math.radians(start_heading_deg))
        alt = float(np.clip(start_alt_m, config.min_alt_m, config.max_alt_m))
        speed = float(np.clip(start_speed_mps, config.min_speed_mps, config.max_speed_mps))
        segments: list[Segment] = []
        t = 0.0
        while t < duration_s:
            evasive = rng.random() < config.evasive_prob
            kind = str(rng.choice(KINDS[1:])) if evasive else "cruise"
            for seg in _make(kind, rng, config, t, heading, alt, speed):
                segments.append(seg)
                end = seg.setpoint(seg.start_s + seg.duration_s)
                heading, alt, speed = end.heading_rad, end.alt_m, end.speed_mps
                t = seg.start_s + seg.duration_s
        return cls(seed=seed, duration_s=float(duration_s), segments=tuple(segments))

    @classmethod
    def draw(
        cls,
        rng: np.random.Generator,
        duration_s: float,
        start_alt_m: float,
        start_speed_mps: float,
        config: CourseConfig = CourseConfig(),
    ) -> tuple[float, Course]:
        """A start heading (deg, uniform) and a course from it, both drawn from ``rng`` (an episode's)."""
        heading_deg = float(rng.uniform(0.0, 360.0))
        seed = int(rng.integers(0, 2**31 - 1))
        return heading_deg, cls.generate(seed, duration_s, heading_deg, start_alt_m, start_speed_mps, config)

    def setpoint_at(self, t_s: float) -> Setpoint:
        """The setpoint at ``t_s`` seconds (before 0: the start; after the end: the last hold)."""
        for seg in self.segments:
            if t_s < seg.start_s + seg.duration_s:
                return seg.setpoint(t_s)
        last = self.segments[-1]
        return last.setpoint(last.start_s + last.duration_s)

    def segment_at(self, t_s: float) -> Segment:
        """The segment flying at ``t_s``."""
        for seg in self.segments:
            if t_s < seg.start_s + seg.duration_s:
                return seg
        return self.segments[-1]


def _make(
    kind: str, rng: np.random.Generator, cfg: CourseConfig, t: float, heading: float, alt: float, speed: float
) -> list[Segment]:
    """The segment(s) of one leg of the given kind."""

    def seg(
        kind: str, dur: float, dpsi: float, rate: float, alt_end: float, climb: float, v_end: float
    ) -> Segment:
        alt_end = float(np.clip(alt_end, cfg.min_alt_m, cfg.max_alt_m))
        v_end = float(np.clip(v_end, cfg.min_speed_mps, cfg.max_speed_mps))
        return Segment(kind, t, dur, heading, dpsi, rate, alt, alt_end, climb, speed, v_end, cfg.accel_mps2)

    lo, hi = cfg.segment_s
    side = 1.0 if rng.random() < 0.5 else -1.0
    if kind == "cruise":
        dpsi = side * rng.uniform(0.0, math.radians(90.0))
        dalt = rng.uniform(-100.0, 100.0)
        v = rng.uniform(cfg.min_speed_mps, cfg.max_speed_mps)
        return [
            seg(kind, rng.uniform(lo, hi), dpsi, cfg.cruise_turn_radps, alt + dalt, cfg.climb_mps * 0.6, v)
        ]
    if kind == "hard_turn":
        dpsi = side * rng.uniform(math.radians(90.0), math.radians(240.0))
        dur = abs(dpsi) / cfg.hard_turn_radps + rng.uniform(2.0, 6.0)
        v = rng.uniform(cfg.min_speed_mps, min(cfg.hard_turn_max_speed_mps, cfg.max_speed_mps))
        return [seg(kind, dur, dpsi, cfg.hard_turn_radps, alt, cfg.climb_mps, v)]
    if kind == "climb":
        dalt = rng.uniform(80.0, 200.0)
        dur = dalt / cfg.climb_mps + rng.uniform(2.0, 6.0)
        dpsi = side * rng.uniform(0.0, math.radians(45.0))
        return [
            seg(kind, dur, dpsi, cfg.cruise_turn_radps, alt + dalt, cfg.climb_mps, cfg.min_speed_mps + 2.0)
        ]
    if kind == "dive":
        dalt = rng.uniform(80.0, 250.0)
        dur = dalt / cfg.dive_mps + rng.uniform(2.0, 6.0)
        dpsi = side * rng.uniform(0.0, math.radians(45.0))
        return [seg(kind, dur, dpsi, cfg.cruise_turn_radps, alt - dalt, cfg.dive_mps, cfg.max_speed_mps)]
    if kind == "jink":
        # Alternating hard turns: each leg starts where the previous one ended.
        out: list[Segment] = []
        for _ in range(int(rng.integers(2, 4))):
            dpsi = side * rng.uniform(math.radians(45.0), math.radians(90.0))
            dur = abs(dpsi) / cfg.hard_turn_radps + rng.uniform(1.0, 3.0)
            v = min(speed, cfg.hard_turn_max_speed_mps)
            leg = seg(kind, dur, dpsi, cfg.hard_turn_radps, alt, cfg.climb_mps, v)
            out.append(leg)
            end = leg.setpoint(leg.start_s + leg.duration_s)
            t, heading, speed = leg.start_s + leg.duration_s, end.heading_rad, end.speed_mps
            side = -side
        return out
    raise ValueError(f"unknown segment kind {kind!r}; expected one of {KINDS}")
