"""The collector: N env copies, each owned by a run, drawing from that run's generator only."""

from __future__ import annotations

import numpy as np
import pytest

from e2m2.envs import make_batched
from e2m2.learn.collector import Collector
from e2m2.preferences import sample_simplex


def _collector(run_of, seeds=(11, 22), noise=0.3):
    env = make_batched("Analytic-2", len(run_of))
    return Collector(env, [np.random.default_rng(s) for s in seeds], run_of=run_of,
                     exploration_noise=noise)


def test_each_copy_draws_from_its_own_runs_generator_in_copy_order():
    collector = _collector([0, 1, 0])
    collector.reset(seed=[5, 6, 7])
    first_w = collector.preferences.copy()
    batch, _ = collector.step(None)  # warm-up: uniform random actions
    # the naive formula: run 0 serves copies 0 and 2, run 1 copy 1, each in copy order
    run0, run1 = np.random.default_rng(11), np.random.default_rng(22)
    expected_w = [sample_simplex(run0, 1, 2)[0], sample_simplex(run1, 1, 2)[0],
                  sample_simplex(run0, 1, 2)[0]]
    np.testing.assert_array_equal(first_w, np.stack(expected_w))
    low = -np.ones((2, 1))
    expected_actions = [run0.uniform(low, 1.0), run1.uniform(low, 1.0), run0.uniform(low, 1.0)]
    np.testing.assert_array_equal(batch.actions, np.stack(expected_actions))
    np.testing.assert_array_equal(batch.preferences, first_w)


def test_policy_actions_get_clipped_noise_from_the_runs_generator():
    collector = _collector([1, 0])
    collector.reset(seed=[1, 2])
    batch, _ = collector.step(lambda obs, w: np.full((len(obs), 2, 1), 0.9))
    run0, run1 = np.random.default_rng(11), np.random.default_rng(22)
    sample_simplex(run1, 1, 2), sample_simplex(run0, 1, 2)  # the two first preferences
    noise = np.stack([run1.normal(0, 0.3, (2, 1)), run0.normal(0, 0.3, (2, 1))])
    np.testing.assert_array_equal(batch.actions, np.clip(0.9 + noise, -1, 1))


def test_episodes_are_kept_per_copy_with_their_preference_and_return():
    collector = _collector([0, 1])
    collector.reset(seed=[3, 4])
    horizon = collector.env.max_episode_steps  # 5 on the analytic task
    finished, returns = [], np.zeros((2, 2))
    held = collector.preferences.copy()
    for _ in range(horizon):
        batch, done = collector.step(None)
        returns += batch.rewards
        finished += done
    assert sorted(e.copy for e in finished) == [0, 1]
    for episode in finished:
        assert episode.run == episode.copy and episode.length == horizon
        np.testing.assert_array_equal(episode.preference, held[episode.copy])
        np.testing.assert_allclose(episode.returns, returns[episode.copy], rtol=0, atol=1e-12)
    assert not np.array_equal(collector.preferences, held)  # a new w for the next episode
    np.testing.assert_array_equal(collector.episode_lengths, [0, 0])


def test_state_dict_round_trip_continues_bit_for_bit():
    a = _collector([0, 1, 1])
    a.reset(seed=[1, 2, 3])
    for _ in range(7):
        a.step(None)
    b = _collector([0, 1, 1], seeds=(99, 98))
    b.reset(seed=[9, 9, 9])
    b.load_state_dict(a.state_dict())
    for _ in range(9):
        batch_a, done_a = a.step(None)
        batch_b, done_b = b.step(None)
        for x, y in zip(batch_a.replay_rows(), batch_b.replay_rows(), strict=True):
            np.testing.assert_array_equal(x, y)
        assert [e.copy for e in done_a] == [e.copy for e in done_b]


def test_bad_run_assignment_is_refused():
    with pytest.raises(ValueError, match="must give each of the 2 env copies a run"):
        _collector([0, 2])
