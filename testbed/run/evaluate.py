"""``testbed eval``: fly seeded lockstep ``SwarmEnv`` episodes and measure slot keeping.

Every aircraft is a real lockstep fdm_server reached over UDP (``agents.envs.SwarmEnv``). Episode
``k`` of ``--seed S`` resets the swarm with seed ``EVAL_SEED_BASE + SEED_STRIDE * S + k``: courses
no training run flies (training seeds are small integers), and the same seeds
``agents/rl/recipes/trackers.py`` evaluates its policy on when ``S`` is 0.

Who flies:

* trackers: a tracker policy file (``agents.rl.a3c.load_tracker_policy``; by default the shipped
  ``agents/policies/tracker_a3c.pt`` if present), else the scripted ``FormationGuidance``;
* target: a target policy file (``agents.policies.load_target_policy``; by default the shipped
  ``target_a2c.pt`` if present), else the scripted ``Autopilot`` on the episode's evasive course.

Metrics, per tracker and over all trackers (``agents.envs.slot_metrics``): mean and 95th-percentile
distance to the formation slot and the fraction of decision steps within 150 m of it, over whole
episodes and over the steady state (from 30 s on); the join time (first within 50 m of the slot);
and the mean episode reward (sum over an episode of the configured reward mode, averaged over
episodes). The functions here know nothing of click.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.envs.slot_metrics import JOIN_M, STEADY_FROM_S, WITHIN_M, SlotTrace, formation_metrics, slot_stats

EVAL_SEED_BASE = 900_000
"""First evaluation seed (``agents/rl/recipes/trackers.py`` evaluates on the same ones)."""
SEED_STRIDE = 1000
"""Seeds of ``--seed S`` start at ``EVAL_SEED_BASE + SEED_STRIDE * S``; at most this many episodes."""
REWARD_MODES = ("dense", "delayed", "sparse")
AUTO = "auto"
SCRIPTED = "scripted"

Policy = Callable[[np.ndarray], np.ndarray]


class EvalError(Exception):
    """Bad options or a policy file that cannot fly: the message names what is wrong."""


@dataclass(frozen=True)
class EvalOptions:
    """What ``testbed eval`` flies."""

    episodes: int = 5
    seed: int = 0
    trackers: int = 2
    duration_s: float = 120.0
    tracker_policy: str = AUTO
    """``auto`` (shipped A3C policy if present, else scripted), ``scripted`` or a policy file path."""
    target_policy: str = AUTO
    """``auto`` (shipped A2C policy if present, else scripted), ``scripted`` or a policy file path."""
    reward_mode: str = "dense"

    def __post_init__(self) -> None:
        if not 1 <= self.episodes <= SEED_STRIDE:
            raise EvalError(f"episodes must be within 1..{SEED_STRIDE}, got {self.episodes}")
        if self.seed < 0:
            raise EvalError(f"seed must be >= 0, got {self.seed}")
        if not 1 <= self.trackers <= 8:
            raise EvalError(f"trackers must be within 1..8 (observations are padded for 8), "
                            f"got {self.trackers}")
        if not (self.duration_s > 0.0 and math.isfinite(self.duration_s)):
            raise EvalError(f"duration must be a positive number of seconds, got {self.duration_s}")
        if self.reward_mode not in REWARD_MODES:
            raise EvalError(f"reward mode {self.reward_mode!r} is not one of {', '.join(REWARD_MODES)}")

    def seeds(self) -> list[int]:
        """The reset seed of every episode."""
        first = EVAL_SEED_BASE + SEED_STRIDE * self.seed
        return [first + k for k in range(self.episodes)]


@dataclass(frozen=True)
class PilotChoice:
    """Who flies an aircraft role, and why (said on stderr and recorded in the JSON)."""

    role: str
    """``trackers`` or ``target``."""
    kind: str
    """``scripted``, ``a3c`` or ``a2c``."""
    path: Path | None
    reason: str

    def as_dict(self) -> dict[str, Any]:
        """JSON form."""
        path = None if self.path is None else str(self.path)
        return {"kind": self.kind, "path": path, "reason": self.reason}


def shipped_tracker_policy() -> Path:
    """Where the shipped A3C tracker policy lives (it may not exist yet)."""
    from agents.policies import POLICY_DIR

    return POLICY_DIR / "tracker_a3c.pt"


def shipped_target_policy() -> Path:
    """Where the shipped A2C target policy lives (it may not exist yet)."""
    from agents.policies import TARGET_POLICY_PATH

    return TARGET_POLICY_PATH


def choose_pilot(role: str, spec: str, shipped: Path, learned_kind: str, scripted_name: str) -> PilotChoice:
    """Resolve ``auto`` / ``scripted`` / PATH into a ``PilotChoice`` (a given PATH must exist)."""
    if spec == SCRIPTED:
        return PilotChoice(role, SCRIPTED, None, f"the scripted {scripted_name} (asked for)")
    if spec == AUTO:
        if shipped.is_file():
            return PilotChoice(role, learned_kind, shipped,
                               f"the shipped {learned_kind.upper()} policy {shipped}")
        return PilotChoice(role, SCRIPTED, None,
                           f"the scripted {scripted_name} (no shipped policy at {shipped})")
    path = Path(spec)
    if not path.is_file():
        raise EvalError(f"{role} policy {path}: no such file "
                        "(give a policy file, 'scripted', or leave the option out)")
    return PilotChoice(role, learned_kind, path, f"the {learned_kind.upper()} policy {path}")


def tracker_pilot(spec: str) -> PilotChoice:
    """Who flies the trackers for ``--tracker-policy spec``."""
    return choose_pilot("trackers", spec, shipped_tracker_policy(), "a3c", "FormationGuidance")


def target_pilot(spec: str) -> PilotChoice:
    """Who flies the target for ``--target-policy spec``."""
    return choose_pilot("target", spec, shipped_target_policy(), "a2c", "Autopilot")


def load_tracker(choice: PilotChoice) -> Policy | None:
    """The tracker policy function, or None for the scripted guidance."""
    if choice.path is None:
        return None
    from agents.policies import PolicyFileError
    from agents.rl.a3c import load_tracker_policy
    from agents.rl.checkpoints import CheckpointError

    try:
        return load_tracker_policy(choice.path)
    except (CheckpointError, PolicyFileError, KeyError, RuntimeError, ValueError) as exc:
        raise EvalError(f"tracker policy {choice.path} cannot be loaded: {exc}") from exc


def load_target(choice: PilotChoice) -> Policy | None:
    """The target policy function, or None for the scripted autopilot.

    A2C policy files (``agents.policies``) are read first; an actor-critic checkpoint as
    ``agents.rl.a3c`` writes them is accepted too, as ``SwarmSpec.target_policy`` does.
    """
    if choice.path is None:
        return None
    from agents.policies import PolicyFileError, load_target_policy

    try:
        return load_target_policy(choice.path)
    except PolicyFileError as first:
        from agents.rl.a3c import load_tracker_policy
        from agents.rl.checkpoints import CheckpointError

        try:
            return load_tracker_policy(choice.path)
        except (CheckpointError, PolicyFileError, KeyError, RuntimeError, ValueError):
            raise EvalError(f"target policy {choice.path} cannot be loaded: {first}") from first


def check_fits(policy: Policy, obs_dim: int, what: str) -> None:
    """Fail early (one clear line) when a policy does not take this environment's observations."""
    from agents.policies import PolicyFileError

    try:
        action = np.asarray(policy(np.zeros(obs_dim, np.float32)))
    except (PolicyFileError, ValueError, RuntimeError) as exc:
        raise EvalError(f"{what} does not fit this environment's {obs_dim}-value observation: {exc}") from exc
    if action.shape != (4,):
        raise EvalError(f"{what} answers with an action of shape {action.shape}, expected (4,)")


