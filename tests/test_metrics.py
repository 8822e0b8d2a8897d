"""Metrics against hand-computed values and independent brute-force implementations."""

import numpy as np
import pytest

from e2m2.metrics import (
    cardinality,
    expected_utility,
    hypervolume,
    non_dominated,
    pareto_front,
    sparsity,
    sweep_metrics,
)

PAPER_REFERENCE = [0.0, -3000.0]  # E2M2, Figure 1


# --- independent reference implementations (no moocore) -------------------------------------
def brute_force_front(points: np.ndarray) -> set[tuple[float, ...]]:
    """Distinct points that no other point dominates, by checking every pair (O(n^2))."""
    front = set()
    for p in points:
        dominated = any(np.all(q >= p) and np.any(q > p) for q in points)
        if not dominated:
            front.add(tuple(p))
    return front


def sweep_line_hypervolume_2d(points: np.ndarray, ref: np.ndarray) -> float:
    """2-D hypervolume (maximisation): sweep x from the right, add each new height's strip."""
    inside = [p for p in points if p[0] > ref[0] and p[1] > ref[1]]
    area, height = 0.0, ref[1]
    for x, y in sorted(inside, key=lambda p: -p[0]):
        if y > height:
            area += (x - ref[0]) * (y - height)
            height = y
    return area


def grid_hypervolume_2d(points: np.ndarray, ref: np.ndarray) -> int:
    """Count the unit cells [i, i+1] x [j, j+1] above ``ref`` that some integer point covers."""
    count = 0
    for i in range(int(ref[0]), int(points[:, 0].max())):
        for j in range(int(ref[1]), int(points[:, 1].max())):
            if np.any((points[:, 0] >= i + 1) & (points[:, 1] >= j + 1)):
                count += 1
    return count


# --- hypervolume -----------------------------------------------------------------------------
def test_hypervolume_hand_computed_staircase():
    # union of [0,1]x[0,3], [0,2]x[0,2], [0,3]x[0,1]: 3 + 2 + 1 = 6
    assert hypervolume([[1, 3], [2, 2], [3, 1]], [0, 0]) == 6.0


def test_hypervolume_at_the_papers_reference_point():
    points = np.array([[100.0, -1000.0], [50.0, -500.0]])
    # 100 * 2000 + 50 * 500 (the second point adds the strip above the first)
    assert hypervolume(points, PAPER_REFERENCE) == 225_000.0
    # no speed (x <= 0) or an efficiency at the reference (-3000) bounds no area
    extra = np.array([[-5.0, -100.0], [0.0, 0.0], [10.0, -3000.0], [200.0, -3500.0]])
    assert hypervolume(np.vstack([points, extra]), PAPER_REFERENCE) == 225_000.0


def test_points_that_do_not_dominate_the_reference_contribute_nothing():
    assert hypervolume([[-1, 5], [5, -1]], [0, 0]) == 0.0
    assert hypervolume([[1, 3], [-1, 10]], [0, 0]) == 3.0


def test_hypervolume_of_nothing_is_zero():
    assert hypervolume([], [0, 0]) == 0.0
    assert hypervolume(np.zeros((0, 2)), [0, 0]) == 0.0


@pytest.mark.parametrize("points, ref, message", [
    ([[1.0, np.nan]], [0, 0], "NaN or inf in row"),
    ([[1.0, np.inf], [1, 1]], [0, 0], r"row\(s\) \[0\]"),
    ([[1.0, 1.0]], [0, np.nan], "reference_point"),
    ([[1.0, 1.0]], [0, -np.inf], "reference_point"),
    ([1.0, 1.0], [0, 0], "2-D"),
    ([[1.0, 1.0, 1.0]], [0, 0], "3 objective"),
    ([[1.0, 1.0]], [[0, 0]], "flat list"),
])
def test_hypervolume_rejects_bad_input(points, ref, message):
    with pytest.raises(ValueError, match=message):
        hypervolume(points, ref)


def test_dominated_points_and_duplicates_change_nothing():
    front = np.array([[1.0, 3.0], [2.0, 2.0], [3.0, 1.0]])
    ref = [0.0, 0.0]
    more = np.vstack([front, [[1.5, 1.5], [2.0, 2.0], [1.0, 3.0], [0.5, 0.5]]])
    assert hypervolume(more, ref) == hypervolume(front, ref) == 6.0
    assert cardinality(more) == cardinality(front) == 3
    assert sparsity(more) == sparsity(front) == 2.0


def test_scaling_one_objective_scales_hypervolume():
    rng = np.random.default_rng(3)
    points = rng.uniform(0.1, 10.0, size=(40, 2))
    base = hypervolume(points, [0, 0])
    for c in (0.5, 3.0, 1000.0):
        scaled = points * [c, 1.0]
        assert hypervolume(scaled, [0, 0]) == pytest.approx(c * base, rel=1e-12)


def test_hypervolume_one_and_three_objectives():
    assert hypervolume([[3.0], [1.0]], [1.0]) == 2.0
    # boxes 1x2x3 and 3x2x1 overlap in 1x2x1: 6 + 6 - 2
    assert hypervolume([[1, 2, 3], [3, 2, 1]], [0, 0, 0]) == 10.0


