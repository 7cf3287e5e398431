"""SRCW: Self-Reflective Curiosity-Weighted tuning of the A3C-ICM hyperparameters, online.

The ``paper`` preset (the default) is the paper's "Pseudocode: SRCW-Tuning" line by line:

``Input`` -- the ten hyperparameters of Table 1, with Table 1's names and ranges (``TABLE_1``).

``Initialize all hyperparameters randomly within specified ranges`` -- ``random_init``. Each value is
drawn on the scale on which the pseudocode's own rules move it:

* additive steps (``icm_beta`` +- 0.05, ``entropy_coefficient`` +- 0.002, ``gradient_clipping_norm``
  + 2) and the two loss weights (which no rule moves; their ranges are short, 0.3 wide): **uniform**;
* multiplicative steps (``curiosity_learning_rate`` x 0.95) and ``icm_learning_rate`` (a learning
  rate like it; its range spans a factor 5, the other's a factor 17): **log-uniform**, so each
  octave of the range is drawn as often (uniform would put 84 % of ``curiosity_learning_rate``
  draws above 1e-4);
* ``rollout_length`` and ``feature_dim``: **uniform over the integers** of the range, both ends in;
* ``reward_normalization``: True or False with probability 1/2.

The two loss weights are drawn independently, as the pseudocode says "all"; Table 1's ranges make
``inverse + forward`` lie in 0.7 .. 1.3.

``For each training episode do: Evaluate`` -- ``SRCW.observe(EpisodeMetrics)`` forms ``Evaluation``:
the reward change ``reward(t) - reward(t-1)`` (episode extrinsic returns), the policy entropy (nats
per action dimension), the gradient norm and the loss trend, and the curiosity-to-extrinsic ratio
``icm_beta * |intrinsic return| / |extrinsic return|``. Then the four rules, in the pseudocode's
order, each on that one evaluation (they are separate ``If`` statements, not ``else if``):

1. ``Reward < threshold and entropy too high``: ``icm_beta = max(0.1, icm_beta - 0.05)``,
   ``entropy_coefficient = max(0.005, entropy_coefficient - 0.002)``;
2. ``Reward < threshold and entropy too low``: ``icm_beta = min(0.6, icm_beta + 0.05)``,
   ``entropy_coefficient = min(0.02, entropy_coefficient + 0.002)``;
3. ``training unstable``: ``curiosity_learning_rate = curiosity_learning_rate * <lost>`` (the printed
   pseudocode breaks off after the ``*``; ``SRCWThresholds.unstable_lr_factor``),
   ``gradient_clipping_norm = min(40, gradient_clipping_norm + 2)``;
4. ``reward improving steadily``: ``curiosity_learning_rate = max(3e-5, curiosity_learning_rate *
   0.95)``, ``entropy_coefficient = entropy_coefficient * 0.95``;

``Optionally: Adjust rollout_length or feature_dim`` -- ``SRCWThresholds.adjust`` (off by default);
``If reward_normalization == True: Normalize rewards`` -- ``TotalRewardNormaliser`` (the *total*
reward ``r_ext + icm_beta * r_int`` of eq. 4); ``Update agent with new hyperparameters`` --
``SharedHyperparams``, which the live workers read before each update.

Every value is clamped to its range for the whole run (``SRCWRanges.clamp``). The floors and caps the
pseudocode writes (0.1, 0.6, 0.005, 0.02, 40, 3e-5) are Table 1's bounds, so under ``TABLE_1`` the
clamp is the pseudocode's ``max``/``min``; it also floors rule 4's entropy decay (the pseudocode
writes no ``max`` there) at 0.005, and rule 3's learning-rate cut at 3e-5.

What the pseudocode leaves open is a named field of ``SRCWThresholds``, its reasoning beside it: the
threshold, "entropy too high/low", "unstable", "improving steadily", the lost multiplier. The loss
weights and ``feature_dim`` are drawn once and held (no rule of the paper moves them; a new
``feature_dim`` means a new ICM encoder, which the optional adjustment alone may ask for).
``icm_learning_rate`` is drawn and held too: the pseudocode tunes only ``curiosity_learning_rate``.

The ``paper-entropy-0`` preset is the paper's rules over ``ENTROPY_TO_ZERO_RANGES``: Table 1 with the
entropy coefficient's range starting at 0 instead of 0.005, so that the rules can remove the bonus.
The ``multiplicative`` preset keeps this project's own multiplicative rules (scale by x0.8 / x1.25, decay
``icm_beta`` while improving, a curiosity-dominance rule the paper does not have) over
``WIDE_RANGES``; ``warm-start`` is the same rules over ``WARM_START_RANGES``, for fine-tuning a
behaviour-cloned policy. None of the three is the paper's (README, "Where we depart from the paper").

Every change is a ``Change`` with its reason, kept in ``SRCW.changes`` and logged on the
``agents.rl.srcw`` logger.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields, replace
from typing import Any, Literal

import numpy as np
import torch

log = logging.getLogger(__name__)

NAMES = ("icm_beta", "icm_learning_rate", "entropy_coefficient", "gradient_clipping_norm", "rollout_length",
         "inverse_loss_weight", "forward_loss_weight", "feature_dim", "curiosity_learning_rate",
         "reward_normalization")
"""Table 1's ten hyperparameters, in Table 1's order."""

INTEGER_NAMES = frozenset({"rollout_length", "feature_dim"})
BOOLEAN_NAMES = frozenset({"reward_normalization"})
LOG_UNIFORM_NAMES = frozenset({"icm_learning_rate", "curiosity_learning_rate"})
ZERO_FLOOR_NAMES = frozenset({"entropy_coefficient"})
"""The one hyperparameter whose range may start at 0 (no entropy bonus): it is drawn uniformly and
moved by additive steps and a decay, all of which a floor of 0 keeps meaningful."""

RuleSet = Literal["paper", "multiplicative"]

# The pseudocode's fixed steps (rules 1, 2, 3, 4); not parameters: they are what "paper" means.
BETA_STEP = 0.05
ENTROPY_STEP = 0.002
CLIP_STEP = 2.0
STEADY_DECAY = 0.95


@dataclass(frozen=True)
class SRCWRanges:
    """The range of every hyperparameter: drawn from at the start, clamped to for the whole run.

    The defaults are Table 1 of the paper exactly (``TABLE_1``). Integers are inclusive at both
    ends; ``reward_normalization`` lists the allowed values.
    """

    icm_beta: tuple[float, float] = (0.1, 0.6)
    """Balances intrinsic (curiosity) and extrinsic rewards: r = r_ext + icm_beta * r_int."""
    icm_learning_rate: tuple[float, float] = (1e-4, 5e-4)
    """Learning rate for the ICM's internal forward and inverse models (``agents.rl.icm``)."""
    entropy_coefficient: tuple[float, float] = (0.005, 0.02)
    """Controls randomness in policy to promote exploration."""
    gradient_clipping_norm: tuple[float, float] = (20.0, 40.0)
    """Upper limit for gradient norms to stabilize training."""
    rollout_length: tuple[int, int] = (5, 20)
    """Tmax: number of steps before the worker sends updates to the global model."""
    inverse_loss_weight: tuple[float, float] = (0.6, 0.9)
    """Weight assigned to inverse model loss in the ICM."""
    forward_loss_weight: tuple[float, float] = (0.1, 0.4)
    """Weight assigned to forward model prediction loss in the ICM."""
    feature_dim: tuple[int, int] = (64, 256)
    """Size of the learned feature representation used in the ICM."""
    curiosity_learning_rate: tuple[float, float] = (3e-5, 5e-4)
    """Learning rate specifically for curiosity-based updates (the ICM's feature encoder)."""
    reward_normalization: tuple[bool, ...] = (False, True)
    """Whether to normalize total rewards for stable training."""

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name in BOOLEAN_NAMES:
                choices = getattr(self, f.name)
                if not choices or not all(isinstance(c, bool) for c in choices):
                    raise ValueError(f"SRCWRanges.{f.name}: need a non-empty tuple of bools, got {choices}")
                continue
            lo, hi = getattr(self, f.name)
            if f.name in ZERO_FLOOR_NAMES:
                if not 0.0 <= lo <= hi:
                    raise ValueError(f"SRCWRanges.{f.name}: need 0 <= low <= high, got ({lo}, {hi})")
            elif not 0.0 < lo <= hi:
                raise ValueError(f"SRCWRanges.{f.name}: need 0 < low <= high, got ({lo}, {hi})")
            if f.name in INTEGER_NAMES and (int(lo) != lo or int(hi) != hi):
                raise ValueError(f"SRCWRanges.{f.name}: integer bounds needed, got ({lo}, {hi})")

    def clamp(self, name: str, value: float) -> float:
        """``value`` clamped into the range of ``name`` (rounded first for the integer ones)."""
        if name in BOOLEAN_NAMES:
            raise ValueError(f"SRCWRanges.clamp: {name} is a choice, not a range")
        lo, hi = getattr(self, name)
        if name in INTEGER_NAMES:
            value = round(value)
        return float(min(max(value, lo), hi))

    def contains(self, hp: Hyperparams) -> bool:
        """Whether every value of ``hp`` lies in its range."""
        for name in NAMES:
            v = getattr(hp, name)
            if name in BOOLEAN_NAMES:
                if v not in getattr(self, name):
                    return False
                continue
            lo, hi = getattr(self, name)
            if not lo <= v <= hi:
                return False
        return True


