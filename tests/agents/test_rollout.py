"""Rollout maths against hand-computed values (in the style of SB3's tests/test_gae.py).

Every expected number below was worked out by hand from the definitions in agents/rl/rollout.py:
delta[t] = r[t] + gamma * V(s_{t+1}) * (1 - terminated[t]) - V(s_t), A[t] = delta[t] + gamma*lam*A[t+1]
within an episode. The shared fixture: rewards 1, 2, 3; values 0.5, 1, 1.5; V(obs[T]) = 2;
gamma = lam = 0.5, so gamma*lam = 0.25.
"""

from __future__ import annotations

import numpy as np
import pytest

from agents.rl.rollout import RolloutStorage, compute_gae, n_step_returns

R = [[1.0], [2.0], [3.0]]
V = [[0.5], [1.0], [1.5]]
LAST = [2.0]
F = [[False], [False], [False]]


def col(*xs: float) -> np.ndarray:
    return np.array(xs, dtype=np.float32)[:, None]


def flags(*idx: int) -> list[list[bool]]:
    return [[i in idx] for i in range(3)]


def gae(terminated: list[list[bool]] = F, truncated: list[list[bool]] = F,
        final: list[list[float]] | None = None, last: list[float] = LAST) -> tuple[np.ndarray, np.ndarray]:
    return compute_gae(R, V, terminated, truncated, last, gamma=0.5, gae_lambda=0.5, final_values=final)


def test_gae_no_episode_end() -> None:
    # deltas: 1 + .5*1 - .5 = 1.0; 2 + .5*1.5 - 1 = 1.75; 3 + .5*2 - 1.5 = 2.5
    adv, ret = gae()
    np.testing.assert_allclose(adv, col(1.59375, 2.375, 2.5))
    np.testing.assert_allclose(ret, col(2.09375, 3.375, 4.0))


def test_gae_terminal_in_the_middle_is_worth_zero_and_cuts_the_chain() -> None:
    # delta1 = 2 + 0 - 1 = 1; A1 = 1 (nothing from t2); A0 = 1 + .25*1
    adv, _ = gae(terminated=flags(1))
    np.testing.assert_allclose(adv, col(1.25, 1.0, 2.5))


def test_gae_truncation_bootstraps_from_the_final_observation() -> None:
    # V(final_obs) = 4: delta1 = 2 + .5*4 - 1 = 3; chain still cut; A0 = 1 + .25*3
    final = [[99.0], [4.0], [99.0]]  # rows that are not truncated must be ignored
    adv, ret = gae(truncated=flags(1), final=final)
    np.testing.assert_allclose(adv, col(1.75, 3.0, 2.5))
    np.testing.assert_allclose(ret, col(2.25, 4.0, 4.0))


def test_termination_wins_when_both_flags_are_set() -> None:
    both, _ = gae(terminated=flags(1), truncated=flags(1), final=[[0.0], [4.0], [0.0]])
    term, _ = gae(terminated=flags(1))
    np.testing.assert_allclose(both, term)


def test_last_row_truncated_ignores_last_values() -> None:
    # delta2 = 3 + .5*10 - 1.5 = 6.5; A1 = 1.75 + .25*6.5; A0 = 1 + .25*A1
    adv, _ = gae(truncated=flags(2), final=[[0.0], [0.0], [10.0]], last=[-1000.0])
    np.testing.assert_allclose(adv, col(1.0 + 0.25 * 3.375, 3.375, 6.5))


def test_last_row_terminated_ignores_last_values() -> None:
    adv, _ = gae(terminated=flags(2), last=[-1000.0])
    np.testing.assert_allclose(adv[2], [1.5])  # 3 - 1.5


def test_lambda_zero_gives_one_step_td_errors() -> None:
    adv, _ = compute_gae(R, V, F, F, LAST, gamma=0.5, gae_lambda=0.0)
    np.testing.assert_allclose(adv, col(1.0, 1.75, 2.5))


def test_n_step_returns_by_hand() -> None:
    np.testing.assert_allclose(n_step_returns(R, F, F, LAST, gamma=0.5), col(3.0, 4.0, 4.0))
    np.testing.assert_allclose(n_step_returns(R, flags(1), F, LAST, gamma=0.5), col(2.0, 2.0, 4.0))
    trunc = n_step_returns(R, F, flags(1), LAST, gamma=0.5, final_values=[[0.0], [4.0], [0.0]])
    np.testing.assert_allclose(trunc, col(3.0, 4.0, 4.0))


