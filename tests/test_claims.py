"""The paper's claims against a set: each verdict on a small case decided by hand."""

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats as scipy_stats

from e2m2.analysis import claims


def _finals(candidate, baseline):
    """The candidate's summary row and a learning table of these final hypervolumes."""
    learning = pd.DataFrame({"method": ["e2m2"] * len(candidate) + ["moma-td3"] * len(baseline),
                             "final_hypervolume": candidate + baseline})
    base_mean = float(np.mean(baseline))
    row = {"hv_improvement": np.mean(candidate) / base_mean - 1 if base_mean else math.nan,
           "hv_improvement_ci_low": 0.0, "hv_improvement_ci_high": 0.5,
           "hypervolume_welch_p": claims.welch_p(candidate, baseline)}
    return row, learning


BASE = [10.0, 10.1, 9.9, 10.2, 9.8]


def test_final_improvement_tests_the_22_percent_itself():
    # +30%, Welch p < 0.05 against MOMA-TD3; against 1.22 x MOMA-TD3 (mean 12.2) E2M2 is
    # significantly above
    row, learning = _finals([13.0, 13.1, 12.9, 13.2, 12.8], BASE)
    result = claims.claim_final_improvement(row, learning, 5)
    assert result["verdict"] == "holds"
    assert result["why"] == ("higher at p < 0.05, and above 22% more (Welch of E2M2 against "
                             "1.22 x MOMA-TD3: p < 0.05)")
    # +10%: higher at p < 0.05, but below 1.22 x MOMA-TD3 at p < 0.05
    row, learning = _finals([11.0, 11.1, 10.9, 11.2, 10.8], BASE)
    result = claims.claim_final_improvement(row, learning, 5)
    assert result["verdict"] == "does not hold"
    assert result["why"] == "E2M2's final HV is below 1.22 x MOMA-TD3's (Welch of E2M2 " \
        "against 1.22 x MOMA-TD3: p < 0.05)"
    # the bootstrap interval alone would have said "does not hold" here: +15% with an
    # interval below 22%, but 3 seeds spread this far do not reject 22%
    # (Welch of [1.10, 1.15, 1.20] against 1.22 x [0.99, 1.00, 1.01]: p = 0.13)
    row, learning = _finals([1.10, 1.15, 1.20], [0.99, 1.00, 1.01])
    row["hv_improvement_ci_high"] = 0.196
    assert claims.welch_p([1.10, 1.15, 1.20], [1.22 * v for v in (0.99, 1.00, 1.01)]) == \
        pytest.approx(0.13, abs=0.01)
    result = claims.claim_final_improvement(row, learning, 3)
    assert result["verdict"] == "holds"
    assert result["why"] == ("higher at p < 0.05, and consistent with 22% more (not rejected: "
                             "Welch of E2M2 against 1.22 x MOMA-TD3, p = 0.13; with a few "
                             "seeds that test has little power)")
    # the same as MOMA-TD3 to within the noise, and 22% more rejected: does not hold
    row, learning = _finals([10.05, 10.15, 9.95, 10.25, 9.85], BASE)
    result = claims.claim_final_improvement(row, learning, 5)
    assert result["verdict"] == "does not hold"
    assert result["why"].endswith("though not separated from MOMA-TD3's")
    # lower at p < 0.05
    row, learning = _finals([9.0, 9.1, 8.9, 9.2, 8.8], BASE)
    assert claims.claim_final_improvement(row, learning, 5)["why"] == (
        "E2M2 ends lower (p < 0.05)")
    # +30% of the means, but the spread hides it and 22% is not rejected either
    row, learning = _finals([5.0, 20.0, 13.0, 8.0, 19.0], BASE)
    result = claims.claim_final_improvement(row, learning, 5)
    assert result["verdict"] == "cannot tell with 5 seeds"
    assert result["measured"].startswith("+30.0% (bootstrap 95% CI [+0.0%, +50.0%]), Welch p "
                                         "= 0.")
    assert "against +22%: Welch p = " in result["measured"]
    # 2 seeds: Welch decides nothing, however far apart
    row, learning = _finals([13.0, 13.1], [10.0, 10.1])
    assert claims.claim_final_improvement(row, learning, 2)["verdict"] == (
        "cannot tell with 2 seeds")
    # no baseline hypervolume: no improvement to measure (not "smaller than 22%")
    row, learning = _finals([3.0, 4.0, 5.0], [0.0, 0.0, 0.0])
    result = claims.claim_final_improvement(row, learning, 3)
    assert (result["measured"], result["verdict"]) == ("n/a", "cannot tell with 3 seeds")


