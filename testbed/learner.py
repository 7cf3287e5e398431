"""``python -m testbed.learner``: the global A3C-ICM-SRCW learner of ``testbed up --learn``.

It owns the global actor-critic and ICM (``agents.networks``, ``agents.icm``), their shared
optimisers (``agents.shared_optim``; shared memory is not needed across sockets, but they are the
same update rules, Adam with a global step count) and the SRCW tuner (``agents.srcw``). Tracker
agents (``testbed.learn_tracker``) fly in realtime with a local copy, send clipped gradients of
``t_max``-step rollouts over TCP (``testbed.learn_wire``) and get fresh parameters and the current
SRCW hyperparameters back: A3C's asynchronous updates, with processes on sockets instead of
threads on shared memory (the design's "gradients applied to a global parameter actor").

Where it starts from, first match wins (the ``READY`` line and the log say which):

1. ``LEARN_DIR/checkpoint.pt`` exists: this is a restart (the supervisor restarts a dead learner)
   -- resume networks, optimiser moments, SRCW state and counters from it;
2. ``--init FILE`` is a learner checkpoint (this module's or ``testbed train trackers``'): resume
   from it; a tracker policy file (``agents.a3c.save_tracker_policy``): warm-start the policy;
3. fresh weights (seeded).

Every ``--checkpoint-every`` updates and at shutdown (SIGTERM/SIGINT) it writes, atomically,
``checkpoint.pt`` + ``checkpoint.json`` (``agents.checkpoints``), ``tracker_policy.pt`` (flyable by
``testbed up`` as a tracker policy) and ``status.json``; TensorBoard scalars go to ``LEARN_DIR/tb``.
A bad message is rejected with a logged reason (junk framing closes that one connection); nothing
a client sends stops the learner.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import selectors
import signal
import socket
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from testbed import learn_wire as wire
from testbed.pilots import card_action_mode

log = logging.getLogger("testbed.learner")

MAX_CLIENTS = 64
MAX_OUTBOX_BYTES = 4 * 1024 * 1024  # a client that stops reading this much is dropped
MAX_OBS_ROWS = 10_000
UPDATE_STATS = ("policy_loss", "value_loss", "entropy", "grad_norm", "inverse_loss", "forward_loss",
                "ext_reward_mean", "int_reward_mean", "slot_distance_m", "compute_ms")
"""Numbers an agent reports with each gradient (``GRADS`` meta ``stats``)."""


@dataclass(frozen=True)
class OnlineConfig:
    """The learner process's settings (the algorithm's are ``agents.a3c.Args``)."""

    learn_dir: Path
    """Checkpoints, status.json and tb/ go here (``<run>/learn``)."""
    listen: tuple[str, int] = ("127.0.0.1", 0)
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


@dataclass
class Stats:
    """Counters written to status.json."""

    updates: int = 0
    env_steps: int = 0
    episodes: int = 0
    rejected: int = 0
    connections: int = 0
    reject_reasons: dict[str, int] = field(default_factory=dict)
    per_tracker: dict[str, int] = field(default_factory=dict)


def _num(d: Any, key: str) -> float:
    try:
        return float(d.get(key, math.nan))
    except (TypeError, ValueError, AttributeError):
        return math.nan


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
    """restart/resume: the ``agents.checkpoints.Checkpoint``."""
    policy_state: dict[str, Any] | None = None
    """warm: the actor-critic state (a policy file holds no critic)."""


def read_init(path: str) -> Start:
    """``--init``: a learner checkpoint (this module's or ``testbed train trackers``') to resume from,
    or a tracker policy file (``agents.policies`` format, or an older checkpoint-format one)."""
    from agents import checkpoints
    from agents.policies import FORMAT as POLICY_FORMAT
    from agents.policies import PolicyFileError, load_policy_file, policy_card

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


class GlobalModel:
    """Global actor-critic + ICM, shared optimisers, SRCW; checkpoints. No sockets here."""

    def __init__(self, cfg: OnlineConfig, args: Any) -> None:
        import torch

        from agents.icm import ICM
        from agents.networks import ActorCritic, NetworkConfig
        from agents.shared_optim import make_shared_optimiser
        from agents.srcw import SRCW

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
        self.icm = None if args.mode == "a3c" else ICM(net_cfg.obs_dim, net_cfg.act_dim, args.icm)
        self.srcw = SRCW(args.srcw_ranges, args.srcw_thresholds, seed=args.seed) \
            if args.mode == "a3c-icm-srcw" else None
        self.hyper = self.srcw.current if self.srcw is not None else args.hyper
        self.policy_opt = make_shared_optimiser(args.optimiser, self.policy.parameters(), args.learning_rate)
        self.icm_opt = None
        if self.icm is not None:
            self.icm.share_memory()
            self.icm_opt = make_shared_optimiser("adam", self.icm.parameters(), self.hyper.icm_learning_rate)
        self.start = self._load(start)
        self.action_mode = card_action_mode(start.card, cfg.action_mode)
        self.policy_names = [n for n, p in self.policy.named_parameters() if p.requires_grad]
        self.icm_names = [n for n, p in self.icm.named_parameters()] if self.icm is not None else []

    # -- start -------------------------------------------------------------------------------------
    def _pick_start(self) -> Start:
        from agents import checkpoints

        if self.ckpt_path.is_file():
            ck = checkpoints.load_checkpoint(self.ckpt_path)
            return Start("restart", str(self.ckpt_path), ck.extra["network"], ck.config, ck)
        if self.cfg.init is None:
            return Start("fresh", None, None, {})
        return read_init(self.cfg.init)

    def _load(self, start: Start) -> str:
        from agents.shared_optim import load_state_tensors
        from agents.srcw import Hyperparams

        if start.source == "fresh":
            return f"fresh weights (seed {self.args.seed})"
        if start.source == "warm":
            missing, unexpected = self.policy.load_state_dict(start.policy_state or {}, strict=False)
            if unexpected or any(not k.startswith("critic.") for k in missing):
                raise ValueError(f"{start.path}: does not fit its network: missing {missing}, "
                                 f"unexpected {unexpected}")
            critic = " and a fresh critic" if missing else ""
            return f"tracker policy {start.path} (warm start: new optimiser and SRCW{critic})"
        ck = start.checkpoint
        self._modules().load_state_dict(ck.model_state, strict=self.icm is not None)
        load_state_tensors(self.policy_opt, ck.extra["policy_opt"])
        if self.icm_opt is not None and "icm_opt" in ck.extra:
            load_state_tensors(self.icm_opt, ck.extra["icm_opt"])
        if self.srcw is not None and "srcw" in ck.extra:
            self.srcw.load_state_dict(ck.extra["srcw"])
        self.hyper = self.srcw.current if self.srcw is not None else Hyperparams(**ck.extra["hyper"])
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
        return {"network": self.policy.config.to_dict(), "mode": a.mode, "t_max": a.t_max, "gamma": a.gamma,
                "gae_lambda": a.gae_lambda, "value_coef": a.value_coef, "icm": asdict(a.icm),
                "reward_mode": self.cfg.reward_mode, "action_mode": self.action_mode,
                "episode_s": self.cfg.episode_s}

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
        torch, hp = self.torch, self.hyper
        grads = wire.unprefixed("policy", msg.tensors)
        self._step(self.policy_opt, self.policy_names, grads, hp.grad_clip_norm, None)
        if self.icm is not None and self.icm_opt is not None:
            self._step(self.icm_opt, self.icm_names, wire.unprefixed("icm", msg.tensors), hp.grad_clip_norm,
                       hp.icm_learning_rate)
        obs = msg.tensors.get("obs_batch")
        if obs is not None and len(obs) and not self.args.freeze_obs_norm:
            self.policy.obs_norm.update(torch.from_numpy(np.array(obs)))
        self.env_steps += int(msg.meta["steps"])
        return self.updates

    def _step(self, opt: Any, names: list[str], grads: dict[str, np.ndarray], clip: float,
              lr: float | None) -> None:
        torch = self.torch
        g = [torch.from_numpy(np.array(grads[n], dtype=np.float32)) for n in names]
        norm = float(torch.linalg.vector_norm(torch.stack([x.norm() for x in g])))
        if norm > clip:  # the agent clipped already; a client that did not is clipped here
            g = [x * (clip / (norm + 1e-6)) for x in g]
        opt.apply(g, lr=lr)

    # -- checkpoints -------------------------------------------------------------------------------
    def checkpoint(self, extra_status: dict[str, Any]) -> None:
        """checkpoint.pt/json (resumable), tracker_policy.pt (flyable), atomically."""
        from agents import checkpoints
        from agents.a3c import json_safe, save_tracker_policy
        from agents.shared_optim import state_tensors

        extra: dict[str, Any] = {"policy_opt": state_tensors(self.policy_opt), "hyper": self.hyper.as_dict(),
                                 "network": self.policy.config.to_dict(), "updates": self.updates,
                                 "online": json_safe(extra_status)}
        if self.icm_opt is not None:
            extra["icm_opt"] = state_tensors(self.icm_opt)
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


class Conn:
    """One agent connection: its frame reader and pending output."""

    def __init__(self, sock: socket.socket, addr: Any) -> None:
        self.sock, self.addr = sock, addr
        self.reader = wire.FrameReader()
        self.out = bytearray()
        self.callsign = "?"

    def name(self) -> str:
        return f"{self.callsign}@{self.addr[0]}:{self.addr[1]}"


class LearnerServer:
    """The socket loop around a ``GlobalModel``: accept, read frames, apply, answer, log, checkpoint."""

    def __init__(self, model: GlobalModel, cfg: OnlineConfig, tensorboard: bool = True) -> None:
        self.model, self.cfg = model, cfg
        self.stats = Stats(updates=model.updates, env_steps=model.env_steps)
        self.sel = selectors.DefaultSelector()
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.listener.bind(cfg.listen)
        self.listener.listen(16)
        self.listener.setblocking(False)
        self.sel.register(self.listener, selectors.EVENT_READ, None)
        self.address = self.listener.getsockname()
        self._window: list[dict[str, float]] = []
        self._last_ckpt_update = model.updates
        self.tb: Any = None
        self._want_tb = tensorboard

    def open_tensorboard(self) -> None:
        """Start the event file. Done at the first update, not at start: importing tensorboard costs
        seconds on a busy machine, and agents should get their first parameters before that."""
        if self._want_tb and self.tb is None:
            from agents.logging_tb import TensorBoardLogger

            purge = (self.model.env_steps + 1) if self.model.env_steps else None
            self.tb = TensorBoardLogger(self.cfg.learn_dir / "tb", purge_step=purge)

    # -- loop --------------------------------------------------------------------------------------
    def serve(self, stop: list[int], max_seconds: float | None = None) -> None:
        """Until ``stop`` becomes truthy (or ``max_seconds``); then a final checkpoint."""
        t_end = math.inf if max_seconds is None else time.monotonic() + max_seconds
        try:
            while not stop and time.monotonic() < t_end:
                for key, events in self.sel.select(timeout=0.2):
                    if key.data is None:
                        self._accept()
                    else:
                        self._service(key.data, events)
        finally:
            self.close()

    def _accept(self) -> None:
        try:
            sock, addr = self.listener.accept()
        except (BlockingIOError, InterruptedError):
            return
        if len(self.sel.get_map()) - 1 >= MAX_CLIENTS:
            log.warning("refusing connection from %s: %d clients already", addr, MAX_CLIENTS)
            sock.close()
            return
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sel.register(sock, selectors.EVENT_READ, Conn(sock, addr))
        self.stats.connections += 1

    def _service(self, conn: Conn, events: int) -> None:
        if events & selectors.EVENT_WRITE:
            self._flush(conn)
        if events & selectors.EVENT_READ:
            try:
                data = conn.sock.recv(1 << 20)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                self._drop(conn, f"receive failed: {exc.strerror or exc}")
                return
            if not data:
                self._drop(conn, "closed by the agent")
                return
            try:
                messages = conn.reader.feed(data)
            except wire.WireError as exc:
                self._reject_reason(str(exc))
                self._drop(conn, f"rejected junk, closing: {exc}")
                return
            for msg in messages:
                self._handle(conn, msg)

    def _handle(self, conn: Conn, msg: wire.Message) -> None:
        if msg.kind == wire.Kind.HELLO:
            conn.callsign = str(msg.meta["callsign"])[:32]
            log.info("agent %s connected (pid %s)", conn.name(), msg.meta["pid"])
            self._send(conn, self.model.params_frame())
        elif msg.kind == wire.Kind.GRADS:
            self._grads(conn, msg)
        else:
            reason = f"{msg.kind.name} is not something an agent sends"
            self._reject_reason(reason)
            log.warning("rejected a message from %s: %s", conn.name(), reason)
            self._send(conn, wire.reject(reason, self.model.updates))

    def _grads(self, conn: Conn, msg: wire.Message) -> None:
        conn.callsign = str(msg.meta["callsign"])[:32]
        why = self.model.check_grads(msg)
        if why:
            self._reject_reason(why.split(":")[0])
            log.warning("rejected gradients from %s: %s", conn.name(), why)
            self._send(conn, wire.reject(why, self.model.updates))
            self._send(conn, self.model.params_frame())  # so a stale agent catches up
            return
        version = int(msg.meta["version"])
        updates = self.model.apply(msg)
        self.stats.updates, self.stats.env_steps = updates, self.model.env_steps
        self.stats.per_tracker[conn.callsign] = self.stats.per_tracker.get(conn.callsign, 0) + 1
        self._log_update(msg.meta["stats"], updates - 1 - version)
        episode = msg.meta.get("episode")
        if isinstance(episode, dict):
            self._episode(conn.callsign, episode)
        self._send(conn, self.model.params_frame())
        if updates - self._last_ckpt_update >= self.cfg.checkpoint_every:
            self.checkpoint()

    # -- output ------------------------------------------------------------------------------------
    def _send(self, conn: Conn, frame: bytes) -> None:
        if len(conn.out) + len(frame) > MAX_OUTBOX_BYTES:
            self._drop(conn, f"not reading its replies ({len(conn.out)} bytes pending)")
            return
        conn.out += frame
        self._flush(conn)

    def _flush(self, conn: Conn) -> None:
        try:
            sent = conn.sock.send(conn.out) if conn.out else 0
        except (BlockingIOError, InterruptedError):
            sent = 0
        except OSError as exc:
            self._drop(conn, f"send failed: {exc.strerror or exc}")
            return
        del conn.out[:sent]
        mask = selectors.EVENT_READ | (selectors.EVENT_WRITE if conn.out else 0)
        try:
            self.sel.modify(conn.sock, mask, conn)
        except (KeyError, ValueError):
            pass  # already dropped

    def _drop(self, conn: Conn, why: str) -> None:
        log.info("connection %s: %s", conn.name(), why)
        try:
            self.sel.unregister(conn.sock)
        except (KeyError, ValueError):
            pass
        conn.sock.close()

    def _reject_reason(self, reason: str) -> None:
        self.stats.rejected += 1
        key = reason[:60]
        self.stats.reject_reasons[key] = self.stats.reject_reasons.get(key, 0) + 1

    # -- logging, SRCW -----------------------------------------------------------------------------
    def _log_update(self, stats: dict[str, Any], staleness: int) -> None:
        s = {k: _num(stats, k) for k in UPDATE_STATS}
        self._window.append(s)
        self.open_tensorboard()
        if self.tb is None:
            return
        hp = self.model.hyper
        step = self.model.env_steps
        self.tb.scalars({"train/actor_loss": s["policy_loss"], "train/critic_loss": s["value_loss"],
                         "train/entropy": s["entropy"], "train/grad_norm": s["grad_norm"],
                         "train/learning_rate": self.model.args.learning_rate,
                         "icm/inverse_loss": s["inverse_loss"], "icm/forward_loss": s["forward_loss"],
                         "rollout/extrinsic_reward": s["ext_reward_mean"],
                         "rollout/intrinsic_reward": s["int_reward_mean"],
                         "tracking/slot_distance_m": s["slot_distance_m"],
                         "learner/staleness_updates": float(staleness),
                         "learner/updates": float(self.model.updates),
                         "agent/gradient_compute_ms": s["compute_ms"],
                         **{f"srcw/{k}": v for k, v in hp.as_dict().items()}}, step)

    def _episode(self, callsign: str, ep: dict[str, Any]) -> None:
        from agents.srcw import EpisodeMetrics

        self.stats.episodes += 1
        w = self._window

        def mean(key: str) -> float:
            xs = [u[key] for u in w if math.isfinite(u[key])]
            return float(np.mean(xs)) if xs else math.nan

        ext, intr = _num(ep, "ext_return"), _num(ep, "int_return")
        if self.model.srcw is not None and math.isfinite(ext):
            m = EpisodeMetrics(ext_return=ext, int_return=intr if math.isfinite(intr) else 0.0,
                               entropy_per_dim=mean("entropy"), grad_norm=mean("grad_norm") if w else 0.0,
                               value_loss=mean("value_loss") if w else 0.0,
                               policy_loss=mean("policy_loss") if w else 0.0,
                               forward_loss=mean("forward_loss"), inverse_loss=mean("inverse_loss"))
            for c in self.model.srcw.observe(m):
                log.info("SRCW (%s episode): %s %.4g -> %.4g (%s)", callsign, c.name, c.old, c.new, c.reason)
                if self.tb is not None:
                    self.tb.text("srcw/changes", f"step {self.model.env_steps}: {c.name} {c.old:.4g} -> "
                                                 f"{c.new:.4g} ({c.reason})")
            self.model.hyper = self.model.srcw.current
        self._window = []
        log.info("episode of %s: extrinsic return %.3f, intrinsic %.4g, mean slot distance %.0f m",
                 callsign, ext, intr, _num(ep, "mean_slot_distance_m"))
        if self.tb is not None:
            self.tb.scalars({"rollout/cumulative_reward": ext, "rollout/intrinsic_return": intr,
                             "rollout/episode_length_mean": _num(ep, "length"),
                             "tracking/mean_slot_distance_m": _num(ep, "mean_slot_distance_m"),
                             "tracking/time_within_150m_frac": _num(ep, "time_within_150m_frac")},
                            self.model.env_steps)

    # -- checkpoints -------------------------------------------------------------------------------
    def status(self) -> dict[str, Any]:
        """status.json: counters, start, live hyperparameters."""
        return {**asdict(self.stats), "start": self.model.start, "hyper": self.model.hyper.as_dict(),
                "checkpoint": str(self.model.ckpt_path), "listen": f"{self.address[0]}:{self.address[1]}",
                "saved_unix_s": round(time.time(), 3)}

    def checkpoint(self) -> None:
        """Checkpoint files, status.json, TensorBoard flush."""
        from testbed.runfolder import write_json

        t0 = time.monotonic()
        status = self.status()
        self.model.checkpoint(status)
        write_json(self.cfg.learn_dir / "status.json", status)
        if self.tb is not None:
            self.tb.flush()
        self._last_ckpt_update = self.model.updates
        log.info("checkpoint at update %d (%d environment steps) in %.0f ms", self.model.updates,
                 self.model.env_steps, 1000 * (time.monotonic() - t0))

    def close(self) -> None:
        """Final checkpoint, close every socket and the event file."""
        self.checkpoint()
        for key in list(self.sel.get_map().values()):
            key.fileobj.close()  # type: ignore[union-attr]
        self.sel.close()
        if self.tb is not None:
            self.tb.close()


# -- the process ------------------------------------------------------------------------------------
def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="testbed.learner", description=__doc__.split("\n")[0])
    p.add_argument("--listen", default="127.0.0.1:0", help="HOST:PORT of the TCP learner link")
    p.add_argument("--learn-dir", required=True, type=Path, help="checkpoints, status.json, tb/")
    p.add_argument("--obs-dim", type=int, default=24, help="observation size for fresh weights")
    p.add_argument("--init", default=None, help="learner checkpoint (resume) or tracker policy (warm start)")
    p.add_argument("--mode", default="a3c-icm-srcw", choices=("a3c", "a3c-icm", "a3c-icm-srcw"))
    p.add_argument("--reward-mode", default="dense", choices=("dense", "delayed", "sparse"))
    p.add_argument("--t-max", type=int, default=20)
    p.add_argument("--checkpoint-every", type=int, default=20, help="updates between checkpoints")
    p.add_argument("--episode-s", type=float, default=30.0)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--no-tensorboard", action="store_true")
    return p


def build(ns: argparse.Namespace) -> tuple[GlobalModel, OnlineConfig]:
    """The model from parsed arguments."""
    from agents.a3c import Args
    from testbed.wire import parse_addr

    cfg = OnlineConfig(learn_dir=ns.learn_dir, listen=parse_addr(ns.listen), obs_dim=ns.obs_dim, init=ns.init,
                       reward_mode=ns.reward_mode, checkpoint_every=max(1, ns.checkpoint_every),
                       episode_s=ns.episode_s)
    # A warm or resumed start keeps the observation statistics its policy was fitted to (a3c's
    # freeze_obs_norm); fresh weights learn them. Restarts get the same argv, hence the same choice.
    args = Args(mode=ns.mode, seed=ns.seed, workers=1, t_max=ns.t_max, run_dir=str(ns.learn_dir),
                tensorboard=not ns.no_tensorboard, freeze_obs_norm=ns.init is not None)
    return GlobalModel(cfg, args), cfg


def main(argv: Sequence[str] | None = None) -> int:
    """Serve until SIGTERM/SIGINT; exits 2 with a one-line error when it cannot start."""
    import json

    os.environ["OMP_NUM_THREADS"] = "1"
    logging.basicConfig(stream=sys.stdout, level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    ns = _parser().parse_args(argv)
    stop: list[int] = []
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda signum, frame: stop.append(signum))
    try:
        ns.learn_dir.mkdir(parents=True, exist_ok=True)
        model, cfg = build(ns)
        server = LearnerServer(model, cfg, tensorboard=not ns.no_tensorboard)
    except OSError as exc:
        print(f"learner: error: cannot listen on {ns.listen}: {exc.strerror or exc}", flush=True)
        return 2
    except Exception as exc:  # noqa: BLE001 - CheckpointError, shape mismatches: one line, exit 2
        print(f"learner: error: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}", flush=True)
        return 2
    host, port = server.address
    ready = {"listen": f"{host}:{port}", "start": model.start, "updates": model.updates,
             "mode": model.args.mode, "network": model.policy.config.to_dict()}
    print("READY " + json.dumps(ready), flush=True)
    log.info("learner on %s:%d, %s; mode %s, reward %s", host, port, model.start, model.args.mode,
             cfg.reward_mode)
    server.checkpoint()  # a restart before the first update resumes from exactly this start
    server.serve(stop)
    log.info("stopped after %d updates (%d rejected)", server.stats.updates, server.stats.rejected)
    return 0


def _exit_now(code: int) -> None:
    """Exit without the interpreter's teardown.

    Everything is on disk by now (checkpoints are fsync'ed, the event file closed), and tearing down
    torch with its shared-memory tensors and the optimiser's multiprocessing lock takes seconds on a
    loaded machine -- long enough for the supervisor's SIGKILL after 5 s.
    """
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    _exit_now(main())
