"""The start-offset curriculum (pure): when it widens, by how much, and what it refuses."""

from __future__ import annotations

import pytest

from agents.envs.curriculum import CurriculumConfig, OffsetCurriculum


def test_widens_after_a_window_of_successes_and_stops_at_the_final_offset() -> None:
    cur = OffsetCurriculum(CurriculumConfig(start_m=30.0, final_m=100.0, step_m=30.0, window=4,
                                            promote_rate=0.75))
    assert cur.offset_m == 30.0
    assert [cur.record(s) for s in (True, False, True)] == [False, False, False]  # window not full
    assert cur.record(True)  # 3 of 4
    assert cur.offset_m == 60.0 and cur.promotions == 1
    # the window starts afresh: three more successes are not enough
    assert not any(cur.record(True) for _ in range(3))
    assert cur.record(True) and cur.offset_m == 90.0
    assert [cur.record(True) for _ in range(4)][-1] and cur.offset_m == 100.0  # capped, not 120
    assert not any(cur.record(True) for _ in range(8))
    assert cur.offset_m == 100.0 and cur.promotions == 3


def test_failures_hold_the_offset_and_it_never_shrinks() -> None:
    cur = OffsetCurriculum(CurriculumConfig(window=4, promote_rate=0.75))
    for _ in range(20):
        cur.record(False)
    assert cur.offset_m == CurriculumConfig().start_m and cur.promotions == 0
    # a sliding window: the third success after the failures makes 3 of the last 4
    got = [cur.record(s) for s in (True, True, True)]
    assert got == [False, False, True]


def test_episode_success_is_a_fraction_of_tracker_steps() -> None:
    cur = OffsetCurriculum(CurriculumConfig(success_frac=0.8))
    assert cur.episode_succeeded(80, 100)
    assert not cur.episode_succeeded(79, 100)
    assert not cur.episode_succeeded(0, 0)


@pytest.mark.parametrize("kw", [{"start_m": 0.0}, {"start_m": 300.0, "final_m": 240.0}, {"step_m": 0.0},
                                {"window": 0}, {"promote_rate": 1.5}, {"success_frac": 0.0}])
def test_bad_config_is_refused(kw: dict[str, float]) -> None:
    with pytest.raises(ValueError, match="curriculum"):
        CurriculumConfig(**kw)  # type: ignore[arg-type]
