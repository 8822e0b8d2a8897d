"""The paper's claims, point by point, against one set: what was measured, a verdict and why.

Each claim of the E2M2 paper about its comparison with the parameter-matched MOMA-TD3 gets a
row: the number measured on the set, a verdict (:data:`VERDICTS`) and the reason. A verdict
of "holds" or "does not hold" needs a test that separates the methods at these seeds (Welch's
p < 0.05, or a probability of improvement whose 95% interval excludes 1/2 with a two-sided
Mann-Whitney p < 0.05, which 3 seeds per method can never reach and 5 can,
:func:`smallest_rank_p`); otherwise it is
"cannot tell with N seeds", whatever the means say. Welch's test decides nothing with fewer
than :data:`MIN_WELCH_SEEDS` seeds per method. Each claim is tested at 0.05 on its own (no
correction for the five claims together); a claim that needs several tests to hold (Figure 2's)
is the more likely to read "does not hold" by chance. Never imports torch.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats as scipy_stats

from e2m2.analysis import fewseeds, routing
from e2m2.analysis.stats import DETECTION_ALPHA, welch_test
from e2m2.methods import BASELINE, CANDIDATE

HOLDS, FAILS, UNCLEAR = "holds", "does not hold", "cannot tell"
VERDICTS = (HOLDS, FAILS, UNCLEAR)
"""The verdicts of a claim; :data:`UNCLEAR` is written "cannot tell with N seeds"."""
PAPER_IMPROVEMENT = 0.22
"""The paper's headline: E2M2's final hypervolume 22% above the matched MOMA-TD3's."""
EARLY_SHARE = 0.25
"""The gap "emerges early" when E2M2's mean leads from this share of the budget on. The paper
does not say how early; a quarter of the budget (500k of its 2M steps) is this project's
reading, stated in the verdict."""
MIN_WELCH_SEEDS = 3
"""Welch's test decides a claim only with at least this many seeds per method: with 2 its t
has 1-2 degrees of freedom and its p rests wholly on the runs being normal, which 2 runs
cannot show."""
SPECIALISATION_QUANTILE = 0.95
"""A seed's routers move with w beyond chance when their mean ``tv_max`` exceeds this quantile
of untrained routers' (:func:`e2m2.analysis.routing.untrained_tv_max`), and less than chance
below ``1 -`` it; under the untrained reference each happens to a seed with probability
``1 -`` this, which the binomial test of :func:`claim_specialisation` counts against."""


def _seeds(n_seeds: int) -> str:
    return f"{n_seeds} seed" + ("" if n_seeds == 1 else "s")


def _unclear(n_seeds: int) -> str:
    return f"{UNCLEAR} with {_seeds(n_seeds)}"


EXACT_RANK_PARTITIONS = 50_000
"""Up to this many ways of splitting the pooled runs into the two samples
(``C(n_x + n_y, n_x)``: 252 for 5 against 5, 48,620 for 9 against 9), :func:`rank_test_p`
enumerates them all; beyond it, the normal approximation is close."""