TABLE_1 = SRCWRanges()
"""The paper's Table 1 (and the pseudocode's ``Input`` block), exactly."""

WIDE_RANGES = replace(TABLE_1, icm_beta=(1e-3, 0.5), entropy_coefficient=(1e-4, 0.05),
                      gradient_clipping_norm=(0.5, 50.0), icm_learning_rate=(1e-5, 1e-3),
                      curiosity_learning_rate=(1e-5, 1e-3))
"""NOT the paper's: this project's own ranges of the ``multiplicative`` preset, set around the
reference values of the ICM and A3C code (noreward-rl: intrinsic scale 0.01, entropy 0.01, clip 40,
lr 1e-4 x LR scale 10; ikostrikov A3C: clip 50; SB3 A2C: clip 0.5), each spanning a decade or more.
The six hyperparameters this preset does not tune keep Table 1's ranges."""

WARM_START_RANGES = replace(WIDE_RANGES, icm_beta=(1e-3, 0.05), entropy_coefficient=(1e-5, 1e-3))
"""NOT the paper's, and below Table 1 entirely for ``icm_beta`` and ``entropy_coefficient``: for
fine-tuning a warm-started (behaviour-cloned) tracker, whose log-std is -1.6 (entropy -0.18 nats per
dimension). A random start of ``entropy_coefficient`` near 0.04 pulls the log-std up faster than the
policy gradient holds it, and the noisier policy flies worse (docs/notes/trackers.md). From a good
start exploration is a small bonus (1e-3 = the Mario ICM setting 5e-4, doubled) and curiosity a
bonus on top of a dense reward (noreward-rl's 0.01 inside). Clip norm and learning rates keep
``WIDE_RANGES``."""

