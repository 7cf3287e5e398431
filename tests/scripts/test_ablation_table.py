"""The one-change-at-a-time table: rows, labels from the recorded command, the test against the baseline."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.scripts.script_module import load_script

load_script("delayed_reward_experiment")  # the table's statistics
abl = load_script("ablation_table")


def _runs(steps: list[int | None], best: list[float]) -> list[dict[str, object]]:
    return [{"reward_mode": "dense", "variant": "a3c", "seed": i + 1, "steps_to_threshold": s,
             "best_smoothed_distance_m": b} for i, (s, b) in enumerate(zip(steps, best, strict=True))]


def test_each_change_is_a_row_tested_against_the_baseline(tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    base = tmp_path / "base.json"
    base.write_text(json.dumps({"runs": _runs([200_000, 210_000, 190_000], [90.0, 95.0, 80.0])}))
    slow = tmp_path / "gae_lambda=1.0" / "results.json"
    slow.parent.mkdir()
    slow.write_text(json.dumps({"meta": {"cli": {"set": [["gae_lambda", 1.0]], "episode_s": 60.0}},
                                "runs": _runs([None, None, None], [300.0, 310.0, 290.0])}))
    other = tmp_path / "other" / "results.json"
    other.parent.mkdir()
    other.write_text(json.dumps({"runs": [{**_runs([1], [1.0])[0], "variant": "a3c-icm"}]}))
    assert abl.main([str(slow), str(other), "--baseline", str(base)]) == 0
    out, err = capsys.readouterr()
    lines = out.strip().splitlines()
    assert lines[2].startswith("| baseline | (none) | 1, 2, 3 | 3/3 | 200,000 |")
    # 3 runs that never reach against 3 that all do: the exact two-sided p is 2 / C(6, 3) = 0.1
    assert lines[3] == ("| gae_lambda=1.0 | gae_lambda=1.0, episode_s=60 | 1, 2, 3 | 0/3 | not reached | "
                        "not reached, not reached, not reached | 300, 310, 290 | 0.100 / 0.100 |")
    assert len(lines) == 4 and "other/results.json: no runs of dense a3c" in err
    with pytest.raises(SystemExit):
        abl.main([str(tmp_path / "missing.json"), "--baseline", str(base)])


def test_a_change_run_in_chunks_is_pooled_into_one_row(tmp_path: Path) -> None:
    exp = abl.exp
    base = tmp_path / "base.json"
    base.write_text(json.dumps({"runs": _runs([200_000, 210_000, 190_000], [90.0, 95.0, 80.0])}))
    chunks = []
    for seeds in ([1], [2, 3]):
        f = tmp_path / f"chunk{seeds[0]}" / "obs_norm_off" / "results.json"
        f.parent.mkdir(parents=True)
        cli = vars(exp.parse(["--set", "freeze_obs_norm=true", "--seeds", *map(str, seeds)]))
        runs = [{**r, "run_dir": f"r{r['seed']}", "episode_steps": [1, 2, 3],
                 "episode_slot_distance_m": [900.0, 100.0, 100.0], "env_steps": 3, "env_steps_per_s": 1.0}
                for r in _runs([100_000] * 3, [50.0] * 3) if r["seed"] in seeds]
        f.write_text(json.dumps({"meta": {"cli": cli}, "runs": runs}))
        chunks.append(str(f))
    pooled = tmp_path / "pooled" / "obs_norm_off"
    assert exp.main(["--report", *chunks, "--pool-seeds", "--modes", "dense", "--variants", "a3c",
                     "--out", str(pooled), "--bootstrap", "50"]) == 0
    line = abl.table(base, [pooled / "results.json"], "dense", "a3c").splitlines()[3]
    assert line.startswith("| obs_norm_off | freeze_obs_norm=True | 1, 2, 3 | 3/3 | 100,000 |")