def rank_test_p(x: np.ndarray, y: np.ndarray) -> float:
    """Two-sided Mann-Whitney U test of ``x`` against ``y``; NaN with an empty sample or a NaN.

    Exact for a handful of seeds, ties included: the share of the splits of the pooled runs
    into samples of these sizes whose rank sum (mid-ranks for ties) is at least as far out
    as the observed one, on the nearer side, doubled and at most 1 (what
    ``scipy.stats.mannwhitneyu`` gives with a ``PermutationMethod`` that enumerates every
    split, which refuses a sample of one run), so it is never below :func:`smallest_rank_p`.
    scipy's default switches to the normal approximation at the first tie: with 3 seeds it
    gives p = 0.047 for [2, 2, 2] against [1, 1, 1] (exact: 0.1), and ties are common here
    (steps to 90% of the gain are evaluation steps). Beyond :data:`EXACT_RANK_PARTITIONS`
    splits: scipy's default (the normal approximation, tie-corrected)."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if x.size == 0 or y.size == 0 or np.isnan(x).any() or np.isnan(y).any():
        return math.nan
    if math.comb(x.size + y.size, x.size) > EXACT_RANK_PARTITIONS:
        return float(scipy_stats.mannwhitneyu(x, y, alternative="two-sided").pvalue)
    # twice the mid-ranks are integers: the rank sums compare exactly
    doubled_ranks = np.rint(2 * scipy_stats.rankdata(np.concatenate([x, y]))).astype(np.int64)
    splits = np.array(list(itertools.combinations(range(doubled_ranks.size), x.size)))
    rank_sums = doubled_ranks[splits].sum(axis=1)
    observed = doubled_ranks[:x.size].sum()
    nearer_tail = min(np.mean(rank_sums >= observed), np.mean(rank_sums <= observed))
    return float(min(1.0, 2 * nearer_tail))


def smallest_rank_p(n_x: int, n_y: int) -> float:
    """The smallest two-sided p that :func:`rank_test_p` can give for samples of ``n_x`` and
    ``n_y`` seeds (exact; ties only raise it): that of two samples that do not overlap,
    ``2 / C(n_x + n_y, n_x)``, at most 1 (3 against 3: 0.1; 5 against 5: 2/252 = 0.0079)."""
    if n_x < 1 or n_y < 1:
        return math.nan
    return min(1.0, 2.0 / math.comb(n_x + n_y, n_x))


def rank_test_reach(n_x: int, n_y: int) -> str:
    """Whether the rank test can reach p < 0.05 with ``n_x`` and ``n_y`` seeds, for a
    verdict's explanation: ``"which 3 seeds per method cannot reach"`` or ``"reachable with 5
    seeds per method: the smallest p is 0.0079"``."""
    seeds = (f"{_seeds(n_x)} per method" if n_x == n_y
             else f"{n_x} and {_seeds(n_y)}")
    smallest = smallest_rank_p(n_x, n_y)
    if not smallest < DETECTION_ALPHA:
        return f"which {seeds} cannot reach"
    return f"reachable with {seeds}: the smallest p is {smallest:.2g}"


def _from_probability(poi: tuple[float, float, float], x: np.ndarray, y: np.ndarray
                      ) -> str | None:
    """HOLDS / FAILS when the bootstrap interval of P(X > Y) excludes 1/2 and the rank test
    agrees (p < 0.05: with a handful of seeds the bootstrap interval alone is too narrow,
    e.g. [1, 1] for 2 seeds that all order one way), else None."""
    _, low, high = poi
    if not rank_test_p(x, y) < DETECTION_ALPHA:
        return None
    if math.isfinite(low) and low > 0.5:
        return HOLDS
    if math.isfinite(high) and high < 0.5:
        return FAILS
    return None


def _p(value: float) -> str:
    return f"{value:.2f}" if math.isfinite(value) else "n/a"


def _interval(point: float, low: float, high: float) -> str:
    return f"{point:.2f} [{low:.2f}, {high:.2f}]"


def welch_p(x: np.ndarray, y: np.ndarray) -> float:
    """Two-sided Welch's t-test p of ``x`` against ``y``
    (:func:`e2m2.analysis.stats.welch_test`, whose p the summaries report): NaN with fewer
    than 2 values in either, a NaN, or no spread in both."""
    return welch_test(x, y)[1]


def _too_few_for_welch(n_seeds: int) -> dict[str, str] | None:
    if n_seeds >= MIN_WELCH_SEEDS:
        return None
    return {"verdict": _unclear(n_seeds),
            "why": f"Welch's test decides nothing with fewer than {MIN_WELCH_SEEDS} seeds per "
                   "method (1-2 degrees of freedom)"}


