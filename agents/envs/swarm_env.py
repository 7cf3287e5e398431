"""``SwarmEnv``: one target and N trackers (PettingZoo ``ParallelEnv``), over the UDP link only.

The target is part of the environment: the scripted ``Autopilot`` flies it along a ``Course``
generated per episode, or ``target_policy`` does (a callable taking ``TargetEnv``'s observation and
returning ``TargetEnv``'s action, e.g. a trained A2C policy). Each tracker is an agent
(``tracker_0`` ... ``tracker_{N-1}``) holding its formation slot; its observation is
``observations.tracker_observation`` (own heading frame, padded for ``max_trackers``), its reward
``rewards.TrackerReward`` in the configured mode. A tracker missing from the actions dict (its
agent died, or it is not learning) is flown by ``FormationGuidance``, as is a tracker after its
agent's episode ended. Every step sends all controls first, then gathers all states; the two halves
are ``step_async`` and ``step_wait``, so one process can keep several swarms' servers busy at once
(``agents.rl.a3c.agents_view.SwarmsView``).

Termination of a tracker: below ``min_agl_m``, slower than ``min_airspeed_mps``, or farther than
``max_slot_distance_m`` from its slot (lost); all trackers terminate if the target crashes.
Truncation: ``episode_s`` elapsed. Finished agents leave ``agents``, as PettingZoo requires.

Trackers start ``start_aft_m`` behind their slots, or, with ``curriculum`` set, at the offset of an
``OffsetCurriculum`` that the env feeds with each finished episode (its trackers' time within the
curriculum's radius) when the next ``reset`` comes; ``start_offset_m`` says where they start.

The servers start on the first ``reset`` (``fleet.FleetOwner``), so the env pickles (SuperSuit's
``concat_vec_envs_v1`` and subprocess vector envs pickle it). ``state()`` is the global state
(every aircraft's, PettingZoo's ``state_space``); PettingZoo's module convention is
``agents.envs.swarm_v0``. ``render_mode``: None, ``"rgb_array"`` (a top view of the formation
around the target) or ``"human"`` (multiplayer traffic to a FlightGear viewer at ``viewer``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
import pymap3d
from pettingzoo import ParallelEnv  # type: ignore[import-untyped]

from agents.envs.course import Course, CourseConfig, Setpoint
from agents.envs.curriculum import CurriculumConfig, OffsetCurriculum
from agents.envs.fleet import FleetOwner, LinkConfig, StartState
from agents.envs.geometry import (
    Slot,
    SlotGeometry,
    default_slots,
    heading_frame_to_ned,
    relative_ned_m,
    slot_geometry,
    slot_offset_ned_m,
    velocity_ned_mps,
)
from agents.envs.observations import (
    ACTION_MODES,
    ACTION_SIZE,
    OBS_LIMIT,
    ActionMode,
    ActionScales,
    action_to_controls,
    target_observation,
    tracker_observation,
    tracker_observation_size,
)
from agents.envs.render import (
    RENDER_MODES,
    SLOT_RGB,
    TARGET_RGB,
    TRACKER_RGB,
    Mark,
    MultiplayerViewer,
    TopView,
    aircraft_mark,
    check_render_mode,
)
from agents.envs.rewards import TrackerReward, TrackerRewardConfig, TrackerRewardInputs, measure
from agents.envs.stabiliser import Stabiliser
from agents.link.aircraft_state import AircraftState, Controls
from agents.pilots.guidance import Autopilot, AutopilotGains, FormationGuidance, GuidanceGains

TargetPolicy = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True, slots=True)
class SwarmEnvConfig:
    """Everything ``SwarmEnv`` (and ``TrackerEnv``) needs."""

    link: LinkConfig = field(default_factory=LinkConfig)
    """Servers: started by the env (default) or attached (target first, then the trackers)."""
    n_trackers: int = 2
    """Number of trackers (agents)."""
    max_trackers: int = 8
    """Observations are padded for this many trackers, so one policy fits every N up to it."""
    slots: tuple[Slot, ...] = ()
    """Formation slots, one per tracker; empty: ``geometry.default_slots(n_trackers)``."""
    episode_s: float = 120.0
    """Episode length (simulated seconds) before truncation."""
    action_mode: ActionMode = "attitude"
    """Trackers' action mode."""
    action_scales: ActionScales = field(default_factory=ActionScales)
    """Full-scale attitude commands (trackers and a policy-flown target)."""
    reward: TrackerRewardConfig = field(default_factory=TrackerRewardConfig)
    """Tracker reward and its mode."""
    course: CourseConfig = field(default_factory=CourseConfig)
    """Bounds of the target's generated courses."""
    target_policy: TargetPolicy | None = None
    """None: the scripted autopilot flies the target; else it maps TargetEnv's observation to an action."""
    target_action_mode: ActionMode = "attitude"
    """Action mode of ``target_policy``'s actions."""
    autopilot: AutopilotGains = field(default_factory=AutopilotGains)
    """Gains of the scripted pilot (the target's autopilot and the trackers' guidance autopilots)."""
    guidance: GuidanceGains = field(default_factory=GuidanceGains)
    """Gains of the trackers' formation guidance (flies trackers without an action)."""
    lat_deg: float = 37.6189
    """Target start latitude."""
    lon_deg: float = -122.375
    """Target start longitude."""
    start_alt_m: float = 900.0
    """Target start altitude."""
    start_speed_mps: float = 51.4
    """Target start calibrated airspeed (100 kt)."""
    start_aft_m: float = 240.0
    """Trackers start this far behind their slots ..."""
    curriculum: CurriculumConfig | None = None
    """None: trackers start ``start_aft_m`` behind their slots; else the curriculum's offset."""
    start_jitter_m: float = 10.0
    """... give or take this much (uniform, along and across; a third of it in height)."""
    start_speed_margin_mps: float = 5.0
    """Trackers start this much faster than the target."""
    min_agl_m: float = 60.0
    """A tracker (or the target) below this height above ground has crashed."""
    min_airspeed_mps: float = 22.0
    """A tracker slower than this has stalled."""
    max_slot_distance_m: float = 3000.0
    """A tracker farther than this from its slot is lost."""

    def __post_init__(self) -> None:
        if not 1 <= self.n_trackers <= self.max_trackers:
            raise ValueError(
                f"n_trackers {self.n_trackers} must be within 1..max_trackers ({self.max_trackers})"
            )
        if self.slots and len(self.slots) != self.n_trackers:
            raise ValueError(
                f"{self.n_trackers} trackers need {self.n_trackers} slots, got {len(self.slots)}"
            )
        for mode in (self.action_mode, self.target_action_mode):
            if mode not in ACTION_MODES:
                raise ValueError(f"action mode {mode!r} is not one of {ACTION_MODES}")
        if self.episode_s <= 0.0:
            raise ValueError(f"episode_s must be positive, got {self.episode_s}")

    def tracker_slots(self) -> tuple[Slot, ...]:
        """The slots in use."""
        return self.slots or default_slots(self.n_trackers)


