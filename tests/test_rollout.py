"""The lockstep rollout under the sweep and the preference shift, against one-by-one episodes."""

import numpy as np
import pytest

from e2m2.envs import make_batched
from e2m2.envs.analytic import optimal_action, optimal_returns
from e2m2.eval.rollout import lockstep_rollout
from e2m2.eval.shift import evaluate_shift
from e2m2.eval.sweep import evaluate_sweep


def elementwise_policy(obs, w):
    """Deterministic and row-wise elementwise (no matmul), so a row's action does not depend on
    which other rows share the call: lockstep and one-by-one runs must agree bit for bit."""
    # Hopper-3x1: three agents of one joint each
    return np.tanh(3.0 * obs[:, :, :1] + 4.0 * (w[:, None, :1] - 0.5)
                   + np.arange(obs.shape[1])[None, :, None])


def one_episode(env_name, seed, w):
    """The naive loop: one env copy, reset with ``seed``, stepped until its episode ends."""
    env = make_batched(env_name, 1, autoreset=False)
    obs, _ = env.reset(seed=[seed])
    total, length = np.zeros(env.n_objectives), 0
    while True:
        actions = elementwise_policy(obs, np.asarray([w]))
        obs, reward, term, trunc, _ = env.step(actions)
        total += reward[0]
        length += 1
        if term[0] or trunc[0]:
            return total, length, bool(term[0])


def test_sweep_equals_each_episode_run_alone_and_drops_fallen_copies():
    # Hopper falls under this policy after a few dozen steps, at a length that depends on the
    # preference and the start: the lockstep loop must keep stepping the others unchanged
    preferences = np.array([[0.1, 0.9], [0.5, 0.5], [0.9, 0.1]])
    sweep = evaluate_sweep("Hopper-3x1", elementwise_policy, preferences,
                           episodes_per_preference=2, eval_seed=7)
    n = len(preferences)
    for j, w in enumerate(preferences):
        for k in range(2):
            total, length, fell = one_episode("Hopper-3x1", 7 + k * n + j, w)
            np.testing.assert_array_equal(sweep.episode_returns[j, k], total)
            assert sweep.episode_lengths[j, k] == length
            assert sweep.terminated[j, k] == fell
    assert sweep.terminated.all() and len(set(sweep.episode_lengths.ravel())) > 1
    assert sweep.episode_lengths.max() < 1000
    assert sweep.env_steps == sweep.episode_lengths.sum()


def test_a_schedule_is_read_at_every_step_and_kept_rewards_sum_to_the_returns():
    env = make_batched("Analytic-2", 2, autoreset=False)
    seen, ended_at = [], []

    def schedule(t):
        w = np.array([[1.0, 0.0], [0.0, 1.0]]) if t < 2 else np.array([[0.0, 1.0], [1.0, 0.0]])
        return w

    def optimal_for_what_it_sees(obs, w):
        seen.append(w.copy())
        return np.repeat(optimal_action(w)[:, None, None], obs.shape[1], axis=1)

    rollout = lockstep_rollout(env, optimal_for_what_it_sees, [0, 1], schedule,
                               keep_rewards=True, on_step=lambda t, ended: ended_at.append(ended))
    assert len(seen) == 5 and ended_at == [0, 0, 0, 0, 2]
    np.testing.assert_array_equal(seen[1], [[1.0, 0.0], [0.0, 1.0]])
    np.testing.assert_array_equal(seen[2], [[0.0, 1.0], [1.0, 0.0]])
    # copy 0: 2 steps all-x then 3 all-y (the optimal actions reward g = 1 along the axis)
    np.testing.assert_allclose(rollout.returns, [[2.0, 3.0], [3.0, 2.0]], atol=1e-12)
    np.testing.assert_array_equal(rollout.rewards.sum(axis=1), rollout.returns)
    assert rollout.lengths.tolist() == [5, 5] and not rollout.terminated.any()
    assert rollout.env_steps == 10


def test_held_preferences_give_the_closed_form_returns():
    preferences = np.array([[0.2, 0.8], [0.7, 0.3]])
    env = make_batched("Analytic-2", 2, autoreset=False)

    def optimal(obs, w):
        return np.repeat(optimal_action(w)[:, None, None], obs.shape[1], axis=1)

    rollout = lockstep_rollout(env, optimal, [3, 4], preferences)
    np.testing.assert_allclose(rollout.returns, optimal_returns(preferences), atol=1e-12)
    assert rollout.rewards is None


def test_max_steps_cuts_the_episodes_and_on_reset_comes_before_the_first_step():
    # the renderer's use: frames after the reset and after each step, a shorter clip
    env = make_batched("Analytic-2", 2, autoreset=False)
    calls = []

    def optimal(obs, w):
        return np.repeat(optimal_action(w)[:, None, None], obs.shape[1], axis=1)

    rollout = lockstep_rollout(env, optimal, [0, 1], np.array([[1.0, 0.0], [0.0, 1.0]]),
                               keep_rewards=True, on_reset=lambda: calls.append("reset"),
                               on_step=lambda t, ended: calls.append((t, ended)), max_steps=3)
    assert calls == ["reset", (1, 0), (2, 0), (3, 0)]  # cut, not ended
    np.testing.assert_allclose(rollout.returns, [[3.0, 0.0], [0.0, 3.0]], atol=1e-12)
    assert rollout.lengths.tolist() == [3, 3] and not rollout.terminated.any()
    assert rollout.rewards.shape == (2, 5, 2) and not rollout.rewards[:, 3:].any()
    assert rollout.env_steps == 6


@pytest.mark.parametrize("switch", [1, 3])
def test_shift_episode_equals_its_schedule_run_through_the_rollout(switch):
    # the shift episode is block 0 of the rollout: its rewards must be the schedule's optimal
    # rewards per segment, and each baseline holds its segment's w throughout
    shift = evaluate_shift("Analytic-2", lambda obs, w: np.repeat(
        optimal_action(w)[:, None, None], obs.shape[1], axis=1),
        f"1,0@0;0,1@{switch}")
    episode = shift.rewards[0]
    np.testing.assert_allclose(episode[:switch], [[1.0, 0.0]] * switch, atol=1e-12)
    np.testing.assert_allclose(episode[switch:], [[0.0, 1.0]] * (5 - switch), atol=1e-12)
    np.testing.assert_allclose(shift.baseline_rewards[0, 0].sum(axis=0), [5.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(shift.baseline_rewards[1, 0].sum(axis=0), [0.0, 5.0], atol=1e-12)
