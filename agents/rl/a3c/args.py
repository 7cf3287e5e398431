"""Every setting of an A3C-ICM-SRCW run: ``Args`` (one frozen dataclass, each field documented) and ``Mode``.

Both learners read it: the offline ``agents.rl.a3c.learner`` (worker processes on shared memory) and
the online ``agents.rl.a3c.online`` learner of ``testbed up --learn``, which refuses the fields it has
no meaning for (``agents.rl.a3c.online.model.check_online_args``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from typing import Any, Literal

from agents.rl.a3c.policy_files import json_safe
from agents.rl.icm import ICMConfig
from agents.rl.srcw import PRESETS, Hyperparams, SRCWThresholds

__all__ = ["MODES", "Args", "Mode", "fixed_hyper", "icm_config"]

Mode = Literal["a3c", "a3c-icm", "a3c-icm-srcw"]
MODES: tuple[Mode, ...] = ("a3c", "a3c-icm", "a3c-icm-srcw")
"""Plain A3C, A3C with the ICM, A3C-ICM tuned online by SRCW."""


@dataclass(frozen=True)
class Args:
    """Every A3C-ICM-SRCW setting. Defaults: ``shared/reference`` section 5 unless said otherwise."""

    mode: Mode = "a3c-icm-srcw"
    """Plain A3C, A3C with a fixed-hyperparameter ICM, or A3C-ICM tuned online by SRCW."""
    seed: int = 1
    """Seeds torch in the learner and ``seed * 1000 + worker_id`` in each worker and its env."""
    workers: int = 2
    """Asynchronous worker processes (more workers than CPU cores only interleave)."""
    envs_per_worker: int = 1
    """Environments each worker steps together (``agents_view.SwarmsView``): all are sent their
    actions before any is collected, so one swarm's servers integrate while the worker reads
    another's; their agents are rows of the same rollout, and one rollout step is this many
    environment steps of ``total_env_steps``."""
    t_max: int = 20
    """Rollout length per update, steps of the worker's environment (A3C and noreward-rl: 20). Table 1's
    ``rollout_length``: with SRCW the tuner's draw replaces it."""
    gamma: float = 0.99
    """Discount factor."""
    gae_lambda: float = 1.0
    """1.0 gives A3C's bootstrapped n-step return A = R - V(s); below 1 is GAE."""
    value_coef: float = 0.5
    """Weight of the critic loss 0.5 * (R - V)^2."""
    learning_rate: float = 3e-4
    """Actor-critic learning rate. The references use 1e-4 with 16-20 workers; with 2 we take 3e-4."""
    lr_anneal: bool = False
    """Decay the actor-critic's learning rate linearly to 0 over the budget (``policy_learning_rate``):
    the last updates of a run only polish the policy it ends with. Off: constant, the A3C of the paper.
    The ICM's two learning rates are Table 1's (SRCW's when it tunes) either way. A resumed run counts
    the steps already taken against ``total_env_steps`` and its own time against ``max_seconds``."""
    optimiser: Literal["adam", "rmsprop"] = "adam"
    """Shared optimiser for the actor-critic (the ICM always uses shared Adam)."""
    hidden: tuple[int, ...] = (64, 64)
    """Actor and critic MLP widths (``agents.rl.networks``)."""
    log_std_init: float = -0.5
    """Initial Gaussian log-std of the policy."""
    icm: ICMConfig = field(default_factory=ICMConfig)
    """Shape and loss weights of the curiosity module (unused in plain A3C). With SRCW, its
    ``feature_dim`` and the two loss weights are the tuner's draw (``icm_config``)."""
    hyper: Hyperparams = field(default_factory=Hyperparams)
    """Table 1's hyperparameters, fixed (modes a3c, a3c-icm): ``icm_beta``, ``entropy_coefficient``,
    ``gradient_clipping_norm``, the two ICM learning rates, ``reward_normalization``; the rollout
    length, feature size and loss weights come from ``t_max`` and ``icm`` (``fixed_hyper``). With
    SRCW the tuner's random start replaces all ten. Plain A3C ignores icm_beta."""
    srcw: str = "paper"
    """The SRCW preset of mode a3c-icm-srcw (``agents.rl.srcw.PRESETS``): ``paper`` (Table 1 and the
    paper's four rules), ``multiplicative``, ``warm-start`` or ``paper-entropy-0`` (this project's, not
    the paper's)."""
    srcw_thresholds: SRCWThresholds = field(default_factory=SRCWThresholds)
    """What the pseudocode leaves open: thresholds, the lost multiplier, the optional adjustment."""
    total_env_steps: int = 20_000
    """Stop when the workers together have taken this many environment steps."""
    max_seconds: float = 1800.0
    """...or after this much wall-clock time (the training budget: at most 30 minutes)."""
    run_dir: str = "runs/trackers"
    """TensorBoard events, checkpoint.pt and checkpoint.json go here."""
    checkpoint_every_s: float = 60.0
    """Seconds between checkpoints (one more is always written at the end)."""
    stop_grace_s: float = 15.0
    """Once the run is stopping (budget, time limit, a failed worker), seconds the learner waits for
    every worker to finish before it ends the run and terminates the rest. A worker that died while
    holding the message queue's lock can leave another unable to report or exit."""
    resume: bool = False
    """Continue from ``run_dir/checkpoint.pt``: networks, optimiser state, SRCW state, step count."""
    init_policy: str | None = None
    """Start the global actor-critic from this tracker policy file (a warm start; ignored on resume)."""
    reward_scale: float = 1.0
    """Multiplies every reward (extrinsic + icm_beta * intrinsic) before the returns are formed. The
    dense tracker reward gives discounted returns of ~100; a critic regressing those has gradient
    norms of 15-740 (measured), which dominate the global clip norm the actor shares and which SRCW
    reads as instability. 0.05 brings returns to ~5. A warm-start critic's output is rescaled by
    the same factor (``agents.rl.a3c.shared.scale_value_head``), so it stays exact."""
    critic_warmup_updates: int = 0
    """For this many global updates only the critic (and the ICM) learn; the actor is frozen. After a
    warm start the policy is good and the critic only roughly fitted (R^2 ~0.7 on demonstrations):
    policy gradients through its errors are noise that pulls the actor off the cloned law."""
    actor_lr_scale: float = 1.0
    """The actor's (and log-std's) learning rate is ``learning_rate * actor_lr_scale``; the critic
    keeps ``learning_rate``. Below 1 when fine-tuning: the critic has to move, the actor little."""
    freeze_obs_norm: bool = False
    """Keep the observation statistics fixed (fine-tuning a warm start: moving statistics would shift
    every input of a policy that was fitted to the old ones)."""
    return_normalization: bool = False
    """Divide every reward the learner trains on by the running standard deviation of the discounted
    extrinsic return (``agents.rl.return_norm``, as SB3's ``VecNormalize`` does with ``norm_reward``),
    the statistics shared by all workers and checkpointed; applied after ``reward_scale`` and the
    intrinsic mix. Puts the critic's targets near unit scale whatever the reward's units."""
    action_bound_coef: float = 0.0
    """Weight of the action-bound loss ``mean(sum(relu(|mu| - 1)^2))`` on the policy's Gaussian mean
    (``agents.rl.a3c.losses.action_bound_loss``); 0: off, the A3C loss as published. The environment
    clips each action to [-1, 1], so beyond the box the action no longer depends on the mean and the
    policy gradient there is pure noise: a mean that drifts out stays out and the policy flies
    bang-bang. The loss pulls it back; inside the box it is zero."""
    log_std_max: float | None = None
    """Upper bound on the policy's Gaussian log-std, kept by projecting after every update
    (``agents.rl.networks.bound_log_std_``); None: unbounded, the A3C of the paper. **A departure from
    the paper when set.** The env clips each action to [-1, 1], so once the noise is wide an entropy
    bonus meets nothing that opposes it and the log-std grows without end (SRCW's paper preset keeps
    the entropy coefficient >= 0.005: std 1.9-612 after 450k steps in the delayed-reward experiment).
    -0.5 (std 0.61, the default start) keeps the noise where it explores without living at the clip."""
    progress_every_s: float = 30.0
    """Seconds between the learner's progress lines on stdout (env steps, rate, slot distance of recent
    episodes, the live hyperparameters); 0: none."""
    tensorboard: bool = True
    """Write TensorBoard events (off in the unit tests to save a second)."""

    def policy_learning_rate(self, env_steps: int, elapsed_s: float) -> float:
        """The actor-critic's learning rate for an update made after ``env_steps`` environment steps
        (all workers) and ``elapsed_s`` seconds of the run: ``learning_rate``, or with ``lr_anneal``
        ``learning_rate * (1 - progress)``, progress the larger of ``env_steps / total_env_steps``
        and ``elapsed_s / max_seconds`` (whichever budget ends the run), kept in [0, 1]."""
        if not self.lr_anneal:
            return self.learning_rate
        progress = max(env_steps / self.total_env_steps, elapsed_s / self.max_seconds)
        return self.learning_rate * (1.0 - min(max(progress, 0.0), 1.0))

    def __post_init__(self) -> None:
        if self.workers < 1 or self.t_max < 1 or self.envs_per_worker < 1:
            raise ValueError("Args: workers, envs_per_worker and t_max must be >= 1, got "
                             f"{self.workers}, {self.envs_per_worker}, {self.t_max}")
        if not (self.reward_scale > 0.0 and self.actor_lr_scale > 0.0) or self.critic_warmup_updates < 0:
            raise ValueError("Args: reward_scale and actor_lr_scale must be > 0, critic_warmup_updates >= 0")
        if not self.action_bound_coef >= 0.0:
            raise ValueError(f"Args.action_bound_coef must be >= 0, got {self.action_bound_coef}")
        if self.log_std_max is not None and not math.isfinite(self.log_std_max):
            raise ValueError(f"Args.log_std_max must be finite or None, got {self.log_std_max}")
        if self.lr_anneal and not (self.total_env_steps > 0 and self.max_seconds > 0.0):
            raise ValueError("Args.lr_anneal needs total_env_steps > 0 and max_seconds > 0 to anneal over, "
                             f"got {self.total_env_steps} and {self.max_seconds}")
        if self.progress_every_s < 0.0:
            raise ValueError(f"Args.progress_every_s must be >= 0, got {self.progress_every_s}")
        if self.mode not in MODES:
            raise ValueError(f"Args.mode must be a3c, a3c-icm or a3c-icm-srcw, got {self.mode!r}")
        if self.srcw not in PRESETS:
            raise ValueError(f"Args.srcw must be one of {', '.join(PRESETS)}, got {self.srcw!r}")
        if self.srcw_thresholds.adjust == "feature_dim":
            raise ValueError("Args.srcw_thresholds.adjust='feature_dim' is not supported by the A3C "
                             "learners: a new feature size needs a new ICM in every worker")

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON form for checkpoints and policy cards."""
        out: dict[str, Any] = json_safe(asdict(self))
        return out


def fixed_hyper(args: Args) -> Hyperparams:
    """The hyperparameters of a run without SRCW: ``args.hyper`` with the rollout length, feature size and
    loss weights that ``args.t_max`` and ``args.icm`` say."""
    return replace(args.hyper, rollout_length=args.t_max, feature_dim=args.icm.feature_dim,
                   inverse_loss_weight=args.icm.inverse_loss_weight,
                   forward_loss_weight=args.icm.forward_loss_weight)


def icm_config(args: Args, hp: Hyperparams) -> ICMConfig:
    """The ICM the run builds: ``args.icm`` with Table 1's ``feature_dim`` and loss weights from ``hp``."""
    return replace(args.icm, feature_dim=hp.feature_dim, inverse_loss_weight=hp.inverse_loss_weight,
                   forward_loss_weight=hp.forward_loss_weight)
