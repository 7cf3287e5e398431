"""The shipped tracker policies: the from-scratch A3C one that ``testbed up`` flies, and the
behaviour-cloned one kept beside it, each with a card that says how it was made; the from-scratch
one joins its slot on an evaluation course it never trained on."""

from __future__ import annotations

import json

from agents.policies import POLICY_DIR
from agents.rl.a3c.envs import SwarmSpec
from agents.rl.a3c.policy_files import load_tracker_policy
from agents.rl.recipes.trackers import EVAL_SEED_BASE, evaluate, shipped_policy


def test_the_shipped_tracker_policy_was_trained_from_scratch_and_its_card_says_how() -> None:
    card = json.loads(shipped_policy().with_suffix(".json").read_text())
    assert "--from-scratch" in card["command"] and "warm_start" not in card
    assert "--warm-start" not in card["command"]
    assert {"seed", "machine", "evaluation", "training", "a3c_args"} <= set(card)
    assert card["a3c_args"]["action_bound_coef"] > 0.0
    assert card["evaluation"]["seeds"][0] >= EVAL_SEED_BASE  # never a training seed
    assert shipped_policy().stat().st_size < 1_000_000


def test_the_behaviour_cloned_tracker_stays_available_and_is_labelled_so() -> None:
    path = POLICY_DIR / "tracker_bc_a3c.pt"
    card = json.loads(path.with_suffix(".json").read_text())
    assert "warm_start" in card and "behaviour-cloned" in card["what"]
    load_tracker_policy(path)  # loads and checks its format


def test_the_shipped_tracker_policy_joins_and_holds_its_slot_on_an_unseen_course() -> None:
    spec = SwarmSpec(n_trackers=2, target_policy=str(POLICY_DIR / "target_a2c.pt"), episode_s=120.0)
    seed = EVAL_SEED_BASE + 7  # not one of the card's evaluation seeds either
    result = evaluate(spec, load_tracker_policy(shipped_policy()), [seed])
    assert result["trackers_terminated"] == 0
    assert result["joined"] == "2/2"  # both trackers came within 50 m of their slots
    assert result["steady_time_within_150m_frac"] >= 0.9  # and stayed with the target after 30 s
