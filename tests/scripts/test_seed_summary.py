"""Seeds of one recipe side by side: per-seed rows from the cards, the t-interval, refusals."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.scripts.script_module import load_script

ss = load_script("seed_summary")

LAW = {"mean_slot_distance_m": 34.9, "time_within_150m_frac": 0.918, "steady_mean_slot_distance_m": 12.3,
       "median_join_time_s": 18.0}


def _card(tmp_path: Path, seed: int, mean_m: float, steady_m: float, courses: list[int]) -> Path:
    policy = {"mean_slot_distance_m": mean_m, "time_within_150m_frac": 0.927,
              "steady_mean_slot_distance_m": steady_m, "median_join_time_s": 14.5}
    path = tmp_path / f"s{seed}" / "tracker_a3c.json"
    path.parent.mkdir()
    block = {"a3c_policy": policy, "scripted_guidance": LAW}
    path.write_text(json.dumps({"seed": seed, "evaluation": {"seeds": courses, **block},
                                "evaluation_more": {"more": block}}))
    return path


def test_three_seeds_give_their_mean_and_t_interval(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    cards = [_card(tmp_path, s, m, st, [900000, 900001])
             for s, m, st in ((2, 26.6, 7.3), (1, 27.4, 8.0), (3, 27.5, 8.0))]
    assert ss.main([str(c) for c in cards]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0] == "courses: [900000, 900001]"
    assert lines[4].startswith(f"| 2 | {cards[0]} | 26.6 | 92.7 | 7.3 | 14.5 |")
    # mean 27.17, sd 0.493, t(0.975, 2) = 4.303: half-width 1.225
    assert lines[7] == ("| mean (95 % t-interval), 3 seeds | | 27.2 (25.9-28.4) | 92.7 (92.7-92.7) | "
                        "7.8 (6.8-8.8) | 14.5 (14.5-14.5) |")
    assert lines[8] == f"| scripted law | {cards[0]} | 34.9 | 91.8 | 12.3 | 18.0 |"
    assert ss.main([str(c) for c in cards] + ["--more", "more"]) == 0
    assert "courses: more" in capsys.readouterr().out


def test_the_quantile_is_students_not_the_normals() -> None:
    assert ss.t_975(2) == pytest.approx(4.303) and ss.t_975(20) == pytest.approx(2.086)
    assert ss.t_975(100) > 1.96
    with pytest.raises(ValueError, match="at least 2 seeds"):
        ss.t_975(0)


def test_cards_on_other_courses_or_without_an_evaluation_are_refused(tmp_path: Path) -> None:
    a = _card(tmp_path, 1, 27.0, 8.0, [900000])
    b = _card(tmp_path, 2, 27.0, 8.0, [901000])
    with pytest.raises(SystemExit, match="s2/tracker_a3c.json: evaluated on \\[901000\\]"):
        ss.main([str(a), str(b)])
    bare = tmp_path / "bare.json"
    bare.write_text(json.dumps({"seed": 4}))
    with pytest.raises(SystemExit, match="bare.json: no evaluation with"):
        ss.main([str(a), str(bare)])
    with pytest.raises(SystemExit, match="no evaluation_more.other"):
        ss.main([str(a), "--more", "other"])
    broken = tmp_path / "broken.json"
    broken.write_text("{")
    with pytest.raises(SystemExit, match="broken.json: not a readable policy card"):
        ss.main([str(broken)])