ENTROPY_TO_ZERO_RANGES = replace(TABLE_1, entropy_coefficient=(0.0, 0.02))
"""NOT the paper's: Table 1 with the entropy coefficient's range widened down to 0 (Table 1:
0.005-0.02), everything else as printed. Under Table 1 the bonus never falls below 0.005, and on a
Gaussian policy whose actions the environment clips to [-1, 1] that floor keeps pulling the log-std
up (README, "What the paper preset does to our Gaussian policy"). With a floor of 0, rule 1's -0.002
steps and rule 4's x0.95 decay can take the bonus away, as the from-scratch recipe's A3C runs
without one."""

@dataclass(frozen=True)
class Hyperparams:
    """One value for each of Table 1's ten hyperparameters (names as in Table 1).

    The defaults are the fixed values of the A3C-ICM baseline (no SRCW), all inside Table 1: the
    reference implementations' value where Table 1 contains it (entropy 0.01, clip 40, n-step 20,
    ``(1 - 0.2) L_inv + 0.2 L_fwd``, Adam lr 1e-4), Table 1's lower end where it does not
    (the references scale curiosity by 0.01; Table 1 starts at 0.1) and its smallest feature size.
    """

    icm_beta: float = 0.1
    icm_learning_rate: float = 1e-4
    entropy_coefficient: float = 0.01
    gradient_clipping_norm: float = 40.0
    rollout_length: int = 20
    inverse_loss_weight: float = 0.8
    forward_loss_weight: float = 0.2
    feature_dim: int = 64
    curiosity_learning_rate: float = 1e-4
    reward_normalization: bool = False

    @property
    def grad_clip_norm(self) -> float:
        """Read-only alias of ``gradient_clipping_norm`` for callers of the earlier field name."""
        return self.gradient_clipping_norm

    def as_dict(self) -> dict[str, Any]:
        """Table 1 name -> value."""
        return asdict(self)

    def as_floats(self) -> dict[str, float]:
        """Table 1 name -> value as a float (True = 1.0), for TensorBoard and shared memory."""
        return {k: float(v) for k, v in asdict(self).items()}

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> Hyperparams:
        """From a ``as_dict``/``as_floats`` mapping (a checkpoint, a message); missing names keep the
        defaults, an earlier field name (``grad_clip_norm``) is read as its Table 1 name."""
        known = {f.name for f in fields(cls)}
        vals = dict(values)
        if "grad_clip_norm" in vals:
            vals.setdefault("gradient_clipping_norm", vals.pop("grad_clip_norm"))
        unknown = set(vals) - known
        if unknown:
            raise ValueError(f"Hyperparams: unknown names {sorted(unknown)}; Table 1 has {list(NAMES)}")
        typed: dict[str, Any] = {}
        for k, v in vals.items():
            typed[k] = bool(v) if k in BOOLEAN_NAMES else int(round(v)) if k in INTEGER_NAMES else float(v)
        return cls(**typed)


