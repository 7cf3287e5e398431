"""Train the tracker policy (A3C-ICM-SRCW, 2 workers, SwarmEnv with 2 trackers) and ship it.

Within one wall-clock budget (``--minutes``, default 30, the training limit):

1. optional warm start (``--warm-start-steps N``, 0 = off): fly N swarm steps with the scripted
   ``FormationGuidance`` (with exploration noise on what is flown, the clean command recorded),
   fit the actor to those attitude commands and the critic to their discounted dense returns
   (behaviour cloning); disclosed in the card as part of the budget;
   ``--warm-start-from PATH --warm-start-seconds S`` reuses one an earlier run wrote, its cost S
   charged to the budget;
2. A3C-ICM-SRCW for the rest of the budget, from the warm start (or from scratch). After a warm
   start the fine-tuning settings apply unless overridden: rewards x ``--reward-scale`` 0.05 (the
   warm-start critic rescaled to match), a critic warm-up of 500 updates with the actor frozen, the
   actor's learning rate 0.1 x the critic's, and the ``warm-start`` SRCW preset (not the paper's:
   ``agents.rl.srcw.WARM_START_RANGES``; from scratch the default is ``paper``);
3. evaluation on unseen seeded courses (120 s episodes, 2 trackers): the learned policy, the
   behaviour-cloned start, and the scripted guidance law, on the same seeds;
4. the policy to ``--out`` (default ``RUN_DIR/tracker_a3c.pt``; with ``--ship`` the shipped
   ``agents/policies/tracker_a3c.pt``, which nothing else overwrites) with a JSON card beside it
   (command, seed, budget, metrics).

From scratch (``--from-scratch``: ``FROM_SCRATCH``'s settings; no warm start, nothing scripted flies):

    python -m agents.rl.recipes.trackers --minutes 60 --mode a3c --from-scratch --episode-s 120 \
        --target-policy agents/policies/target_a2c.pt

With the behaviour-cloning warm start (how ``agents/policies/tracker_bc_a3c.pt`` was made; not from
scratch):

    python -m agents.rl.recipes.trackers --minutes 30 --seed 1 --warm-start-steps 6000 --dagger 2 \
        --run-dir runs/trackers_bc
"""

from __future__ import annotations

import argparse
import functools
import importlib.util
import math
import os
import platform
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents.rl import checkpoints
from agents.rl.a3c import (
    MODES,
    Args,
    Learner,
    Mode,
    SwarmSpec,
    json_safe,
    load_tracker_policy,
    make_swarm_env,
    save_tracker_policy,
    save_warm_start,
)
from agents.rl.checkpoints import require_checkpoint
from agents.rl.networks import ActorCritic, NetworkConfig
from agents.rl.recipes import command_argv
from agents.rl.run_guard import guarded, json_line
from agents.rl.srcw import PRESET_CHOICES, Hyperparams

EVAL_SEED_BASE = 900_000  # far from every training seed (worker seeds are seed * 1000 + id)


# -- warm start: behaviour cloning of the scripted guidance law -----------------------------------------
def expert_action(guidance: Any, own: Any, target: Any, dt_s: float, scales: Any) -> np.ndarray:
    """The guidance law's attitude command, as an attitude-mode action in [-1, 1]."""
    cmd = guidance.autopilot.attitude(own, guidance.setpoint(own, target), dt_s)
    a = [cmd.roll_rad / scales.max_roll_rad, cmd.pitch_rad / scales.max_pitch_rad,
         cmd.yaw_rate_radps / scales.max_yaw_rate_radps, 2.0 * cmd.throttle - 1.0]
    return np.clip(np.asarray(a, np.float32), -1.0, 1.0)


