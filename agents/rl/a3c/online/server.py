"""The socket loop of the online learner: accept agents, read frames, apply, answer, log, checkpoint.

``LearnerServer`` wraps a ``GlobalModel`` (``agents.rl.a3c.online.model``) in one non-blocking
``selectors`` loop over TCP: at most ``MAX_CLIENTS`` agents, each with a bounded outbox. A bad
message is rejected with a logged reason (junk framing closes that one connection); nothing a client
sends stops the server. SRCW is fed here, from the episode reports that ride on ``GRADS``.
"""

from __future__ import annotations

import logging
import math
import selectors
import socket
import time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from agents.rl.a3c.metrics import A3CMetrics
from agents.rl.a3c.online import wire as wire
from agents.rl.a3c.online.model import GlobalModel, OnlineConfig

log = logging.getLogger("agents.rl.a3c.online.learner")

MAX_CLIENTS = 64
MAX_OUTBOX_BYTES = 4 * 1024 * 1024  # a client that stops reading this much is dropped
UPDATE_STATS = ("policy_loss", "value_loss", "entropy", "grad_norm", "inverse_loss", "forward_loss",
                "ext_reward_mean", "int_reward_mean", "slot_distance_m", "compute_ms")
"""Numbers an agent reports with each gradient (``GRADS`` meta ``stats``)."""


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
        if cfg.listen_fd is not None:  # bound and listening already (the parent's)
            self.listener = socket.socket(fileno=cfg.listen_fd)
        else:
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
        self.metrics = A3CMetrics(None)  # gets the event file when it opens
        self._want_tb = tensorboard

    def open_tensorboard(self) -> None:
        """Start the event file. Done at the first update, not at start: importing tensorboard costs
        seconds on a busy machine, and agents should get their first parameters before that."""
        if self._want_tb and self.tb is None:
            from agents.rl.tensorboard import TensorBoardLogger

            purge = (self.model.env_steps + 1) if self.model.env_steps else None
            self.tb = TensorBoardLogger(self.cfg.learn_dir / "tb", purge_step=purge)
            self.metrics.tb = self.tb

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
        from agents.rl.a3c.messages import UpdateReport

        s = {k: _num(stats, k) for k in UPDATE_STATS}
        self._window.append(s)
        self.open_tensorboard()
        if self.tb is None:
            return
        m, a, hp = self.model, self.model.args, self.model.hyper
        step = m.env_steps
        # the rates this update was applied with (the actor's is 0 while the critic warms up)
        actor_lr = 0.0 if m.updates <= a.critic_warmup_updates else a.learning_rate * a.actor_lr_scale
        rates = [("actor", actor_lr), ("critic", a.learning_rate)]
        if m.icm is not None:
            rates += [("icm", hp.icm_learning_rate), ("curiosity", hp.curiosity_learning_rate)]
        report = UpdateReport(-1, m.updates, step, s["policy_loss"], s["value_loss"], s["entropy"],
                              s["grad_norm"], s["inverse_loss"], s["forward_loss"], s["ext_reward_mean"],
                              s["int_reward_mean"], entropy_loss=-s["entropy"] * m.policy.config.act_dim,
                              learning_rates=tuple(rates))
        self.metrics.update(report)
        self.tb.scalars({"tracking/slot_distance_m": s["slot_distance_m"],
                         "learner/staleness_updates": float(staleness),
                         "learner/updates": float(m.updates),
                         "agent/gradient_compute_ms": s["compute_ms"],
                         # per update too: an online episode is long (30 s), a short run may finish none
                         **{f"srcw/{k}": float(v) for k, v in hp.as_dict().items()}}, step)

    def _episode(self, callsign: str, ep: dict[str, Any]) -> None:
        from agents.rl.a3c.messages import EpisodeReport
        from agents.rl.srcw import EpisodeMetrics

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
                self.metrics.change(c, self.model.env_steps, f"{callsign} episode")
            self.model.hyper = self.model.srcw.current  # reaches the trackers with the next PARAMS
        self._window = []
        log.info("episode of %s: extrinsic return %.3f, intrinsic %.4g, mean slot distance %.0f m",
                 callsign, ext, intr, _num(ep, "mean_slot_distance_m"))
        length = _num(ep, "length")
        report = EpisodeReport(-1, self.stats.episodes, self.model.env_steps,
                               int(length) if math.isfinite(length) else 0, ext, intr,
                               _num(ep, "mean_slot_distance_m"), _num(ep, "time_within_150m_frac"))
        self.metrics.episode(report, self.model.hyper,
                             self.model.srcw.last if self.model.srcw is not None else None)

    # -- checkpoints -------------------------------------------------------------------------------
    def status(self) -> dict[str, Any]:
        """status.json: counters, start, live hyperparameters."""
        return {**asdict(self.stats), "start": self.model.start, "hyper": self.model.hyper.as_dict(),
                "checkpoint": str(self.model.ckpt_path), "listen": f"{self.address[0]}:{self.address[1]}",
                "saved_unix_s": round(time.time(), 3)}

    def checkpoint(self) -> None:
        """Checkpoint files, status.json, TensorBoard flush."""
        from testbed.run.runfolder import write_json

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


