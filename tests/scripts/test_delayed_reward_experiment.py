"""The delayed-reward experiment's statistics (pure): scores, censoring, bootstrap, Mann-Whitney; and its
report over pooled results files."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from tests.scripts.script_module import load_script

exp = load_script("delayed_reward_experiment")


def test_steps_to_threshold_uses_the_trailing_mean() -> None:
    steps = [100, 200, 300, 400, 500]
    dist = [400.0, 200.0, 120.0, 100.0, 90.0]
    # trailing means of 3: 240, 140 (at 400 steps) -> first <= 150 at 400
    assert exp.steps_to_threshold(steps, dist, 150.0, 3) == 400
    assert exp.steps_to_threshold(steps, dist, 50.0, 3) is None
    assert exp.best_smoothed(dist, 3) == pytest.approx((120 + 100 + 90) / 3)


def test_bootstrap_median_of_censored_scores() -> None:
    med, lo, hi = exp.bootstrap_median([100, 200, 300, 400, 500], resamples=4000)
    assert med == 300.0 and 100.0 <= lo < med < hi <= 500.0
    # two of five censored: the median is still the third-fastest, the upper bound unbounded
    med, lo, hi = exp.bootstrap_median([100, 200, 300, None, None], resamples=4000)
    assert med == 300.0 and lo >= 100.0 and math.isinf(hi)
    # most censored: the median itself is "not reached"
    med, _, _ = exp.bootstrap_median([100, None, None], resamples=100)
    assert math.isinf(med)
    # even count: the mean of the middle two, or inf if one of them is censored
    assert exp.bootstrap_median([100, 300], resamples=10)[0] == 200.0
    assert math.isinf(exp.bootstrap_median([100, None], resamples=10)[0])


def test_mann_whitney_exact_p_values() -> None:
    # complete separation, 5 vs 5: two of C(10, 5) = 252 assignments are as extreme
    u, p = exp.mann_whitney([1, 2, 3, 4, 5], [6, 7, 8, 9, 10])
    assert u == 25.0 and p == pytest.approx(2 / 252)
    # censored runs lose to every run that reached the threshold, and tie with each other
    u, p = exp.mann_whitney([1000, 2000, 3000], [None, None, None])
    assert u == 9.0 and p == pytest.approx(2 / 20)
    u, p = exp.mann_whitney([None, None], [None, None])
    assert u == 2.0 and p == 1.0
    # identical groups: no evidence
    _, p = exp.mann_whitney([1, 2, 3], [1, 2, 3])
    assert p == 1.0


def test_mann_whitney_refuses_an_empty_group() -> None:
    with pytest.raises(ValueError, match="both groups"):
        exp.mann_whitney([], [1])


def test_a_delay_that_does_not_delay_is_refused_before_any_run(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        exp.parse(["--modes", "delayed", "--delay-steps", "10"])
    assert "longer than the rollout" in capsys.readouterr().err
    cli = exp.parse(["--modes", "dense", "--delay-steps", "10"])  # no delayed mode: nothing to check
    assert cli.modes == ["dense"] and cli.variants == list(exp.VARIANTS) and cli.seeds == [1, 2, 3, 4, 5]


def _run(mode: str, variant: str, seed: int, steps: int | None, best: float) -> dict[str, object]:
    return {"reward_mode": mode, "variant": variant, "seed": seed, "steps_to_threshold": steps,
            "best_smoothed_distance_m": best, "env_steps": 1000, "env_steps_per_s": 500.0}


def test_summary_tests_both_the_steps_and_the_closest_approach() -> None:
    # nobody reaches the threshold, but SRCW comes closer in every seed: only the second test sees it
    runs = [_run("delayed", "a3c", s, None, 400.0 + s) for s in range(1, 6)]
    runs += [_run("delayed", "a3c-icm-srcw", s, None, 200.0 + s) for s in range(1, 6)]
    cli = exp.parse(["--modes", "delayed", "--variants", "a3c", "a3c-icm-srcw", "--bootstrap", "200"])
    t = exp.summary(runs, cli)["tests"]["delayed"]
    assert t["p_two_sided"] == 1.0 and t["u_srcw_faster"] == 12.5
    assert t["u_srcw_closer"] == 25.0 and t["p_closer_two_sided"] == pytest.approx(2 / 252)
    table = exp.table(exp.summary(runs, cli), cli)
    assert "| delayed | 12.5 of 25 | 5 vs 5 | 1.000 | 25 of 25 | 0.008 |" in table


def _full(mode: str, variant: str, seed: int, best: float) -> dict[str, object]:
    return {**_run(mode, variant, seed, None, best), "run_dir": f"runs/{mode}-{variant}-s{seed}",
            "episode_steps": [100, 200, 300], "episode_slot_distance_m": [900.0, best, best]}


def test_report_pools_results_files_a_later_cell_replacing_an_earlier_one_and_trains_nothing(
        tmp_path: Path) -> None:
    first, second = tmp_path / "a.json", tmp_path / "b.json"
    first.write_text(json.dumps({"runs": [_full("delayed", "a3c", 1, 300.0),
                                          _full("delayed", "a3c-icm-srcw", 1, 500.0),
                                          _full("delayed", "a3c-icm-srcw", 2, 510.0),
                                          _full("dense", "a3c", 1, 90.0)]}))
    # e.g. a variant run again with another setting: the later file's cell replaces the earlier one whole
    second.write_text(json.dumps({"runs": [_full("delayed", "a3c-icm-srcw", 1, 250.0)]}))
    out = tmp_path / "report"
    assert exp.main(["--report", str(first), str(second), "--modes", "delayed", "--out", str(out),
                     "--bootstrap", "100"]) == 0
    doc = json.loads((out / "results.json").read_text())
    assert [(r["reward_mode"], r["variant"], r["best_smoothed_distance_m"]) for r in doc["runs"]] == [
        ("delayed", "a3c", 300.0), ("delayed", "a3c-icm-srcw", 250.0)]  # the dense run is left out
    assert doc["meta"]["pooled"] == [str(first), str(second)]
    assert (out / "learning_curves.png").stat().st_size > 0
    assert exp.main(["--report", str(second), "--modes", "dense", "--out", str(out)]) == 2  # none to report


def _results(path: Path, runs: list[dict[str, object]], *argv: str) -> Path:
    """A results file as a training command with these options would have recorded it."""
    path.write_text(json.dumps({"meta": {"cli": vars(exp.parse(list(argv)))}, "runs": runs}))
    return path


def test_pool_seeds_joins_one_configuration_run_in_chunks_and_refuses_different_settings(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    first = _results(tmp_path / "a.json", [_full("dense", "a3c", 1, 90.0), _full("dense", "a3c", 2, 95.0),
                                           _full("dense", "a3c-icm-srcw", 1, 130.0)], "--seeds", "1", "2")
    later = _results(tmp_path / "b.json", [_full("dense", "a3c-icm-srcw", 2, 200.0),
                                           _full("dense", "a3c-icm-srcw", 1, 140.0)], "--seeds", "2")
    out = tmp_path / "report"
    assert exp.main(["--report", str(first), str(later), "--pool-seeds", "--modes", "dense",
                     "--out", str(out), "--bootstrap", "100"]) == 0
    doc = json.loads((out / "results.json").read_text())
    assert [(r["variant"], r["seed"], r["best_smoothed_distance_m"]) for r in doc["runs"]] == [
        ("a3c", 1, 90.0), ("a3c", 2, 95.0), ("a3c-icm-srcw", 1, 140.0), ("a3c-icm-srcw", 2, 200.0)]
    assert doc["meta"]["settings"]["budget_steps"] == 10**9
    # the pooled report can be pooled again: its settings travel with it
    assert exp.main(["--report", str(out / "results.json"), str(first), "--pool-seeds", "--modes", "dense",
                     "--out", str(tmp_path / "again"), "--bootstrap", "100"]) == 0
    # runs of another setting (here the bounded noise) are not seeds of the same cell
    bounded = _results(tmp_path / "c.json", [_full("dense", "a3c-icm-srcw", 3, 120.0)],
                       "--log-std-max", "-0.5")
    assert exp.main(["--report", str(first), str(bounded), "--pool-seeds", "--modes", "dense",
                     "--out", str(tmp_path / "no")]) == 2
    err = capsys.readouterr().err
    assert "different settings" in err and "log_std_max -0.5 vs None" in err
    with pytest.raises(SystemExit):
        exp.parse(["--pool-seeds"])  # nothing to pool without --report


def test_set_changes_one_learner_setting_typed_and_refuses_what_it_cannot_set(
        capsys: pytest.CaptureFixture[str]) -> None:
    from agents.rl.a3c import Args

    cli = exp.parse(["--modes", "dense", "--set", "gae_lambda=1", "--set", "t_max=20",
                     "--set", "return_normalization=false", "--set", "hyper.entropy_coefficient=0.01",
                     "--set", "log_std_max=none"])
    assert cli.set == [("gae_lambda", 1.0), ("t_max", 20), ("return_normalization", False),
                       ("hyper.entropy_coefficient", 0.01), ("log_std_max", None)]
    base = Args(return_normalization=True, t_max=32, gae_lambda=0.95, log_std_max=-0.5)
    args = exp.with_overrides(base, cli.set)
    assert (args.gae_lambda, args.t_max, args.return_normalization, args.log_std_max) == (
        1.0, 20, False, None)
    assert isinstance(args.t_max, int) and args.hyper.entropy_coefficient == 0.01
    assert args.hyper.gradient_clipping_norm == base.hyper.gradient_clipping_norm  # the rest kept
    assert exp.with_overrides(base, []) is base
    for bad, says in [("gae_lambda", "FIELD=VALUE"), ("seed=3", "not a field"), ("nonsense=1", "not a field"),
                      ("hyper.nonsense=1", "no field"), ("t_max=abc", "a number"), ("t_max=0", "t_max"),
                      ("return_normalization=2", "true or false"), ("gae_lambda=nan", "finite"),
                      ("learning_rate=none", "none")]:
        with pytest.raises(SystemExit):
            exp.parse(["--modes", "dense", "--set", bad])
        assert says in capsys.readouterr().err, bad


def test_a_rollout_set_longer_than_the_delay_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        exp.parse(["--modes", "delayed", "--delay-steps", "60", "--set", "t_max=64"])
    assert "longer than the rollout" in capsys.readouterr().err
    cli = exp.parse(["--modes", "delayed", "--delay-steps", "60", "--set", "t_max=40"])
    assert cli.set == [("t_max", 40)]
