"""Attitude-command actions -> surface commands, on the agent side.

An agent in attitude-command mode asks for a bank angle, a pitch attitude, a yaw rate *beyond the
coordinated-turn rate* and a throttle lever; the stabiliser turns that into aileron, elevator and
rudder with PID loops on the reported attitude and body rates. It uses only what the testbed-state
protocol carries, so it flies a real FlightGear exactly as it flies our fdm_server.

Sign conventions are FlightGear's: aileron +1 rolls right, elevator -1 (stick back) pitches up,
rudder +1 yaws right.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from agents.envs.geometry import GRAVITY_MPS2
from agents.link.aircraft_state import AircraftState, Controls


def clip(x: float, lo: float, hi: float) -> float:
    """``x`` limited to [lo, hi]."""
    return lo if x < lo else hi if x > hi else x


@dataclass(frozen=True, slots=True)
class AttitudeCommand:
    """Setpoints of the attitude-command action mode (SI)."""

    roll_rad: float
    pitch_rad: float
    yaw_rate_radps: float = 0.0
    throttle: float = 0.7


@dataclass(frozen=True, slots=True)
class StabiliserGains:
    """PID gains for the c172p at 45-65 m/s (tuned against JSBSim 1.3.3 at 120 Hz, 10 Hz decisions)."""

    roll_p: float = 1.6
    """Aileron per radian of bank error."""
    roll_i: float = 0.3
    """Aileron per radian-second of bank error."""
    roll_d: float = 0.25
    """Aileron per rad/s of roll rate (damping)."""
    pitch_p: float = 2.5
    """Elevator per radian of pitch error."""
    pitch_i: float = 0.9
    """Elevator per radian-second of pitch error (finds the trim)."""
    pitch_d: float = 0.6
    """Elevator per rad/s of pitch rate (damping)."""
    yaw_p: float = 1.0
    """Rudder per rad/s of yaw-rate error."""
    integral_limit: float = 0.6
    """Largest surface deflection an integrator may hold (anti-windup)."""
    max_roll_rad: float = math.radians(50.0)
    """Bank commands are clipped to this."""
    max_pitch_rad: float = math.radians(20.0)
    """Pitch commands are clipped to +/- this."""


@dataclass(slots=True)
class Stabiliser:
    """Holds an ``AttitudeCommand`` with PID loops; ``reset()`` between episodes."""

    gains: StabiliserGains = field(default_factory=StabiliserGains)
    _roll_int: float = 0.0
    _pitch_int: float = 0.0

    def reset(self) -> None:
        """Forget the integrators."""
        self._roll_int = 0.0
        self._pitch_int = 0.0

    def command(self, state: AircraftState, cmd: AttitudeCommand, dt_s: float) -> Controls:
        """Surface commands that drive ``state`` toward ``cmd`` over the next ``dt_s`` seconds."""
        g = self.gains
        roll_cmd = clip(cmd.roll_rad, -g.max_roll_rad, g.max_roll_rad)
        pitch_cmd = clip(cmd.pitch_rad, -g.max_pitch_rad, g.max_pitch_rad)
        roll_err = roll_cmd - state.roll_rad
        pitch_err = pitch_cmd - state.pitch_rad

        aileron_pd = g.roll_p * roll_err - g.roll_d * state.p_radps
        self._roll_int = integrate_anti_windup(
            self._roll_int, g.roll_i * roll_err * dt_s, aileron_pd, 1.0, g.integral_limit
        )
        aileron = clip(aileron_pd + self._roll_int, -1.0, 1.0)

        # Stick back (negative) pitches up; pitch-rate damping pushes against q.
        elevator_pd = -(g.pitch_p * pitch_err) + g.pitch_d * state.q_radps
        self._pitch_int = integrate_anti_windup(
            self._pitch_int, -g.pitch_i * pitch_err * dt_s, elevator_pd, 1.0, g.integral_limit
        )
        elevator = clip(elevator_pd + self._pitch_int, -1.0, 1.0)

        r_coord = coordinated_yaw_rate_radps(state)
        rudder = clip(g.yaw_p * (cmd.yaw_rate_radps + r_coord - state.r_radps), -1.0, 1.0)
        return Controls(
            aileron=aileron, elevator=elevator, rudder=rudder, throttle=clip(cmd.throttle, 0.0, 1.0)
        )


def coordinated_yaw_rate_radps(state: AircraftState) -> float:
    """Body yaw rate of a coordinated level turn at the current bank and airspeed."""
    speed = max(state.airspeed_mps, 10.0)
    return GRAVITY_MPS2 * math.sin(state.roll_rad) * math.cos(state.pitch_rad) / speed


def integrate_anti_windup(
    integral: float, increment: float, proportional: float, limit_out: float, limit_int: float
) -> float:
    """Conditional integration about a symmetric output limit (anti-windup): stop winding once the
    output (``proportional + integral``) saturates in the increment's direction."""
    total = proportional + integral
    if (total >= limit_out and increment > 0.0) or (total <= -limit_out and increment < 0.0):
        return integral
    return clip(integral + increment, -limit_int, limit_int)
