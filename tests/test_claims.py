"""The paper's claims against a set: each verdict on a small case decided by hand."""

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats as scipy_stats

from e2m2.analysis import claims


def test_final_improvement_needs_a_significant_difference():
    row = {"hv_improvement": 0.30, "hv_improvement_ci_low": 0.10,
           "hv_improvement_ci_high": 0.50, "hypervolume_welch_p": 0.01}
    assert claims.claim_final_improvement(row, 5)["verdict"] == "holds"
    smaller = {**row, "hv_improvement": 0.10, "hv_improvement_ci_high": 0.15}
    assert claims.claim_final_improvement(smaller, 5)["verdict"] == "does not hold"
    lower = {**row, "hv_improvement": -0.10, "hv_improvement_ci_high": -0.02}
    assert claims.claim_final_improvement(lower, 5)["verdict"] == "does not hold"
    noisy = {**row, "hypervolume_welch_p": 0.3}
    result = claims.claim_final_improvement(noisy, 5)
    assert result["verdict"] == "cannot tell with 5 seeds"
    assert result["measured"] == ("+30.0% (bootstrap 95% CI [+10.0%, +50.0%]), Welch p = 0.30")


def _learning(column, candidate, baseline):
    return pd.DataFrame({"method": ["e2m2"] * len(candidate) + ["moma-td3"] * len(baseline),
                         column: candidate + baseline})


def test_gap_early_and_persistent_and_faster():
    curves = pd.DataFrame({"step": [0, 50, 100, 150] * 2,
                           "method": ["e2m2"] * 4 + ["moma-td3"] * 4,
                           "mean": [1.0, 3.0, 4.0, 5.0, 1.0, 2.0, 2.5, 3.0]})
    # equal at step 0 (not ahead), ahead from step 50 = a third of the budget: not early
    separated = _learning("auc", [5.0, 6.0, 7.0, 8.0, 9.0], [1.0, 2.0, 3.0, 4.0, 4.5])
    result = claims.claim_early_and_persistent(curves, separated, 5)
    assert result["verdict"] == "cannot tell with 5 seeds"
    assert "ahead from step 50 to the end (3 of 4 evaluations ahead)" in result["measured"]
    curves.loc[curves["step"] == 0, "mean"] = [1.5, 1.0]
    assert claims.claim_early_and_persistent(curves, separated, 5)["verdict"] == "holds"
    # 3 seeds that all order one way: the bootstrap interval is [1, 1], but the rank test's
    # smallest p at 3 against 3 is 0.1
    three = _learning("auc", [5.0, 6.0, 7.0], [1.0, 2.0, 3.0])
    assert claims.claim_early_and_persistent(curves, three, 3)["verdict"] == (
        "cannot tell with 3 seeds")
    behind_at_the_end = curves.copy()
    behind_at_the_end.loc[behind_at_the_end["step"] == 150, "mean"] = [2.0, 3.0]
    result = claims.claim_early_and_persistent(behind_at_the_end, separated, 5)
    assert result["verdict"] == "cannot tell with 5 seeds"
    assert "behind at the last evaluation" in result["measured"]
    assert "does not persist" in result["why"]
    reversed_ = _learning("auc", [1.0, 2.0, 3.0, 4.0, 4.5], [5.0, 6.0, 7.0, 8.0, 9.0])
    assert claims.claim_early_and_persistent(curves, reversed_, 5)["verdict"] == "does not hold"
    sooner = _learning("steps_to_90pct", [100.0, 150.0, 200.0, 250.0, 280.0],
                       [300.0, 350.0, 400.0, 450.0, 500.0])
    assert claims.claim_faster(sooner, 5)["verdict"] == "holds"
    mixed = _learning("steps_to_90pct", [100.0, 400.0], [300.0, 200.0])
    assert claims.claim_faster(mixed, 2)["verdict"] == "cannot tell with 2 seeds"


def _speed_and_end(steps_c, steps_b, final_c, final_b):
    """A learning table of 5 + 5 runs: steps to 50% (half of the 90%), 90%, AUC, final HV."""
    table = pd.DataFrame({"method": ["e2m2"] * len(steps_c) + ["moma-td3"] * len(steps_b),
                          "steps_to_90pct": steps_c + steps_b,
                          "final_hypervolume": final_c + final_b})
    return table.assign(steps_to_50pct=table["steps_to_90pct"] / 2,
                        auc=table["final_hypervolume"] / 2)


