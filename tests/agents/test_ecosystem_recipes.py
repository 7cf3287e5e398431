"""The README's recipes for other RL tools, run exactly as printed there (only shorter).

Each Python block of the README section "Using the environments with other RL tools" runs as its
own script in a fresh interpreter, with ``total_timesteps`` cut to a few hundred steps: SB3 PPO on
``testbed/Target-v0``, and PPO on the swarm through SuperSuit (which pickles the env into its
vector). The saved models must load and act in the environments' action space. Needs the
``ecosystem`` extra (stable-baselines3, supersuit).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from stable_baselines3 import PPO

ROOT = Path(__file__).resolve().parents[2]
SECTION = "## Using the environments with other RL tools"
FULL_RUN = "total_timesteps=100_000"


def recipes() -> list[str]:
    """The section's Python code blocks, in order."""
    text = (ROOT / "README.md").read_text()
    start = text.index(SECTION)
    end = text.find("\n## ", start + len(SECTION))
    return re.findall(r"```python\n(.*?)```", text[start:end], flags=re.S)


def run_recipe(code: str, steps: int, cwd: Path) -> str:
    assert code.count(FULL_RUN) == 1, "the recipe's learn() call changed; update this test"
    script = cwd / "recipe.py"
    script.write_text(code.replace(FULL_RUN, f"total_timesteps={steps}"))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, str(script)], cwd=cwd, env=env, capture_output=True, text=True,
                         timeout=280)
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout


def test_readme_has_both_recipes() -> None:
    codes = recipes()
    assert len(codes) == 2
    assert 'gymnasium.make("testbed/Target-v0")' in codes[0]
    assert "pettingzoo_env_to_vec_env_v1" in codes[1] and 'base_class="stable_baselines3"' in codes[1]


@pytest.mark.process
@pytest.mark.slow
def test_sb3_ppo_on_target_v0_recipe(tmp_path: Path) -> None:
    stdout = run_recipe(recipes()[0], 512, tmp_path)
    assert re.search(r"total_timesteps\s*\|\s*512\b", stdout), stdout[-2000:]
    model = PPO.load(tmp_path / "ppo_target.zip", device="cpu")
    assert model.observation_space.shape == (18,)
    action, _ = model.predict(np.zeros(18, np.float32), deterministic=True)
    assert action.shape == (4,) and model.action_space.contains(action.astype(np.float32))


@pytest.mark.process
@pytest.mark.slow
def test_sb3_ppo_on_the_swarm_through_supersuit_recipe(tmp_path: Path) -> None:
    # 2 swarms x 2 trackers = 4 vector slots; 128 steps each is one rollout and one update.
    stdout = run_recipe(recipes()[1], 512, tmp_path)
    assert re.search(r"total_timesteps\s*\|\s*512\b", stdout), stdout[-2000:]
    model = PPO.load(tmp_path / "ppo_swarm.zip", device="cpu")
    obs_size = model.observation_space.shape[0]
    assert obs_size > 18  # the tracker observation (own, target, slot, padded neighbours)
    action, _ = model.predict(np.zeros((4, obs_size), np.float32), deterministic=True)
    assert action.shape == (4, 4)