def claim_final_improvement(row: Mapping[str, Any], learning: pd.DataFrame,
                            n_seeds: int) -> dict[str, str]:
    """"Final hypervolume 22% higher": the candidate's row of
    :func:`e2m2.analysis.stats.summarize` (the improvement of the means, its bootstrap
    interval and Welch's p against MOMA-TD3), and Welch's test of E2M2's final hypervolumes
    against 1.22 x MOMA-TD3's (``learning``: :func:`e2m2.analysis.fewseeds.learning_speed`),
    the test of mean(E2M2) = 1.22 mean(MOMA-TD3). Holds when E2M2 is higher at p < 0.05 and
    22% is not rejected (the reason says whether E2M2 is above 22% at p < 0.05 or only
    consistent with it); does not hold when E2M2 is lower at p < 0.05 or below 22% more at
    p < 0.05 (whether or not it is separated from MOMA-TD3). Each is a two-sided p below 0.05
    with its direction: a one-sided test at 0.025."""
    value, low, high = (float(row.get(k, math.nan)) for k in (
        "hv_improvement", "hv_improvement_ci_low", "hv_improvement_ci_high"))
    p = float(row.get("hypervolume_welch_p", math.nan))
    cand = _values(learning, CANDIDATE, "final_hypervolume")
    base = _values(learning, BASELINE, "final_hypervolume")
    paper = 1.0 + PAPER_IMPROVEMENT
    p_paper = welch_p(cand, paper * base)
    if not math.isfinite(value):
        return {"measured": "n/a", "verdict": _unclear(n_seeds),
                "why": "no improvement to measure (MOMA-TD3's mean final HV is 0, or a method "
                       "is missing)"}
    measured = (f"{value:+.1%} (bootstrap 95% CI [{low:+.1%}, {high:+.1%}]), Welch p = {_p(p)};"
                f" against +{PAPER_IMPROVEMENT:.0%}: Welch p = {_p(p_paper)}")
    few = _too_few_for_welch(n_seeds)
    if few is not None:
        return {"measured": measured, **few}
    higher = math.isfinite(p) and p < DETECTION_ALPHA
    below_paper = (math.isfinite(p_paper) and p_paper < DETECTION_ALPHA
                   and cand.mean() < paper * base.mean())
    against = f"Welch of E2M2 against {paper:g} x MOMA-TD3"
    if higher and value <= 0:
        return {"measured": measured, "verdict": FAILS,
                "why": f"E2M2 ends lower (p < {DETECTION_ALPHA:g})"}
    if below_paper:
        return {"measured": measured, "verdict": FAILS,
                "why": f"E2M2's final HV is below {paper:g} x MOMA-TD3's ({against}: p < "
                       f"{DETECTION_ALPHA:g})" + ("" if higher else
                                                  ", though not separated from MOMA-TD3's")}
    if higher:
        above_paper = (math.isfinite(p_paper) and p_paper < DETECTION_ALPHA
                       and cand.mean() > paper * base.mean())
        return {"measured": measured, "verdict": HOLDS,
                "why": f"higher at p < {DETECTION_ALPHA:g}, and " + (
                    f"above 22% more ({against}: p < {DETECTION_ALPHA:g})" if above_paper else
                    f"consistent with 22% more (not rejected: {against}, p = {_p(p_paper)}; "
                    "with a few seeds that test has little power)")}
    return {"measured": measured, "verdict": _unclear(n_seeds),
            "why": f"p >= {DETECTION_ALPHA:g} against MOMA-TD3 and against 22% more: the seeds' "
                   "spread hides a difference of this size (see the seeds needed below)"}