def test_faster_and_higher_on_hand_decided_cases():
    sooner, later = [100e3, 150e3, 200e3, 250e3, 280e3], [300e3, 350e3, 400e3, 450e3, 500e3]
    high, low = [6.0, 7.0, 8.0, 9.0, 10.0], [1.0, 2.0, 3.0, 4.0, 5.0]
    both = claims.faster_and_higher(_speed_and_end(sooner, later, high, low), 5)
    assert (both["faster_verdict"], both["higher_verdict"], both["answer"]) == (
        "holds", "holds", "both")
    # complete separation of 5 against 5: P = 1 [1, 1], exact two-sided p = 2 / 252
    assert both["higher"] == "final HV +166.7% (means); P(E2M2 higher) 1.00 [1.00, 1.00], " \
        "rank test p = 0.01"
    assert both["steps"] == ("50% of the gain 98k vs 200k; 90% 196k vs 400k; time-averaged HV "
                             "4.00e0 vs 1.50e0")
    assert claims.faster_and_higher(_speed_and_end(sooner, later, low, high), 5)["answer"] == \
        "learns faster only (ends lower)"
    assert claims.faster_and_higher(_speed_and_end(later, sooner, high, low), 5)["answer"] == \
        "ends higher only (learns slower)"
    assert claims.faster_and_higher(_speed_and_end(later, sooner, low, high), 5)["answer"] == \
        "neither (slower and lower)"
    mixed_end = [6.0, 2.0, 8.0, 4.0, 10.0]
    one = claims.faster_and_higher(_speed_and_end(sooner, later, mixed_end, low), 5)
    assert one["higher_verdict"] == "cannot tell with 5 seeds"
    assert one["answer"] == "learns faster; the other cannot be told with 5 seeds"
    # 3 against 3 ordered one way: the rank test's smallest p is 0.1, so nothing is shown,
    # and the answer gives the means' directions
    three = claims.faster_and_higher(_speed_and_end(sooner[:3], later[:3], low[:3],
                                                    high[:3]), 3)
    assert three["answer"] == "neither can be told with 3 seeds (E2M2's means: sooner, lower)"
    assert claims.ends_higher(_speed_and_end([], later, [], low), 5)["why"] == "one method only"


def test_rank_test_p_is_the_exact_mann_whitney_p():
    # complete separation: 2 of the C(6, 3) = 20 orderings are as extreme (two-sided), 2 of
    # C(10, 5) = 252 at 5 against 5
    assert claims.rank_test_p([4, 5, 6], [1, 2, 3]) == pytest.approx(0.1)
    assert claims.rank_test_p([6, 7, 8, 9, 10], [1, 2, 3, 4, 5]) == pytest.approx(2 / 252)


def test_rank_test_p_stays_exact_with_ties():
    """Tied seeds (steps to 90% are evaluation steps) keep the exact p: twice the share of
    splits of the pooled runs as far out as the observed one. [2, 2, 2] against [1, 1, 1] is
    the one split of C(6, 3) = 20 with the highest rank sum: p = 2 / 20 = 0.1 (the normal
    approximation gives 0.047); at 3 against 4, 2 / 35 (0.025); [2, 2, 2, 3] against
    [1, 1, 1, 1], 2 / 70 (0.018)."""
    assert claims.rank_test_p([2, 2, 2], [1, 1, 1]) == pytest.approx(0.1)
    assert claims.rank_test_p([2, 2, 2], [1, 1, 1, 1]) == pytest.approx(2 / 35)
    assert claims.rank_test_p([2, 2, 2, 3], [1, 1, 1, 1]) == pytest.approx(2 / 70)
    assert claims.rank_test_p([3, 3, 3], [3, 3, 3]) == pytest.approx(1.0)
    assert claims.rank_test_p([2], [1, 1, 1]) == pytest.approx(0.5)  # 1 of the 4 splits
    assert math.isnan(claims.rank_test_p([1.0, math.nan], [2.0, 3.0]))  # not "no difference"
    assert math.isnan(claims.rank_test_p([], [2.0, 3.0]))
    # scipy's exact permutation test, where it accepts the samples (two runs or more each)
    for x, y in (([1, 2, 2, 3, 3], [2, 3, 3, 4, 5]), ([5, 5, 1, 7], [5, 2, 2]),
                 ([0.5, 0.5, 0.5, 0.7, 0.9, 0.9], [0.5, 0.1, 0.9])):
        exact = scipy_stats.mannwhitneyu(
            x, y, alternative="two-sided",
            method=scipy_stats.PermutationMethod(n_resamples=np.inf)).pvalue
        assert claims.rank_test_p(x, y) == pytest.approx(exact)
    # beyond EXACT_RANK_PARTITIONS splits: scipy's normal approximation
    many, fewer = [float(v % 7) for v in range(10)], [float(v % 5) for v in range(10)]
    assert math.comb(20, 10) > claims.EXACT_RANK_PARTITIONS
    assert claims.rank_test_p(many, fewer) == pytest.approx(scipy_stats.mannwhitneyu(
        many, fewer, alternative="two-sided", method="asymptotic").pvalue)


