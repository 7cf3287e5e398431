"""``TargetEnv``: one aircraft flying a generated course (Gymnasium), over the UDP link only.

Each episode generates a new ``Course`` from the episode's seed and starts the aircraft on it
(random start heading, the configured altitude and speed). The agent sees the heading, altitude
and speed errors against the course's setpoint, the setpoint's rates and its own attitude and
rates (``observations.target_observation``); it acts in attitude-command mode (default) or raw
surface mode (``observations.action_to_controls``). Reward: LAG's heading-task score
(``rewards.target_reward``), in (0, 1] per step.

Termination: below ``min_agl_m`` (crashed), ``max_alt_error_m`` off the course's altitude, or
slower than ``min_airspeed_mps`` (stalled). Truncation: ``episode_s`` elapsed.

The server starts on the first ``reset`` (``fleet.FleetOwner``), so the env pickles; it is
registered as ``gymnasium.make("testbed/Target-v0")``. ``render_mode``: None, ``"rgb_array"`` (a
top view of the aircraft, its recent track and the course's heading) or ``"human"`` (multiplayer
traffic to a FlightGear viewer at ``viewer``); see ``render``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from agents.envs.course import Course, CourseConfig, Setpoint
from agents.envs.fleet import FleetOwner, LinkConfig, StartState
from agents.envs.geometry import GeodeticPoint, position_of, turn_bank_rad, wrap_pi
from agents.envs.observations import (
    ACTION_MODES,
    ACTION_SIZE,
    OBS_LIMIT,
    TARGET_OBS_SIZE,
    ActionMode,
    ActionScales,
    action_to_controls,
    target_observation,
)
from agents.envs.render import (
    RENDER_MODES,
    SETPOINT_RGB,
    TARGET_RGB,
    TRAIL_RGB,
    Mark,
    MultiplayerViewer,
    TopView,
    check_render_mode,
    offset_ne_m,
)
from agents.envs.rewards import TargetRewardConfig, target_reward
from agents.envs.stabiliser import Stabiliser
from agents.link.aircraft_state import AircraftState


@dataclass(frozen=True, slots=True)
class TargetEnvConfig:
    """Everything ``TargetEnv`` needs."""

    link: LinkConfig = field(default_factory=LinkConfig)
    """Servers: started by the env (default) or attached."""
    episode_s: float = 120.0
    """Episode length (simulated seconds) before truncation."""
    action_mode: ActionMode = "attitude"
    """``attitude`` (stabiliser on the agent side) or ``surface``."""
    action_scales: ActionScales = field(default_factory=ActionScales)
    """Full-scale attitude commands."""
    course: CourseConfig = field(default_factory=CourseConfig)
    """Bounds of the generated courses."""
    reward: TargetRewardConfig = field(default_factory=TargetRewardConfig)
    """Scales of the heading-task reward."""
    lat_deg: float = 37.6189
    """Start latitude (sea-level terrain in JSBSim's default planet)."""
    lon_deg: float = -122.375
    """Start longitude."""
    start_alt_m: float = 900.0
    """Start altitude above sea level."""
    start_speed_mps: float = 51.4
    """Start calibrated airspeed (100 kt)."""
    min_agl_m: float = 60.0
    """Terminate below this height above ground."""
    max_alt_error_m: float = 300.0
    """Terminate this far off the course's altitude."""
    min_airspeed_mps: float = 22.0
    """Terminate below this airspeed (stalled)."""
    control_delay_frames: tuple[int, int] = (0, 0)
    """Simulated control latency, drawn per episode uniformly from this range (inclusive) of physics
    frames: the server flies the first k frames of every step on the previous controls (k=3: 25 ms
    at 120 Hz). A policy trained at (0, 0) has never seen latency; FlightGear adds 1-3 frames."""

    def __post_init__(self) -> None:
        if self.action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode {self.action_mode!r} is not one of {ACTION_MODES}")
        if self.episode_s <= 0.0:
            raise ValueError(f"episode_s must be positive, got {self.episode_s}")
        lo, hi = self.control_delay_frames
        if not 0 <= lo <= hi <= self.link.frames_per_step:
            raise ValueError(f"control_delay_frames {self.control_delay_frames} must satisfy "
                             f"0 <= low <= high <= frames_per_step ({self.link.frames_per_step})")


class TargetEnv(FleetOwner, gym.Env[np.ndarray, np.ndarray]):
    """One aircraft, one generated course per episode; see the module docstring."""

    metadata: dict[str, Any] = {"render_modes": list(RENDER_MODES), "render_fps": 10}

    TRAIL_LEN = 600
    """Positions kept for the picture's track (a minute at 10 Hz)."""

    def __init__(self, config: TargetEnvConfig | None = None, render_mode: str | None = None,
                 viewer: tuple[str, int] = ("127.0.0.1", 5000)) -> None:
        """``config`` (defaults otherwise); ``render_mode`` None, ``"rgb_array"`` or ``"human"``;
        ``viewer``: the FlightGear ``--multiplay=in`` address ``"human"`` sends to."""
        self.config = config or TargetEnvConfig()
        self.render_mode = check_render_mode(render_mode)
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.config.link.dt_s)}
        self.observation_space = gym.spaces.Box(-OBS_LIMIT, OBS_LIMIT, (TARGET_OBS_SIZE,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (ACTION_SIZE,), np.float32)
        self._init_fleet(1, self.config.link)
        self._viewer = MultiplayerViewer(viewer, self.config.link.dt_s)
        self._top_view = TopView()
        self._trail: deque[GeodeticPoint] = deque(maxlen=self.TRAIL_LEN)
        self._stabiliser = Stabiliser()
        self._course: Course | None = None
        self._state: AircraftState | None = None
        self._t0 = 0.0
        self._delay_frames: int | None = None  # None: not yet told to the server

    @property
    def course(self) -> Course:
        """This episode's course."""
        if self._course is None:
            raise RuntimeError("call reset() first")
        return self._course

    @property
    def state(self) -> AircraftState:
        """The aircraft's last reported state."""
        if self._state is None:
            raise RuntimeError("call reset() first")
        return self._state

    def elapsed_s(self) -> float:
        """Simulated seconds since the episode started."""
        return self.state.time_s - self._t0

    def setpoint(self) -> Setpoint:
        """What the course asks for now."""
        return self.course.setpoint_at(self.elapsed_s())

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """New course and a fresh aircraft at its start."""
        super().reset(seed=seed)
        cfg = self.config
        heading_deg, self._course = Course.draw(
            self.np_random, cfg.episode_s, cfg.start_alt_m, cfg.start_speed_mps, cfg.course
        )
        start = StartState(cfg.lat_deg, cfg.lon_deg, cfg.start_alt_m, heading_deg, cfg.start_speed_mps)
        lo, hi = cfg.control_delay_frames
        # drawn after the course, and only with a range: seeds without delay fly as they always did
        delay = int(self.np_random.integers(lo, hi + 1)) if hi > 0 else 0
        fleet = self._start_fleet()
        if delay != self._delay_frames:  # an attached server keeps what an earlier env told it
            fleet.set_control_delay([delay])
            self._delay_frames = delay
        self._state = fleet.reset([start])[0]
        # The reset's first reply is one step in; episode time counts from there.
        self._t0 = self._state.time_s
        self._stabiliser.reset()
        self._trail.clear()
        self._trail.append(position_of(self._state))
        if self.render_mode == "human":
            self.render()
        return target_observation(self._state, self.setpoint()), self._info()

    def _fleet_started(self) -> None:
        self._delay_frames = None  # a new fleet: tell its server the delay on this reset

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One decision (``link.frames_per_step`` physics frames): ``step_send`` then ``step_receive``."""
        self.step_send(action)
        return self.step_receive()

    def step_send(self, action: np.ndarray) -> None:
        """First half of ``step``: send the controls; the server integrates while the caller does
        other work (``agents.rl.a2c.EnvSet`` sends to every env before it waits for any)."""
        cfg = self.config
        controls = action_to_controls(
            action, cfg.action_mode, self.state, self._stabiliser, cfg.link.dt_s, cfg.action_scales
        )
        self._require_fleet().send([controls])

    def step_receive(self) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Second half of ``step``: wait for the server's state; Gymnasium's step tuple."""
        cfg = self.config
        self._state = self._require_fleet().receive()[0]
        sp = self.setpoint()
        s = self._state
        self._trail.append(position_of(s))
        if self.render_mode == "human":
            self.render()
        bank_ff = turn_bank_rad(sp.turn_rate_radps, s.groundspeed_mps)
        heading_err = wrap_pi(sp.heading_rad - s.heading_rad)
        reward = target_reward(
            cfg.reward, heading_err, sp.alt_m - s.alt_m, sp.speed_mps - s.airspeed_mps, s.roll_rad - bank_ff
        )
        terminated = (
            s.agl_m < cfg.min_agl_m
            or abs(sp.alt_m - s.alt_m) > cfg.max_alt_error_m
            or s.airspeed_mps < cfg.min_airspeed_mps
        )
        truncated = not terminated and self.elapsed_s() >= cfg.episode_s - 1e-9
        return target_observation(s, sp), float(reward), bool(terminated), bool(truncated), self._info(sp)

    def step_async(self, action: np.ndarray) -> None:
        """``step_send`` under the name Gymnasium's and SB3's vector envs use for the first half."""
        self.step_send(action)

    def step_wait(self) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """``step_receive`` under the name Gymnasium's and SB3's vector envs use for the second half."""
        return self.step_receive()

    def render(self) -> np.ndarray | None:
        """``"rgb_array"``: a north-up picture centred on the aircraft (red, with its heading), its
        track (grey dots) and the course's heading (green line); ``"human"``: the aircraft sent to
        the FlightGear viewer (also done by every ``reset`` and ``step``); None: nothing."""
        if self.render_mode is None or self._state is None:
            return None
        if self.render_mode == "human":
            self._viewer.send([("TARGET", self._state)])
            return None
        s = self._state
        marks = [Mark(*offset_ne_m(s, p), TRAIL_RGB, kind="dot") for p in self._trail]
        marks.append(Mark(0.0, 0.0, SETPOINT_RGB, heading_rad=self.setpoint().heading_rad, kind="dot"))
        marks.append(Mark(0.0, 0.0, TARGET_RGB, heading_rad=s.heading_rad))
        return self._top_view.draw(marks)

    def close(self) -> None:
        """Stop the server this env started and close the viewer socket (idempotent)."""
        super().close()
        self._viewer.close()

    def _info(self, sp: Setpoint | None = None) -> dict[str, Any]:
        s, t = self.state, self.elapsed_s()
        sp = sp or self.course.setpoint_at(t)
        return {
            "heading_error_deg": math.degrees(wrap_pi(sp.heading_rad - s.heading_rad)),
            "alt_error_m": sp.alt_m - s.alt_m,
            "speed_error_mps": sp.speed_mps - s.airspeed_mps,
            "segment": self.course.segment_at(t).kind,
            "time_s": t,
            "control_delay_frames": self._delay_frames or 0,
        }
