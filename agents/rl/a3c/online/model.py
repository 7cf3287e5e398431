"""The global model of the online learner: networks, shared optimisers, SRCW, checkpoints. No sockets.

``read_init`` decides what ``--init`` is (a learner checkpoint to resume from, or a tracker policy
file to warm-start from); ``GlobalModel`` picks the start (see ``agents.rl.a3c.online.learner``), checks and
applies ``GRADS`` messages (``agents.rl.a3c.online.wire``), builds ``PARAMS`` replies and writes the
checkpoint files.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from agents.pilots.live import card_action_mode
from agents.rl.a3c.args import Args
from agents.rl.a3c.online import wire as wire

MAX_OBS_ROWS = 10_000

ONLINE_HONOURED = {
    "mode": "which networks and whether SRCW tunes", "seed": "torch and SRCW in the learner",
    "t_max": "rollout length of every tracker (sent with PARAMS)", "gamma": "sent with PARAMS",
    "gae_lambda": "sent with PARAMS", "value_coef": "sent with PARAMS",
    "learning_rate": "the learner's shared optimiser", "optimiser": "the learner's shared optimiser",
    "hidden": "fresh weights", "log_std_init": "fresh weights", "icm": "the ICM's shape (sent with PARAMS)",
    "hyper": "the fixed hyperparameters of modes a3c and a3c-icm (sent with PARAMS)",
    "srcw": "the learner's SRCW preset", "srcw_thresholds": "the learner's SRCW",
    "run_dir": "must be the learner's LEARN_DIR", "reward_scale": "every tracker's rewards (sent with "
    "PARAMS); a warm-start critic is rescaled to match", "critic_warmup_updates": "trackers send critic-only "
    "gradients and the learner applies none to the actor while its update count is below it",
    "actor_lr_scale": "the actor's and log-std's learning rate in the learner's optimiser",
    "freeze_obs_norm": "the learner's observation statistics", "tensorboard": "the learner's event file",
    "action_bound_coef": "every tracker's loss (sent with PARAMS)",
    "log_std_max": "the learner's actor-critic after every update",
}
"""``Args`` fields the online learner honours, and where."""

ONLINE_REFUSED = {
    "workers": "the workers of --learn are the scenario's tracker agents; set the trackers in the scenario",
    "envs_per_worker": "each online tracker agent flies its one aircraft in the scenario's swarm",
    "total_env_steps": "the online learner runs until the run stops (testbed up --duration)",
    "max_seconds": "the online learner runs until the run stops (testbed up --duration)",
    "checkpoint_every_s": "the online learner checkpoints every N updates (OnlineConfig.checkpoint_every, "
                          "[learn] checkpoint_every)",
    "stop_grace_s": "the online learner starts no worker processes to wait for",
    "resume": "the online learner always resumes from LEARN_DIR/checkpoint.pt when it exists; "
              "--init names another checkpoint",
    "init_policy": "the online learner's start is OnlineConfig.init (--init, testbed up --learn-from)",
    "return_normalization": "the online trackers keep no shared return statistics",
    "progress_every_s": "the online learner logs per update, not on a timer",
    "lr_anneal": "the online learner has no budget to anneal over: it runs until the run stops",
}
"""``Args`` fields that mean nothing online: a value other than the default is refused, with the reason."""


@dataclass(frozen=True)
class OnlineConfig:
    """The learner process's settings (the algorithm's are ``agents.rl.a3c.args.Args``)."""

    learn_dir: Path
    """Checkpoints, status.json and tb/ go here (``<run>/learn``)."""
    listen: tuple[str, int] = ("127.0.0.1", 0)
    listen_fd: int | None = None
    """A listening TCP socket inherited from the parent (``--listen fd:N``); then ``listen`` is unused.
    ``testbed up`` binds the learner's port itself and keeps it across restarts of the learner."""
    obs_dim: int = 24
    """Observation size for fresh weights (``tracker_observation_size(n_trackers)``)."""
    act_dim: int = 4
    init: str | None = None
    """A learner checkpoint (resume) or tracker policy file (warm start); None: fresh weights."""
    reward_mode: str = "dense"
    action_mode: str = "attitude"
    checkpoint_every: int = 20
    """Updates between checkpoints."""
    episode_s: float = 30.0
    """Told to the agents: flight time per episode report (SRCW's evaluation period)."""
    max_staleness: int = 50
    """A gradient computed on parameters more than this many updates old is rejected."""



