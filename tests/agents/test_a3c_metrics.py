"""A short offline A3C-ICM-SRCW run: its event file holds the paper's eight Fig. 7-8 metrics (SB3's tags),
every SRCW hyperparameter, the ICM's and the rewards' curves, the slot distance; an SRCW change reaches
the live workers (they report the learning rate they applied) and is logged with its reason."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest
import torch.multiprocessing as mp
from test_a3c import point_env  # type: ignore[import-not-found]  # tests/agents is on sys.path

from agents.rl import tensorboard as tb
from agents.rl.a3c.args import Args
from agents.rl.a3c.learner import Learner
from agents.rl.srcw import NAMES, TABLE_1, SRCWThresholds, make_srcw


@pytest.mark.process
def test_a_short_a3c_run_logs_every_fig_7_8_metric_and_srcw_changes_reach_the_workers(tmp_path: Path) -> None:
    # grad_spike 0: every episode after the first window counts as "unstable", so rule 3 halves the
    # curiosity learning rate at each episode down to Table 1's floor
    th = SRCWThresholds(window=2, grad_spike=0.0)
    # no step budget: the run stops once SRCW has changed the curiosity rate and ten more updates
    # have been applied (every one begun after the change reads it), however the scheduler shared
    # the two cores between the workers and the parent that runs SRCW
    args = Args(mode="a3c-icm-srcw", workers=2, t_max=5, total_env_steps=10**9, max_seconds=600.0,
                run_dir=str(tmp_path), tensorboard=True, hidden=(16,), seed=3, srcw_thresholds=th)
    start = make_srcw("paper", 3, th)
    assert start is not None
    learner = Learner(args, point_env)

    def stop_once_a_change_was_applied() -> None:
        mark = None
        while not learner.g.stop.is_set():
            changed = any(c["name"] == "curiosity_learning_rate" for c in learner.result.srcw_changes)
            if mark is None and changed:
                mark = learner.g.policy_opt.steps
            if mark is not None and learner.g.policy_opt.steps >= mark + 10:
                learner.g.stop.set()
            time.sleep(0.05)

    watcher = threading.Thread(target=stop_once_a_change_was_applied, daemon=True)
    watcher.start()
    result = learner.run()
    watcher.join(timeout=30)
    assert mp.active_children() == []
    scalars = tb.read_scalars(tmp_path / "tb")

    for tag in tb.PAPER_METRICS:
        assert scalars.get(tag), f"{tag} not logged"
    for name in NAMES:
        assert scalars.get(tb.srcw_tag(name)), name
    for tag in (tb.FORWARD_LOSS, tb.INVERSE_LOSS, tb.INTRINSIC_REWARD, tb.EXTRINSIC_REWARD,
                tb.SLOT_DISTANCE_M, tb.GRAD_NORM, "srcw/reward_change", "srcw/curiosity_ratio"):
        assert scalars.get(tag), tag
    # the learning rate is the one applied to the actor; each group's own rate is logged beside it
    # (event files hold float32: compared to 1e-6)
    assert all(v == pytest.approx(args.learning_rate * args.actor_lr_scale, rel=1e-6)
               for _, v in scalars[tb.LEARNING_RATE])
    critic = scalars[tb.learning_rate_tag("critic")]
    assert all(v == pytest.approx(args.learning_rate, rel=1e-6) for _, v in critic)
    fps = [v for _, v in scalars[tb.FPS]]
    assert min(fps) >= 0 and fps[-1] > 0  # SB3's: steps since the first update over the time since
    # one action dimension: SB3's entropy loss is minus the entropy, update by update
    assert sorted(-v for _, v in scalars[tb.ENTROPY_LOSS]) == pytest.approx(
        sorted(v for _, v in scalars[tb.ENTROPY]), rel=1e-5)
    # every hyperparameter logged stays inside Table 1, and starts at the paper preset's draw
    for name in NAMES[:-1]:
        lo, hi = getattr(TABLE_1, name)
        assert all(lo * (1 - 1e-6) <= v <= hi * (1 + 1e-6) for _, v in scalars[tb.srcw_tag(name)]), name
    assert scalars[tb.srcw_tag("rollout_length")][0][1] == start.current.rollout_length

    changes = [c for c in result.srcw_changes if c["name"] == "curiosity_learning_rate"]
    assert changes and all(c["reason"].startswith("rule 3: training unstable") for c in changes)
    applied = [v for _, v in scalars[tb.learning_rate_tag("curiosity")]]

    def was_applied(rate: float) -> bool:
        return any(v == pytest.approx(rate, rel=1e-6) for v in applied)

    # the workers updated the ICM's encoder at rates SRCW set during the run, not only the start value
    assert any(was_applied(c["new"]) for c in changes)
    assert was_applied(start.current.curiosity_learning_rate)
    assert result.hyper.curiosity_learning_rate < start.current.curiosity_learning_rate
    assert result.hyper.gradient_clipping_norm > start.current.gradient_clipping_norm or \
        start.current.gradient_clipping_norm == 40.0