def _learning(column, candidate, baseline):
    return pd.DataFrame({"method": ["e2m2"] * len(candidate) + ["moma-td3"] * len(baseline),
                         column: candidate + baseline})


def _levels(candidate, baseline, level=5.0):
    return _learning("steps_to_level", candidate, baseline).assign(convergence_level=level)


def test_gap_early_and_persistent():
    curves = pd.DataFrame({"step": [0, 50, 100, 150, 200] * 2,
                           "method": ["e2m2"] * 5 + ["moma-td3"] * 5,
                           "mean": [1.0, 3.0, 4.0, 5.0, 6.0, 1.5, 2.0, 2.5, 3.0, 3.5]})
    # ahead from step 50 = a quarter of the budget; step 0 (behind here) does not count
    separated = _learning("auc", [5.0, 6.0, 7.0, 8.0, 9.0], [1.0, 2.0, 3.0, 4.0, 4.5])
    result = claims.claim_early_and_persistent(curves, separated, 5)
    assert result["verdict"] == "holds"
    assert "ahead from step 50 to the end (4 of 4 evaluations after step 0 ahead)" in \
        result["measured"]
    # behind at step 50: ahead from step 100, half the budget
    late = curves.copy()
    late.loc[(late["step"] == 50) & (late["method"] == "e2m2"), "mean"] = 1.9
    result = claims.claim_early_and_persistent(late, separated, 5)
    assert result["verdict"] == "cannot tell with 5 seeds"
    assert result["why"] == "ahead only from step 100, later than 25% of the budget"
    # 3 seeds that all order one way: the bootstrap interval is [1, 1], but the rank test's
    # smallest p at 3 against 3 is 0.1
    three = _learning("auc", [5.0, 6.0, 7.0], [1.0, 2.0, 3.0])
    assert claims.claim_early_and_persistent(curves, three, 3)["verdict"] == (
        "cannot tell with 3 seeds")
    behind_at_the_end = curves.copy()
    behind_at_the_end.loc[behind_at_the_end["step"] == 200, "mean"] = [2.0, 3.0]
    result = claims.claim_early_and_persistent(behind_at_the_end, separated, 5)
    assert result["verdict"] == "cannot tell with 5 seeds"
    assert "behind at the last evaluation" in result["measured"]
    assert "does not persist" in result["why"]
    reversed_ = _learning("auc", [1.0, 2.0, 3.0, 4.0, 4.5], [5.0, 6.0, 7.0, 8.0, 9.0])
    assert claims.claim_early_and_persistent(curves, reversed_, 5)["verdict"] == "does not hold"
    # a method without a time-averaged HV (one evaluation): cannot tell, not a crash
    assert claims.claim_early_and_persistent(curves, _learning("auc", [math.nan] * 5, [
        1.0] * 5), 5)["verdict"] == "cannot tell with 5 seeds"


def test_faster_counts_a_run_that_never_settles_as_the_slowest():
    sooner = _levels([100.0, 150.0, 200.0, 250.0, 280.0], [300.0, 350.0, 400.0, 450.0, 500.0])
    assert claims.claim_faster(sooner, 5)["verdict"] == "holds"
    # two E2M2 runs never settle above the level: they are not left out, they rank last
    # (P = (3 x 5 + 2 x 0) / 25 = 0.6, no longer "holds")
    censored = _levels([100.0, 150.0, 200.0, math.inf, math.inf],
                       [300.0, 350.0, 400.0, 450.0, 500.0])
    result = claims.claim_faster(censored, 5)
    assert result["verdict"] == "cannot tell with 5 seeds"
    assert "P(E2M2 sooner) 0.60" in result["measured"]
    assert "E2M2 0k (3 of 5 seeds settle there)" in result["measured"]  # median 200 steps
    # no E2M2 run settles, every MOMA-TD3 run does: does not hold
    never = _levels([math.inf] * 5, [300.0, 350.0, 400.0, 450.0, 500.0])
    result = claims.claim_faster(never, 5)
    assert result["verdict"] == "does not hold"
    assert "E2M2 never (0 of 5 seeds settle there)" in result["measured"]
    mixed = _levels([100.0, 400.0], [300.0, 200.0])
    assert claims.claim_faster(mixed, 2)["verdict"] == "cannot tell with 2 seeds"
    # no common level (a method did not gain on average)
    assert claims.claim_faster(_levels([100.0] * 5, [200.0] * 5, math.nan), 5)[
        "measured"] == "no common level"