def collect_demos(spec: SwarmSpec, steps: int, seed: int, noise: float, gamma: float,
                  learner: Any = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(obs, expert action, discounted return) for every tracker-step of ``steps`` swarm steps.

    ``learner`` None: the guidance law flies (plus ``noise``); else ``learner(obs)`` flies and the
    guidance law only labels (DAgger: the states the learner reaches get the expert's answer).
    """
    from agents.envs import SwarmEnv
    from agents.pilots.guidance import FormationGuidance
    from agents.rl.a3c import swarm_config

    cfg = swarm_config(spec)
    env = SwarmEnv(cfg)
    rng = np.random.default_rng(seed)
    obs_l, act_l, ret_l = [], [], []
    try:
        done = 0
        while done < steps:
            obs, _ = env.reset(seed=int(rng.integers(0, 2**31 - 1)))
            guides = [FormationGuidance(slot) for slot in env.slots]
            traj: dict[str, list[tuple[np.ndarray, np.ndarray, float]]] = {a: [] for a in env.agents}
            while env.agents and done < steps:
                acts, labels = {}, {}
                for a in env.agents:
                    i = env.possible_agents.index(a)
                    labels[a] = expert_action(guides[i], env.tracker_states[i], env.target_state,
                                              cfg.link.dt_s, cfg.action_scales)
                    flown = labels[a] if learner is None else learner(obs[a])
                    acts[a] = np.clip(flown + rng.normal(0, noise, 4), -1, 1).astype(np.float32)
                nxt, rew, _, _, _ = env.step(acts)
                for a in acts:
                    traj[a].append((obs[a], labels[a], float(rew[a])))
                obs = {**obs, **nxt}
                done += 1
            for rows in traj.values():
                g, rets = 0.0, []
                for _, _, r in reversed(rows):
                    g = r + gamma * g
                    rets.append(g)
                rets.reverse()
                obs_l += [o for o, _, _ in rows]
                act_l += [x for _, x, _ in rows]
                ret_l += rets
    finally:
        env.close()
    return np.asarray(obs_l, np.float32), np.asarray(act_l, np.float32), np.asarray(ret_l, np.float32)


def behaviour_clone(net: ActorCritic, obs: np.ndarray, act: np.ndarray, ret: np.ndarray,
                    epochs: int, seed: int, log_std: float) -> dict[str, float]:
    """Fit actor mean (MSE to the expert) and critic (MSE to returns); set the policy's log-std."""
    torch.manual_seed(seed)
    o, a, r = torch.from_numpy(obs), torch.from_numpy(act), torch.from_numpy(ret)
    if float(net.obs_norm.count) == 0.0:
        net.obs_norm.update(o)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    n, r_var = len(o), float(r.var()) + 1e-6
    for _ in range(epochs):
        perm = torch.randperm(n)
        for k in range(0, n, 256):
            idx = perm[k:k + 256]
            mean = net.actor(net.obs_norm(o[idx]))
            # actor and critic are separate MLPs: the variance-scaled critic term only sets its pace
            loss = (mean - a[idx]).pow(2).mean() + (net.value(o[idx]) - r[idx]).pow(2).mean() / r_var
            opt.zero_grad()
            loss.backward()
            opt.step()
    with torch.no_grad():
        net.log_std.fill_(log_std)
        act_mse = float((net.actor(net.obs_norm(o)) - a).pow(2).mean())
        v_r2 = 1.0 - float((net.value(o) - r).pow(2).mean() / r.var())
    return {"bc_action_mse": round(act_mse, 5), "bc_value_r2": round(v_r2, 4), "bc_samples": n}


def warm_start(spec: SwarmSpec, cli: TrackerOptions, base: Args, path: str) -> dict[str, Any]:
    """Behaviour cloning then ``--dagger`` DAgger rounds; the policy is written to ``path``."""
    per_round = cli.warm_start_steps // (cli.dagger + 1)
    obs, act, ret = collect_demos(spec, per_round, cli.seed, cli.warm_start_noise, base.gamma)
    net = ActorCritic(NetworkConfig(obs.shape[1], act.shape[1], tuple(base.hidden), base.log_std_init))
    stats = behaviour_clone(net, obs, act, ret, epochs=30, seed=cli.seed, log_std=-1.6)
    for k in range(cli.dagger):
        save_tracker_policy(path + ".actor", net, {"what": "warm start in progress"})
        o2, a2, r2 = collect_demos(spec, per_round, cli.seed + 100 + k, 0.05, base.gamma,
                                   learner=load_tracker_policy(path + ".actor"))
        obs, act, ret = np.concatenate([obs, o2]), np.concatenate([act, a2]), np.concatenate([ret, r2])
        stats = behaviour_clone(net, obs, act, ret, epochs=20, seed=cli.seed + k, log_std=-1.6)
    card = {"what": "behaviour-cloned guidance law + DAgger (warm start)"}
    save_warm_start(path, net, card)  # with its critic, for the A3C run
    save_tracker_policy(path + ".actor", net, card)  # the shared format, for evaluation
    return stats | {"dagger_rounds": cli.dagger}


# -- evaluation ---------------------------------------------------------------------------------------
def evaluate(spec: SwarmSpec, policy: Any, seeds: list[int]) -> dict[str, Any]:
    """Fly 120 s episodes; ``policy`` None = the scripted guidance law flies every tracker. The slot
    metrics of ``agents.envs.slot_metrics``: whole episodes, the steady state from 30 s on, the join."""
    from agents.envs import SwarmEnv
    from agents.envs.slot_metrics import SlotTrace, formation_metrics
    from agents.rl.a3c import swarm_config

    # the evaluation's task is fixed: 120 s from the full start offset, whatever training's curriculum
    env = SwarmEnv(replace(swarm_config(spec), episode_s=120.0, curriculum=None))
    traces: list[SlotTrace] = []
    lost = 0
    try:
        for seed in seeds:
            obs, info = env.reset(seed=seed)
            own = {a: SlotTrace() for a in env.possible_agents}
            while env.agents:
                acts = {} if policy is None else {a: policy(obs[a]) for a in env.agents}
                obs, _, term, _, info = env.step(acts)
                for a in info:
                    own[a].add(info[a]["time_s"], info[a]["slot_distance_m"])
                lost += sum(bool(t) for t in term.values())
            traces += own.values()
    finally:
        env.close()
    m = formation_metrics(traces)
    steady, join = m["steady_state"], m["join"]
    return {"mean_slot_distance_m": _round(m["mean_slot_distance_m"]),
            "p95_slot_distance_m": _round(m["p95_slot_distance_m"]),
            "time_within_150m_frac": _round(m["time_within_150m_frac"], 3),
            "steady_mean_slot_distance_m": _round(steady["mean_slot_distance_m"]),
            "steady_p95_slot_distance_m": _round(steady["p95_slot_distance_m"]),
            "steady_time_within_150m_frac": _round(steady["time_within_150m_frac"], 3),
            "median_join_time_s": _round(join["median_join_time_s"]),
            "joined": f"{join['joined']}/{join['traces']}",
            "trackers_terminated": lost, "episodes": len(seeds)}


def _round(x: float | None, digits: int = 1) -> float | None:
    return None if x is None else round(float(x), digits)


def reuse_warm_start(path: str, run_dir: Path) -> str:
    """Copy an earlier run's warm start into ``run_dir`` (whole actor-critic + its actor for eval)."""
    import shutil

    from agents.rl.a3c.shared import warm_start as load_warm_start

    dst = str(run_dir / "bc_policy.pt")
    if Path(path).resolve() != Path(dst).resolve():
        shutil.copyfile(path, dst)
    net = ActorCritic(NetworkConfig.from_dict(checkpoints.load_checkpoint(dst).config["network"]))
    load_warm_start(dst, net)  # checks the shape against the file's own config
    save_tracker_policy(dst + ".actor", net, {"what": f"warm start reused from {path}"})
    return dst


def a3c_args(cli: TrackerOptions, base: Args, bc_path: str | None) -> Args:
    """The run's ``Args``: after a warm start, a slow actor, a critic warm-up and the warm-start preset."""
    warm = bc_path is not None
    # warm-start after a warm start: measured, the paper's entropy range (0.005..0.02) makes a cloned
    # policy noisier and it flies worse (agents.rl.srcw.WARM_START_RANGES)
    preset = cli.srcw or ("warm-start" if warm else "paper")
    mode = "a3c-icm" if preset == "off" and base.mode == "a3c-icm-srcw" else base.mode
    actor_scale = cli.actor_lr_scale if cli.actor_lr_scale is not None else (0.1 if warm else 1.0)
    warmup = cli.critic_warmup if cli.critic_warmup is not None else (500 if warm else 0)
    algo = cli.algorithm()
    lr = cli.learning_rate if cli.learning_rate is not None else (1e-4 if warm else algo["learning_rate"])
    hyper = replace(base.hyper, entropy_coefficient=algo["entropy_coef"],
                    gradient_clipping_norm=algo["grad_clip"])
    return replace(base, init_policy=bc_path, learning_rate=lr, lr_anneal=bool(algo["lr_anneal"]),
                   freeze_obs_norm=warm or cli.no_obs_norm,
                   reward_scale=algo["reward_scale"], actor_lr_scale=actor_scale,
                   critic_warmup_updates=warmup,
                   mode=mode, srcw=base.srcw if preset == "off" else preset, gae_lambda=algo["gae_lambda"],
                   t_max=int(algo["t_max"]), log_std_init=algo["log_std_init"],
                   return_normalization=bool(algo["return_norm"]),
                   action_bound_coef=algo["action_bound_coef"], log_std_max=cli.log_std_max, hyper=hyper)


FROM_SCRATCH: dict[str, float] = {"gae_lambda": 0.95, "t_max": 32, "entropy_coef": 0.0, "grad_clip": 0.5,
                                  "return_norm": True, "reward_scale": 1.0, "log_std_init": -1.0,
                                  "learning_rate": 7e-4, "action_bound_coef": 1.0, "lr_anneal": True}
"""``--from-scratch``: the settings of SB3's PPO recipe that learns this task from scratch, carried over
to A3C where A3C has them -- GAE with lambda 0.95, rewards divided by the running spread of the
discounted return (``Args.return_normalization``, VecNormalize's ``norm_reward``) instead of a fixed
scale, no entropy bonus, a global gradient clip of 0.5 -- and rollouts of 32 steps (64 tracker-steps
per update with 2 trackers) instead of A3C's 20; then what this recipe's own runs chose (docs/results.md,
"Trackers from scratch"): learning rate 7e-4, decaying linearly to 0 over the budget
(``Args.lr_anneal``), initial log-std -1.0 (std 0.37) and the action-bound loss
(``Args.action_bound_coef``: keeps the policy's means inside the action box the env clips to, where
the policy gradient can still move them). Each value can be overridden by its own flag. They are the
fixed hyperparameters of modes a3c and a3c-icm; mode a3c-icm-srcw's draws replace the entropy, clip
and rollout length."""

CLASSIC: dict[str, float] = {"gae_lambda": Args.gae_lambda, "t_max": Args.t_max,
                             "entropy_coef": Hyperparams().entropy_coefficient,
                             "grad_clip": Hyperparams().gradient_clipping_norm, "return_norm": False,
                             "reward_scale": 0.05, "log_std_init": Args.log_std_init,
                             "learning_rate": Args.learning_rate, "action_bound_coef": 0.0,
                             "lr_anneal": False}
"""The settings without ``--from-scratch``: A3C's n-step returns (lambda 1) over 20 steps, Table 1's
fixed entropy 0.01 and clip 40, rewards x 0.05 (dense returns ~100 -> ~5), the A3C loss alone, a
constant learning rate."""


# -- options, run, main ---------------------------------------------------------------------------------
TRACKER_POLICY_NAME = "tracker_a3c.pt"
"""File name of the policy, in ``run_dir`` (or, with ``ship``, in ``agents/policies/``)."""


@dataclass(frozen=True)
class TrackerOptions:
    """Every setting of the recipe (``python -m agents.rl.recipes.trackers --help`` lists the flags)."""

    budget_s: float = 30 * 60.0
    """Total wall-clock budget, warm start included, seconds (``--minutes`` on the command line)."""
    seed: int = Args.seed
    mode: Mode = Args.mode
    workers: int = Args.workers
    envs_per_worker: int = Args.envs_per_worker
    """Swarms each worker steps together (``Args.envs_per_worker``)."""
    reward_mode: str = "dense"
    episode_s: float = 60.0
    """Training episode length, simulated seconds."""
    delay_steps: int = 50
    """``delayed`` reward: steps paid at once (>= 5 s of flight and longer than any rollout)."""
    shaping: float = 0.0
    """Potential-based shaping weight (``agents.envs.rewards``; 0: off)."""
    curriculum: bool = False
    """Widen the trackers' start offset as they succeed (``agents.envs.curriculum``)."""
    warm_start_steps: int = 0
    """Swarm steps of guidance demonstrations to clone first (0: from scratch)."""
    warm_start_noise: float = 0.15
    dagger: int = 2
    """DAgger rounds after behaviour cloning."""
    warm_start_from: str | None = None
    """Reuse the warm start file an earlier run wrote (its bc_policy.pt) instead of cloning."""
    warm_start_seconds: float = 0.0
    """With ``warm_start_from``: what that warm start cost; charged to the budget."""
    learning_rate: float | None = None
    """Critic learning rate; None: the configuration's (``FROM_SCRATCH`` or ``CLASSIC``), 1e-4 after a
    warm start."""
    actor_lr_scale: float | None = None
    """Actor lr = learning rate x this; None: 0.1 after a warm start, else 1."""
    reward_scale: float | None = None
    """``Args.reward_scale``; None: 0.05 (dense returns ~100 -> ~5), 1 with ``from_scratch``."""
    from_scratch: bool = False
    """Use the ``FROM_SCRATCH`` settings (the flags below still override each one)."""
    gae_lambda: float | None = None
    """``Args.gae_lambda``; None: the configuration's (``FROM_SCRATCH`` or ``CLASSIC``)."""
    t_max: int | None = None
    """Rollout length ``Args.t_max``; None: the configuration's."""
    entropy_coef: float | None = None
    """Fixed entropy coefficient (modes a3c, a3c-icm); None: the configuration's."""
    grad_clip: float | None = None
    """Fixed global gradient-clip norm (modes a3c, a3c-icm); None: the configuration's."""
    return_norm: bool = False
    """``Args.return_normalization`` (on with ``from_scratch``)."""
    log_std_init: float | None = None
    """Initial log-std of the policy; None: the configuration's."""
    action_bound_coef: float | None = None
    """``Args.action_bound_coef``; None: the configuration's (1 with ``from_scratch``, else 0)."""
    log_std_max: float | None = None
    """``Args.log_std_max``, the bound on the policy's log-std (a departure from the paper); None: none."""
    no_obs_norm: bool = False
    """Hold the network's observation normaliser at mean 0, variance 1 (``Args.freeze_obs_norm``): the
    network sees the env's own scaling (positions / 200 m, velocities / 20 m/s). Default: running
    statistics from scratch; a warm start always holds the clone's."""
    lr_anneal: bool | None = None
    """``Args.lr_anneal``: the actor-critic's learning rate decays linearly to 0 over the A3C budget;
    None: the configuration's (on with ``from_scratch``, else a constant rate)."""
    critic_warmup: int | None = None
    """Updates with the actor frozen; None: 500 after a warm start, else 0."""
    srcw: str | None = None
    """SRCW preset (``agents.rl.srcw.PRESET_CHOICES``): ``paper``, ``multiplicative``, ``warm-start``,
    ``paper-entropy-0`` or ``off`` (mode a3c-icm); None: warm-start after a warm start, else paper."""
    target_policy: str | None = None
    """Target policy file (None: the scripted autopilot flies the target)."""
    eval_episodes: int = 5
    run_dir: str = "runs/trackers"
    resume: bool = False
    out: str | None = None
    """Where the policy goes; None: ``run_dir/tracker_a3c.pt``. Never the shipped file (that is ``ship``)."""
    ship: bool = False
    """Write the policy to the shipped ``agents/policies/tracker_a3c.pt`` (and nowhere else)."""
    backend: str = "local"
    """``local``: worker processes on this machine (``agents.rl.a3c.learner``); ``ray``: Ray actors on
    a cluster (``agents.rl.a3c.ray_backend``, the ``ray`` extra)."""
    ray_address: str | None = None
    """With ``backend = "ray"``: ``auto`` or the head's ``HOST:PORT``; None: a private Ray here."""

    def __post_init__(self) -> None:
        if self.backend not in ("local", "ray"):
            raise ValueError(f"backend must be local or ray, got {self.backend!r}")
        if self.ray_address is not None and self.backend != "ray":
            raise ValueError("a Ray address needs backend ray")
        if self.backend == "ray" and importlib.util.find_spec("ray") is None:
            raise ValueError("backend ray needs Ray: pip install -e '.[ray]'")
        if not (self.budget_s > 0.0 and math.isfinite(self.budget_s)):
            raise ValueError(f"budget must be a positive number of seconds, got {self.budget_s}")
        if self.shaping < 0.0:
            raise ValueError(f"shaping must be >= 0, got {self.shaping}")
        check_delay_options(self.reward_mode, self.delay_steps, int(self.algorithm()["t_max"]))
        if min(self.eval_episodes, self.workers, self.envs_per_worker) < 1 or self.warm_start_steps < 0:
            raise ValueError("eval_episodes, workers and envs_per_worker must be >= 1, warm_start_steps >= 0")
        if self.ship and self.out is not None:
            raise ValueError("give ship or out, not both")
        if self.srcw is not None and self.srcw not in PRESET_CHOICES:
            raise ValueError(f"srcw must be one of {', '.join(PRESET_CHOICES)}, got {self.srcw!r}")
        if not self.ship and self.policy_path().resolve() == shipped_policy().resolve():
            raise ValueError(f"{self.policy_path()} is the shipped policy: only ship writes it")

    def algorithm(self) -> dict[str, float]:
        """The learner's settings: ``FROM_SCRATCH`` or ``CLASSIC``, each overridden by its own option."""
        out = dict(FROM_SCRATCH if self.from_scratch else CLASSIC)
        for key in ("gae_lambda", "t_max", "entropy_coef", "grad_clip", "reward_scale", "log_std_init",
                    "learning_rate", "action_bound_coef", "lr_anneal"):
            if getattr(self, key) is not None:
                out[key] = getattr(self, key)
        out["return_norm"] = bool(out["return_norm"]) or self.return_norm
        return out

    def policy_path(self) -> Path:
        """Where ``run`` writes the policy (see ``out`` and ``ship``)."""
        if self.ship:
            return shipped_policy()
        return Path(self.out) if self.out is not None else Path(self.run_dir) / TRACKER_POLICY_NAME


def check_delay_options(reward_mode: str, delay_steps: int, t_max: int = Args.t_max) -> None:
    """``agents.envs.rewards.check_delay`` against the longest rollout a run may use (``t_max``
    or the top of SRCW's ``rollout_length`` range) at the link's decision interval."""
    from agents.envs.fleet import LinkConfig
    from agents.envs.rewards import TrackerRewardConfig, check_delay
    from agents.rl.srcw import SRCWRanges

    longest = max(t_max, SRCWRanges().rollout_length[1])
    check_delay(TrackerRewardConfig(mode=reward_mode, delay_steps=delay_steps),  # type: ignore[arg-type]
                longest, LinkConfig().dt_s)


def shipped_policy() -> Path:
    """The shipped tracker policy, ``agents/policies/tracker_a3c.pt``."""
    from agents.policies import POLICY_DIR

    return Path(POLICY_DIR) / TRACKER_POLICY_NAME


_FLAGS = {f: "--" + f.replace("_", "-") for f in (
    "seed", "mode", "workers", "envs_per_worker", "reward_mode", "episode_s", "delay_steps", "shaping",
    "curriculum",
    "warm_start_steps", "warm_start_noise", "dagger",
    "warm_start_from", "warm_start_seconds", "learning_rate", "actor_lr_scale", "reward_scale",
    "critic_warmup", "from_scratch", "gae_lambda", "t_max", "entropy_coef", "grad_clip", "return_norm",
    "log_std_init", "action_bound_coef", "log_std_max", "no_obs_norm", "lr_anneal", "srcw", "target_policy",
    "eval_episodes", "run_dir", "resume", "out", "ship", "backend", "ray_address")}


def command(opts: TrackerOptions) -> str:
    """The command line that runs ``opts``."""
    budget = [] if opts.budget_s == TrackerOptions.budget_s else ["--minutes", repr(opts.budget_s / 60.0)]
    return " ".join(["python -m agents.rl.recipes.trackers", *budget, *command_argv(opts, _FLAGS)])


def parse(argv: list[str] | None) -> TrackerOptions:
    """Options from a command line (``None``: ``sys.argv``); argparse errors exit 2."""
    d = TrackerOptions()
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--minutes", type=float, default=d.budget_s / 60.0,
                   help="total wall-clock budget (warm start included)")
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--mode", default=d.mode, choices=list(MODES))
    p.add_argument("--workers", type=int, default=d.workers)
    p.add_argument("--envs-per-worker", type=int, default=d.envs_per_worker,
                   help="swarms each worker steps together (one's servers integrate while it reads another)")
    p.add_argument("--reward-mode", default=d.reward_mode, choices=["dense", "delayed", "sparse"])
    p.add_argument("--episode-s", type=float, default=d.episode_s, help="training episode length")
    p.add_argument("--delay-steps", type=int, default=d.delay_steps,
                   help="delayed reward: steps paid at once (>= 5 s of flight, longer than a rollout)")
    p.add_argument("--shaping", type=float, default=d.shaping,
                   help="potential-based shaping weight: Phi = w * (1000 m - slot distance) / 100 m, 0 from "
                        "1000 m on (0 = off)")
    p.add_argument("--curriculum", action="store_true",
                   help="start trackers near their slots and widen the offset as they succeed")
    p.add_argument("--warm-start-steps", type=int, default=d.warm_start_steps,
                   help="guidance demonstrations (0 = from scratch)")
    p.add_argument("--warm-start-noise", type=float, default=d.warm_start_noise)
    p.add_argument("--dagger", type=int, default=d.dagger, help="DAgger rounds after behaviour cloning")
    p.add_argument("--warm-start-from", default=None, metavar="PATH",
                   help="reuse a warm start file an earlier run wrote (its bc_policy.pt) instead of cloning")
    p.add_argument("--warm-start-seconds", type=float, default=d.warm_start_seconds,
                   help="with --warm-start-from: what that warm start cost; charged to --minutes")
    p.add_argument("--learning-rate", type=float, default=None,
                   help=f"critic learning rate; default: Args' ({Args.learning_rate:g}; 7e-4 with "
                        "--from-scratch; 1e-4 after a warm start)")
    p.add_argument("--actor-lr-scale", type=float, default=None,
                   help="actor lr = learning rate x this (default 0.1 after a warm start, else 1)")
    p.add_argument("--reward-scale", type=float, default=None,
                   help="Args.reward_scale (default 0.05: dense returns ~100 -> ~5; 1 with --from-scratch)")
    p.add_argument("--from-scratch", action="store_true",
                   help="the from-scratch settings (FROM_SCRATCH): GAE lambda 0.95, rollouts of 32, rewards "
                        "divided by the running std of the return, entropy 0, gradient clip 0.5, lr 7e-4 "
                        "annealed to 0, log-std -1.0, action-bound loss 1 (each flag overrides its own)")
    p.add_argument("--gae-lambda", type=float, default=None, help="GAE lambda (1 = n-step returns)")
    p.add_argument("--t-max", type=int, default=None, help="rollout length, steps")
    p.add_argument("--entropy-coef", type=float, default=None,
                   help="fixed entropy coefficient (modes a3c, a3c-icm)")
    p.add_argument("--grad-clip", type=float, default=None,
                   help="fixed global gradient-clip norm (modes a3c, a3c-icm)")
    p.add_argument("--return-norm", action="store_true",
                   help="divide rewards by the running std of the discounted return (VecNormalize-style)")
    p.add_argument("--log-std-init", type=float, default=None, help="initial log-std of the policy")
    p.add_argument("--action-bound-coef", type=float, default=None,
                   help="weight of the loss on policy means outside [-1, 1] (default 1 with --from-scratch, "
                        "else 0)")
    p.add_argument("--log-std-max", type=float, default=None,
                   help="keep the policy's log-std <= this after every update (a departure from the paper; "
                        "default: unbounded)")
    p.add_argument("--no-obs-norm", action="store_true",
                   help="hold the observation normaliser at mean 0, variance 1: the env's own scaling "
                        "(default: running statistics)")
    p.add_argument("--lr-anneal", action=argparse.BooleanOptionalAction, default=None,
                   help="decay the actor-critic's learning rate linearly to 0 over the budget "
                        "(default: on with --from-scratch, else constant)")
    p.add_argument("--critic-warmup", type=int, default=None,
                   help="updates with the actor frozen (default 500 after a warm start, else 0)")
    p.add_argument("--srcw", default=None, choices=list(PRESET_CHOICES),
                   help="SRCW preset: paper (Table 1 and the paper's rules; default from scratch), "
                        "multiplicative, warm-start (default after a warm start), paper-entropy-0 "
                        "(the paper's rules, entropy range reaching 0), off")
    p.add_argument("--target-policy", default=None, help="target policy file (default: scripted autopilot)")
    p.add_argument("--eval-episodes", type=int, default=d.eval_episodes)
    p.add_argument("--run-dir", default=d.run_dir)
    p.add_argument("--resume", action="store_true")
    p.add_argument("--out", default=None, help=f"policy file (default: RUN_DIR/{TRACKER_POLICY_NAME})")
    p.add_argument("--ship", action="store_true",
                   help=f"write the policy to the shipped agents/policies/{TRACKER_POLICY_NAME} instead")
    p.add_argument("--backend", default=d.backend, choices=["local", "ray"],
                   help="local worker processes, or Ray actors on a cluster (pip install -e '.[ray]')")
    p.add_argument("--ray-address", default=None,
                   help="with --backend ray: auto or HOST:PORT of the head (default: a private Ray here)")
    ns = p.parse_args(argv)
    values = {k: v for k, v in vars(ns).items() if k != "minutes"}
    try:
        return TrackerOptions(budget_s=ns.minutes * 60.0, **values)
    except ValueError as exc:
        p.error(str(exc))


def main(argv: list[str] | None = None) -> int:
    """``python -m agents.rl.recipes.trackers``: ``run`` with the options of the command line."""
    return run(parse(argv))


@guarded("testbed train trackers")
def run(opts: TrackerOptions) -> int:
    """Warm start, train, evaluate, write the policy (module docstring); the exit code."""
    if opts.resume:
        require_checkpoint(Path(opts.run_dir) / "checkpoint.pt")
    t_start = time.monotonic()
    out = opts.policy_path()
    spec = SwarmSpec(n_trackers=2, reward_mode=opts.reward_mode, episode_s=opts.episode_s,
                     target_policy=opts.target_policy, delay_steps=opts.delay_steps,
                     shaping_weight=opts.shaping, shaping_gamma=Args.gamma, curriculum=opts.curriculum)
    run_dir = Path(opts.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    base = Args(mode=opts.mode, seed=opts.seed, workers=opts.workers, envs_per_worker=opts.envs_per_worker,
                run_dir=str(run_dir), resume=opts.resume, total_env_steps=10**9)
    card: dict[str, Any] = {"command": command(opts), "seed": opts.seed,
                            "machine": f"{platform.node()}, {platform.machine()}, {os.cpu_count()} CPUs",
                            "spec": json_safe(asdict(opts)) | {"swarm": asdict(spec)}}
    bc_path = None
    if opts.warm_start_from is not None and not opts.resume:
        bc_path = reuse_warm_start(opts.warm_start_from, run_dir)
        card["warm_start"] = {"reused": opts.warm_start_from, "seconds": opts.warm_start_seconds}
    elif opts.warm_start_steps > 0 and not opts.resume:
        bc_path = str(run_dir / "bc_policy.pt")
        card["warm_start"] = warm_start(spec, opts, base, bc_path)
        card["warm_start"]["seconds"] = round(time.monotonic() - t_start, 1)
        print("warm start:", card["warm_start"], flush=True)
    args = a3c_args(opts, base, bc_path)
    remaining = opts.budget_s - opts.warm_start_seconds - (time.monotonic() - t_start)
    args = replace(args, max_seconds=max(remaining, 10.0))
    card["a3c_args"] = {k: v for k, v in args.to_dict().items()
                        if k in ("learning_rate", "actor_lr_scale", "reward_scale", "critic_warmup_updates",
                                 "srcw", "mode", "freeze_obs_norm", "t_max", "gamma", "max_seconds",
                                 "gae_lambda", "log_std_init", "return_normalization", "action_bound_coef",
                                 "log_std_max", "lr_anneal", "hyper")}
    factory = functools.partial(make_swarm_env, spec=spec)
    if opts.backend == "ray":
        from agents.rl.a3c.ray_backend import RayLearner, RayOptions
        learner: Learner = RayLearner(args, factory, RayOptions(address=opts.ray_address))
    else:
        learner = Learner(args, factory)
    result = learner.run()
    eps = sorted(result.episodes, key=lambda e: e.env_steps)
    last = eps[-10:]
    card["training"] = {
        "env_steps": result.env_steps, "updates": result.updates, "a3c_wall_s": round(result.wall_s, 1),
        "env_steps_per_s": round(result.env_steps_per_s, 1), "episodes": len(eps),
        "last10_mean_slot_distance_m": round(float(np.nanmean([e.mean_slot_distance_m for e in last])), 1)
        if last else math.nan,
        "final_hyperparameters": result.hyper.as_dict(), "srcw_changes": len(result.srcw_changes),
        "total_wall_s": round(time.monotonic() - t_start, 1)}
    print("training:", card["training"], flush=True)
    save_tracker_policy(out, learner.g.policy, card)
    seeds = [EVAL_SEED_BASE + i for i in range(opts.eval_episodes)]
    card["evaluation"] = {"seeds": seeds, "episode_s": 120.0,
                          "target": opts.target_policy or "scripted autopilot",
                          "a3c_policy": evaluate(spec, load_tracker_policy(out), seeds),
                          "scripted_guidance": evaluate(spec, None, seeds)}
    if bc_path:
        card["evaluation"]["warm_start_only"] = evaluate(spec, load_tracker_policy(bc_path + ".actor"), seeds)
    save_tracker_policy(out, learner.g.policy, card | {"env_steps": result.env_steps})
    print(f"policy written to {out}", flush=True)
    print(json_line(card["evaluation"]), flush=True)  # the last line: strict JSON, one line
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
