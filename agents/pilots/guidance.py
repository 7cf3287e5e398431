"""The scripted pilot: PID autopilot (heading, altitude, speed) and formation guidance (pure).

``Autopilot`` flies a ``Setpoint``: heading error -> bank command, altitude error -> climb-rate
command -> pitch command, speed error -> throttle, all with limits and anti-windup, inner loops in
``Stabiliser``; the setpoint's turn and climb rates are fed forward. ``FormationGuidance`` turns
the target's state into a setpoint for a tracker -- a velocity field around the slot: fly the
slot's own velocity (the target's, plus the slot's swing as the target turns), plus a correction
proportional to the slot error predicted ``lead_s`` ahead from the relative velocity (a PD law,
saturating into pure pursuit far out), plus a push away from any aircraft within
``avoid_radius_m`` -- and flies it with an ``Autopilot``. It is the baseline every learned tracker
is compared with and what flies an aircraft whose agent has died, so it never raises on odd
states: it clips.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from agents.envs.course import Setpoint
from agents.envs.geometry import (
    Slot,
    relative_ned_m,
    slot_relative_ned_m,
    slot_velocity_ned_mps,
    turn_bank_rad,
    turn_rate_radps,
    wrap_pi,
)
from agents.envs.stabiliser import AttitudeCommand, Stabiliser, StabiliserGains, clip, integrate_anti_windup
from agents.link.aircraft_state import AircraftState, Controls


@dataclass(frozen=True, slots=True)
class AutopilotGains:
    """Outer-loop gains and limits for the c172p (tuned against JSBSim 1.3.3)."""

    heading_p: float = 1.4
    """Bank (rad) per radian of heading error."""
    max_bank_rad: float = math.radians(40.0)
    """Bank limit of heading changes (40 deg: 1.3 g, well inside the c172p's envelope)."""
    alt_p: float = 0.12
    """Climb rate (m/s) per metre of altitude error."""
    max_climb_mps: float = 4.0
    """Climb-rate command limit."""
    max_descent_mps: float = 7.0
    """Descent-rate command limit."""
    climb_p: float = 0.035
    """Pitch (rad) per m/s of climb-rate error."""
    climb_i: float = 0.01
    """Pitch (rad) per m of integrated climb-rate error (finds the attitude of level flight)."""
    pitch_trim_rad: float = math.radians(1.0)
    """Pitch attitude of level flight near 50 m/s, the integrator's starting point."""
    bank_pitch_rad: float = math.radians(4.0)
    """Extra pitch per unit of (1/cos(bank) - 1): a banked wing needs more lift."""
    speed_p: float = 0.16
    """Throttle per m/s of airspeed error."""
    speed_i: float = 0.02
    """Throttle per m of integrated airspeed error."""
    throttle_trim: float = 0.65
    """Throttle of level flight near 50 m/s, the integrator's starting point."""
    min_throttle: float = 0.05
    """Keep the engine turning."""
    integral_limit: float = 0.35
    """Limit on every outer-loop integrator (rad of pitch or throttle fraction)."""
    stabiliser: StabiliserGains = StabiliserGains()
    """Inner loops."""


@dataclass(slots=True)
class Autopilot:
    """PID heading/altitude/speed hold producing ``Controls``; ``reset()`` between episodes."""

    gains: AutopilotGains = field(default_factory=AutopilotGains)
    stabiliser: Stabiliser = field(init=False)
    _pitch_int: float = 0.0
    _throttle_int: float = 0.0

    def __post_init__(self) -> None:
        self.stabiliser = Stabiliser(self.gains.stabiliser)

    def reset(self) -> None:
        """Forget every integrator."""
        self.stabiliser.reset()
        self._pitch_int = 0.0
        self._throttle_int = 0.0

    def attitude(self, state: AircraftState, setpoint: Setpoint, dt_s: float) -> AttitudeCommand:
        """The attitude command the outer loops ask of the stabiliser."""
        g = self.gains
        heading_err = wrap_pi(setpoint.heading_rad - state.heading_rad)
        # Coordinated-turn bank for the setpoint's own turn rate, plus the correction.
        bank_ff = turn_bank_rad(setpoint.turn_rate_radps, state.groundspeed_mps)
        roll = clip(bank_ff + g.heading_p * heading_err, -g.max_bank_rad, g.max_bank_rad)

        climb_wanted = setpoint.climb_mps + g.alt_p * (setpoint.alt_m - state.alt_m)
        climb_cmd = clip(climb_wanted, -g.max_descent_mps, g.max_climb_mps)
        climb_err = climb_cmd - state.climb_mps
        pitch_pd = g.pitch_trim_rad + g.climb_p * climb_err + g.bank_pitch_rad * (1.0 / math.cos(roll) - 1.0)
        max_pitch = g.stabiliser.max_pitch_rad
        self._pitch_int = integrate_anti_windup(
            self._pitch_int, g.climb_i * climb_err * dt_s, pitch_pd, max_pitch, g.integral_limit
        )
        pitch = clip(pitch_pd + self._pitch_int, -max_pitch, max_pitch)

        speed_err = setpoint.speed_mps - state.airspeed_mps
        thr_pd = g.throttle_trim + g.speed_p * speed_err
        self._throttle_int = integrate_anti_windup(
            self._throttle_int, g.speed_i * speed_err * dt_s, thr_pd - 0.5, 0.5, g.integral_limit
        )
        throttle = clip(thr_pd + self._throttle_int, g.min_throttle, 1.0)
        return AttitudeCommand(roll_rad=roll, pitch_rad=pitch, yaw_rate_radps=0.0, throttle=throttle)

    def command(self, state: AircraftState, setpoint: Setpoint, dt_s: float) -> Controls:
        """Surface and throttle commands that fly ``setpoint`` over the next ``dt_s`` seconds."""
        return self.stabiliser.command(state, self.attitude(state, setpoint, dt_s), dt_s)


@dataclass(frozen=True, slots=True)
class GuidanceGains:
    """Formation-guidance law parameters."""

    position_gain_per_s: float = 0.24
    """Velocity correction (m/s) per metre of predicted horizontal slot error."""
    max_correction_mps: float = 40.0
    """Largest correction: beyond ~ this / gain metres the law is pure pursuit of the lead point."""
    lead_s: float = 3.0
    """The slot error is predicted this far ahead from the relative velocity (the law's damping)."""
    turn_lead_s: float = 0.0
    """Turn the slot's velocity with the target this far ahead (0: off; the turn-rate feedforward
    does this job better, measured)."""
    min_speed_mps: float = 42.0
    """Slowest airspeed the tracker is asked to fly (c172p stall ~25 m/s, 2 g margin)."""
    max_speed_mps: float = 68.0
    """Fastest (full throttle in level flight)."""
    min_alt_m: float = 150.0
    """Never commanded below this altitude, whatever the target does."""
    avoid_radius_m: float = 45.0
    """Other aircraft closer than this push the tracker away (c172p span: 11 m)."""
    avoid_speed_mps: float = 12.0
    """Horizontal push at zero distance, fading linearly to 0 at ``avoid_radius_m``."""
    avoid_alt_m: float = 25.0
    """Vertical step-away at zero distance: the lower aircraft goes down, the higher one up."""


@dataclass(slots=True)
class FormationGuidance:
    """Holds a tracker in ``slot`` behind the target; ``command(own, target, dt_s) -> Controls``."""

    slot: Slot
    gains: GuidanceGains = field(default_factory=GuidanceGains)
    autopilot: Autopilot = field(default_factory=Autopilot)

    def reset(self) -> None:
        """Forget the autopilot's integrators."""
        self.autopilot.reset()

    def setpoint(
        self, own: AircraftState, target: AircraftState, others: Sequence[AircraftState] = ()
    ) -> Setpoint:
        """The heading, altitude and speed that bring ``own`` onto the slot and keep it there.

        ``others``: aircraft to keep clear of (the other trackers; the target is always avoided).
        """
        g = self.gains
        to_slot = slot_relative_ned_m(target, own, self.slot)
        v_slot = slot_velocity_ned_mps(target, self.slot)[:2]
        v_own = np.array([own.v_north_mps, own.v_east_mps])
        # Predicted error: position error plus relative velocity times the lead (a PD law).
        error = to_slot[:2] + (v_slot - v_own) * g.lead_s
        correction = g.position_gain_per_s * error
        norm = float(np.linalg.norm(correction))
        if norm > g.max_correction_mps:
            correction *= g.max_correction_mps / norm
        omega = turn_rate_radps(target)
        push, step_up = self._avoidance(own, (target, *others))
        v_des = _rotate_ne(v_slot, omega * g.turn_lead_s) + correction + push
        heading = math.atan2(float(v_des[1]), float(v_des[0]))
        # Ground speed wanted -> airspeed command (they differ only by the wind).
        speed = float(np.linalg.norm(v_des)) + (own.airspeed_mps - own.groundspeed_mps)
        airspeed = clip(speed, g.min_speed_mps, g.max_speed_mps)
        alt = max(own.alt_m - float(to_slot[2]) + step_up, g.min_alt_m)
        # Feedforward: the slot turns and climbs with the target.
        return Setpoint(heading, alt, airspeed, turn_rate_radps=omega, climb_mps=target.climb_mps)

    def _avoidance(self, own: AircraftState, others: Sequence[AircraftState]) -> tuple[np.ndarray, float]:
        """Horizontal velocity push and altitude step away from every aircraft inside the radius."""
        g = self.gains
        push, step_up = np.zeros(2), 0.0
        for other in others:
            away = -relative_ned_m(own, other)  # from the other aircraft to us
            distance = float(np.linalg.norm(away))
            if distance >= g.avoid_radius_m or distance < 1e-6:
                continue
            weight = 1.0 - distance / g.avoid_radius_m
            horizontal = float(np.linalg.norm(away[:2]))
            if horizontal > 1e-6:
                push += g.avoid_speed_mps * weight * away[:2] / horizontal
            # NED down is positive: the one above (away[2] < 0) climbs; a tie goes up.
            step_up += g.avoid_alt_m * weight * (1.0 if away[2] <= 0.0 else -1.0)
        return push, step_up

    def command(
        self, own: AircraftState, target: AircraftState, dt_s: float, others: Sequence[AircraftState] = ()
    ) -> Controls:
        """Controls for ``own`` over the next ``dt_s`` seconds, keeping clear of ``others``."""
        return self.autopilot.command(own, self.setpoint(own, target, others), dt_s)


def _rotate_ne(vec_ne: np.ndarray, angle_rad: float) -> np.ndarray:
    """A horizontal (north, east) vector turned clockwise (like a heading) by ``angle_rad``."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([c * vec_ne[0] - s * vec_ne[1], s * vec_ne[0] + c * vec_ne[1]])