def claim_early_and_persistent(curves: pd.DataFrame, learning: pd.DataFrame,
                               n_seeds: int) -> dict[str, str]:
    """"The gap emerges early and persists to convergence": from the mean curves
    (:func:`e2m2.analysis.stats.aggregate`) after step 0 (the untrained policies differ by
    their draw only) the first step from which E2M2's mean stays ahead to the end, and
    P(E2M2 > MOMA-TD3) of the time-averaged hypervolume, which decides."""
    wide = curves.pivot_table(index="step", columns="method", values="mean").sort_index()
    if CANDIDATE not in wide or BASELINE not in wide:
        return {"measured": "n/a", "verdict": _unclear(n_seeds), "why": "one method only"}
    if len(wide) > 1:
        wide = wide.iloc[1:]
    ahead = (wide[CANDIDATE] > wide[BASELINE]).to_numpy()
    steps = wide.index.to_numpy()
    behind = np.flatnonzero(~ahead)
    since = (steps[behind[-1] + 1] if behind.size and behind[-1] + 1 < steps.size
             else (steps[0] if not behind.size else math.nan))
    auc_c, auc_b = _values(learning, CANDIDATE, "auc"), _values(learning, BASELINE, "auc")
    if auc_c.size == 0 or auc_b.size == 0:
        return {"measured": "n/a", "verdict": _unclear(n_seeds),
                "why": "no time-averaged HV: a method has fewer than 2 evaluations"}
    poi = fewseeds.improvement_probability_interval([auc_c], [auc_b])
    lead = (f"E2M2's mean ahead from step {since:,.0f} to the end" if math.isfinite(since)
            else "E2M2's mean behind at the last evaluation")
    measured = (f"{lead} ({int(ahead.sum())} of {ahead.size} evaluations after step 0 ahead); "
                f"P(E2M2 > MOMA-TD3) of the time-averaged HV {_interval(*poi)}")
    verdict = _from_probability(poi, auc_c, auc_b)
    early = math.isfinite(since) and since <= EARLY_SHARE * steps[-1]
    if verdict == HOLDS and early:
        return {"measured": measured, "verdict": HOLDS,
                "why": f"ahead from within the first {EARLY_SHARE:.0%} of the budget (this "
                       "project's reading of early), and the area's interval excludes 1/2"}
    if verdict == FAILS:
        return {"measured": measured, "verdict": FAILS,
                "why": "MOMA-TD3's time-averaged HV is higher (interval below 1/2)"}
    if verdict is None:
        why = ("the seeds do not separate: the interval of P(E2M2 > MOMA-TD3) includes 1/2 "
               "or the rank test's p >= 0.05")
    elif not math.isfinite(since):
        why = ("more area under E2M2's curve, but its mean is behind at the last evaluation: "
               "the gap does not persist to the end")
    else:
        why = f"ahead only from step {since:,.0f}, later than {EARLY_SHARE:.0%} of the budget"
    return {"measured": measured, "verdict": _unclear(n_seeds), "why": why}


def _values(learning: pd.DataFrame, method: str, column: str) -> np.ndarray:
    values = learning.loc[learning["method"] == method, column].to_numpy(dtype=np.float64)
    return values[np.isfinite(values)]


def _steps_to_level(learning: pd.DataFrame, method: str) -> np.ndarray:
    """A method's steps to stay above the common level, ``inf`` (never settled) kept."""
    if "steps_to_level" not in learning:
        return np.array([])
    values = learning.loc[learning["method"] == method, "steps_to_level"].to_numpy(
        dtype=np.float64)
    return values[~np.isnan(values)]


def _median_steps(values: np.ndarray) -> str:
    median = float(np.median(values)) if values.size else math.nan
    return "never" if median == math.inf else f"{median / 1000:,.0f}k" if math.isfinite(
        median) else "n/a"