# -------------------------------------------------------------------------------------------- metrics


@dataclass
class TrackerTally:
    """One tracker over every episode: its slot trace per episode, rewards and terminations."""

    name: str
    traces: list[SlotTrace] = field(default_factory=list)
    episode_rewards: list[float] = field(default_factory=list)
    terminated: int = 0


def tally_doc(tally: TrackerTally) -> dict[str, Any]:
    """One tracker's row of the result."""
    mean_reward = float(np.mean(tally.episode_rewards)) if tally.episode_rewards else None
    return {"tracker": tally.name, **formation_metrics(tally.traces), "mean_episode_reward": mean_reward,
            "episodes_terminated": tally.terminated}


def overall_doc(tallies: list[TrackerTally]) -> dict[str, Any]:
    """Every tracker's samples pooled."""
    rewards = [r for t in tallies for r in t.episode_rewards]
    return {**formation_metrics(tr for t in tallies for tr in t.traces),
            "mean_episode_reward": float(np.mean(rewards)) if rewards else None,
            "episodes_terminated": sum(t.terminated for t in tallies)}


# ------------------------------------------------------------------------------------------- flying


def steps_per_episode(duration_s: float, dt_s: float) -> int:
    """Decision steps of a full-length episode."""
    return max(1, math.ceil(duration_s / dt_s - 1e-9))


def fly_episode(env: Any, seed: int, tracker_policy: Policy | None, tallies: list[TrackerTally],
                on_step: Callable[[], None]) -> dict[str, Any]:
    """One episode; appends to ``tallies`` and returns the episode's own row."""
    obs, _ = env.reset(seed=seed)
    rewards = {a: 0.0 for a in env.possible_agents}
    own = {a: SlotTrace() for a in env.possible_agents}
    steps = 0
    while env.agents:
        actions: dict[str, np.ndarray] = {}
        if tracker_policy is not None:
            live = list(env.agents)
            batch = tracker_policy(np.stack([obs[a] for a in live]))
            actions = {a: np.asarray(batch[i], np.float32) for i, a in enumerate(live)}
        obs, reward, terminated, _, infos = env.step(actions)
        for agent, info in infos.items():
            own[agent].add(info["time_s"], info["slot_distance_m"])
            rewards[agent] += float(reward[agent])
            if terminated[agent]:
                tallies[env.possible_agents.index(agent)].terminated += 1
        steps += 1
        on_step()
    for i, agent in enumerate(env.possible_agents):
        tallies[i].traces.append(own[agent])
        tallies[i].episode_rewards.append(rewards[agent])
    return {"seed": seed, "steps": steps, "flown_s": steps * env.config.link.dt_s,
            "mean_slot_distance_m": {a: slot_stats(own[a].distances_m)["mean_slot_distance_m"] for a in own},
            "episode_reward": rewards}


