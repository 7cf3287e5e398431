"""The pilots a realtime agent (or the stand-in pilot of ``testbed up``) flies an aircraft with.

* ``ScriptedTarget``: the PID autopilot on the course setpoint at run time t (wall-clock seconds
  since the run's ``t0_epoch``, the same for every process of a run).
* ``PolicyTarget``: a learned target policy file (``agents.policies``, A2C) on the same course:
  observation ``target_observation(state, setpoint)``, action through ``action_to_controls``.
* ``ScriptedTracker``: ``FormationGuidance`` onto the tracker's slot behind the target.
* ``PolicyTracker``: a learned tracker policy file (``agents.rl.a3c.save_tracker_policy``): observation
  ``tracker_observation(own, target, slot, peers, max_trackers)``, where ``peers`` are the other
  trackers' latest states (None for one not heard from).

Each is a ``Pilot``: ``command(own, target, dt_s, peers) -> Controls | None`` and ``reset()``.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Protocol

from agents.envs.course import Course
from agents.envs.geometry import Slot
from agents.link.aircraft_state import AircraftState, Controls
from agents.pilots.guidance import Autopilot, FormationGuidance

FT_TO_M = 0.3048
KT_TO_MPS = 1852.0 / 3600.0
Peers = Sequence[AircraftState | None]


class Pilot(Protocol):
    """What flies one aircraft."""

    def command(self, own: AircraftState, target: AircraftState | None, dt_s: float,
                peers: Peers = ()) -> Controls | None:
        """Controls for the next ``dt_s`` seconds (None: not enough to go on yet)."""

    def reset(self) -> None:
        """Forget integrators (after a gap in the state stream)."""


class ScriptedTarget:
    """The target's scripted pilot: the autopilot on the course setpoint at run time t."""

    def __init__(self, course: Course, t0_epoch: float) -> None:
        self.course, self.t0_epoch, self.autopilot = course, t0_epoch, Autopilot()

    @staticmethod
    def make_course(seed: int, duration_s: float, start: tuple[float, float, float]) -> Course:
        """Course from the scenario's seed and the target's initial (heading deg, alt ft, speed kt)."""
        heading_deg, alt_ft, speed_kt = start
        return Course.generate(seed, duration_s, heading_deg, alt_ft * FT_TO_M, speed_kt * KT_TO_MPS)

    @classmethod
    def for_course(cls, seed: int, duration_s: float, start: tuple[float, float, float],
                   t0_epoch: float) -> ScriptedTarget:
        """The scripted target on the scenario's course."""
        return cls(cls.make_course(seed, duration_s, start), t0_epoch)

    def command(self, own: AircraftState, target: AircraftState | None, dt_s: float,
                peers: Peers = ()) -> Controls | None:
        """Controls toward the course setpoint now."""
        setpoint = self.course.setpoint_at(time.time() - self.t0_epoch)
        return self.autopilot.command(own, setpoint, dt_s)

    def reset(self) -> None:
        """Forget integrators (after a gap in the state stream)."""
        self.autopilot.reset()


class ScriptedTracker:
    """A tracker's scripted pilot: formation guidance onto its slot."""

    def __init__(self, slot: Slot) -> None:
        self.guidance = FormationGuidance(slot)

    def command(self, own: AircraftState, target: AircraftState | None, dt_s: float,
                peers: Peers = ()) -> Controls | None:
        """Controls toward the slot; None without a fresh target state."""
        if target is None:
            return None
        return self.guidance.command(own, target, dt_s)

    def reset(self) -> None:
        """Forget integrators (after a gap in the state stream)."""
        self.guidance.reset()


class PolicyTarget(ScriptedTarget):
    """A learned target policy on the course (torch is imported here, one thread)."""

    def __init__(self, course: Course, t0_epoch: float, path: str | Path) -> None:
        super().__init__(course, t0_epoch)
        import torch

        from agents.envs.stabiliser import Stabiliser
        from agents.policies import PolicyFileError, load_target_policy, policy_card

        torch.set_num_threads(1)
        self.policy = load_target_policy(path)
        try:
            card: dict[str, Any] = policy_card(path)
        except PolicyFileError:
            card = {}
        self.mode = str(card.get("action_mode", "attitude"))
        self.stabiliser = Stabiliser()

    def command(self, own: AircraftState, target: AircraftState | None, dt_s: float,
                peers: Peers = ()) -> Controls | None:
        """Controls from the policy's action for the course setpoint now."""
        from agents.envs.observations import action_to_controls, target_observation

        setpoint = self.course.setpoint_at(time.time() - self.t0_epoch)
        action = self.policy(target_observation(own, setpoint))
        return action_to_controls(action, self.mode, own, self.stabiliser, dt_s)  # type: ignore[arg-type]

    def reset(self) -> None:
        """Forget the stabiliser's integrators."""
        self.stabiliser.reset()


def card_action_mode(card: dict[str, Any], default: str = "attitude") -> str:
    """The action mode a tracker policy was trained for: the card's ``action_mode``, or the swarm
    spec ``testbed train trackers`` records in it (``spec.swarm.action_mode``)."""
    spec = card.get("spec")
    swarm = spec.get("swarm") if isinstance(spec, dict) else None
    mode = card.get("action_mode") or (swarm.get("action_mode") if isinstance(swarm, dict) else None)
    return str(mode) if mode in ("attitude", "surface") else default


def _tracker_policy_description(path: str | Path) -> tuple[int, dict[str, Any]]:
    """(observation size, card) of a tracker policy file: the ``agents.policies`` format that
    ``agents.rl.a3c.save_tracker_policy`` writes, or the older checkpoint-format file."""
    from agents.policies import PolicyFileError, load_policy_file, policy_card
    from agents.rl import checkpoints

    try:
        payload = load_policy_file(path)
    except PolicyFileError:
        config = checkpoints.load_checkpoint(path).config
        return int(config["network"]["obs_dim"]), config
    try:
        card = policy_card(path)
    except PolicyFileError:
        card = {}
    return int(payload["network"]["obs_dim"]), card


class PolicyTracker:
    """A learned tracker policy on its slot (torch is imported here, one thread)."""

    def __init__(self, slot: Slot, path: str | Path) -> None:
        import torch

        from agents.envs.stabiliser import Stabiliser
        from agents.rl.a3c import load_tracker_policy

        torch.set_num_threads(1)
        self.slot = slot
        self.policy = load_tracker_policy(path)
        obs_dim, card = _tracker_policy_description(path)
        # tracker_observation_size(n) = 20 + 4 (n - 1): the policy fixes the swarm size it can see.
        self.max_trackers = (obs_dim - 20) // 4 + 1
        if obs_dim != 20 + 4 * (self.max_trackers - 1):
            raise ValueError(f"{path}: observation size {obs_dim} is not a tracker observation")
        self.mode = card_action_mode(card)
        self.stabiliser = Stabiliser()

    def command(self, own: AircraftState, target: AircraftState | None, dt_s: float,
                peers: Peers = ()) -> Controls | None:
        """Controls from the policy's action; None without a fresh target state."""
        from agents.envs.observations import action_to_controls, tracker_observation

        if target is None:
            return None
        others = list(peers)[: self.max_trackers - 1]  # a policy for fewer trackers sees the first ones
        obs = tracker_observation(own, target, self.slot, others, self.max_trackers)
        return action_to_controls(self.policy(obs), self.mode, own, self.stabiliser, dt_s)  # type: ignore[arg-type]

    def reset(self) -> None:
        """Forget the stabiliser's integrators."""
        self.stabiliser.reset()