def claim_faster(learning: pd.DataFrame, n_seeds: int) -> dict[str, str]:
    """"E2M2 converges faster": the steps each run takes to stay above its env's common
    level (:func:`e2m2.analysis.fewseeds.convergence_level`, the same for both methods), a
    run that never settles there counted later than every run that does; P(E2M2 sooner)
    and the rank test decide."""
    levels = learning["convergence_level"].to_numpy(dtype=np.float64) if (
        "convergence_level" in learning) else np.array([])
    level = float(levels[np.isfinite(levels)][0]) if np.isfinite(levels).any() else math.nan
    cand, base = _steps_to_level(learning, CANDIDATE), _steps_to_level(learning, BASELINE)
    if not math.isfinite(level) or cand.size == 0 or base.size == 0:
        return {"measured": "no common level", "verdict": _unclear(n_seeds),
                "why": "a method's mean final HV is not above the runs' start (or a method is "
                       "missing): no level both reach"}

    def settled(values: np.ndarray) -> str:
        return f"{int(np.isfinite(values).sum())} of {values.size}"

    poi = fewseeds.improvement_probability_interval([-cand], [-base])
    measured = (f"steps until the HV stays above {level:.3g} ({fewseeds.CONVERGENCE_SHARE:.0%}"
                f" of the way from the start to the lower method's mean final HV), median: "
                f"E2M2 {_median_steps(cand)} ({settled(cand)} seeds settle there), MOMA-TD3 "
                f"{_median_steps(base)} ({settled(base)}); P(E2M2 sooner) {_interval(*poi)}")
    return _probability_claim(poi, -cand, -base, measured, "sooner", n_seeds)


def _probability_claim(poi: tuple[float, float, float], x: np.ndarray, y: np.ndarray,
                       measured: str, better: str, n_seeds: int) -> dict[str, str]:
    """A claim decided by P(X > Y) (:func:`_from_probability`), ``better`` naming what X > Y
    means for E2M2 ("sooner", "higher")."""
    verdict = _from_probability(poi, x, y)
    if verdict is None:
        return {"measured": measured, "verdict": _unclear(n_seeds),
                "why": f"the seeds do not separate: the interval of P(E2M2 {better}) includes "
                       "1/2 or the rank test's p >= 0.05"}
    return {"measured": measured, "verdict": verdict,
            "why": f"the interval of P(E2M2 {better}) is " + ("above" if verdict == HOLDS
                                                             else "below") + " 1/2"}


def ends_higher(learning: pd.DataFrame, n_seeds: int) -> dict[str, str]:
    """Does E2M2 end higher: P(E2M2 > MOMA-TD3) of each run's final hypervolume (last
    training evaluation) with its bootstrap interval, and the rank test."""
    cand, base = _values(learning, CANDIDATE, "final_hypervolume"), _values(
        learning, BASELINE, "final_hypervolume")
    if cand.size == 0 or base.size == 0:
        return {"measured": "n/a", "verdict": _unclear(n_seeds), "why": "one method only"}
    poi = fewseeds.improvement_probability_interval([cand], [base])
    measured = (f"final HV {cand.mean() / base.mean() - 1:+.1%} (means); P(E2M2 higher) "
                f"{_interval(*poi)}, rank test p = {_p(rank_test_p(cand, base))}")
    return _probability_claim(poi, cand, base, measured, "higher", n_seeds)