# ---------------------------------------------------------------------------------------------------
# What the pseudocode leaves open
# ---------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SRCWThresholds:
    """Every choice the pseudocode leaves to the implementer, named, with the reasoning beside it.

    Fields marked (multiplicative) are read by the ``multiplicative`` rule set only.
    """

    reward_threshold: float = 0.0
    """``Reward < threshold`` with Reward = reward(t) - reward(t-1): fires when the episode's
    extrinsic return fell (or did not rise). 0 is the one threshold that needs no reward scale: the
    testbed's tracker returns range from about -300 (dense) to +30 (sparse) per episode."""
    entropy_high: float = 1.2
    """Policy entropy per action dimension (nats) above this is "too high". A Gaussian's entropy is
    1.419 + ln(std): 1.2 is std 0.80, at which a zero-mean action leaves [-1, 1] (and is clipped)
    in 21 % of steps -- the policy is mostly noise."""
    entropy_low: float = -0.3
    """Entropy per dimension below this is "too low": std 0.18, under a tenth of the action span;
    the policy has stopped exploring (the behaviour-cloned tracker sits at -0.18)."""
    window: int = 5
    """Episodes per window of the loss trend and of "improving steadily"."""
    grad_spike: float = 3.0
    """"Unstable" (1 of 3): the episode's mean gradient norm (before clipping) above grad_spike x the
    median of the last 4 windows' episodes. A rolling median, because gradient norms drift by
    orders of magnitude while the critic learns the returns; 3x is a spike, not drift."""
    loss_rise: float = 2.0
    """"Unstable" (2 of 3): the mean value loss of the last window above loss_rise x that of the window
    before -- the critic's error doubling is the training-loss trend gone wrong. (3 of 3: a
    non-finite loss or gradient norm.)"""
    improve_z: float = 2.0
    """"Improving steadily": the mean return of the last ``window`` episodes above the window before's
    by more than improve_z standard errors (a two-sample z: scale-free, and one lucky episode in
    five cannot make it)..."""
    improve_patience: int = 3
    """...at this many consecutive episodes: "steadily"."""
    unstable_lr_factor: float = 0.5
    """The multiplier the printed pseudocode lost in rule 3 (``curiosity_learning_rate *``). Halving:
    instability calls for a faster cut than rule 4's gentle x0.95, and x0.5 is the usual back-off
    (loss scaling, learning-rate-on-plateau schedules); Table 1's floor 3e-5 clamps it."""
    adjust: Literal["none", "rollout_length", "feature_dim"] = "none"
    """The pseudocode's ``Optionally: Adjust rollout_length or feature_dim``; off by default (the
    paper gives no rule). ``rollout_length``: + ``rollout_step`` when training is unstable (longer
    rollouts average more steps into each gradient). ``feature_dim``: + ``feature_dim_step`` when
    rule 2 fires (reward falling, policy no longer exploring: a larger feature space gives the
    forward model more to be surprised by); the learner must then build a new ICM encoder."""
    rollout_step: int = 1
    """Steps added to ``rollout_length`` by the optional adjustment."""
    feature_dim_step: int = 32
    """Features added to ``feature_dim`` by the optional adjustment."""
    # -- multiplicative rule set ---------------------------------------------------------------------
    stall_z: float = 1.0
    """(multiplicative) |z| of the windowed reward change below this = reward has stalled."""
    ratio_high: float = 1.0
    """(multiplicative) icm_beta * |r_int| above ratio_high * |r_ext| = curiosity dominates."""
    ext_silent: float = 1.0
    """(multiplicative) |extrinsic return| below this: the dominance rule skips the episode (a sparse
    reward that has paid nothing yet; 1.0 = one step of the capture bonus)."""
    up: float = 1.25
    """(multiplicative) Multiplier for a raise."""
    down: float = 0.8
    """(multiplicative) Multiplier for a cut."""

    def __post_init__(self) -> None:
        if self.window < 2 or self.improve_patience < 1:
            raise ValueError("SRCWThresholds: window must be >= 2 and improve_patience >= 1")
        if not 0.0 < self.unstable_lr_factor <= 1.0:
            raise ValueError("SRCWThresholds: unstable_lr_factor must be in (0, 1]")
        if not (self.up > 1.0 and 0.0 < self.down < 1.0):
            raise ValueError("SRCWThresholds: need up > 1 and 0 < down < 1")
        if self.entropy_low >= self.entropy_high:
            raise ValueError("SRCWThresholds: entropy_low must be below entropy_high")
        if self.adjust not in ("none", "rollout_length", "feature_dim"):
            raise ValueError(f"SRCWThresholds.adjust must be none, rollout_length or feature_dim, "
                             f"got {self.adjust!r}")
        if self.rollout_step < 1 or self.feature_dim_step < 1:
            raise ValueError("SRCWThresholds: rollout_step and feature_dim_step must be >= 1")


