"""SRCW: Self-Reflective Curiosity-Weighted tuning of the A3C-ICM hyperparameters, online.

The tuner follows the paper's pseudocode as issue 5 states it (the paper itself is not available
here): start from a random point of the Table 1 ranges; after every episode look at the reward
change, the policy entropy, the gradient norms and loss trends, and the curiosity-to-extrinsic reward
ratio; then

1. *unstable* training (a non-finite loss or gradient, a gradient-norm spike, or a rising value
   loss) -> raise the gradient-clipping norm and cut the curiosity learning rate;
2. reward *improving steadily* -> decay ``icm_beta`` and ``entropy_coefficient`` (exploration is
   paying off, so hand the reward back to the task); we read the issue's "decays both" as these two;
3. reward *stalled* with entropy too high -> lower ``icm_beta`` and ``entropy_coefficient``;
   stalled with entropy too low -> raise both (``icm_beta`` only while curiosity does not already
   dominate the extrinsic reward);
4. curiosity dominating (``icm_beta * |r_int| > ratio_high * |r_ext|``) -> lower ``icm_beta``,
   except in an episode whose extrinsic return is below ``ext_silent`` (a sparse reward that has
   paid nothing yet: curiosity is meant to dominate then);

every value clamped to its range, every change recorded with its reason (``SRCW.changes`` and the
``agents.rl.srcw`` logger), and the new values written to a ``SharedHyperparams`` block that the live
workers read before each update.

Reward change is measured scale-free: the difference between the mean return of the last ``window``
episodes and the ``window`` before, divided by the standard error of that difference (a two-sample
z). Entropy is per action dimension (nats), so thresholds do not depend on the action size.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import asdict, dataclass, fields, replace

import numpy as np
import torch

log = logging.getLogger(__name__)

NAMES = ("icm_beta", "entropy_coefficient", "grad_clip_norm", "icm_learning_rate")


@dataclass(frozen=True)
class SRCWRanges:
    """Ranges SRCW searches and clamps to: OUR READING of the paper's Table 1.

    The paper is not available here, so the bounds are ours, set around the reference values of
    ``shared/reference/peers-and-hyperparameters.md`` section 5 and chosen by us where the
    references give no range (all four are our choice):

    * ``icm_beta`` (weight of the intrinsic reward, the paper's eta): 0.001 .. 0.5 -- noreward-rl
      uses 0.01, 0.2 for Mario;
    * ``entropy_coefficient``: 1e-4 .. 0.05 -- A3C lore 0.01, Mario ICM 0.0005;
    * ``grad_clip_norm``: 0.5 .. 50 -- SB3's A2C clips at 0.5, A3C/ICM code at 40 and 50;
    * ``icm_learning_rate``: 1e-5 .. 1e-3 -- noreward-rl's 1e-4 x its LR scale 10 = 1e-3 on top.

    Fine-tuning a warm-started policy uses the narrower ``FINE_TUNE_RANGES`` (reasons there).
    """

    icm_beta: tuple[float, float] = (1e-3, 0.5)
    entropy_coefficient: tuple[float, float] = (1e-4, 0.05)
    grad_clip_norm: tuple[float, float] = (0.5, 50.0)
    icm_learning_rate: tuple[float, float] = (1e-5, 1e-3)

    def __post_init__(self) -> None:
        for f in fields(self):
            lo, hi = getattr(self, f.name)
            if not 0.0 < lo <= hi:
                raise ValueError(f"SRCWRanges.{f.name}: need 0 < low <= high, got ({lo}, {hi})")

    def clamp(self, name: str, value: float) -> float:
        """``value`` clamped into the range of ``name``."""
        lo, hi = getattr(self, name)
        return float(min(max(value, lo), hi))


FINE_TUNE_RANGES = SRCWRanges(icm_beta=(1e-3, 0.05), entropy_coefficient=(1e-5, 1e-3),
                              grad_clip_norm=(0.5, 50.0), icm_learning_rate=(1e-5, 1e-3))
"""Ranges for fine-tuning a warm-started (behaviour-cloned) policy; OUR choice, narrower than
``SRCWRanges()`` where the paper's ranges assume learning from scratch:

* ``entropy_coefficient`` 1e-5 .. 1e-3 (not up to 0.05): the cloned policy's log-std is set to -1.6
  (entropy -0.18 nats per dimension). Measured in the first fine-tuning run: SRCW's random start
  drew 0.037, whose pull on the log-std outweighed the policy gradient, entropy crept up and the
  noisier policy flew worse (34 -> 50 m). From a good start exploration should be a small bonus;
  1e-3 is the Mario ICM setting (5e-4) doubled.
* ``icm_beta`` 1e-3 .. 0.05 (not up to 0.5): with the dense reward paying every step, curiosity
  is a bonus, not the signal; noreward-rl's 0.01 is inside.
* ``grad_clip_norm`` and ``icm_learning_rate`` unchanged: the instability rule (raise the clip when
  gradients spike) is the paper's and keeps its full range; with ``Args.reward_scale`` the
  gradients it sees are O(1) instead of O(100), so the rule fires on real spikes.
"""


@dataclass(frozen=True)
class Hyperparams:
    """The four values SRCW tunes (also the fixed values of the A3C-ICM baseline)."""

    icm_beta: float = 0.01
    entropy_coefficient: float = 0.01
    grad_clip_norm: float = 40.0
    icm_learning_rate: float = 1e-3

    def as_dict(self) -> dict[str, float]:
        """name -> value."""
        return asdict(self)


@dataclass(frozen=True)
class SRCWThresholds:
    """When each rule fires and how hard it pushes (documented parameters of the tuner)."""

    window: int = 5
    """Episodes in each of the two windows whose mean returns are compared."""
    stall_z: float = 1.0
    """|z| of the reward change below this = reward has stalled."""
    improve_z: float = 2.0
    """z above this = reward improved at this evaluation."""
    improve_patience: int = 3
    """Consecutive improving evaluations that make 'improving steadily'."""
    entropy_high: float = 1.2
    """Per-dimension policy entropy (nats) above this is 'too high' (Gaussian std ~ 1.4)."""
    entropy_low: float = -0.3
    """Per-dimension entropy below this is 'too low' (Gaussian std ~ 0.18)."""
    grad_spike: float = 3.0
    """An episode's mean gradient norm above grad_spike x the median of earlier episodes = unstable."""
    loss_rise: float = 2.0
    """Mean value loss of the last window above loss_rise x that of the window before = unstable."""
    ratio_high: float = 1.0
    """icm_beta * |intrinsic return| above ratio_high * |extrinsic return| = curiosity dominates."""
    ext_silent: float = 1.0
    """|extrinsic return| below this = the episode paid (almost) nothing; the ratio rule skips it
    (1.0 = one step of the sparse mode's capture bonus)."""
    up: float = 1.25
    """Multiplier for a raise."""
    down: float = 0.8
    """Multiplier for a cut."""
    decay: float = 0.95
    """Multiplier for the decay while reward improves steadily."""

    def __post_init__(self) -> None:
        if self.window < 2 or self.improve_patience < 1:
            raise ValueError("SRCWThresholds: window must be >= 2 and improve_patience >= 1")
        if not (self.up > 1.0 and 0.0 < self.down < 1.0 and 0.0 < self.decay < 1.0):
            raise ValueError("SRCWThresholds: need up > 1 and 0 < down, decay < 1")
        if self.entropy_low >= self.entropy_high:
            raise ValueError("SRCWThresholds: entropy_low must be below entropy_high")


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
class Change:
    """One hyperparameter change and why it was made."""

    episode: int
    name: str
    old: float
    new: float
    reason: str


class SRCW:
    """The online tuner. Feed it ``observe(metrics)`` once per episode; read ``current``."""

    def __init__(self, ranges: SRCWRanges | None = None, thresholds: SRCWThresholds | None = None,
                 seed: int = 0, initial: Hyperparams | None = None) -> None:
        self.ranges = ranges or SRCWRanges()
        self.th = thresholds or SRCWThresholds()
        self.current = initial if initial is not None else random_init(self.ranges, seed)
        self.episode = 0
        self.changes: list[Change] = []
        self._returns: deque[float] = deque(maxlen=2 * self.th.window)
        self._value_losses: deque[float] = deque(maxlen=2 * self.th.window)
        self._grad_norms: list[float] = []
        self._improving_streak = 0

    # -- the evaluation ---------------------------------------------------------------------------
    def observe(self, m: EpisodeMetrics) -> list[Change]:
        """Evaluate one finished episode, apply the rules, return the changes made (maybe none)."""
        self.episode += 1
        made: list[Change] = []
        self._returns.append(m.ext_return)
        if math.isfinite(m.value_loss):
            self._value_losses.append(m.value_loss)
        unstable = self._instability(m)
        if unstable:
            made += self._scale("grad_clip_norm", self.th.up, f"unstable: {unstable}")
            made += self._scale("icm_learning_rate", self.th.down, f"unstable: {unstable}")
        z = self.reward_z()
        if z is not None:
            made += self._reward_rules(z, m.entropy_per_dim, self._curiosity_ratio(m))
        ratio = self._curiosity_ratio(m)
        # An episode whose task reward paid (almost) nothing -- a sparse reward before the first
        # capture -- has no extrinsic signal for curiosity to drown: curiosity is meant to lead then.
        silent = abs(m.ext_return) < self.th.ext_silent
        if not silent and ratio > self.th.ratio_high and not any(c.name == "icm_beta" for c in made):
            made += self._scale("icm_beta", self.th.down,
                                f"curiosity dominates: beta*|r_int|/|r_ext| = {ratio:.3g} "
                                f"> {self.th.ratio_high}")
        if math.isfinite(m.grad_norm):
            self._grad_norms.append(m.grad_norm)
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
            # rolling: gradient norms drift by orders of magnitude as the critic learns the returns
            med = float(np.median(self._grad_norms[-4 * self.th.window:]))
            if med > 0 and m.grad_norm > self.th.grad_spike * med:
                return f"gradient norm {m.grad_norm:.3g} > {self.th.grad_spike} x median {med:.3g}"
        w = self.th.window
        if len(self._value_losses) == 2 * w:
            v = list(self._value_losses)
            prev, recent = sum(v[:w]) / w, sum(v[w:]) / w
            if prev > 0 and recent > self.th.loss_rise * prev:
                return f"value loss rising: {recent:.3g} > {self.th.loss_rise} x {prev:.3g}"
        return ""

    def _curiosity_ratio(self, m: EpisodeMetrics) -> float:
        weighted = self.current.icm_beta * abs(m.int_return)
        return weighted / max(abs(m.ext_return), 1e-8)

    def _reward_rules(self, z: float, entropy: float, ratio: float) -> list[Change]:
        th = self.th
        self._improving_streak = self._improving_streak + 1 if z > th.improve_z else 0
        made: list[Change] = []
        if self._improving_streak >= th.improve_patience:
            why = f"reward improving steadily: z > {th.improve_z} for {self._improving_streak} episodes"
            made += self._scale("icm_beta", th.decay, why)
            made += self._scale("entropy_coefficient", th.decay, why)
        elif abs(z) < th.stall_z and entropy > th.entropy_high:
            why = (f"reward stalled (|z| = {abs(z):.2f} < {th.stall_z}), "
                   f"entropy {entropy:.3g} > {th.entropy_high}")
            made += self._scale("icm_beta", th.down, why)
            made += self._scale("entropy_coefficient", th.down, why)
        elif abs(z) < th.stall_z and entropy < th.entropy_low:
            why = (f"reward stalled (|z| = {abs(z):.2f} < {th.stall_z}), "
                   f"entropy {entropy:.3g} < {th.entropy_low}")
            if ratio < th.ratio_high:
                made += self._scale("icm_beta", th.up, why)
            made += self._scale("entropy_coefficient", th.up, why)
        return made

    def _scale(self, name: str, factor: float, reason: str) -> list[Change]:
        old = float(getattr(self.current, name))
        new = self.ranges.clamp(name, old * factor)
        if new == old:
            return []  # already at the bound: nothing changes, nothing to log
        self.current = replace(self.current, **{name: new})
        change = Change(self.episode, name, old, new, reason)
        log.info("SRCW episode %d: %s %.4g -> %.4g (%s)", self.episode, name, old, new, reason)
        return [change]

    # -- checkpoints -------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, object]:
        """Everything needed to resume the tuner (plain Python values)."""
        return {"current": self.current.as_dict(), "episode": self.episode,
                "returns": list(self._returns), "value_losses": list(self._value_losses),
                "grad_norms": list(self._grad_norms[-200:]), "streak": self._improving_streak}

    def load_state_dict(self, state: dict[str, object]) -> None:
        """Inverse of ``state_dict``."""
        self.current = Hyperparams(**state["current"])  # type: ignore[arg-type]
        self.episode = int(state["episode"])  # type: ignore[call-overload]
        self._returns.extend(state["returns"])  # type: ignore[arg-type]
        self._value_losses.extend(state["value_losses"])  # type: ignore[arg-type]
        self._grad_norms = list(state["grad_norms"])  # type: ignore[call-overload]
        self._improving_streak = int(state["streak"])  # type: ignore[call-overload]


def random_init(ranges: SRCWRanges, seed: int) -> Hyperparams:
    """A point drawn log-uniformly from every range (each spans a decade or more)."""
    rng = np.random.default_rng(seed)
    values = {}
    for name in NAMES:
        lo, hi = getattr(ranges, name)
        values[name] = float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
    return Hyperparams(**values)


class SharedHyperparams:
    """The live values in shared memory: the learner writes, every worker reads before each update.

    One float64 tensor of four entries (order ``NAMES``); a torch shared tensor pickles to workers
    by handle, and a whole-row copy is the only write, so a reader sees each value either old or new.
    """

    def __init__(self, initial: Hyperparams) -> None:
        self.tensor = torch.zeros(len(NAMES), dtype=torch.float64).share_memory_()
        self.write(initial)

    def write(self, hp: Hyperparams) -> None:
        """Publish new values to every worker."""
        self.tensor.copy_(torch.tensor([getattr(hp, n) for n in NAMES], dtype=torch.float64))

    def read(self) -> Hyperparams:
        """The current values."""
        vals = self.tensor.tolist()
        return Hyperparams(**dict(zip(NAMES, vals, strict=True)))
