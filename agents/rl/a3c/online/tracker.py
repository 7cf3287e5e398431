"""A tracker that keeps learning while it flies (``testbed up --learn``): the agent side of A3C.

``LearningTracker`` is a ``Pilot``. Every decision it builds the observation exactly as
``PolicyTracker`` and ``SwarmEnv`` do (``tracker_observation``), scores the transition that just
ended with ``agents.envs.rewards`` in the scenario's reward mode, samples an action from its local
actor-critic and flies it through the stabiliser. Every ``t_max`` decisions it computes the update
of that rollout exactly as an offline worker does (``agents.rl.a3c.losses``: the ICM's intrinsic
reward, ``reward_scale * (r_ext + icm_beta * r_int)``, n-step returns and ``A = R - V(s)``, only the
critic's terms during the critic warm-up), backpropagates it on its local copy, clips with the live
``gradient_clipping_norm`` and hands the gradients to ``LearnLink``. The settings come with every ``PARAMS``
(``agents.rl.a3c.online.model.GlobalModel.config_doc``).

``LearnLink`` is a thread that owns the TCP connection to the learner: it (re)connects with
back-off, sends queued gradient frames and keeps the newest ``PARAMS`` reply. The decision loop
only ever touches two in-memory slots, so it never blocks on the learner: while the learner is
slow or down the tracker keeps flying on its last parameters, at most ``MAX_QUEUED`` gradients
wait and older ones are dropped (and counted). Fresh parameters are loaded at the next decision.
Until the first parameters arrive the tracker flies the scripted ``FormationGuidance``. A gap in
the state stream drops the partial rollout (an n-step return must not span it).
"""

from __future__ import annotations

import logging
import math
import os
import selectors
import socket
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agents.envs.geometry import Slot, SlotGeometry, slot_geometry
from agents.link.aircraft_state import AircraftState, Controls
from agents.pilots.live import Peers, ScriptedTracker
from agents.rl.a3c.online import wire as wire

log = logging.getLogger("agents.rl.a3c.online.tracker")

MAX_QUEUED = 4


@dataclass
class LinkCounters:
    """What the link did (printed when the agent stops)."""

    queued: int = 0
    sent: int = 0
    dropped: int = 0
    params: int = 0
    rejected: int = 0
    connects: int = 0
    last_reject: str = ""


class LearnLink:
    """Background TCP client of the learner; ``submit`` and ``take_params`` never block."""

    def __init__(self, addr: tuple[str, int], callsign: str, max_queued: int = MAX_QUEUED) -> None:
        self.addr, self.callsign = addr, callsign
        self.counters = LinkCounters()
        self._queue: deque[bytes] = deque()
        self._max = max_queued
        self._params: wire.Message | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"learn-link-{callsign}", daemon=True)

    def start(self) -> LearnLink:
        """Start the link thread."""
        self._thread.start()
        return self

    def submit(self, frame: bytes) -> None:
        """Queue a gradient frame; the oldest is dropped when ``max_queued`` are waiting."""
        with self._lock:
            if len(self._queue) >= self._max:
                self._queue.popleft()
                self.counters.dropped += 1
            self._queue.append(frame)
            self.counters.queued += 1

    def take_params(self) -> wire.Message | None:
        """The newest PARAMS received since the last call (None if none)."""
        with self._lock:
            msg, self._params = self._params, None
            return msg

    def close(self) -> None:
        """Stop the thread (a frame half sent is abandoned)."""
        self._stop.set()
        self._thread.join(timeout=2.0)

    # -- the thread ----------------------------------------------------------------------------
    def _run(self) -> None:
        _preload()
        backoff = 0.2
        while not self._stop.is_set():
            sock = self._connect()
            if sock is None:
                self._stop.wait(backoff)
                backoff = min(2.0, backoff * 2)
                continue
            backoff = 0.2
            try:
                self._talk(sock)
            except (OSError, wire.WireError) as exc:
                log.warning("learner link %s:%d lost: %s", *self.addr, exc)
            finally:
                sock.close()

    def _connect(self) -> socket.socket | None:
        try:
            sock = socket.create_connection(self.addr, timeout=1.0)
        except OSError:
            return None
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.setblocking(False)
        self.counters.connects += 1
        return sock

    def _talk(self, sock: socket.socket) -> None:
        reader, out = wire.FrameReader(), bytearray(wire.hello(self.callsign, os.getpid()))
        sel = selectors.DefaultSelector()
        sel.register(sock, selectors.EVENT_READ | selectors.EVENT_WRITE)
        try:
            while not self._stop.is_set():
                if not out:
                    with self._lock:
                        if self._queue:
                            out += self._queue.popleft()
                            self.counters.sent += 1
                sel.modify(sock, selectors.EVENT_READ | (selectors.EVENT_WRITE if out else 0))
                for _, events in sel.select(timeout=0.05):
                    if events & selectors.EVENT_WRITE and out:
                        try:
                            del out[:sock.send(out)]
                        except BlockingIOError:
                            pass
                    if events & selectors.EVENT_READ:
                        self._receive(sock, reader)
        finally:
            sel.close()

    def _receive(self, sock: socket.socket, reader: wire.FrameReader) -> None:
        try:
            data = sock.recv(1 << 20)
        except BlockingIOError:
            return
        if not data:
            raise OSError("closed by the learner")
        for msg in reader.feed(data):
            if msg.kind == wire.Kind.PARAMS:
                with self._lock:
                    self._params = msg
                    self.counters.params += 1
            elif msg.kind == wire.Kind.REJECT:
                self.counters.rejected += 1
                self.counters.last_reject = str(msg.meta["reason"])
                log.warning("learner rejected our gradients: %s", msg.meta["reason"])