def test_envs_are_independent_columns() -> None:
    rewards = np.array([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0]])
    values = np.array([[0.5, 0.5], [1.0, 1.0], [1.5, 1.5]])
    term = np.array([[False, False], [False, True], [False, False]])
    adv, _ = compute_gae(rewards, values, term, np.zeros_like(term), [2.0, 2.0], gamma=0.5, gae_lambda=0.5)
    np.testing.assert_allclose(adv[:, :1], gae()[0])
    np.testing.assert_allclose(adv[:, 1:], gae(terminated=flags(1))[0])


def test_gae_with_lambda_one_equals_n_step_returns_on_random_rollouts() -> None:
    rng = np.random.default_rng(0)
    t_steps, n_envs = 17, 5
    rewards = rng.normal(size=(t_steps, n_envs))
    values = rng.normal(size=(t_steps, n_envs))
    term = rng.random((t_steps, n_envs)) < 0.1
    trunc = rng.random((t_steps, n_envs)) < 0.1
    final = rng.normal(size=(t_steps, n_envs))
    last = rng.normal(size=n_envs)
    _, ret = compute_gae(rewards, values, term, trunc, last, gamma=0.9, gae_lambda=1.0, final_values=final)
    ref = n_step_returns(rewards, term, trunc, last, gamma=0.9, final_values=final)
    np.testing.assert_allclose(ret, ref, rtol=1e-5, atol=1e-5)


def test_bad_shapes_and_coefficients_are_named() -> None:
    with pytest.raises(ValueError, match="values"):
        compute_gae(R, [[1.0], [2.0]], F, F, LAST, gamma=0.9, gae_lambda=0.9)
    with pytest.raises(ValueError, match="last_values"):
        compute_gae(R, V, F, F, [1.0, 2.0], gamma=0.9, gae_lambda=0.9)
    with pytest.raises(ValueError, match="gae_lambda"):
        compute_gae(R, V, F, F, LAST, gamma=0.9, gae_lambda=1.5)


def _filled_storage() -> RolloutStorage:
    st = RolloutStorage(num_steps=3, num_envs=2, obs_shape=(4,), action_shape=(2,))
    for t in range(3):
        st.add(obs=np.full((2, 4), t), action=np.full((2, 2), 10 + t), log_prob=[-t, -t],
               value=[V[t][0], V[t][0]], reward=[R[t][0], R[t][0]],
               terminated=[False, t == 1], truncated=[t == 1, False], final_value=[4.0, 4.0])
    return st


def test_storage_batch_matches_compute_gae_and_flattens_step_major() -> None:
    st = _filled_storage()
    assert st.full
    batch = st.batch(np.array([2.0, 2.0]), gamma=0.5, gae_lambda=0.5)
    adv = batch.advantages.reshape(3, 2)
    np.testing.assert_allclose(adv[:, 0], [1.75, 3.0, 2.5])  # truncated at t=1 (bootstrap 4)
    np.testing.assert_allclose(adv[:, 1], [1.25, 1.0, 2.5])  # terminated at t=1
    np.testing.assert_allclose(batch.returns, batch.advantages + batch.values)
    assert batch.obs.shape == (6, 4) and batch.actions.shape == (6, 2)
    np.testing.assert_array_equal(batch.obs[:, 0], [0, 0, 1, 1, 2, 2])
    np.testing.assert_array_equal(batch.actions[:, 0], [10, 10, 11, 11, 12, 12])


def test_storage_refuses_overflow_bad_shapes_and_early_batch() -> None:
    st = _filled_storage()
    with pytest.raises(IndexError, match="reset"):
        st.add(np.zeros((2, 4)), np.zeros((2, 2)), [0, 0], [0, 0], [0, 0], [False] * 2, [False] * 2)
    st.reset()
    with pytest.raises(ValueError, match="obs"):
        st.add(np.zeros((3, 4)), np.zeros((2, 2)), [0, 0], [0, 0], [0, 0], [False] * 2, [False] * 2)
    with pytest.raises(ValueError, match="holds 0 of 3"):
        st.batch([0.0, 0.0], gamma=0.9, gae_lambda=0.9)