def faster_and_higher(learning: pd.DataFrame, n_seeds: int) -> dict[str, str]:
    """Whether E2M2 learns faster (:func:`claim_faster`: steps to stay above the common level) and
    whether it ends higher (:func:`ends_higher`), and the two together: ``faster``, ``higher``
    (each ``measured`` and ``verdict``), ``steps`` (the mean steps to 50% and 90% of the
    final gain and the time-averaged HV per method) and ``answer``: "both", "learns faster
    only", "ends higher only", "neither" (each shown, or its opposite shown), or what
    cannot be told with these seeds."""
    faster, higher = claim_faster(learning, n_seeds), ends_higher(learning, n_seeds)

    def mean_of(method: str, column: str) -> float:
        values = _values(learning, method, column)
        return float(values.mean()) if values.size else math.nan

    def kilo(value: float) -> str:
        return f"{value / 1000:,.0f}k" if math.isfinite(value) else "n/a"

    def scientific(value: float) -> str:
        return f"{value:.2e}".replace("e+0", "e").replace("e+", "e")

    steps = "; ".join(
        f"{label} {kilo(mean_of(CANDIDATE, column))} vs {kilo(mean_of(BASELINE, column))}"
        for label, column in (("50% of the gain", "steps_to_50pct"),
                              ("90%", "steps_to_90pct"))) + (
        f"; time-averaged HV {scientific(mean_of(CANDIDATE, 'auc'))} vs "
        f"{scientific(mean_of(BASELINE, 'auc'))}")
    to_level = [_steps_to_level(learning, m) for m in (CANDIDATE, BASELINE)]
    # the direction of P(E2M2 sooner), which decides the verdict (a median could say
    # otherwise); none when no run of either settles at the level
    settles = any(np.isfinite(v).any() for v in to_level)
    share = (fewseeds.probability_of_improvement(-to_level[0], -to_level[1])
             if settles and all(v.size for v in to_level) else math.nan)
    sooner = math.nan if math.isnan(share) else 0.5 - share
    above = mean_of(CANDIDATE, "final_hypervolume") - mean_of(BASELINE, "final_hypervolume")
    directions = []
    if math.isfinite(sooner):
        directions.append("sooner" if sooner < 0 else "later" if sooner > 0 else "as soon")
    if math.isfinite(above):
        directions.append("higher" if above > 0 else "lower" if above < 0 else "as high")
    means = ", ".join(directions)
    known = {faster["verdict"], higher["verdict"]} <= {HOLDS, FAILS}
    if faster["verdict"] == HOLDS and higher["verdict"] == HOLDS:
        answer = "both"
    elif known:
        answer = {(HOLDS, FAILS): "learns faster only (ends lower)",
                  (FAILS, HOLDS): "ends higher only (learns slower)",
                  (FAILS, FAILS): "neither (slower and lower)"}[
            (faster["verdict"], higher["verdict"])]
    elif HOLDS in (faster["verdict"], higher["verdict"]):
        shown = "learns faster" if faster["verdict"] == HOLDS else "ends higher"
        answer = f"{shown}; the other cannot be told with {_seeds(n_seeds)}"
    elif FAILS in (faster["verdict"], higher["verdict"]):
        shown = "learns slower" if faster["verdict"] == FAILS else "ends lower"
        answer = f"{shown}; the other cannot be told with {_seeds(n_seeds)}"
    else:
        answer = f"neither can be told with {_seeds(n_seeds)}" + (
            f" (the point estimates: E2M2 {means})" if means else "")
    return {"faster": faster["measured"], "faster_verdict": faster["verdict"],
            "higher": higher["measured"], "higher_verdict": higher["verdict"],
            "steps": steps, "answer": answer}


def _per_seed(front_runs: pd.DataFrame, method: str, column: str) -> np.ndarray:
    values = front_runs.loc[front_runs["method"] == method, column].to_numpy(dtype=np.float64)
    return values[np.isfinite(values)]