def _preload() -> None:
    """Import torch and the learning modules in the link thread, before it first connects.

    On a busy machine with few cores that takes seconds to tens of seconds. Here the agent is READY and
    flying the scripted guidance at once, and the decision loop only loses the odd tick while the
    thread holds the GIL; importing first and flying after would leave the aircraft on held
    controls for the whole import (and after every restart of the agent)."""
    import torch

    torch.set_num_threads(1)
    import agents.envs.observations
    import agents.envs.rewards
    import agents.envs.stabiliser
    import agents.rl.a3c.losses  # noqa: F401


@dataclass
class _Tally:
    """Sums over the current episode (a window of ``episode_s`` of flight)."""

    ext: float = 0.0
    int_: float = 0.0
    steps: int = 0
    dist: list[float] = field(default_factory=list)

    def report(self) -> dict[str, float]:
        d = np.asarray(self.dist) if self.dist else np.array([math.nan])
        return {"ext_return": self.ext, "int_return": self.int_, "length": float(self.steps),
                "mean_slot_distance_m": float(np.mean(d)),
                "time_within_150m_frac": float(np.mean(d <= 150.0)) if self.dist else math.nan}


class LearningTracker:
    """The learning pilot of one tracker (see the module docstring)."""

    def __init__(self, slot: Slot, link: LearnLink, agent_hz: float, callsign: str) -> None:
        self.torch: Any = None  # the link thread imports it before any parameters can arrive
        self.slot, self.link, self.callsign = slot, link, callsign
        self.agent_hz = agent_hz
        self.fallback = ScriptedTracker(slot)
        self.config: dict[str, Any] | None = None
        self.version = -1
        self.hyper: dict[str, float] = {}
        self.net: Any = None
        self.icm: Any = None
        self.compute_ms: deque[float] = deque(maxlen=200)
        self.updates_sent = 0
        self._pending: tuple[np.ndarray, np.ndarray, float, float] | None = None
        self._episode_report: dict[str, float] | None = None

    # -- parameters ------------------------------------------------------------------------------
    def _poll_params(self) -> None:
        msg = self.link.take_params()
        if msg is None:
            return
        cfg = msg.meta["config"]
        if self.config is None or cfg != self.config:
            self._build(cfg)
        self.net.load_state_dict(self._state("policy", msg))
        if self.icm is not None:
            self.icm.load_state_dict(self._state("icm", msg))
        self.version, self.hyper = int(msg.meta["version"]), dict(msg.meta["hyper"])

    def _state(self, prefix: str, msg: wire.Message) -> dict[str, Any]:
        arrays = wire.unprefixed(prefix, msg.tensors)
        return {k: self.torch.from_numpy(np.array(v)) for k, v in arrays.items()}

    def _build(self, cfg: dict[str, Any]) -> None:
        import torch

        from agents.envs.rewards import TrackerReward, TrackerRewardConfig
        from agents.envs.stabiliser import Stabiliser
        from agents.rl.icm import ICM, CuriosityReward, ICMConfig
        from agents.rl.networks import ActorCritic, NetworkConfig
        from agents.rl.rollout import RolloutStorage
        from agents.rl.srcw import TotalRewardNormaliser

        torch.set_num_threads(1)
        self.torch = torch
        net_cfg = NetworkConfig.from_dict(cfg["network"])
        self.max_trackers = (net_cfg.obs_dim - 20) // 4 + 1
        self.net = ActorCritic(net_cfg)
        icm_cfg = ICMConfig(**cfg["icm"])
        self.icm = ICM(net_cfg.obs_dim, net_cfg.act_dim, icm_cfg) if cfg["mode"] != "a3c" else None
        self.curiosity = CuriosityReward(icm_cfg)
        self.reward_normaliser = TotalRewardNormaliser()  # Table 1's reward_normalization (total reward)
        self.reward = TrackerReward(TrackerRewardConfig(mode=cfg["reward_mode"]))
        self.t_max = int(cfg["t_max"])
        self.storage = RolloutStorage(self.t_max, 1, (net_cfg.obs_dim,), (net_cfg.act_dim,))
        self.next_obs = np.zeros((self.t_max, net_cfg.obs_dim), np.float32)
        self.dist = np.zeros(self.t_max)
        self.episode_steps = max(1, round(float(cfg["episode_s"]) * self.agent_hz))
        self.stabiliser = Stabiliser()
        self.tally = _Tally()
        self.config = cfg
        self._pending = None

    # -- flying ----------------------------------------------------------------------------------
    def command(self, own: AircraftState, target: AircraftState | None, dt_s: float,
                peers: Peers = ()) -> Controls | None:
        """Controls from the local policy (the scripted guidance until the first parameters)."""
        from agents.envs.observations import action_to_controls, tracker_observation
        from agents.rl.networks import clip_action

        self._poll_params()
        if target is None:
            self._break()
            return None
        if self.net is None:
            return self.fallback.command(own, target, dt_s, peers)
        others = list(peers)[: self.max_trackers - 1]
        geometry = slot_geometry(target, own, self.slot, others)  # the observation's and the reward's
        obs = tracker_observation(own, target, self.slot, others, self.max_trackers, geometry)
        if self._pending is not None:
            self._record(obs, own, target, [p for p in others if p is not None], geometry)
        action, logp, value = self.net.act(self.torch.from_numpy(obs))
        self._pending = (obs, action.numpy(), float(logp), float(value))
        return action_to_controls(clip_action(action).numpy(), self.config["action_mode"],  # type: ignore[index]
                                  own, self.stabiliser, dt_s)

    def _record(self, obs: np.ndarray, own: AircraftState, target: AircraftState,
                others: list[AircraftState], geometry: SlotGeometry) -> None:
        from agents.envs.rewards import measure

        assert self._pending is not None
        prev_obs, action, logp, value = self._pending
        x = measure(target, own, self.slot, others, geometry)
        r = self.reward.step(x)
        t = self.storage.step
        self.storage.add(prev_obs[None], action[None], [logp], [value], [r], [False], [False])
        self.next_obs[t], self.dist[t] = obs, x.slot_distance_m
        self.tally.ext += r
        self.tally.steps += 1
        self.tally.dist.append(x.slot_distance_m)
        if self.tally.steps >= self.episode_steps:
            self._episode_report, self.tally = self.tally.report(), _Tally()
        if self.storage.full:
            self._learn(obs)
            self.storage.reset()

    def _break(self) -> None:
        """A gap: no transition or n-step return may span it."""
        self._pending = None
        if self.net is not None:
            self.storage.reset()

    def reset(self) -> None:
        """Forget integrators and the partial rollout (after a gap in the state stream)."""
        self.fallback.reset()
        if self.net is not None:
            self.stabiliser.reset()
        self._break()

    # -- learning --------------------------------------------------------------------------------
    def gradients(self, last_obs: np.ndarray) -> tuple[Any, Any, float]:
        """The update of the stored rollout on the local networks (``agents.rl.a3c.losses``, as the
        offline workers compute it): their ``.grad`` are left clipped; returns the actor-critic loss,
        the ICM part and the actor-critic's norm before clipping."""
        from agents.rl.a3c.losses import actor_critic_loss, backward, clip_gradients, intrinsic_reward

        st, cfg, hp = self.storage, self.config, self.hyper
        assert cfg is not None
        active = np.ones((self.t_max, 1), bool)  # one agent, flying every row of the rollout
        intrinsic = intrinsic_reward(self.icm, self.curiosity, self.net.obs_norm, st.obs, st.actions,
                                     self.next_obs[:, None], active)
        ac = actor_critic_loss(self.net, st, active, intrinsic.reward, last_obs[None], gamma=cfg["gamma"],
                               gae_lambda=cfg["gae_lambda"], value_coef=cfg["value_coef"],
                               entropy_coef=hp["entropy_coefficient"], icm_beta=hp["icm_beta"],
                               reward_scale=cfg["reward_scale"],
                               critic_only=self.version < int(cfg["critic_warmup_updates"]),
                               normaliser=self.reward_normaliser, normalise=bool(hp["reward_normalization"]),
                               bound_coef=float(cfg["action_bound_coef"]))
        backward(ac, intrinsic, self.net, self.icm)
        norm = clip_gradients(self._trainable(self.net), hp["gradient_clipping_norm"])
        if intrinsic.loss is not None:
            clip_gradients(self._trainable(self.icm), hp["gradient_clipping_norm"])
        return ac, intrinsic, norm

    def _learn(self, last_obs: np.ndarray) -> None:
        """The update of the rollout, its clipped gradients to the link."""
        t0 = time.perf_counter()
        ac, intrinsic, norm = self.gradients(last_obs)
        self.tally.int_ += float(intrinsic.reward.sum())
        if not math.isfinite(norm):
            return  # never sent; the learner would refuse it anyway
        tensors = wire.prefixed("policy", self._grads(self.net))
        if intrinsic.loss is not None:
            tensors.update(wire.prefixed("icm", self._grads(self.icm)))
        tensors["obs_batch"] = self.storage.obs[:, 0].copy()
        act_dim = self.net.config.act_dim
        ms = 1000 * (time.perf_counter() - t0)
        self.compute_ms.append(ms)
        meta: dict[str, Any] = {
            "callsign": self.callsign, "version": self.version, "steps": self.t_max,
            "stats": {"policy_loss": float(ac.policy_loss.detach()),
                      "value_loss": float(ac.value_loss.detach()),
                      "entropy": float(ac.entropy.detach()) / act_dim, "grad_norm": norm,
                      "inverse_loss": intrinsic.inverse_loss, "forward_loss": intrinsic.forward_loss,
                      "ext_reward_mean": ac.ext_reward_mean, "int_reward_mean": ac.int_reward_mean,
                      "slot_distance_m": float(self.dist.mean()), "compute_ms": ms}}
        if self._episode_report is not None:
            meta["episode"], self._episode_report = self._episode_report, None
        self.link.submit(wire.encode(wire.Kind.GRADS, meta, tensors))
        self.updates_sent += 1

    @staticmethod
    def _trainable(module: Any) -> list[Any]:
        return [p for p in module.parameters() if p.requires_grad]

    def _grads(self, module: Any) -> dict[str, np.ndarray]:
        """Every trainable parameter's gradient by name (zeros where it got none: the critic warm-up)."""
        zeros = self.torch.zeros_like
        return {n: (p.grad if p.grad is not None else zeros(p)).numpy().copy()
                for n, p in module.named_parameters() if p.requires_grad}

    def summary(self) -> str:
        """One line for the agent's log at exit."""
        c = self.link.counters
        ms = sorted(self.compute_ms)
        median = f"{ms[len(ms) // 2]:.1f} ms" if ms else "-"
        return (f"learned online: {self.updates_sent} gradients computed (median {median}), {c.sent} sent, "
                f"{c.dropped} dropped, {c.rejected} rejected, {c.params} parameter sets received "
                f"(last version {self.version}), {c.connects} connections")