@dataclass(frozen=True)
class Start:
    """What the learner starts from (see the module docstring)."""

    source: str
    """restart, resume, warm or fresh."""
    path: str | None
    network: dict[str, Any] | None
    card: dict[str, Any]
    """Config or card of the file (its action mode)."""
    checkpoint: Any = None
    """restart/resume: the ``agents.rl.checkpoints.Checkpoint``."""
    policy_state: dict[str, Any] | None = None
    """warm: the actor-critic state (a policy file holds no critic)."""


def read_init(path: str) -> Start:
    """``--init``: a learner checkpoint (this module's or ``testbed train trackers``') to resume from,
    or a tracker policy file (``agents.policies`` format, or an older checkpoint-format one)."""
    from agents.policies import FORMAT as POLICY_FORMAT
    from agents.policies import PolicyFileError, load_policy_file, policy_card
    from agents.rl import checkpoints

    try:
        ck = checkpoints.load_checkpoint(path)
    except checkpoints.CheckpointError as exc:
        try:
            payload = load_policy_file(path)
        except PolicyFileError:
            raise exc from None
        try:
            card = policy_card(path)
        except PolicyFileError:
            card = {}
        assert payload["format"] == POLICY_FORMAT
        return Start("warm", path, dict(payload["network"]), card, policy_state=payload["state_dict"])
    if "policy_opt" in ck.extra and "network" in ck.extra:
        return Start("resume", path, ck.extra["network"], ck.config, ck)
    if isinstance(ck.config.get("network"), dict):
        return Start("warm", path, ck.config["network"], ck.config, policy_state=ck.model_state)
    raise checkpoints.CheckpointError(f"{path}: neither a learner checkpoint nor a tracker policy")


def check_online_args(args: Args, learn_dir: Path) -> None:
    """Refuse ``args`` the online learner cannot honour (``ONLINE_REFUSED``), naming every field and why.

    Every ``Args`` field is either in ``ONLINE_HONOURED`` or in ``ONLINE_REFUSED``.
    """
    default = Args()
    bad = [f"{name}={getattr(args, name)!r}: {why}" for name, why in ONLINE_REFUSED.items()
           if getattr(args, name) != getattr(default, name)]
    if Path(args.run_dir) != Path(learn_dir):
        bad.append(f"run_dir={args.run_dir!r}: must be the learner's LEARN_DIR {str(learn_dir)!r}")
    if bad:
        raise ValueError("the online learner cannot honour " + "; ".join(bad))


def _check_coverage() -> None:
    names, ruled = {f.name for f in fields(Args)}, set(ONLINE_HONOURED) | set(ONLINE_REFUSED)
    if names != ruled or set(ONLINE_HONOURED) & set(ONLINE_REFUSED):
        raise AssertionError(f"Args fields without exactly one online rule: {sorted(names ^ ruled)}")


_check_coverage()


