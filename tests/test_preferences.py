"""Preferences: simplex sampling, the evaluation sweep, validation of user-given values."""

import numpy as np
import pytest

from e2m2.preferences import (
    PreferenceError,
    evaluation_sweep,
    sample_simplex,
    validate_preference,
    validate_preferences,
)


def test_sample_simplex_two_objectives_is_uniform_w0_and_exact_complement():
    w = sample_simplex(np.random.default_rng(0), 20_000)
    assert w.shape == (20_000, 2) and w.dtype == np.float64
    assert np.array_equal(w[:, 1], 1.0 - w[:, 0])  # exactly, not approximately
    assert w.min() >= 0.0 and w.max() <= 1.0
    # U(0, 1): mean 1/2, variance 1/12 (tolerances ~ 6 standard errors)
    assert abs(w[:, 0].mean() - 0.5) < 0.013
    assert abs(w[:, 0].var() - 1 / 12) < 0.006


def test_sample_simplex_is_reproducible_from_the_generator():
    a = sample_simplex(np.random.default_rng(7), 5)
    b = sample_simplex(np.random.default_rng(7), 5)
    assert np.array_equal(a, b)


def test_sample_simplex_many_objectives_is_dirichlet_one():
    w = sample_simplex(np.random.default_rng(1), 20_000, n_objectives=3)
    assert w.shape == (20_000, 3)
    assert np.allclose(w.sum(axis=1), 1.0) and (w >= 0).all()
    # Dirichlet(1,1,1): each marginal is Beta(1, 2), mean 1/3
    assert np.allclose(w.mean(axis=0), 1 / 3, atol=0.01)
    validate_preferences(w, 3)


def test_sample_simplex_edge_sizes():
    assert sample_simplex(np.random.default_rng(0), 0).shape == (0, 2)
    assert np.array_equal(sample_simplex(np.random.default_rng(0), 3, 1), np.ones((3, 1)))
    with pytest.raises(PreferenceError, match="n=-1"):
        sample_simplex(np.random.default_rng(0), -1)
    with pytest.raises(PreferenceError, match="n_objectives=0"):
        sample_simplex(np.random.default_rng(0), 2, 0)


def test_evaluation_sweep_matches_the_paper():
    w = evaluation_sweep(100)
    assert w.shape == (100, 2) and w.dtype == np.float64
    assert np.allclose(w[0], [0.01, 0.99]) and np.allclose(w[-1], [0.99, 0.01])
    assert np.array_equal(w[:, 1], 1.0 - w[:, 0])
    assert np.allclose(np.diff(w[:, 0]), 0.98 / 99)  # linear, equally spaced
    validate_preferences(w, 2)


def test_evaluation_sweep_small_sizes():
    assert np.allclose(evaluation_sweep(1), [[0.5, 0.5]])  # the documented midpoint
    assert np.allclose(evaluation_sweep(2), [[0.01, 0.99], [0.99, 0.01]])
    assert np.allclose(evaluation_sweep(3, low=0.0, high=1.0), [[0, 1], [0.5, 0.5], [1, 0]])


def test_evaluation_sweep_rejects_bad_arguments():
    with pytest.raises(ValueError, match="only 2 objectives"):
        evaluation_sweep(10, n_objectives=3)
    with pytest.raises(PreferenceError, match="n=0"):
        evaluation_sweep(0)
    with pytest.raises(PreferenceError, match="low < high"):
        evaluation_sweep(5, low=0.9, high=0.1)
    with pytest.raises(PreferenceError, match="high=1.5"):
        evaluation_sweep(5, high=1.5)


@pytest.mark.parametrize("value", [[0.3, 0.7], (0.3, 0.7), np.array([0.3, 0.7]),
                                   "[0.3, 0.7]", " 0.3, 0.7 ", [0, 1]])
def test_validate_preference_accepts_lists_tuples_arrays_and_strings(value):
    w = validate_preference(value, 2)
    assert w.dtype == np.float64 and w.shape == (2,)
    assert np.isclose(w.sum(), 1.0)


def test_validate_preference_never_renormalises():
    w = validate_preference([0.3 + 5e-7, 0.7], 2)  # within tolerance: returned as given
    assert w[0] == 0.3 + 5e-7
    with pytest.raises(PreferenceError, match=r"sum to 0\.9.*never renormalised"):
        validate_preference([0.3, 0.6], 2)


@pytest.mark.parametrize("value, message", [
    ([0.5, 0.5, 0.0], "3 weight"),
    ([1.0], "1 weight"),
    ([float("nan"), 1.0], "NaN"),
    ([np.inf, 0.0], "NaN or inf"),
    ([-0.1, 1.1], "negative"),
    ("[0.3, 0.7", "list of numbers"),
    ('["a", "b"]', "number"),
    ([True, False], "number"),
    ([[0.5, 0.5]], "flat list"),
])
def test_validate_preference_rejects_with_a_message_naming_the_value(value, message):
    with pytest.raises(PreferenceError, match=message) as info:
        validate_preference(value, 2)
    assert "is not allowed" in str(info.value)
    assert isinstance(info.value, ValueError)


def test_validate_preferences_batch():
    ws = validate_preferences("[[0.3, 0.7], [1, 0]]", 2)
    assert ws.shape == (2, 2) and ws.dtype == np.float64
    with pytest.raises(PreferenceError, match=r"preference 1 \[0\.2, 0\.2\]"):
        validate_preferences([[0.3, 0.7], [0.2, 0.2]], 2)
    with pytest.raises(PreferenceError, match="shape"):
        validate_preferences([0.3, 0.7], 2)
    with pytest.raises(PreferenceError, match="non-empty"):
        validate_preferences([], 2)
    with pytest.raises(PreferenceError, match="3 weight"):
        validate_preferences([[0.2, 0.3, 0.5]], 2)