def claim_front(front_runs: pd.DataFrame, best_returns: Mapping[str, np.ndarray],
                objective: str, n_seeds: int) -> dict[str, str]:
    """"Figure 2: a front more dominant and more diverse, with substantially higher speed":
    per seed, the final front's hypervolume (Welch, from :data:`MIN_WELCH_SEEDS` seeds), its
    cardinality (more non-dominated points: one common measure of a more diverse front; it
    says nothing of their spread, which the summary's sparsity and Figure 2 show) and its best
    ``objective`` return
    (each P(E2M2 > MOMA-TD3) with the rank test). Holds when all three separate in E2M2's
    favour; does not hold when any separates the other way. ``front_runs``: one row per
    (method, seed) with ``hypervolume`` and ``cardinality`` of its final front (the sweep,
    else the last training evaluation: then its HV test is that of the first claim). "At
    comparable or better efficiency" is drawn in Figure 2, not tested."""
    hv_c, hv_b = (_per_seed(front_runs, m, "hypervolume") for m in (CANDIDATE, BASELINE))
    card_c, card_b = (_per_seed(front_runs, m, "cardinality") for m in (CANDIDATE, BASELINE))
    speed_c, speed_b = (np.asarray(best_returns[m], dtype=np.float64)
                        for m in (CANDIDATE, BASELINE))
    p = welch_p(hv_c, hv_b)
    diff = float(hv_c.mean() - hv_b.mean()) if hv_c.size and hv_b.size else math.nan
    poi_card = fewseeds.improvement_probability_interval([card_c], [card_b])
    poi_speed = fewseeds.improvement_probability_interval([speed_c], [speed_b])
    measured = (f"HV difference of the means {diff:+.3g} (Welch p = {_p(p)}); cardinality "
                f"{card_c.mean():.1f} vs {card_b.mean():.1f}, P(E2M2 more points) "
                f"{_interval(*poi_card)}; best {objective} return {speed_c.mean():,.0f} vs "
                f"{speed_b.mean():,.0f}, P(E2M2 faster) {_interval(*poi_speed)}")
    # with too few seeds for Welch the HV part cannot decide; the rank tests still can
    dominant = (HOLDS if diff > 0 else FAILS) if (
        n_seeds >= MIN_WELCH_SEEDS and math.isfinite(p) and p < DETECTION_ALPHA) else None
    parts = {"HV": dominant, "cardinality": _from_probability(poi_card, card_c, card_b),
             f"best {objective} return": _from_probability(poi_speed, speed_c, speed_b)}
    if all(v == HOLDS for v in parts.values()):
        return {"measured": measured, "verdict": HOLDS,
                "why": f"higher HV at p < 0.05, more points and a higher best {objective} "
                       "return (intervals above 1/2, rank p < 0.05)"}
    against = [name for name, v in parts.items() if v == FAILS]
    if against:
        return {"measured": measured, "verdict": FAILS,
                "why": "MOMA-TD3's fronts are ahead at these seeds in " + ", ".join(against)}
    shown = [name for name, v in parts.items() if v == HOLDS]
    few = (f" (the HV's Welch test needs {MIN_WELCH_SEEDS} seeds per method)"
           if n_seeds < MIN_WELCH_SEEDS else "")
    return {"measured": measured, "verdict": _unclear(n_seeds),
            "why": ("E2M2 ahead in " + ", ".join(shown) + "; the rest does not separate" if shown
                    else f"neither the HV, the cardinality nor the best {objective} return "
                         "separates the methods") + few}