class GlobalModel:
    """Global actor-critic + ICM, shared optimisers, SRCW; checkpoints. No sockets here.

    ``args`` are the algorithm's settings; ``check_online_args`` refuses those that mean nothing online.
    """

    def __init__(self, cfg: OnlineConfig, args: Args) -> None:
        import torch

        from agents.rl.a3c.args import fixed_hyper, icm_config
        from agents.rl.a3c.shared import actor_lr_scales
        from agents.rl.icm import ICM
        from agents.rl.networks import ActorCritic, NetworkConfig
        from agents.rl.shared_optim import make_shared_optimiser
        from agents.rl.srcw import make_srcw

        check_online_args(args, cfg.learn_dir)
        torch.set_num_threads(1)
        torch.manual_seed(args.seed)
        self.cfg, self.args, self.torch = cfg, args, torch
        self.ckpt_path = cfg.learn_dir / "checkpoint.pt"
        self.env_steps = 0
        start = self._pick_start()
        net_cfg = NetworkConfig(cfg.obs_dim, cfg.act_dim, tuple(args.hidden), args.log_std_init)
        if start.network is not None:
            net_cfg = NetworkConfig.from_dict(start.network)
        self.policy = ActorCritic(net_cfg)
        self.policy.share_memory()
        self.srcw = make_srcw(args.srcw, args.seed, args.srcw_thresholds) if args.mode == "a3c-icm-srcw" \
            else None
        self.hyper = self.srcw.current if self.srcw is not None else fixed_hyper(args)
        # with SRCW the ICM's feature size and loss weights are the tuner's draw (sent with PARAMS)
        self.icm_cfg = icm_config(args, self.hyper)
        self.icm = None if args.mode == "a3c" else ICM(net_cfg.obs_dim, net_cfg.act_dim, self.icm_cfg)
        self.policy_opt = make_shared_optimiser(args.optimiser, self.policy.parameters(), args.learning_rate,
                                                actor_lr_scales(self.policy, args.actor_lr_scale))
        self.icm_opt = self.curiosity_opt = None
        self.icm_head_names: list[str] = []
        self.icm_encoder_names: list[str] = []
        if self.icm is not None:
            self.icm.share_memory()
            groups = self.icm.parameter_groups()  # Table 1's two ICM learning rates, one optimiser each
            ids = {id(p) for p in groups["curiosity_learning_rate"]}
            named = list(self.icm.named_parameters())
            self.icm_head_names = [n for n, p in named if id(p) not in ids]
            self.icm_encoder_names = [n for n, p in named if id(p) in ids]
            self.icm_opt = make_shared_optimiser("adam", groups["icm_learning_rate"],
                                                 self.hyper.icm_learning_rate)
            self.curiosity_opt = make_shared_optimiser("adam", groups["curiosity_learning_rate"],
                                                       self.hyper.curiosity_learning_rate)
        self.start = self._load(start)
        self.action_mode = card_action_mode(start.card, cfg.action_mode)
        self.policy_names = [n for n, p in self.policy.named_parameters() if p.requires_grad]
        self.actor_names = {n for n in self.policy_names if n.startswith(("actor.", "log_std"))}
        self.icm_names = [n for n, p in self.icm.named_parameters()] if self.icm is not None else []

    # -- start -------------------------------------------------------------------------------------
    def _pick_start(self) -> Start:
        from agents.rl import checkpoints

        if self.ckpt_path.is_file():
            ck = checkpoints.load_checkpoint(self.ckpt_path)
            return Start("restart", str(self.ckpt_path), ck.extra["network"], ck.config, ck)
        if self.cfg.init is None:
            return Start("fresh", None, None, {})
        return read_init(self.cfg.init)

    def _load(self, start: Start) -> str:
        from agents.rl.shared_optim import load_state_tensors
        from agents.rl.srcw import Hyperparams

        if start.source == "fresh":
            return f"fresh weights (seed {self.args.seed})"
        if start.source == "warm":
            missing, unexpected = self.policy.load_state_dict(start.policy_state or {}, strict=False)
            if unexpected or any(not k.startswith("critic.") for k in missing):
                raise ValueError(f"{start.path}: does not fit its network: missing {missing}, "
                                 f"unexpected {unexpected}")
            critic = " and a fresh critic" if missing else ""
            if self.args.reward_scale != 1.0 and not missing:  # as the offline learner's warm start
                from agents.rl.a3c.shared import scale_value_head

                scale_value_head(self.policy, self.args.reward_scale)
            return f"tracker policy {start.path} (warm start: new optimiser and SRCW{critic})"
        ck = start.checkpoint
        self._modules().load_state_dict(ck.model_state, strict=self.icm is not None)
        load_state_tensors(self.policy_opt, ck.extra["policy_opt"])
        if self.icm_opt is not None and "icm_opt" in ck.extra:
            load_state_tensors(self.icm_opt, ck.extra["icm_opt"])
        if self.curiosity_opt is not None and "curiosity_opt" in ck.extra:
            load_state_tensors(self.curiosity_opt, ck.extra["curiosity_opt"])
        if self.srcw is not None and "srcw" in ck.extra:
            self.srcw.load_state_dict(ck.extra["srcw"])
        self.hyper = self.srcw.current if self.srcw is not None \
            else Hyperparams.from_mapping(ck.extra["hyper"])
        self.env_steps = ck.step
        what = "restarted from its checkpoint" if start.source == "restart" else "resumed from"
        return f"{what} {ck.path} at update {self.updates}, {ck.step} environment steps"

    def _modules(self) -> Any:
        parts: dict[str, Any] = {"policy": self.policy}
        if self.icm is not None:
            parts["icm"] = self.icm
        return self.torch.nn.ModuleDict(parts)

    @property
    def updates(self) -> int:
        """Updates applied to the global policy (its optimiser's global step count)."""
        return int(self.policy_opt.steps)

    # -- messages ----------------------------------------------------------------------------------
    def config_doc(self) -> dict[str, Any]:
        """What an agent needs to learn with this model (sent in every PARAMS)."""
        a = self.args
        return {"network": self.policy.config.to_dict(), "mode": a.mode, "t_max": self.hyper.rollout_length,
                "gamma": a.gamma, "gae_lambda": a.gae_lambda, "value_coef": a.value_coef,
                "icm": asdict(self.icm_cfg),
                "reward_scale": a.reward_scale, "critic_warmup_updates": a.critic_warmup_updates,
                "action_bound_coef": a.action_bound_coef, "reward_mode": self.cfg.reward_mode,
                "action_mode": self.action_mode, "episode_s": self.cfg.episode_s}

    def params_frame(self) -> bytes:
        """PARAMS: every parameter and buffer, the config and the live hyperparameters."""
        policy = {k: v.detach().numpy() for k, v in self.policy.state_dict().items()}
        tensors = wire.prefixed("policy", policy)
        if self.icm is not None:
            icm = {k: v.detach().numpy() for k, v in self.icm.state_dict().items()}
            tensors.update(wire.prefixed("icm", icm))
        return wire.encode(wire.Kind.PARAMS, {"version": self.updates, "config": self.config_doc(),
                                              "hyper": self.hyper.as_dict()}, tensors)

    def check_grads(self, msg: wire.Message) -> str:
        """Why a GRADS message cannot be applied ('' if it can)."""
        version, now = int(msg.meta["version"]), self.updates
        if version > now:
            return f"gradient computed on update {version}, newer than the learner's {now} (it restarted)"
        if now - version > self.cfg.max_staleness:
            return f"gradient {now - version} updates stale (limit {self.cfg.max_staleness})"
        for prefix, module, names in (("policy", self.policy, self.policy_names),
                                      ("icm", self.icm, self.icm_names)):
            got = wire.unprefixed(prefix, msg.tensors)
            if module is None:
                continue
            if set(got) != set(names):
                missing, extra = sorted(set(names) - set(got)), sorted(set(got) - set(names))
                return (f"{prefix} gradients do not match the network: missing {missing[:3]}, "
                        f"unexpected {extra[:3]}")
            params = dict(module.named_parameters())
            for name in names:
                if tuple(got[name].shape) != tuple(params[name].shape):
                    return f"{prefix}/{name}: shape {tuple(got[name].shape)} != {tuple(params[name].shape)}"
                if not np.isfinite(got[name]).all():
                    return f"{prefix}/{name}: non-finite gradient"
        obs, obs_dim = msg.tensors.get("obs_batch"), self.policy.config.obs_dim
        if obs is not None and (obs.ndim != 2 or obs.shape[1] != obs_dim
                                or obs.shape[0] > MAX_OBS_ROWS or not np.isfinite(obs).all()):
            return f"obs_batch: shape {obs.shape}, not finite (n <= {MAX_OBS_ROWS}, {obs_dim})"
        if not 0 <= int(msg.meta["steps"]) <= MAX_OBS_ROWS:
            return f"steps {msg.meta['steps']} out of range"
        return ""

    def apply(self, msg: wire.Message) -> int:
        """Apply a checked GRADS message; returns the new update count."""
        from agents.rl.networks import bound_log_std_

        torch, hp = self.torch, self.hyper
        grads: dict[str, np.ndarray | None] = dict(wire.unprefixed("policy", msg.tensors))
        # A gradient computed during the critic warm-up (on parameters older than its end) is critic-only:
        # the actor is frozen here, whatever a client sent for it (zeros would still move Adam's moments).
        if int(msg.meta["version"]) < self.args.critic_warmup_updates:
            grads.update(dict.fromkeys(self.actor_names))
        self._step(self.policy_opt, self.policy_names, grads, hp.gradient_clipping_norm, None)
        bound_log_std_(self.policy, self.args.log_std_max)
        if self.icm is not None and self.icm_opt is not None:
            icm_grads = wire.unprefixed("icm", msg.tensors)
            self._step(self.icm_opt, self.icm_head_names, icm_grads, hp.gradient_clipping_norm,
                       hp.icm_learning_rate)
            self._step(self.curiosity_opt, self.icm_encoder_names, icm_grads, hp.gradient_clipping_norm,
                       hp.curiosity_learning_rate)
        obs = msg.tensors.get("obs_batch")
        if obs is not None and len(obs) and not self.args.freeze_obs_norm:
            self.policy.obs_norm.update(torch.from_numpy(np.array(obs)))
        self.env_steps += int(msg.meta["steps"])
        return self.updates

    @property
    def warming_up(self) -> bool:
        """The critic warm-up (``Args.critic_warmup_updates``): no update reaches the actor yet."""
        return self.updates < self.args.critic_warmup_updates

    def _step(self, opt: Any, names: list[str], grads: dict[str, np.ndarray] | dict[str, np.ndarray | None],
              clip: float, lr: float | None) -> None:
        torch = self.torch
        g = [None if grads[n] is None else torch.from_numpy(np.array(grads[n], dtype=np.float32))
             for n in names]
        live = [x for x in g if x is not None]
        norm = float(torch.linalg.vector_norm(torch.stack([x.norm() for x in live]))) if live else 0.0
        if norm > clip:  # the agent clipped already; a client that did not is clipped here
            g = [None if x is None else x * (clip / (norm + 1e-6)) for x in g]
        opt.apply(g, lr=lr)

    # -- checkpoints -------------------------------------------------------------------------------
    def checkpoint(self, extra_status: dict[str, Any]) -> None:
        """checkpoint.pt/json (resumable), tracker_policy.pt (flyable), atomically."""
        from agents.rl import checkpoints
        from agents.rl.a3c.policy_files import json_safe, save_tracker_policy
        from agents.rl.shared_optim import state_tensors

        extra: dict[str, Any] = {"policy_opt": state_tensors(self.policy_opt), "hyper": self.hyper.as_dict(),
                                 "network": self.policy.config.to_dict(), "updates": self.updates,
                                 "online": json_safe(extra_status)}
        if self.icm_opt is not None and self.curiosity_opt is not None:
            extra["icm_opt"] = state_tensors(self.icm_opt)
            extra["curiosity_opt"] = state_tensors(self.curiosity_opt)
        if self.srcw is not None:
            extra["srcw"] = self.srcw.state_dict()
        online = json_safe({**asdict(self.cfg), "learn_dir": str(self.cfg.learn_dir)})
        config = {**self.args.to_dict(), "online": online, "action_mode": self.action_mode,
                  "updates": self.updates}
        checkpoints.save_checkpoint(self.ckpt_path, model=self._modules(), optimizer=None,
                                    step=self.env_steps, config=config, extra=extra)
        card = {"env_steps": self.env_steps, "updates": self.updates, "action_mode": self.action_mode,
                "source": "testbed up --learn", "reward_mode": self.cfg.reward_mode}
        save_tracker_policy(self.cfg.learn_dir / "tracker_policy.pt", self.policy, card)

