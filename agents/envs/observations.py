"""Observation vectors and action conventions shared by the environments (pure).

Every observation is a float32 vector, each entry scaled to order one and clipped to
``[-OBS_LIMIT, OBS_LIMIT]``. Every action is a float32 vector of 4 in ``[-1, 1]``:

* ``attitude`` mode: bank (x ``max_roll_rad``), pitch (x ``max_pitch_rad``), yaw rate beyond the
  coordinated turn (x ``max_yaw_rate_radps``), throttle ((a + 1) / 2) -- held by ``Stabiliser``;
* ``surface`` mode: aileron, elevator, rudder (FlightGear signs), throttle ((a + 1) / 2).

``TargetEnv``, ``SwarmEnv`` (its target policy) and ``TrackerEnv`` all use these functions, so a
policy trained on one reads the same numbers everywhere.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from agents.envs.course import Setpoint
from agents.envs.geometry import (
    GRAVITY_MPS2,
    Slot,
    SlotGeometry,
    ned_to_heading_frame,
    slot_geometry,
    wrap_pi,
)
from agents.envs.stabiliser import AttitudeCommand, Stabiliser
from agents.link.aircraft_state import AircraftState, Controls

ActionMode = Literal["attitude", "surface"]
ACTION_MODES: tuple[ActionMode, ...] = ("attitude", "surface")
OBS_LIMIT = 10.0
ACTION_SIZE = 4
POSITION_SCALE_M = 200.0
VELOCITY_SCALE_MPS = 20.0


@dataclass(frozen=True, slots=True)
class ActionScales:
    """What a full-scale (+/-1) attitude-mode action asks for."""

    max_roll_rad: float = math.radians(50.0)
    max_pitch_rad: float = math.radians(20.0)
    max_yaw_rate_radps: float = 0.3


def _own_terms(s: AircraftState) -> list[float]:
    """Attitude, rates, speed and height of one aircraft (11 numbers)."""
    return [
        s.roll_rad,
        s.pitch_rad,
        s.p_radps,
        s.q_radps,
        s.r_radps,
        s.alpha_rad,
        s.beta_rad,
        s.airspeed_mps / 50.0 - 1.0,
        s.climb_mps / 10.0,
        s.alt_m / 1000.0,
        s.agl_m / 1000.0,
    ]


TARGET_OBS_SIZE = 18


def target_observation(state: AircraftState, setpoint: Setpoint) -> np.ndarray:
    """Heading/altitude/speed errors, setpoint rates and the aircraft's own terms (18 numbers)."""
    heading_err = wrap_pi(setpoint.heading_rad - state.heading_rad)
    values = [
        math.sin(heading_err),
        math.cos(heading_err),
        (setpoint.alt_m - state.alt_m) / 100.0,
        (setpoint.speed_mps - state.airspeed_mps) / 10.0,
        setpoint.turn_rate_radps * 10.0,
        setpoint.climb_mps / 5.0,
        math.atan(setpoint.turn_rate_radps * state.groundspeed_mps / GRAVITY_MPS2),
        *_own_terms(state),
    ]
    return _pack(values)


def tracker_observation_size(max_trackers: int) -> int:
    """Length of a tracker observation padded for ``max_trackers``."""
    return 11 + 3 + 3 + 3 + 4 * (max_trackers - 1)


def tracker_observation(
    own: AircraftState,
    target: AircraftState,
    slot: Slot,
    others: Sequence[AircraftState | None],
    max_trackers: int,
    geometry: SlotGeometry | None = None,
) -> np.ndarray:
    """One tracker's view, in its own heading frame (forward, right, down).

    Own terms (11); the slot's relative position (/200 m) and velocity (/20 m/s) (6); the target's
    heading relative to ours (sin, cos) and its bank (3); then for each of ``max_trackers - 1``
    other trackers its relative position (/200 m) and a 1 marking a present entry (4 each; zeros
    pad absent ones; ``None`` marks a tracker that is not flying). ``geometry``: this step's
    ``slot_geometry`` of the same arguments, when the caller has it already (the reward's).
    """
    if len(others) > max_trackers - 1:
        raise ValueError(f"{len(others)} other trackers do not fit max_trackers={max_trackers}")
    g = geometry if geometry is not None else slot_geometry(target, own, slot, others)
    h = own.heading_rad
    rel_pos = ned_to_heading_frame(g.to_slot_ned_m, h) / POSITION_SCALE_M
    rel_vel = ned_to_heading_frame(g.slot_relative_velocity_ned_mps, h)
    d_heading = wrap_pi(target.heading_rad - h)
    values = [
        *_own_terms(own),
        *rel_pos,
        *(rel_vel / VELOCITY_SCALE_MPS),
        math.sin(d_heading),
        math.cos(d_heading),
        target.roll_rad,
    ]
    for to_other in g.to_others_ned_m:
        if to_other is None:
            values += [0.0, 0.0, 0.0, 0.0]
        else:
            values += [*(ned_to_heading_frame(to_other, h) / POSITION_SCALE_M), 1.0]
    values += [0.0] * (4 * (max_trackers - 1 - len(others)))
    return _pack(values)


def _pack(values: Sequence[float]) -> np.ndarray:
    """float32 vector with NaN -> 0 and everything clipped to +/-OBS_LIMIT (infinities included).

    Plain Python over 18-30 numbers: numpy's ``nan_to_num`` + ``clip`` cost ~25 us here, this ~4 us.
    """
    lim = OBS_LIMIT
    return np.array(
        [0.0 if v != v else lim if v > lim else -lim if v < -lim else v for v in values], dtype=np.float32
    )


def action_to_controls(
    action: np.ndarray,
    mode: ActionMode,
    state: AircraftState,
    stabiliser: Stabiliser,
    dt_s: float,
    scales: ActionScales = ActionScales(),
) -> Controls:
    """Controls for one action vector (see the module docstring); out-of-range entries are clipped."""
    flat = np.asarray(action, dtype=np.float64).reshape(-1)
    if flat.shape != (ACTION_SIZE,):
        raise ValueError(f"action must have {ACTION_SIZE} entries, got shape {np.shape(action)}")
    a = [0.0 if x != x else 1.0 if x > 1.0 else -1.0 if x < -1.0 else x for x in flat.tolist()]
    throttle = 0.5 * (float(a[3]) + 1.0)
    if mode == "surface":
        return Controls(aileron=float(a[0]), elevator=float(a[1]), rudder=float(a[2]), throttle=throttle)
    if mode != "attitude":
        raise ValueError(f"action mode {mode!r} is not one of {ACTION_MODES}")
    cmd = AttitudeCommand(
        roll_rad=float(a[0]) * scales.max_roll_rad,
        pitch_rad=float(a[1]) * scales.max_pitch_rad,
        yaw_rate_radps=float(a[2]) * scales.max_yaw_rate_radps,
        throttle=throttle,
    )
    return stabiliser.command(state, cmd, dt_s)
