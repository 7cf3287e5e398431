"""``python -m agents.rl.a3c.online.learner``: the global A3C-ICM-SRCW learner of ``testbed up --learn``.

It owns the global actor-critic and ICM (``agents.rl.networks``, ``agents.rl.icm``), their shared
optimisers (``agents.rl.shared_optim``; shared memory is not needed across sockets, but they are the
same update rules, Adam with a global step count) and the SRCW tuner (``agents.rl.srcw``). Tracker
agents (``agents.rl.a3c.online.tracker``) fly in realtime with a local copy, send clipped gradients of
``t_max``-step rollouts over TCP (``agents.rl.a3c.online.wire``) and get fresh parameters and the current
SRCW hyperparameters back: A3C's asynchronous updates, with processes on sockets instead of
threads on shared memory (the design's "gradients applied to a global parameter actor").

Where it starts from, first match wins (the ``READY`` line and the log say which):

1. ``LEARN_DIR/checkpoint.pt`` exists: this is a restart (the supervisor restarts a dead learner)
   -- resume networks, optimiser moments, SRCW state and counters from it;
2. ``--init FILE`` is a learner checkpoint (this module's or ``testbed train trackers``'): resume
   from it; a tracker policy file (``agents.rl.a3c.save_tracker_policy``): warm-start the policy;
3. fresh weights (seeded).

Every ``--checkpoint-every`` updates and at shutdown (SIGTERM/SIGINT) it writes, atomically,
``checkpoint.pt`` + ``checkpoint.json`` (``agents.rl.checkpoints``), ``tracker_policy.pt`` (flyable by
``testbed up`` as a tracker policy) and ``status.json``; TensorBoard scalars go to ``LEARN_DIR/tb``.
A bad message is rejected with a logged reason (junk framing closes that one connection); nothing
a client sends stops the learner.

This module is the process (arguments, signals, the ``READY`` line); the model is
``agents.rl.a3c.online.model`` and the socket loop ``agents.rl.a3c.online.server``, re-exported here.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
from collections.abc import Sequence
from pathlib import Path

from agents.rl.a3c.args import MODES, Args
from agents.rl.a3c.online.model import MAX_OBS_ROWS, GlobalModel, OnlineConfig, Start, read_init
from agents.rl.a3c.online.server import (
    MAX_CLIENTS,
    MAX_OUTBOX_BYTES,
    UPDATE_STATS,
    Conn,
    LearnerServer,
    Stats,
)
from agents.rl.srcw import PRESETS

__all__ = ["MAX_CLIENTS", "MAX_OBS_ROWS", "MAX_OUTBOX_BYTES", "UPDATE_STATS", "Conn", "GlobalModel",
           "LearnerServer", "OnlineConfig", "Start", "Stats", "build", "main", "online_args", "read_init"]

log = logging.getLogger("agents.rl.a3c.online.learner")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="agents.rl.a3c.online.learner", description=__doc__.split("\n")[0])
    p.add_argument("--listen", default="127.0.0.1:0",
                   help="HOST:PORT of the TCP learner link, or fd:N (a listening socket passed down)")
    p.add_argument("--learn-dir", required=True, type=Path, help="checkpoints, status.json, tb/")
    p.add_argument("--obs-dim", type=int, default=24, help="observation size for fresh weights")
    p.add_argument("--init", default=None, help="learner checkpoint (resume) or tracker policy (warm start)")
    p.add_argument("--mode", default=Args.mode, choices=MODES)
    p.add_argument("--srcw", default=Args.srcw, choices=tuple(PRESETS),
                   help="SRCW preset of mode a3c-icm-srcw (agents.rl.srcw.PRESETS; paper = Table 1 and "
                        "the paper's rules)")
    p.add_argument("--reward-mode", default="dense", choices=("dense", "delayed", "sparse"))
    p.add_argument("--t-max", type=int, default=Args.t_max)
    p.add_argument("--reward-scale", type=float, default=Args.reward_scale, help="Args.reward_scale")
    p.add_argument("--actor-lr-scale", type=float, default=Args.actor_lr_scale, help="Args.actor_lr_scale")
    p.add_argument("--critic-warmup-updates", type=int, default=Args.critic_warmup_updates,
                   help="Args.critic_warmup_updates")
    p.add_argument("--checkpoint-every", type=int, default=20, help="updates between checkpoints")
    p.add_argument("--episode-s", type=float, default=30.0)
    p.add_argument("--seed", type=int, default=Args.seed)
    p.add_argument("--no-tensorboard", action="store_true")
    return p


def online_args(ns: argparse.Namespace) -> Args:
    """The algorithm's settings of the online learner: ``Args`` defaults, and the fields its command
    line sets (the rest of ``Args`` is either a default it honours or refused by ``GlobalModel``)."""
    # A warm or resumed start keeps the observation statistics its policy was fitted to
    # (freeze_obs_norm); fresh weights learn them. Restarts get the same argv, hence the same choice.
    return Args(mode=ns.mode, srcw=ns.srcw, seed=ns.seed, t_max=ns.t_max, run_dir=str(ns.learn_dir),
                tensorboard=not ns.no_tensorboard, freeze_obs_norm=ns.init is not None,
                reward_scale=ns.reward_scale, actor_lr_scale=ns.actor_lr_scale,
                critic_warmup_updates=ns.critic_warmup_updates)


def build(ns: argparse.Namespace) -> tuple[GlobalModel, OnlineConfig]:
    """The model from parsed arguments."""
    from testbed.run.codecs import parse_addr

    inherited = ns.listen.startswith("fd:")
    if inherited and not ns.listen[3:].isdigit():
        raise ValueError(f"--listen {ns.listen!r}: fd:N needs a file descriptor number")
    cfg = OnlineConfig(learn_dir=ns.learn_dir, listen=("", 0) if inherited else parse_addr(ns.listen),
                       listen_fd=int(ns.listen[3:]) if inherited else None, obs_dim=ns.obs_dim, init=ns.init,
                       reward_mode=ns.reward_mode, checkpoint_every=max(1, ns.checkpoint_every),
                       episode_s=ns.episode_s)
    return GlobalModel(cfg, online_args(ns)), cfg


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
        server = LearnerServer(model, cfg, tensorboard=model.args.tensorboard)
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