@dataclass(frozen=True)
class EpisodeMetrics:
    """What SRCW looks at after one episode (averages over that episode's updates)."""

    ext_return: float
    int_return: float  # raw intrinsic return, before icm_beta
    entropy_per_dim: float
    grad_norm: float
    value_loss: float
    policy_loss: float = 0.0
    forward_loss: float = 0.0
    inverse_loss: float = 0.0


@dataclass(frozen=True)
class Evaluation:
    """The pseudocode's ``Evaluate`` block for one episode (what the rules saw; logged each episode)."""

    episode: int
    reward_change: float  # reward(t) - reward(t-1); nan at the first episode
    entropy_per_dim: float
    grad_norm: float
    unstable: str  # why training looks unstable, '' if it does not
    reward_z: float  # windowed two-sample z of the return; nan until two windows are full
    improving_steadily: bool
    curiosity_ratio: float  # icm_beta * |r_int| / |r_ext|


@dataclass(frozen=True)
class Change:
    """One hyperparameter change and why it was made."""

    episode: int
    name: str
    old: float
    new: float
    reason: str


# ---------------------------------------------------------------------------------------------------
# The tuner
# ---------------------------------------------------------------------------------------------------
class SRCW:
    """The online tuner. Feed it ``observe(metrics)`` once per episode; read ``current``.

    ``rules="paper"`` with ``TABLE_1`` (the defaults) is the paper's pseudocode; see the module
    docstring for the line-by-line map and ``PRESETS`` for the named combinations.
    """

    def __init__(self, ranges: SRCWRanges | None = None, thresholds: SRCWThresholds | None = None,
                 seed: int = 0, initial: Hyperparams | None = None, rules: RuleSet = "paper") -> None:
        if rules not in ("paper", "multiplicative"):
            raise ValueError(f"SRCW: rules must be 'paper' or 'multiplicative', got {rules!r}")
        self.ranges = ranges or TABLE_1
        self.th = thresholds or SRCWThresholds()
        self.rules: RuleSet = rules
        start = initial if initial is not None else random_init(self.ranges, seed)
        self.current = clamp_all(self.ranges, start)
        self.episode = 0
        self.changes: list[Change] = []
        self.last: Evaluation | None = None
        self._prev_return: float | None = None
        self._returns: deque[float] = deque(maxlen=2 * self.th.window)
        self._value_losses: deque[float] = deque(maxlen=2 * self.th.window)
        self._grad_norms: list[float] = []
        self._improving_streak = 0

    # -- Evaluate ----------------------------------------------------------------------------------
    def evaluate(self, m: EpisodeMetrics) -> Evaluation:
        """The ``Evaluate`` block for one finished episode (updates the trend statistics)."""
        self.episode += 1
        change = m.ext_return - self._prev_return if self._prev_return is not None else math.nan
        self._prev_return = m.ext_return
        self._returns.append(m.ext_return)
        if math.isfinite(m.value_loss):
            self._value_losses.append(m.value_loss)
        unstable = self._instability(m)
        if math.isfinite(m.grad_norm):
            self._grad_norms.append(m.grad_norm)
            del self._grad_norms[:-4 * self.th.window]
        z = self.reward_z()
        self._improving_streak = self._improving_streak + 1 if z is not None and z > self.th.improve_z else 0
        ratio = self.current.icm_beta * abs(m.int_return) / max(abs(m.ext_return), 1e-8)
        return Evaluation(self.episode, change, m.entropy_per_dim, m.grad_norm, unstable,
                          z if z is not None else math.nan,
                          self._improving_streak >= self.th.improve_patience, ratio)

    def observe(self, m: EpisodeMetrics) -> list[Change]:
        """Evaluate one finished episode, apply the rules, return the changes made (maybe none)."""
        ev = self.evaluate(m)
        self.last = ev
        made = self._paper_rules(ev) if self.rules == "paper" else self._multiplicative_rules(ev, m)
        self.changes += made
        return made

    def reward_z(self) -> float | None:
        """Two-sample z of (mean of last window) - (mean of the window before); None until full."""
        w = self.th.window
        if len(self._returns) < 2 * w:
            return None
        r = np.asarray(self._returns, dtype=np.float64)
        prev, recent = r[:w], r[w:]
        se = math.sqrt((prev.var(ddof=1) + recent.var(ddof=1)) / w)
        scale = max(se, 1e-6 * (1.0 + abs(prev.mean())))  # constant returns: no division by zero
        return float((recent.mean() - prev.mean()) / scale)

    def _instability(self, m: EpisodeMetrics) -> str:
        """Why training looks unstable this episode ('' if it does not)."""
        if not all(math.isfinite(x) for x in (m.grad_norm, m.value_loss, m.policy_loss)):
            return "non-finite loss or gradient norm"
        if len(self._grad_norms) >= self.th.window:
            med = float(np.median(self._grad_norms))
            if med > 0 and m.grad_norm > self.th.grad_spike * med:
                return f"gradient norm {m.grad_norm:.3g} > {self.th.grad_spike} x median {med:.3g}"
        w = self.th.window
        if len(self._value_losses) == 2 * w:
            v = list(self._value_losses)
            prev, recent = sum(v[:w]) / w, sum(v[w:]) / w
            if prev > 0 and recent > self.th.loss_rise * prev:
                return f"value loss rising: {recent:.3g} > {self.th.loss_rise} x {prev:.3g}"
        return ""

    # -- the paper's four rules --------------------------------------------------------------------
    def _paper_rules(self, ev: Evaluation) -> list[Change]:
        th, hp = self.th, self.current
        made: list[Change] = []
        fell = math.isfinite(ev.reward_change) and ev.reward_change < th.reward_threshold
        fell_why = f"reward change {ev.reward_change:.3g} < threshold {th.reward_threshold:g}"
        # Rule 1: If Reward < threshold and entropy too high
        if fell and ev.entropy_per_dim > th.entropy_high:
            why = f"rule 1: {fell_why}, entropy {ev.entropy_per_dim:.3g} > {th.entropy_high:g}"
            made += self._set("icm_beta", hp.icm_beta - BETA_STEP, why)
            made += self._set("entropy_coefficient", hp.entropy_coefficient - ENTROPY_STEP, why)
        # Rule 2: If Reward < threshold and entropy too low
        if fell and ev.entropy_per_dim < th.entropy_low:
            why = f"rule 2: {fell_why}, entropy {ev.entropy_per_dim:.3g} < {th.entropy_low:g}"
            made += self._set("icm_beta", hp.icm_beta + BETA_STEP, why)
            made += self._set("entropy_coefficient", hp.entropy_coefficient + ENTROPY_STEP, why)
            if th.adjust == "feature_dim":
                made += self._set("feature_dim", hp.feature_dim + th.feature_dim_step, f"optional: {why}")
        # Rule 3: If training unstable
        if ev.unstable:
            why = f"rule 3: training unstable: {ev.unstable}"
            cur = self.current
            made += self._set("curiosity_learning_rate", cur.curiosity_learning_rate * th.unstable_lr_factor,
                              why)
            made += self._set("gradient_clipping_norm", cur.gradient_clipping_norm + CLIP_STEP, why)
            if th.adjust == "rollout_length":
                made += self._set("rollout_length", cur.rollout_length + th.rollout_step, f"optional: {why}")
        # Rule 4: If reward improving steadily
        if ev.improving_steadily:
            why = (f"rule 4: reward improving steadily: z {ev.reward_z:.3g} > {th.improve_z:g} for "
                   f"{self._improving_streak} episodes")
            cur = self.current
            made += self._set("curiosity_learning_rate", cur.curiosity_learning_rate * STEADY_DECAY, why)
            made += self._set("entropy_coefficient", cur.entropy_coefficient * STEADY_DECAY, why)
        return made

    # -- this project's multiplicative rules (not the paper's) ---------------------------------------
    def _multiplicative_rules(self, ev: Evaluation, m: EpisodeMetrics) -> list[Change]:
        th = self.th
        made: list[Change] = []
        if ev.unstable:
            why = f"unstable: {ev.unstable}"
            made += self._scale("gradient_clipping_norm", th.up, why)
            made += self._scale("icm_learning_rate", th.down, why)
            made += self._scale("curiosity_learning_rate", th.down, why)
        z = ev.reward_z
        if math.isfinite(z):
            if ev.improving_steadily:
                why = f"reward improving steadily: z > {th.improve_z} for {self._improving_streak} episodes"
                made += self._scale("icm_beta", STEADY_DECAY, why)
                made += self._scale("entropy_coefficient", STEADY_DECAY, why)
            elif abs(z) < th.stall_z and ev.entropy_per_dim > th.entropy_high:
                why = (f"reward stalled (|z| = {abs(z):.2f} < {th.stall_z}), "
                       f"entropy {ev.entropy_per_dim:.3g} > {th.entropy_high}")
                made += self._scale("icm_beta", th.down, why)
                made += self._scale("entropy_coefficient", th.down, why)
            elif abs(z) < th.stall_z and ev.entropy_per_dim < th.entropy_low:
                why = (f"reward stalled (|z| = {abs(z):.2f} < {th.stall_z}), "
                       f"entropy {ev.entropy_per_dim:.3g} < {th.entropy_low}")
                if ev.curiosity_ratio < th.ratio_high:
                    made += self._scale("icm_beta", th.up, why)
                made += self._scale("entropy_coefficient", th.up, why)
        silent = abs(m.ext_return) < th.ext_silent
        if not silent and ev.curiosity_ratio > th.ratio_high and not any(c.name == "icm_beta" for c in made):
            made += self._scale("icm_beta", th.down, f"curiosity dominates: beta*|r_int|/|r_ext| = "
                                f"{ev.curiosity_ratio:.3g} > {th.ratio_high}")
        return made

    def _scale(self, name: str, factor: float, reason: str) -> list[Change]:
        return self._set(name, float(getattr(self.current, name)) * factor, reason)

    def _set(self, name: str, value: float, reason: str) -> list[Change]:
        """Set ``name`` to ``value`` clamped to its range; a Change unless it was already there."""
        old = float(getattr(self.current, name))
        new = self.ranges.clamp(name, value)
        if new == old:
            return []  # already at the bound: nothing changes, nothing to log
        typed: dict[str, Any] = {name: int(new) if name in INTEGER_NAMES else new}
        self.current = replace(self.current, **typed)
        change = Change(self.episode, name, old, new, reason)
        log.info("SRCW episode %d: %s %.4g -> %.4g (%s)", self.episode, name, old, new, reason)
        return [change]

    # -- checkpoints -------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, object]:
        """Everything needed to resume the tuner (plain Python values)."""
        return {"current": self.current.as_dict(), "episode": self.episode, "rules": self.rules,
                "prev_return": self._prev_return, "returns": list(self._returns),
                "value_losses": list(self._value_losses), "grad_norms": list(self._grad_norms),
                "streak": self._improving_streak}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Inverse of ``state_dict``."""
        self.current = clamp_all(self.ranges, Hyperparams.from_mapping(state["current"]))
        self.episode = int(state["episode"])
        prev = state.get("prev_return")
        self._prev_return = None if prev is None else float(prev)
        self._returns.clear()
        self._returns.extend(state["returns"])
        self._value_losses.clear()
        self._value_losses.extend(state["value_losses"])
        self._grad_norms = list(state["grad_norms"])
        self._improving_streak = int(state["streak"])


def random_init(ranges: SRCWRanges, seed: int) -> Hyperparams:
    """A point drawn at random within every range (distributions: the module docstring)."""
    rng = np.random.default_rng(seed)
    values: dict[str, Any] = {}
    for name in NAMES:
        if name in BOOLEAN_NAMES:
            choices = getattr(ranges, name)
            values[name] = bool(choices[int(rng.integers(len(choices)))])
            continue
        lo, hi = getattr(ranges, name)
        if name in INTEGER_NAMES:
            values[name] = int(rng.integers(int(lo), int(hi) + 1))
        elif name in LOG_UNIFORM_NAMES:
            values[name] = min(max(float(math.exp(rng.uniform(math.log(lo), math.log(hi)))), lo), hi)
        else:
            values[name] = float(rng.uniform(lo, hi))
    return Hyperparams(**values)


def clamp_all(ranges: SRCWRanges, hp: Hyperparams) -> Hyperparams:
    """``hp`` with every value clamped to its range (a boolean outside its choices is an error)."""
    values: dict[str, Any] = {}
    for name in NAMES:
        v = getattr(hp, name)
        if name in BOOLEAN_NAMES:
            if v not in getattr(ranges, name):
                raise ValueError(f"{name}={v} is not one of {getattr(ranges, name)}")
            values[name] = v
        else:
            c = ranges.clamp(name, v)
            values[name] = int(c) if name in INTEGER_NAMES else c
    return Hyperparams(**values)


# ---------------------------------------------------------------------------------------------------
# Presets: the CLI's --srcw paper|multiplicative|warm-start|off
# ---------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SRCWPreset:
    """A named combination of ranges and rule set."""

    name: str
    ranges: SRCWRanges
    rules: RuleSet
    description: str


PRESETS: dict[str, SRCWPreset] = {
    "paper": SRCWPreset("paper", TABLE_1, "paper", "Table 1 and the paper's four rules (default)"),
    "multiplicative": SRCWPreset("multiplicative", WIDE_RANGES, "multiplicative",
                                 "not the paper's: x0.8/x1.25 rules over WIDE_RANGES"),
    "warm-start": SRCWPreset("warm-start", WARM_START_RANGES, "multiplicative",
                             "not the paper's: multiplicative rules over WARM_START_RANGES, for "
                             "fine-tuning a behaviour-cloned policy"),
    "paper-entropy-0": SRCWPreset("paper-entropy-0", ENTROPY_TO_ZERO_RANGES, "paper",
                                  "not the paper's: the paper's four rules over Table 1 with the "
                                  "entropy coefficient's range reaching 0 (ENTROPY_TO_ZERO_RANGES)"),
}
"""Every SRCW preset by its CLI name; ``off`` (no tuning) is the absence of one."""

PRESET_CHOICES = (*PRESETS, "off")
"""The choices of ``--srcw``."""


def make_srcw(preset: str, seed: int, thresholds: SRCWThresholds | None = None,
              initial: Hyperparams | None = None) -> SRCW | None:
    """The tuner ``--srcw preset`` names (None for ``off``)."""
    if preset == "off":
        return None
    if preset not in PRESETS:
        raise ValueError(f"--srcw must be one of {', '.join(PRESET_CHOICES)}, got {preset!r}")
    p = PRESETS[preset]
    return SRCW(p.ranges, thresholds, seed=seed, initial=initial, rules=p.rules)


# ---------------------------------------------------------------------------------------------------
# The pseudocode's last two steps: normalise the total reward; update the agent
# ---------------------------------------------------------------------------------------------------
class TotalRewardNormaliser:
    """``If reward_normalization == True: Normalize rewards`` -- the total reward of eq. 4.

    Divides each step's total reward ``r_ext + icm_beta * r_int`` by the running standard deviation
    of the total rewards seen so far (this worker's); the mean is not subtracted, because a constant
    shift of every reward changes which episodes ending early pay off. The statistics are updated
    whether or not normalisation is on, so that SRCW switching it on mid-run (the ``multiplicative``
    preset never does; the paper's draws it once) starts from a warm estimate.
    """

    def __init__(self, eps: float = 1e-8) -> None:
        from agents.rl.icm import RunningStd

        self.stats = RunningStd(eps)

    def __call__(self, total: np.ndarray, enabled: bool) -> np.ndarray:
        """``total`` (any shape, the rows that count) -> the rewards to learn from."""
        self.stats.update(torch.from_numpy(np.asarray(total, dtype=np.float64)).reshape(-1))
        if not enabled:
            return total
        out: np.ndarray = (total / self.stats.std).astype(total.dtype, copy=False)
        return out


class SharedHyperparams:
    """The live values in shared memory: the learner writes, every worker reads before each update.

    One float64 tensor of ten entries (order ``NAMES``; True = 1.0); a torch shared tensor pickles
    to workers by handle, and a whole-row copy is the only write, so a reader sees each value old or
    new.
    """

    def __init__(self, initial: Hyperparams) -> None:
        self.tensor = torch.zeros(len(NAMES), dtype=torch.float64)
        self.tensor.share_memory_()
        self.write(initial)

    def write(self, hp: Hyperparams) -> None:
        """Publish new values to every worker."""
        f = hp.as_floats()
        self.tensor.copy_(torch.tensor([f[n] for n in NAMES], dtype=torch.float64))

    def read(self) -> Hyperparams:
        """The current values."""
        return Hyperparams.from_mapping(dict(zip(NAMES, self.tensor.tolist(), strict=True)))
