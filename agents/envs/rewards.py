"""Rewards (pure): the tracker's formation reward in three modes, safety penalties, the target's task.

Tracker reward = formation term (what the mode pays) - safety penalties (always paid at once: a
penalty delayed past a crash teaches nothing).

* ``dense``: the formation term every step:
  ``exp(-d / distance_scale_m) + closing_weight * clip(closing / closing_scale_mps, -1, 1)
  + heading_weight * (1 + cos(heading error)) / 2``.
* ``delayed``: the same terms accumulated and paid as one sum every ``delay_steps`` steps (and at
  the end of the episode), zero in between -- the delayed-reward problem the ICM is there to solve.
  The default delay is 50 steps, 5 s at 10 Hz; a delay no longer than one A3C rollout would hand
  every rollout its reward anyway, so trainers check it with ``check_delay``.
* ``sparse``: ``capture_bonus`` on steps where the tracker is inside ``capture_radius_m``, else 0.

Optional potential-based shaping (Ng, Harada & Russell 1999), paid every step in every mode:
``F = shaping_gamma * Phi(s') - Phi(s)`` with ``Phi(s) = shaping_weight * (shaping_cap_m - min(d,
shaping_cap_m)) / shaping_scale_m`` -- minus the scaled slot distance, plus the constant that makes it 0
from the cap on -- and ``Phi = 0`` at a terminal state, so the optimal policy of the unshaped reward is
kept (with ``shaping_gamma`` equal to the learner's discount). The constant matters in practice though
not in theory: with ``Phi = -w d / scale`` a terminal state pays ``+w d / scale``, and getting lost
(terminated past ``SwarmEnvConfig.max_slot_distance_m``) is then the best-paid act of an episode;
measured, a policy trained so flew away. With the offset ``Phi >= 0``, ending an episode never pays
(``F = -Phi(s) <= 0``) and a lost tracker gets nothing. Off by default (``shaping_weight = 0``).

Safety penalties, each a ramp from 0 at its threshold to its weight at zero:
separation from every other tracker below ``min_separation_m``; height above ground below
``min_agl_m``; airspeed below ``min_airspeed_mps`` (the c172p stalls near 25 m/s clean).

The target's reward follows LAG's heading task: the geometric mean of Gaussian scores of the
heading, altitude, speed and roll errors (scales 5 deg, 15.24 m, 24 m/s... see ``TargetRewardConfig``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from agents.envs.geometry import Slot, SlotGeometry, slot_geometry, wrap_pi
from agents.link.aircraft_state import AircraftState

RewardMode = Literal["dense", "delayed", "sparse"]
REWARD_MODES: tuple[RewardMode, ...] = ("dense", "delayed", "sparse")

MIN_DELAY_S = 5.0
"""Shortest delay ``check_delay`` accepts, simulated seconds: long enough that credit must travel
across several rollouts and manoeuvres, not just across one step."""


@dataclass(frozen=True, slots=True)
class TrackerRewardConfig:
    """Weights, scales and mode of the tracker reward."""

    mode: RewardMode = "dense"
    """``dense`` (every step), ``delayed`` (every ``delay_steps``) or ``sparse`` (inside capture radius)."""
    distance_scale_m: float = 100.0
    """Distance term ``exp(-d / scale)``: 1 on the slot, 0.37 at this distance."""
    closing_weight: float = 0.3
    """Weight of the closing-speed term (positive while closing on the slot)."""
    closing_scale_mps: float = 10.0
    """Closing speed that earns the full closing weight."""
    heading_weight: float = 0.2
    """Weight of the heading-alignment term (1 aligned with the target, 0 opposite)."""
    delay_steps: int = 50
    """``delayed`` mode: pay the accumulated formation reward every this many steps (50 = 5 s at 10 Hz,
    longer than the longest rollout Table 1 allows, 20)."""
    capture_radius_m: float = 50.0
    """``sparse`` mode: distance to the slot that counts as holding it."""
    capture_bonus: float = 1.0
    """``sparse`` mode: reward per step inside the capture radius."""
    min_separation_m: float = 30.0
    """Separation from another tracker below which the separation penalty starts."""
    separation_weight: float = 2.0
    """Separation penalty at zero separation (per other tracker)."""
    min_agl_m: float = 150.0
    """Height above ground below which the ground penalty starts."""
    ground_weight: float = 2.0
    """Ground penalty at zero height."""
    min_airspeed_mps: float = 33.0
    """Airspeed below which the stall penalty starts (c172p stall ~25 m/s clean)."""
    stall_weight: float = 2.0
    """Stall penalty at zero airspeed."""
    shaping_weight: float = 0.0
    """Potential-based shaping: ``Phi = shaping_weight * (cap - min(d, cap)) / scale``; 0 turns it off."""
    shaping_scale_m: float = 100.0
    """Slot distance that is worth ``shaping_weight`` of potential."""
    shaping_cap_m: float = 1000.0
    """Potential is 0 from this slot distance on (and at a terminal state), ``shaping_weight * cap /
    scale`` on the slot."""
    shaping_gamma: float = 0.99
    """Discount in ``F = gamma * Phi(s') - Phi(s)``; must equal the learner's (``Args.gamma``) for the
    optimum to be kept exactly."""

    def __post_init__(self) -> None:
        if self.mode not in REWARD_MODES:
            raise ValueError(f"reward mode {self.mode!r} is not one of {REWARD_MODES}")
        if self.delay_steps < 1:
            raise ValueError(f"delay_steps must be >= 1, got {self.delay_steps}")
        if self.shaping_weight < 0.0 or not 0.0 < self.shaping_gamma <= 1.0:
            raise ValueError(
                f"shaping_weight must be >= 0 and shaping_gamma in (0, 1], got {self.shaping_weight}, "
                f"{self.shaping_gamma}"
            )
        for name in (
            "distance_scale_m",
            "closing_scale_mps",
            "capture_radius_m",
            "min_separation_m",
            "min_agl_m",
            "min_airspeed_mps",
            "shaping_scale_m",
            "shaping_cap_m",
        ):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")


def check_delay(cfg: TrackerRewardConfig, rollout_length: int, dt_s: float) -> None:
    """Refuse a ``delayed`` reward that does not delay: ``delay_steps`` must cover ``MIN_DELAY_S`` of
    flight at ``dt_s`` per step and be longer than ``rollout_length`` (the longest rollout the learner
    may use). Other modes pass."""
    if cfg.mode != "delayed":
        return
    if cfg.delay_steps <= rollout_length:
        raise ValueError(
            f"delay_steps {cfg.delay_steps} must be longer than the rollout ({rollout_length} steps): "
            "a shorter delay pays every rollout its reward"
        )
    if cfg.delay_steps * dt_s < MIN_DELAY_S - 1e-9:
        raise ValueError(
            f"delay_steps {cfg.delay_steps} x {dt_s:g} s = {cfg.delay_steps * dt_s:g} s is shorter than "
            f"{MIN_DELAY_S:g} s of flight (at least {math.ceil(MIN_DELAY_S / dt_s - 1e-9)} steps)"
        )


def potential(cfg: TrackerRewardConfig, slot_distance_m: float) -> float:
    """The shaping potential ``Phi`` of a non-terminal state (0 when shaping is off)."""
    closer_than_cap_m = cfg.shaping_cap_m - min(slot_distance_m, cfg.shaping_cap_m)
    return cfg.shaping_weight * closer_than_cap_m / cfg.shaping_scale_m


@dataclass(frozen=True, slots=True)
class TrackerRewardInputs:
    """What the tracker reward depends on, measured once per step."""

    slot_distance_m: float
    closing_mps: float
    """Rate at which the slot distance shrinks (positive closing)."""
    heading_error_rad: float
    """Own heading minus the target's, wrapped."""
    separations_m: tuple[float, ...]
    """Distance to every other tracker."""
    agl_m: float
    airspeed_mps: float


def measure(
    target: AircraftState, own: AircraftState, slot: Slot, others: Sequence[AircraftState] = (),
    geometry: SlotGeometry | None = None,
) -> TrackerRewardInputs:
    """The reward inputs of tracker ``own`` holding ``slot`` behind ``target``; ``geometry``: this
    step's ``slot_geometry`` of the same arguments, when the caller has it already."""
    g = geometry if geometry is not None else slot_geometry(target, own, slot, others)
    to_slot, relative_v = g.to_slot_ned_m, g.slot_relative_velocity_ned_mps
    distance = float(np.linalg.norm(to_slot))
    # d(distance)/dt = (to_slot . relative_v) / distance; closing is its negative.
    closing = -float(np.dot(to_slot, relative_v)) / distance if distance > 1e-6 else 0.0
    return TrackerRewardInputs(
        slot_distance_m=distance,
        closing_mps=closing,
        heading_error_rad=wrap_pi(own.heading_rad - target.heading_rad),
        separations_m=tuple(float(np.linalg.norm(d)) for d in g.to_others_ned_m if d is not None),
        agl_m=own.agl_m,
        airspeed_mps=own.airspeed_mps,
    )


def formation_reward(cfg: TrackerRewardConfig, x: TrackerRewardInputs) -> float:
    """The dense formation term of one step."""
    distance = math.exp(-x.slot_distance_m / cfg.distance_scale_m)
    closing = cfg.closing_weight * max(-1.0, min(1.0, x.closing_mps / cfg.closing_scale_mps))
    heading = cfg.heading_weight * 0.5 * (1.0 + math.cos(x.heading_error_rad))
    return distance + closing + heading


def _ramp(value: float, threshold: float, weight: float) -> float:
    return weight * max(0.0, 1.0 - max(value, 0.0) / threshold) if value < threshold else 0.0


def safety_penalty(cfg: TrackerRewardConfig, x: TrackerRewardInputs) -> float:
    """Sum of the separation, ground and stall penalties of one step (>= 0)."""
    separation = sum(_ramp(d, cfg.min_separation_m, cfg.separation_weight) for d in x.separations_m)
    ground = _ramp(x.agl_m, cfg.min_agl_m, cfg.ground_weight)
    stall = _ramp(x.airspeed_mps, cfg.min_airspeed_mps, cfg.stall_weight)
    return separation + ground + stall


@dataclass(slots=True)
class TrackerReward:
    """Per-tracker reward with the mode's memory (the delayed accumulator); ``reset()`` per episode."""

    config: TrackerRewardConfig = field(default_factory=TrackerRewardConfig)
    _pending: float = 0.0
    _steps: int = 0
    _phi: float | None = None

    def reset(self, x: TrackerRewardInputs | None = None) -> None:
        """Forget anything accumulated; ``x``: the episode's first state, whose potential the first
        step's shaping starts from (None: the first step pays no shaping)."""
        self._pending = 0.0
        self._steps = 0
        self._phi = None if x is None else potential(self.config, x.slot_distance_m)

    def shaping(self, x: TrackerRewardInputs, terminal: bool) -> float:
        """``gamma * Phi(s') - Phi(s)`` for the step into ``x`` (``Phi(s') = 0`` if ``terminal``);
        remembers ``Phi(s')``."""
        cfg = self.config
        if cfg.shaping_weight == 0.0:
            return 0.0
        nxt = 0.0 if terminal else potential(cfg, x.slot_distance_m)
        f = 0.0 if self._phi is None else cfg.shaping_gamma * nxt - self._phi
        self._phi = nxt
        return f

    @property
    def pending(self) -> float:
        """Formation reward accumulated and not yet paid (``delayed`` mode)."""
        return self._pending

    def step(self, x: TrackerRewardInputs, episode_over: bool = False, terminal: bool = False) -> float:
        """Reward of one step; ``episode_over`` pays out whatever ``delayed`` mode still holds;
        ``terminal`` (a crash or loss, not a time limit) sets the next potential to 0."""
        cfg = self.config
        # shaping is paid at once in every mode, like the penalties: it enters as a negative penalty
        penalty = safety_penalty(cfg, x) - self.shaping(x, terminal)
        if cfg.mode == "sparse":
            return (cfg.capture_bonus if x.slot_distance_m <= cfg.capture_radius_m else 0.0) - penalty
        if cfg.mode == "dense":
            return formation_reward(cfg, x) - penalty
        self._pending += formation_reward(cfg, x)
        self._steps += 1
        if self._steps % cfg.delay_steps == 0 or episode_over:
            paid, self._pending = self._pending, 0.0
            return paid - penalty
        return -penalty


@dataclass(frozen=True, slots=True)
class TargetRewardConfig:
    """Scales of the target's heading-task reward (LAG's heading reward; scale = 1-sigma error)."""

    heading_scale_rad: float = math.radians(5.0)
    alt_scale_m: float = 15.24
    speed_scale_mps: float = 24.0
    roll_scale_rad: float = 0.35


def target_reward(
    cfg: TargetRewardConfig,
    heading_error_rad: float,
    alt_error_m: float,
    speed_error_mps: float,
    roll_error_rad: float,
) -> float:
    """Geometric mean of ``exp(-0.5 (e / scale)^2)`` over heading, altitude, speed and roll: in (0, 1].

    ``roll_error_rad`` is the bank beyond what the setpoint's turn needs (0 in straight flight).
    """
    terms = (
        (wrap_pi(heading_error_rad) / cfg.heading_scale_rad) ** 2,
        (alt_error_m / cfg.alt_scale_m) ** 2,
        (speed_error_mps / cfg.speed_scale_mps) ** 2,
        (roll_error_rad / cfg.roll_scale_rad) ** 2,
    )
    # exp of the mean log: the geometric mean of the four Gaussians.
    return math.exp(-0.5 * sum(terms) / len(terms))