def build_env(opts: EvalOptions, target_policy: Policy | None) -> Any:
    """The lockstep swarm (starts its own fdm_servers on ephemeral loopback ports)."""
    from agents.envs import SwarmEnv, SwarmEnvConfig
    from agents.envs.rewards import TrackerRewardConfig

    config = SwarmEnvConfig(n_trackers=opts.trackers, episode_s=opts.duration_s,
                            reward=TrackerRewardConfig(mode=opts.reward_mode),  # type: ignore[arg-type]
                            target_policy=target_policy)
    return SwarmEnv(config)


def decision_dt_s() -> float:
    """Seconds per decision of the default link (for progress totals)."""
    from agents.envs import LinkConfig

    return LinkConfig().dt_s


def evaluate(opts: EvalOptions, *, on_step: Callable[[], None] = lambda: None,
             say: Callable[[str], None] = lambda _msg: None) -> dict[str, Any]:
    """Fly ``opts.episodes`` episodes and return the JSON document ``testbed eval --json`` prints."""
    trackers, target = tracker_pilot(opts.tracker_policy), target_pilot(opts.target_policy)
    say(f"eval: trackers flown by {trackers.reason}")
    say(f"eval: target flown by {target.reason}")
    tracker_fn, target_fn = load_tracker(trackers), load_target(target)
    if target_fn is not None:
        from agents.envs.observations import TARGET_OBS_SIZE

        check_fits(target_fn, TARGET_OBS_SIZE, f"target policy {target.path}")
    env = build_env(opts, target_fn)
    try:
        if tracker_fn is not None:
            check_fits(tracker_fn, env.observation_space(env.possible_agents[0]).shape[0],
                       f"tracker policy {trackers.path}")
        tallies = [TrackerTally(a) for a in env.possible_agents]
        episodes = []
        full = steps_per_episode(opts.duration_s, env.config.link.dt_s)
        for seed in opts.seeds():
            row = fly_episode(env, seed, tracker_fn, tallies, on_step)
            for _ in range(full - row["steps"]):  # an episode that ended early: keep the bar honest
                on_step()
            episodes.append(row)
    finally:
        env.close()
    return {
        "config": {"episodes": opts.episodes, "seed": opts.seed, "seeds": opts.seeds(),
                   "trackers": opts.trackers, "duration_s": opts.duration_s, "reward_mode": opts.reward_mode,
                   "decision_dt_s": env.config.link.dt_s, "within_m": WITHIN_M},
        "pilots": {"trackers": trackers.as_dict(), "target": target.as_dict()},
        "trackers": [tally_doc(t) for t in tallies],
        "overall": overall_doc(tallies),
        "episodes": episodes,
    }


def format_table(result: dict[str, Any]) -> str:
    """The human-readable form of ``evaluate``'s result."""
    cfg = result["config"]
    lines = [f"{cfg['episodes']} episode(s) of {cfg['duration_s']:g} s, {cfg['trackers']} tracker(s), "
             f"reward {cfg['reward_mode']}, seeds {cfg['seeds'][0]}..{cfg['seeds'][-1]}",
             f"trackers: {result['pilots']['trackers']['reason']}",
             f"target:   {result['pilots']['target']['reason']}",
             f"{'tracker':<12} {'mean m':>9} {'p95 m':>9} {'<=150 m':>8} {'steady m':>9} {'join s':>7} "
             f"{'joined':>7} {'ep. reward':>11} {'lost':>5}"]
    for row in [*result["trackers"], {"tracker": "all", **result["overall"]}]:
        join = row["join"]
        lines.append(f"{row['tracker']:<12} {_num(row['mean_slot_distance_m'], '9.1f')} "
                     f"{_num(row['p95_slot_distance_m'], '9.1f')} "
                     f"{_num(row['time_within_150m_frac'], '8.3f')} "
                     f"{_num(row['steady_state']['mean_slot_distance_m'], '9.1f')} "
                     f"{_num(join['median_join_time_s'], '7.1f')} {join['joined']:>3}/{join['traces']:<3} "
                     f"{_num(row['mean_episode_reward'], '11.2f')} {row['episodes_terminated']:>5}")
    lines.append(f"steady m: mean slot distance from {STEADY_FROM_S:g} s on; join s: median time to first "
                 f"come within {JOIN_M:g} m of the slot")
    return "\n".join(lines)


def _num(value: float | None, fmt: str) -> str:
    width = int(fmt.split(".")[0])
    return f"{'-':>{width}}" if value is None else format(value, fmt)