def _speed_and_end(steps_c, steps_b, final_c, final_b):
    """A learning table of 5 + 5 runs: steps to the level, to 90% of the gain (the same), to
    50% (half of it), AUC, final HV."""
    table = pd.DataFrame({"method": ["e2m2"] * len(steps_c) + ["moma-td3"] * len(steps_b),
                          "steps_to_level": steps_c + steps_b,
                          "final_hypervolume": final_c + final_b})
    return table.assign(steps_to_90pct=table["steps_to_level"],
                        steps_to_50pct=table["steps_to_level"] / 2, convergence_level=3.0,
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
    assert three["answer"] == ("neither can be told with 3 seeds (the point estimates: E2M2 "
                               "sooner, lower)")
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
    """3 seeds per method whose steps to the level all tie within each method and order one way:
    the bootstrap interval of P(E2M2 sooner) is [1, 1], but no rank test of 3 against 3
    reaches p < 0.05 (scipy's default would have said 0.047 and "holds")."""
    tied = _levels([300e3] * 3, [500e3] * 3)
    result = claims.claim_faster(tied, 3)
    assert result["verdict"] == "cannot tell with 3 seeds"
    assert "P(E2M2 sooner) 1.00 [1.00, 1.00]" in result["measured"]
    five = _levels([300e3] * 5, [500e3] * 5)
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


def _weights(seeds):
    """seeds[seed][agent] = the weight of expert 0 at each preference (expert 1: the rest)."""
    rows = []
    for seed, agents in enumerate(seeds):
        for agent, first in enumerate(agents):
            n = len(first)
            for pref, a in enumerate(first):
                for expert, alpha in enumerate((a, 1.0 - a)):
                    rows.append({"env": "Ant-2x4", "method": "e2m2", "seed": seed,
                                 "pref_index": pref, "w_speed": pref / (n - 1),
                                 "w_efficiency": 1 - pref / (n - 1), "agent": agent,
                                 "expert": expert, "alpha": alpha})
    return pd.DataFrame(rows)


SWITCHES = [0.95, 0.5, 0.05]  # expert 0 at one end, expert 1 at the other: TV 0.9
FROZEN = [0.6, 0.6, 0.6]  # one blend everywhere: TV 0


def test_specialisation_is_tested_against_untrained_routers():
    from e2m2.analysis import routing

    grid = np.array([[0.0, 1.0], [0.5, 0.5], [1.0, 0.0]])
    untrained = routing.untrained_tv_max(grid, n_experts=2, n_agents=2)
    low, high = np.quantile(untrained, [0.05, 0.95])
    # an untrained 2-expert router moves its blend by at most ~0.61 (logit range +-1.41)
    assert 0.0 < low < 0.2 < high < 0.61
    # every seed's routers move more than 95% of untrained ones: 5 of 5, binomial p = 0.05^5
    result = claims.claim_specialisation(_weights([[SWITCHES, SWITCHES]] * 5))
    assert result["verdict"] == "holds"
    assert ("5 of 5 seeds above that with every agent switching its dominant expert along w "
            "(binomial p = 3.1e-07), 0 below (p = 1)") in result["measured"]
    # 1 of 5 above: what chance gives 23% of the time
    typical = [0.5, 0.6, 0.7]  # TV 0.2, between the untrained quantiles
    result = claims.claim_specialisation(_weights([[SWITCHES, SWITCHES]]
                                                  + [[typical, typical]] * 4))
    assert result["verdict"] == "cannot tell with 5 seeds"
    assert "binomial p = 0.23" in result["measured"]
    # routers that ignore w, at every seed: flattened below what untrained routers do
    assert claims.claim_specialisation(_weights([[FROZEN, FROZEN]] * 3))["verdict"] == (
        "does not hold")
    # seeds that disagree: 2 specialise, 2 flattened (each p = 0.023), 1 typical
    result = claims.claim_specialisation(_weights([[SWITCHES, SWITCHES]] * 2 + [
        [FROZEN, FROZEN]] * 2 + [[typical, typical]]))
    assert (result["verdict"], result["why"]) == ("cannot tell with 5 seeds", "the seeds "
                                                  "disagree: more specialise and more flattened "
                                                  "than chance gives")
    # one agent switching and one frozen: the seed's mean TV (0.45) is high, but it does not
    # route distinct regions to distinct experts with every agent
    assert claims.claim_specialisation(_weights([[SWITCHES, FROZEN]] * 3))["verdict"] == (
        "cannot tell with 3 seeds")
    # one expert leads everywhere (0.98 -> 0.52): the blend moves, but no region goes to
    # another expert
    leading = [0.98, 0.75, 0.52]
    assert claims.claim_specialisation(_weights([[leading, leading]] * 3))["verdict"] == (
        "cannot tell with 3 seeds")
    assert claims.claim_specialisation(None)["verdict"] == "cannot tell"


def _fronts(hv_c, hv_b, card_c, card_b):
    return pd.DataFrame({"method": ["e2m2"] * len(hv_c) + ["moma-td3"] * len(hv_b),
                         "hypervolume": hv_c + hv_b, "cardinality": card_c + card_b})


def test_front_claim_needs_higher_hv_more_points_and_faster_best_solutions():
    hv_c, hv_b = [13.0, 13.1, 12.9, 13.2, 12.8], BASE
    speed = {"e2m2": np.array([6.0, 7.0, 8.0, 9.0, 10.0]),
             "moma-td3": np.array([1.0, 2.0, 3.0, 4.0, 5.0])}
    many, few = [20.0, 21.0, 22.0, 23.0, 24.0], [4.0, 5.0, 6.0, 7.0, 8.0]
    result = claims.claim_front(_fronts(hv_c, hv_b, many, few), speed, "speed", 5)
    assert result["verdict"] == "holds"
    assert result["measured"].startswith("HV difference of the means +3 (Welch p = 0.00); "
                                         "cardinality 22.0 vs 6.0, P(E2M2 more points) 1.00")
    # higher HV and faster, but fewer points: not "more diverse"
    result = claims.claim_front(_fronts(hv_c, hv_b, few, many), speed, "speed", 5)
    assert result["verdict"] == "does not hold"
    assert result["why"] == "MOMA-TD3's fronts are ahead at these seeds in cardinality"
    # the same number of points: the diversity part is not shown
    result = claims.claim_front(_fronts(hv_c, hv_b, many, many), speed, "speed", 5)
    assert result["verdict"] == "cannot tell with 5 seeds"
    assert result["why"] == "E2M2 ahead in HV, best speed return; the rest does not separate"
    assert claims.claim_front(_fronts(hv_c[:2], hv_b[:2], many[:2], few[:2]),
                              {m: v[:2] for m, v in speed.items()}, "speed", 2)[
        "verdict"] == "cannot tell with 2 seeds"


def test_the_claims_sections_helpers_on_small_cases():
    from e2m2.analysis import reliability, report

    # the median over every seed, one that never takes off counted after all that do
    assert reliability._censored_median(pd.Series([200e3, math.nan, 550e3])) == "550k"
    assert reliability._censored_median(pd.Series([math.nan, math.nan, 100e3])) == "never"
    assert reliability._censored_median(pd.Series([], dtype=float)) == "n/a"
    paper = report._paper_setting("Ant-2x4", 2_000_000, (0.0, -3000.0),
                                  {"e2m2": 5, "moma-td3": 5})
    assert paper.startswith("The paper's setting (Ant-2x4, 2,000,000 steps, reference point ")
    assert paper.endswith("with 5 and 5 seeds (the paper: 5).")
    half = report._paper_setting("Ant-2x4", 1_000_000, (0.0, -3000.0),
                                 {"e2m2": 3, "moma-td3": 3})
    assert half.startswith("Not the paper's setting: 1,000,000 steps (the paper: 2,000,000); "
                           "3 and 3 seeds (the paper: 5).")
    other = report._paper_setting("HalfCheetah-2x3", 500_000, (-1000.0, -1000.0),
                                  {"e2m2": 3, "moma-td3": 3})
    assert other.count("(the paper: ") == 4  # env, steps, reference point, seeds
    fronts = pd.DataFrame({"method": ["e2m2"] * 3 + ["moma-td3"] * 3, "seed": [0, 1, 2] * 2,
                           "hypervolume": [1.0, 3.0, 2.0, 5.0, 5.0, 4.0]})
    # seed 0: the lowest of E2M2's 3; tied first of MOMA-TD3's (ties share the better rank)
    assert report._seed_ranks(fronts, 0) == {"E2M2": (3, 3),
                                             "MOMA-AC (TD3, parameter-matched)": (1, 3)}
