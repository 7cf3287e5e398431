"""``testbed.run.evaluate`` without click: options, pilot choice, metrics, and real lockstep episodes
flown by policy files (untrained networks saved in the real formats, so the loading and the
observation wiring are exercised end to end)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from agents.envs.slot_metrics import STEADY_FROM_S, SlotTrace, formation_metrics, slot_stats
from testbed.run import evaluate as ev


def test_seeds_are_distinct_per_seed_set_and_far_from_training_seeds() -> None:
    a = ev.EvalOptions(episodes=3, seed=0).seeds()
    b = ev.EvalOptions(episodes=3, seed=1).seeds()
    assert len(set(a)) == 3 and not set(a) & set(b)
    # training runs seed their courses with small integers (seed + 1000 * env, seed * 1000 + worker)
    assert min(a + b) >= ev.EVAL_SEED_BASE > 100_000


@pytest.mark.parametrize(("kwargs", "word"), [
    ({"episodes": 0}, "episodes"), ({"trackers": 9}, "trackers"), ({"duration_s": 0.0}, "duration"),
    ({"duration_s": math.inf}, "duration"), ({"reward_mode": "shaped"}, "reward mode"),
    ({"seed": -1}, "seed"),
])
def test_bad_options_name_what_is_wrong(kwargs: dict[str, object], word: str) -> None:
    with pytest.raises(ev.EvalError, match=word):
        ev.EvalOptions(**kwargs)  # type: ignore[arg-type]


def test_pilot_choice(tmp_path: Path) -> None:
    shipped = tmp_path / "shipped.pt"
    none = ev.choose_pilot("trackers", "auto", shipped, "a3c", "FormationGuidance")
    assert none.kind == "scripted" and "no shipped policy" in none.reason and none.path is None
    shipped.write_bytes(b"x")
    auto = ev.choose_pilot("trackers", "auto", shipped, "a3c", "FormationGuidance")
    assert auto.kind == "a3c" and auto.path == shipped and "shipped" in auto.reason
    forced = ev.choose_pilot("trackers", "scripted", shipped, "a3c", "FormationGuidance")
    assert forced.kind == "scripted" and forced.path is None
    with pytest.raises(ev.EvalError, match="nope.pt: no such file"):
        ev.choose_pilot("target", str(tmp_path / "nope.pt"), shipped, "a2c", "Autopilot")


def _trace(*samples: tuple[float, float]) -> SlotTrace:
    tr = SlotTrace()
    for t, d in samples:
        tr.add(t, d)
    return tr


def test_slot_stats_and_pooling() -> None:
    stats = slot_stats([100.0, 200.0, 140.0, 160.0])
    assert stats["mean_slot_distance_m"] == pytest.approx(150.0)
    assert stats["time_within_150m_frac"] == pytest.approx(0.5)
    assert stats["p95_slot_distance_m"] == pytest.approx(np.percentile([100, 200, 140, 160], 95))
    assert slot_stats([])["mean_slot_distance_m"] is None
    a = ev.TrackerTally("a", [_trace((0.1, 10.0), (0.2, 20.0))], [1.0, 3.0], 0)
    b = ev.TrackerTally("b", [_trace((0.1, 300.0))], [-2.0], 1)
    pooled = ev.overall_doc([a, b])
    assert pooled["samples"] == 3 and pooled["mean_slot_distance_m"] == pytest.approx(110.0)
    assert pooled["mean_episode_reward"] == pytest.approx(2.0 / 3.0)
    assert pooled["episodes_terminated"] == 1
    assert ev.tally_doc(a)["mean_episode_reward"] == pytest.approx(2.0)


def test_steady_state_and_join_time_split_an_episode_at_30_s_and_at_50_m() -> None:
    # joins at 12 s (first sample within 50 m), then holds 20 m off from 30 s on
    joins = _trace((0.0, 240.0), (12.0, 50.0), (20.0, 80.0), (STEADY_FROM_S, 20.0), (60.0, 20.0))
    never = _trace((0.0, 240.0), (STEADY_FROM_S, 300.0))
    m = formation_metrics([joins, never])
    assert m["samples"] == 7 and m["mean_slot_distance_m"] == pytest.approx(950.0 / 7)
    assert m["steady_state"]["samples"] == 3
    assert m["steady_state"]["mean_slot_distance_m"] == pytest.approx(340.0 / 3)
    assert m["join"] == {"within_m": 50.0, "traces": 2, "joined": 1, "median_join_time_s": 12.0,
                         "max_join_time_s": 12.0}
    assert formation_metrics([never])["join"]["median_join_time_s"] is None
    assert formation_metrics([])["steady_state"]["mean_slot_distance_m"] is None


def _untrained_policies(tmp_path: Path) -> tuple[Path, Path]:
    """A tracker policy (``agents.rl.a3c.save_tracker_policy`` format) and a target policy
    (``agents.policies`` format)."""
    import torch

    from agents.envs.observations import TARGET_OBS_SIZE, tracker_observation_size
    from agents.policies import save_policy
    from agents.rl.a3c import save_tracker_policy
    from agents.rl.networks import ActorCritic, NetworkConfig

    torch.manual_seed(0)
    tracker = ActorCritic(NetworkConfig(tracker_observation_size(8), 4, (16, 16)))
    target = ActorCritic(NetworkConfig(TARGET_OBS_SIZE, 4, (16, 16)))
    with torch.no_grad():  # near-neutral commands: the untrained aircraft stay in the air for a few seconds
        for net in (tracker, target):
            for p in net.actor.parameters():
                p.mul_(0.01)
    return (save_tracker_policy(tmp_path / "tracker.pt", tracker, {"what": "test"}),
            save_policy(tmp_path / "target.pt", target))


def test_policy_files_fly_a_real_episode(tmp_path: Path) -> None:
    tracker_path, target_path = _untrained_policies(tmp_path)
    opts = ev.EvalOptions(episodes=1, duration_s=4.0, trackers=2, tracker_policy=str(tracker_path),
                          target_policy=str(target_path), reward_mode="sparse")
    steps: list[int] = []
    said: list[str] = []
    result = ev.evaluate(opts, on_step=lambda: steps.append(1), say=said.append)
    assert result["pilots"]["trackers"]["kind"] == "a3c"
    assert result["pilots"]["target"]["kind"] == "a2c"
    assert any(str(tracker_path) in line for line in said) and any(str(target_path) in line for line in said)
    assert len(steps) == ev.steps_per_episode(4.0, result["config"]["decision_dt_s"]) == 40
    assert [t["tracker"] for t in result["trackers"]] == ["tracker_0", "tracker_1"]
    for row in [*result["trackers"], result["overall"]]:
        assert row["samples"] > 0
        assert math.isfinite(row["mean_slot_distance_m"]) and row["mean_slot_distance_m"] > 0.0
        assert row["p95_slot_distance_m"] >= row["mean_slot_distance_m"] * 0.5
        assert 0.0 <= row["time_within_150m_frac"] <= 1.0
        assert math.isfinite(row["mean_episode_reward"])
    assert "tracker_0" in ev.format_table(result)


def test_a_policy_for_other_observations_is_refused_in_one_line(tmp_path: Path) -> None:
    import torch

    from agents.rl.a3c import save_tracker_policy
    from agents.rl.networks import ActorCritic, NetworkConfig

    torch.manual_seed(0)
    path = save_tracker_policy(tmp_path / "small.pt", ActorCritic(NetworkConfig(5, 4, (8,))), {})
    opts = ev.EvalOptions(episodes=1, duration_s=1.0, tracker_policy=str(path), target_policy="scripted")
    with pytest.raises(ev.EvalError, match="does not fit") as info:
        ev.evaluate(opts)
    assert "\n" not in str(info.value)


def test_a_file_that_is_no_policy_is_refused(tmp_path: Path) -> None:
    junk = tmp_path / "junk.pt"
    junk.write_text("not a policy")
    with pytest.raises(ev.EvalError, match="junk.pt cannot be loaded"):
        ev.load_target(ev.target_pilot(str(junk)))
    with pytest.raises(ev.EvalError, match="junk.pt cannot be loaded"):
        ev.load_tracker(ev.tracker_pilot(str(junk)))