@pytest.mark.parametrize("seed", range(6))
def test_hypervolume_matches_brute_force_on_random_sets_with_ties(seed):
    rng = np.random.default_rng(seed)
    # small integer range: many repeated coordinates and duplicate points
    points = rng.integers(-2, 8, size=(int(rng.integers(1, 40)), 2)).astype(float)
    ref = np.array([-1.0, 0.0])
    expected = sweep_line_hypervolume_2d(points, ref)
    assert hypervolume(points, ref) == pytest.approx(expected, abs=1e-9)
    assert hypervolume(points, ref) == grid_hypervolume_2d(points, ref)
    continuous = rng.normal(size=(200, 2)) * [100, 1000]
    ref = np.array([-150.0, -1500.0])
    assert hypervolume(continuous, ref) == pytest.approx(
        sweep_line_hypervolume_2d(continuous, ref), rel=1e-12)


# --- non-dominated filter and cardinality ----------------------------------------------------
@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("d", [2, 3])
def test_non_dominated_matches_brute_force_on_random_sets_with_ties(seed, d):
    rng = np.random.default_rng(100 + seed)
    points = rng.integers(0, 5, size=(60, d)).astype(float)
    mask = non_dominated(points)
    expected = brute_force_front(points)
    assert {tuple(p) for p in points[mask]} == expected
    assert mask.sum() == len(expected) == cardinality(points)  # distinct points only
    weak = non_dominated(points, keep_duplicates=True)
    assert weak.sum() == sum(tuple(p) in expected for p in points)


def test_non_dominated_keeps_the_first_copy_of_a_duplicate():
    points = [[1, 1], [0, 1], [2, 0], [1, 1], [2, 0]]
    assert non_dominated(points).tolist() == [True, False, True, False, False]
    assert non_dominated(points, keep_duplicates=True).tolist() == [
        True, False, True, True, True]
    assert cardinality(points) == 2
    assert non_dominated([]).shape == (0,)
    assert cardinality([]) == 0


def test_weakly_dominated_point_is_dominated():
    # (1, 2) is as good as (2, 2) in objective 1 and worse in objective 0
    assert non_dominated([[2, 2], [1, 2]]).tolist() == [True, False]


def test_pareto_front_is_sorted_and_distinct():
    front = pareto_front([[3, 1], [1, 3], [2, 2], [2, 2], [0, 0]])
    assert front.tolist() == [[1, 3], [2, 2], [3, 1]]


# --- EUM -------------------------------------------------------------------------------------
def test_expected_utility_hand_computed():
    returns = [[1.0, 3.0], [2.0, 2.0]]
    prefs = [[0.25, 0.75], [0.5, 0.5]]
    # (0.25 + 2.25 + 2) / 2: each return is scored under its own preference
    assert expected_utility(returns, prefs) == pytest.approx(2.25)
    assert expected_utility([[100.0, -1000.0]], [[1.0, 0.0]]) == 100.0


def test_expected_utility_rejects_mismatch_and_bad_preferences():
    with pytest.raises(ValueError, match="shape"):
        expected_utility([[1, 2], [3, 4]], [[0.5, 0.5]])
    with pytest.raises(ValueError, match="3 weight"):
        expected_utility([[1, 2]], [[0.2, 0.3, 0.5]])
    with pytest.raises(ValueError, match="sum"):
        expected_utility([[1, 2]], [[0.5, 0.6]])
    with pytest.raises(ValueError, match="empty"):
        expected_utility([], [[0.5, 0.5]])
    with pytest.raises(ValueError, match="NaN"):
        expected_utility([[np.nan, 2]], [[0.5, 0.5]])


# --- sparsity --------------------------------------------------------------------------------
def test_sparsity_hand_computed():
    # gaps 1, 1 in each objective: (1 + 1 + 1 + 1) / (3 - 1)
    assert sparsity([[1, 3], [2, 2], [3, 1]]) == 2.0
    # two points: gaps 3 and 3 -> (9 + 9) / 1
    assert sparsity([[0, 4], [3, 1]]) == 18.0
    # dominated (1, 1) is not part of the front
    assert sparsity([[0, 4], [3, 1], [1, 1]]) == 18.0
    # uneven gaps in objective 0 (1, 3) and objective 1 (2, 2): (1 + 9 + 4 + 4) / 2
    assert sparsity([[0, 4], [1, 2], [4, 0]]) == 9.0


def test_sparsity_of_fewer_than_two_front_points_is_zero():
    assert sparsity([]) == 0.0
    assert sparsity([[1, 1]]) == 0.0
    assert sparsity([[1, 1], [0, 0], [1, 1]]) == 0.0  # one distinct front point


# --- all together ----------------------------------------------------------------------------
def test_sweep_metrics():
    returns = np.array([[1.0, 3.0], [2.0, 2.0], [3.0, 1.0], [1.0, 1.0]])
    prefs = np.array([[0.0, 1.0], [0.5, 0.5], [1.0, 0.0], [0.5, 0.5]])
    out = sweep_metrics(returns, prefs, [0.0, 0.0])
    assert out == {"hypervolume": 6.0, "eum": pytest.approx((3 + 2 + 3 + 1) / 4),
                   "cardinality": 3, "sparsity": 2.0}
    assert isinstance(out["cardinality"], int) and isinstance(out["hypervolume"], float)
