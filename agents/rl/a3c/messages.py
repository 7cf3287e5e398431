"""Typed messages from A3C workers to the learner process (one ``multiprocessing`` queue).

Workers never talk to each other; the learner (the parent process) reads these, logs them, feeds
SRCW and decides when the run stops. Every message names the worker that sent it. All fields are
plain Python values so a message pickles in microseconds and is readable in a debugger.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class WorkerStarted:
    """The worker built its environment and local networks and is about to collect."""

    worker_id: int
    pid: int
    n_agents: int


@dataclass(frozen=True, slots=True)
class UpdateReport:
    """One asynchronous update applied to the global networks (one rollout of ``t_max`` steps)."""

    worker_id: int
    update: int  # the global optimiser's step number of this update
    env_steps: int  # global environment steps (all workers) when the update was applied
    policy_loss: float
    value_loss: float
    entropy: float  # mean policy entropy per action, nats
    grad_norm: float  # actor-critic gradient norm before clipping
    inverse_loss: float  # nan when the ICM is off
    forward_loss: float  # nan when the ICM is off
    ext_reward_mean: float  # mean extrinsic reward per agent-step of the rollout
    int_reward_mean: float  # mean intrinsic reward (before icm_beta), 0.0 when the ICM is off
    entropy_loss: float = float("nan")  # SB3's entropy loss: -(mean entropy summed over the actions)
    learning_rates: tuple[tuple[str, float], ...] = ()
    """(parameter group, the learning rate it was updated with) -- 0.0 for a group left untouched
    (the actor during the critic warm-up, any group whose gradient was not finite)."""


@dataclass(frozen=True, slots=True)
class EpisodeReport:
    """One finished episode of the worker's environment (all its trackers together)."""

    worker_id: int
    episode: int  # this worker's episode counter
    env_steps: int  # global environment steps when the episode ended
    length: int  # decision steps in the episode
    ext_return: float  # mean over trackers of the summed extrinsic reward
    # Mean over trackers of the summed intrinsic reward (before icm_beta). Curiosity is computed per
    # rollout, so a rollout that straddles the episode's end is credited to the next episode.
    int_return: float
    mean_slot_distance_m: float  # nan when the environment reports no slot distance
    time_within_150m_frac: float  # nan likewise


@dataclass(frozen=True, slots=True)
class WorkerFailed:
    """The worker raised; the learner stops the run and reports this (id + traceback)."""

    worker_id: int
    exc_type: str
    message: str
    traceback: str


@dataclass(frozen=True, slots=True)
class WorkerFinished:
    """The worker saw the stop signal or the step budget and closed its environment."""

    worker_id: int
    local_env_steps: int


WorkerMessage = WorkerStarted | UpdateReport | EpisodeReport | WorkerFailed | WorkerFinished


class WorkerError(RuntimeError):
    """One or more workers failed; the run was stopped cleanly. ``failures`` holds their reports
    (raised by ``agents.rl.a3c.learner.Learner.run``)."""

    def __init__(self, failures: list[WorkerFailed]) -> None:
        self.failures = failures
        lines = [f"worker {f.worker_id} failed: {f.exc_type}: {f.message}\n{f.traceback}" for f in failures]
        super().__init__("A3C run stopped:\n" + "\n".join(lines))