def test_three_tied_seeds_per_method_cannot_decide_a_claim():
    """3 seeds per method whose steps to 90% all tie within each method and all order one way:
    the bootstrap interval of P(E2M2 sooner) is [1, 1], but no rank test of 3 against 3
    reaches p < 0.05 (scipy's default would have said 0.047 and "holds")."""
    tied = _learning("steps_to_90pct", [300e3] * 3, [500e3] * 3)
    result = claims.claim_faster(tied, 3)
    assert result["verdict"] == "cannot tell with 3 seeds"
    assert "P(E2M2 sooner) 1.00 [1.00, 1.00]" in result["measured"]
    five = _learning("steps_to_90pct", [300e3] * 5, [500e3] * 5)
    assert claims.claim_faster(five, 5)["verdict"] == "holds"


def test_smallest_rank_p_is_that_of_two_samples_that_do_not_overlap():
    """2 / C(n + m, n), checked against the test itself, and what a verdict says of it."""
    for n, m, expected in ((2, 2, 1 / 3), (3, 3, 0.1), (3, 2, 0.2), (4, 4, 2 / 70),
                           (5, 5, 2 / 252), (1, 1, 1.0)):
        assert claims.smallest_rank_p(n, m) == pytest.approx(expected)
        separated = claims.rank_test_p(list(range(10, 10 + n)), list(range(m)))
        assert separated == pytest.approx(expected)
    assert math.isnan(claims.smallest_rank_p(0, 3))
    assert claims.rank_test_reach(3, 3) == "which 3 seeds per method cannot reach"
    assert claims.rank_test_reach(3, 2) == "which 3 and 2 seeds cannot reach"
    assert claims.rank_test_reach(5, 5) == ("reachable with 5 seeds per method: the smallest "
                                            "p is 0.0079")


def _weights(alphas):
    """alphas[agent] = the weight of expert 0 at each of three preferences (expert 1: rest)."""
    rows = []
    for agent, first in enumerate(alphas):
        for pref, a in enumerate(first):
            for expert, alpha in enumerate((a, 1.0 - a)):
                rows.append({"env": "Ant-2x4", "method": "e2m2", "seed": 0,
                             "pref_index": pref, "w_speed": pref / 2, "w_efficiency":
                             1 - pref / 2, "agent": agent, "expert": expert, "alpha": alpha})
    return pd.DataFrame(rows)


def test_specialisation_counts_routers_that_switch_and_move():
    # agent 0 switches from expert 0 to expert 1 along w; agent 1 keeps one fixed blend
    assert claims.claim_specialisation(_weights([[0.9, 0.6, 0.1], [0.6, 0.6, 0.6]]))[
        "verdict"] == "cannot tell"
    assert claims.claim_specialisation(_weights([[0.9, 0.6, 0.1], [0.2, 0.3, 0.8]]))[
        "verdict"] == "holds"
    assert claims.claim_specialisation(_weights([[0.6, 0.6, 0.6], [0.7, 0.7, 0.7]]))[
        "verdict"] == "does not hold"
    assert claims.claim_specialisation(None)["verdict"] == "cannot tell"