def claim_specialisation(weights: pd.DataFrame | None) -> dict[str, str]:
    """"Experts specialise in distinct regions of the front", per seed (the seeds are the
    units): its routers move their blend along w beyond chance (the mean over its agents of
    ``tv_max`` of :func:`e2m2.analysis.routing.collapse_diagnostic` above the
    :data:`SPECIALISATION_QUANTILE` quantile of untrained routers' on the same grid,
    :func:`e2m2.analysis.routing.untrained_tv_max`), and every agent of it routes different
    regions of w to different experts (its dominant expert changes along w) and is not frozen;
    it has flattened when that mean is below the untrained routers' lower quantile. Under the
    untrained reference each happens to a seed with probability at most ``1 -``
    :data:`SPECIALISATION_QUANTILE`, so a one-sided binomial test over the seeds decides:
    holds when more seeds specialise than chance gives (p < 0.05), does not hold when more
    have flattened, cannot tell otherwise or when both are significant (seeds that disagree).
    Which expert leads where is in the routing figures."""
    if weights is None or weights.empty:
        return {"measured": "no routing analysis in this set", "verdict": UNCLEAR,
                "why": "the router weights were not computed"}
    agents = routing.collapse_diagnostic(weights).agents
    keys = [c for c in ("env", "method", "seed") if c in agents.columns]
    by_seed = agents.groupby(keys) if keys else agents.groupby(lambda _: 0)
    per_seed = by_seed["tv_max"].mean().to_numpy()
    every_agent_switches = by_seed.apply(
        lambda a: bool(((a["n_modes"] >= 2) & ~a["frozen"]).all())).to_numpy(dtype=bool)
    n_agents = int(agents["agent"].nunique())
    n_experts = int(weights["expert"].max()) + 1
    untrained = routing.untrained_tv_max(routing.router_grid(weights), n_experts, n_agents)
    chance = 1.0 - SPECIALISATION_QUANTILE
    upper, lower = np.quantile(untrained, [SPECIALISATION_QUANTILE, chance])
    special = int(((per_seed > upper) & every_agent_switches).sum())
    flat = int((per_seed < lower).sum())
    n_seeds = per_seed.size
    p_special = float(scipy_stats.binomtest(special, n_seeds, chance, "greater").pvalue)
    p_flat = float(scipy_stats.binomtest(flat, n_seeds, chance, "greater").pvalue)
    measured = (f"the blend moves along w by TV {', '.join(f'{v:.2f}' for v in per_seed)} "
                f"(per seed, mean over its {n_agents} agents; untrained routers: median "
                f"{np.median(untrained):.2f}, {1 - 2 * chance:.0%} within "
                f"[{lower:.2f}, {upper:.2f}]); {special} of {n_seeds} seeds above that with "
                f"every agent switching its dominant expert along w (binomial p = "
                f"{p_special:.2g}), {flat} below (p = {p_flat:.2g}); "
                f"{int(agents['n_dead'].sum())} dead experts in all")
    if p_special < DETECTION_ALPHA and p_flat < DETECTION_ALPHA:
        return {"measured": measured, "verdict": _unclear(n_seeds),
                "why": "the seeds disagree: more specialise and more flattened than chance gives"}
    if p_special < DETECTION_ALPHA:
        return {"measured": measured, "verdict": HOLDS,
                "why": f"more seeds than chance gives (p < {DETECTION_ALPHA:g}) route different "
                       "regions of w to different experts, moving more than untrained routers"}
    if p_flat < DETECTION_ALPHA:
        return {"measured": measured, "verdict": FAILS,
                "why": f"more seeds than chance gives (p < {DETECTION_ALPHA:g}) move their blend "
                       "along w less than untrained routers: they flattened"}
    return {"measured": measured, "verdict": _unclear(n_seeds),
            "why": "no more seeds specialise (or flatten) than chance gives among untrained "
                   "routers"}


CLAIMS = ("final hypervolume 22% higher than the matched baseline",
          "the gap emerges early and persists to convergence",
          "E2M2 converges faster",
          "Figure 2: a front both more dominant and more diverse, with substantially higher "
          "speed at comparable or better efficiency",
          "experts specialise in distinct regions of the front")
"""The paper's claims, in the order of :func:`claims_table`."""


def claims_table(summary: pd.DataFrame, front_runs: pd.DataFrame, curves: pd.DataFrame,
                 learning: pd.DataFrame, best_returns: Mapping[str, np.ndarray],
                 objective: str, weights: pd.DataFrame | None) -> pd.DataFrame:
    """One row per claim (:data:`CLAIMS`): ``claim, measured, verdict, why``, for a set's
    env with both methods. ``front_runs`` holds one row per (method, seed) of the final
    fronts (the sweeps, else the last training evaluation) with their ``hypervolume`` and
    ``cardinality``, ``best_returns`` each method's per-seed best ``objective`` return on
    those fronts."""
    rows = {r["method"]: r for r in summary.to_dict("records")}
    n_seeds = int(min(rows[CANDIDATE]["n_seeds"], rows[BASELINE]["n_seeds"]))
    found = [claim_final_improvement(rows[CANDIDATE], learning, n_seeds),
             claim_early_and_persistent(curves, learning, n_seeds),
             claim_faster(learning, n_seeds),
             claim_front(front_runs, best_returns, objective, n_seeds),
             claim_specialisation(weights)]
    return pd.DataFrame([{"claim": claim, **result}
                         for claim, result in zip(CLAIMS, found, strict=True)])


def claims_markdown(table: pd.DataFrame, env: str) -> str:
    """The claims table of one env as Markdown."""
    lines = [f"### {env}\n", "| the paper's claim | measured here | verdict | why |",
             "|---|---|---|---|"]
    lines += [f"| {r.claim} | {r.measured} | **{r.verdict}** | {r.why} |"
              for r in table.itertuples()]
    return "\n".join(lines) + "\n"