class SwarmEnv(FleetOwner, ParallelEnv[str, np.ndarray, np.ndarray]):  # type: ignore[misc]
    """One target, N tracker agents; see the module docstring."""

    metadata: dict[str, Any] = {"name": "swarm_v0", "render_modes": list(RENDER_MODES), "render_fps": 10}

    STATE_PER_AIRCRAFT = 10
    """``state()`` entries per aircraft: NED offset from the target (3, m), NED velocity (3, m/s),
    roll, pitch, heading (rad), airspeed (m/s)."""

    def __init__(self, config: SwarmEnvConfig | None = None, render_mode: str | None = None,
                 viewer: tuple[str, int] = ("127.0.0.1", 5000)) -> None:
        """``config`` (defaults otherwise); ``render_mode`` None, ``"rgb_array"`` or ``"human"``;
        ``viewer``: the FlightGear ``--multiplay=in`` address ``"human"`` sends to."""
        self.config = cfg = config or SwarmEnvConfig()
        self.render_mode = check_render_mode(render_mode)
        self.metadata = {**self.metadata, "render_fps": round(1.0 / cfg.link.dt_s)}
        self.possible_agents = [f"tracker_{i}" for i in range(cfg.n_trackers)]
        self.agents: list[str] = []
        self.slots = cfg.tracker_slots()
        self._obs_space = gym.spaces.Box(
            -OBS_LIMIT, OBS_LIMIT, (tracker_observation_size(cfg.max_trackers),), np.float32
        )
        self._act_space = gym.spaces.Box(-1.0, 1.0, (ACTION_SIZE,), np.float32)
        self.state_space = gym.spaces.Box(
            -np.inf, np.inf, ((cfg.n_trackers + 1) * self.STATE_PER_AIRCRAFT,), np.float32
        )
        self._init_fleet(cfg.n_trackers + 1, cfg.link)
        self._viewer = MultiplayerViewer(viewer, cfg.link.dt_s)
        self._top_view = TopView()
        self._autopilot = Autopilot(cfg.autopilot)
        self._target_stabiliser = Stabiliser()
        self._stabilisers = [Stabiliser() for _ in self.possible_agents]
        self._guidance = [
            FormationGuidance(slot, cfg.guidance, Autopilot(cfg.autopilot)) for slot in self.slots
        ]
        self._rewards = [TrackerReward(cfg.reward) for _ in self.possible_agents]
        self.curriculum = OffsetCurriculum(cfg.curriculum) if cfg.curriculum is not None else None
        """The start-offset curriculum (None: fixed ``start_aft_m``)."""
        self._within = 0  # tracker-steps this episode inside the curriculum's radius ...
        self._tracker_steps = 0  # ... of this many
        self._rng = np.random.default_rng()
        self._course: Course | None = None
        self._states: list[AircraftState] = []
        self._pending: list[str] | None = None  # the live agents of a step_async not yet collected
        self._t0 = 0.0

    def observation_space(self, agent: str) -> gym.spaces.Box:
        """Every tracker's observation space (the same Box object every call, as PettingZoo wants)."""
        return self._obs_space

    def action_space(self, agent: str) -> gym.spaces.Box:
        """Every tracker's action space (the same Box)."""
        return self._act_space

    # -- state ---------------------------------------------------------------------------------

    @property
    def course(self) -> Course:
        """The target's course this episode."""
        if self._course is None:
            raise RuntimeError("call reset() first")
        return self._course

    @property
    def target_state(self) -> AircraftState:
        """The target's last state."""
        return self._states[0]

    @property
    def tracker_states(self) -> list[AircraftState]:
        """Every tracker's last state, in agent order."""
        return self._states[1:]

    def elapsed_s(self) -> float:
        """Simulated seconds since the episode started."""
        return self.target_state.time_s - self._t0

    def setpoint(self) -> Setpoint:
        """What the course asks of the target now."""
        return self.course.setpoint_at(self.elapsed_s())

    # -- episode -------------------------------------------------------------------------------

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """New course, target and trackers at their starts; a seed reproduces the episode exactly."""
        if self._pending is not None:  # a step sent and never collected: its replies are drained
            self._pending = None
            self._require_fleet().receive()
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        cfg = self.config
        if self.curriculum is not None and self._tracker_steps > 0:
            self.curriculum.record(self.curriculum.episode_succeeded(self._within, self._tracker_steps))
        self._within = self._tracker_steps = 0
        heading_deg, self._course = Course.draw(
            self._rng, cfg.episode_s, cfg.start_alt_m, cfg.start_speed_mps, cfg.course
        )
        starts = [StartState(cfg.lat_deg, cfg.lon_deg, cfg.start_alt_m, heading_deg, cfg.start_speed_mps)]
        starts += [self._tracker_start(slot, heading_deg) for slot in self.slots]
        self._states = self._start_fleet().reset(starts)
        self._t0 = self.target_state.time_s
        self._autopilot.reset()
        self._target_stabiliser.reset()
        for i in range(cfg.n_trackers):
            self._stabilisers[i].reset()
            self._guidance[i].reset()
        obs, infos = {}, {}
        for i, agent in enumerate(self.possible_agents):
            g = self._geometry(i)
            x = measure(self.target_state, self.tracker_states[i], self.slots[i], self._others(i), g)
            self._rewards[i].reset(x)
            obs[agent], infos[agent] = self._observe(i, g), self._info(x)
        self.agents = list(self.possible_agents)
        if self.render_mode == "human":
            self.render()
        return obs, infos

    @property
    def start_offset_m(self) -> float:
        """How far behind their slots the trackers start the next episode (or started this one)."""
        return self.curriculum.offset_m if self.curriculum is not None else self.config.start_aft_m

    def _tracker_start(self, slot: Slot, heading_deg: float) -> StartState:
        cfg = self.config
        jitter = self._rng.uniform(-cfg.start_jitter_m, cfg.start_jitter_m, size=3) * np.array(
            [1.0, 1.0, 1 / 3]
        )
        frd = slot.heading_frame_m() + np.array([-self.start_offset_m, 0.0, 0.0]) + jitter
        n, e, d = heading_frame_to_ned(frd, math.radians(heading_deg))
        lat, lon, alt = pymap3d.ned2geodetic(n, e, d, cfg.lat_deg, cfg.lon_deg, cfg.start_alt_m)
        return StartState(
            float(lat), float(lon), float(alt), heading_deg, cfg.start_speed_mps + cfg.start_speed_margin_mps
        )

    def step(
        self, actions: dict[str, np.ndarray]
    ) -> tuple[
        dict[str, np.ndarray], dict[str, float], dict[str, bool], dict[str, bool], dict[str, dict[str, Any]]
    ]:
        """One decision for everyone: all controls out, then all states in (``step_async`` then
        ``step_wait``)."""
        self.step_async(actions)
        return self.step_wait()

    def step_async(self, actions: dict[str, np.ndarray]) -> None:
        """The first half of ``step``: every aircraft's controls sent, its server integrating. Another
        env's step can run while this one's servers work; collect with ``step_wait``."""
        if not self.agents:
            raise RuntimeError("the episode is over; call reset()")
        if self._pending is not None:
            raise RuntimeError("step_async() twice without step_wait()")
        cfg, dt = self.config, self.config.link.dt_s
        live = list(self.agents)
        controls = [self._target_controls()]
        for i, (agent, own) in enumerate(zip(self.possible_agents, self.tracker_states, strict=True)):
            action = actions.get(agent) if agent in live else None
            if action is None:
                controls.append(self._guidance[i].command(own, self.target_state, dt, self._others(i)))
            else:
                controls.append(
                    action_to_controls(
                        action, cfg.action_mode, own, self._stabilisers[i], dt, cfg.action_scales
                    )
                )
        self._require_fleet().send(controls)
        self._pending = live

    def step_wait(
        self,
    ) -> tuple[
        dict[str, np.ndarray], dict[str, float], dict[str, bool], dict[str, bool], dict[str, dict[str, Any]]
    ]:
        """The second half of ``step``: gather every state the last ``step_async`` asked for; returns
        what ``step`` returns."""
        if self._pending is None:
            raise RuntimeError("step_wait() without step_async()")
        cfg, live = self.config, self._pending
        self._pending = None
        self._states = self._require_fleet().receive()

        truncated = self.elapsed_s() >= cfg.episode_s - 1e-9
        target_down = self.target_state.agl_m < cfg.min_agl_m
        obs, rewards, terms, truncs, infos = {}, {}, {}, {}, {}
        for agent in live:
            i = self.possible_agents.index(agent)
            own = self.tracker_states[i]
            g = self._geometry(i)
            x = measure(self.target_state, own, self.slots[i], self._others(i), g)
            terminated = (
                target_down
                or own.agl_m < cfg.min_agl_m
                or own.airspeed_mps < cfg.min_airspeed_mps
                or x.slot_distance_m > cfg.max_slot_distance_m
            )
            rewards[agent] = float(
                self._rewards[i].step(x, episode_over=terminated or truncated, terminal=terminated)
            )
            if self.curriculum is not None:
                self._tracker_steps += 1
                self._within += x.slot_distance_m <= self.curriculum.config.success_radius_m
            terms[agent], truncs[agent] = bool(terminated), bool(truncated and not terminated)
            obs[agent], infos[agent] = self._observe(i, g), self._info(x)
        self.agents = [a for a in live if not (terms[a] or truncs[a])]
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terms, truncs, infos

    def state(self) -> np.ndarray:
        """The global state (``state_space``): per aircraft, target first, its NED offset from the
        target (m), NED velocity (m/s), roll, pitch, heading (rad) and airspeed (m/s)."""
        if not self._states:
            raise RuntimeError("call reset() first")
        target = self.target_state
        rows = [
            np.concatenate([
                relative_ned_m(target, s), velocity_ned_mps(s),
                [s.roll_rad, s.pitch_rad, s.heading_rad, s.airspeed_mps],
            ])
            for s in self._states
        ]
        return np.concatenate(rows).astype(np.float32)

    def render(self) -> np.ndarray | None:
        """``"rgb_array"``: a north-up picture centred on the target (red), the trackers (blue) with
        their headings and their slots (grey rings); ``"human"``: every aircraft sent to the
        FlightGear viewer (also done by every ``reset`` and ``step``); None: nothing."""
        if self.render_mode is None or not self._states:
            return None
        if self.render_mode == "human":
            named = [("TARGET", self.target_state)]
            named += [(f"TRK{i}", s) for i, s in enumerate(self.tracker_states)]
            self._viewer.send(named)
            return None
        target = self.target_state
        offsets = [slot_offset_ned_m(target, slot) for slot in self.slots]
        marks = [Mark(float(n), float(e), SLOT_RGB, kind="ring") for n, e, _ in offsets]
        marks += [aircraft_mark(target, s, TRACKER_RGB) for s in self.tracker_states]
        marks.append(aircraft_mark(target, target, TARGET_RGB))
        return self._top_view.draw(marks)

    def close(self) -> None:
        """Stop the servers this env started and close the viewer socket (idempotent)."""
        super().close()
        self._viewer.close()

    def _target_controls(self) -> Controls:
        cfg, dt = self.config, self.config.link.dt_s
        sp = self.setpoint()
        if cfg.target_policy is None:
            return self._autopilot.command(self.target_state, sp, dt)
        action = np.asarray(cfg.target_policy(target_observation(self.target_state, sp)), dtype=np.float32)
        return action_to_controls(
            action, cfg.target_action_mode, self.target_state, self._target_stabiliser, dt, cfg.action_scales
        )

    def _others(self, i: int) -> list[AircraftState]:
        """Every tracker's last state but tracker ``i``'s."""
        return [s for j, s in enumerate(self.tracker_states) if j != i]

    def _geometry(self, i: int) -> SlotGeometry:
        """Tracker ``i``'s slot geometry this step, which its reward and its observation share."""
        return slot_geometry(self.target_state, self.tracker_states[i], self.slots[i], self._others(i))

    def _observe(self, i: int, geometry: SlotGeometry) -> np.ndarray:
        own, others = self.tracker_states[i], self._others(i)
        return tracker_observation(own, self.target_state, self.slots[i], others, self.config.max_trackers,
                                   geometry)

    def _info(self, x: TrackerRewardInputs) -> dict[str, Any]:
        return {"slot_distance_m": x.slot_distance_m, "time_s": self.elapsed_s()}
