"""The paper's claims, point by point, against one set: what was measured, a verdict and why.

Each claim of the E2M2 paper about its comparison with the parameter-matched MOMA-TD3 gets a
row: the number measured on the set, a verdict (:data:`VERDICTS`) and the reason. A verdict
of "holds" or "does not hold" needs a test that separates the methods at these seeds (Welch's
p < 0.05, or a probability of improvement whose 95% interval excludes 1/2 with a two-sided
Mann-Whitney p < 0.05, which 3 seeds per method can never reach and 5 can,
:func:`smallest_rank_p`); otherwise it is
"cannot tell with N seeds", whatever the means say. Never imports torch.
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
from e2m2.analysis.stats import DETECTION_ALPHA
from e2m2.methods import BASELINE, CANDIDATE

HOLDS, FAILS, UNCLEAR = "holds", "does not hold", "cannot tell"
VERDICTS = (HOLDS, FAILS, UNCLEAR)
"""The verdicts of a claim; :data:`UNCLEAR` is written "cannot tell with N seeds"."""
PAPER_IMPROVEMENT = 0.22
"""The paper's headline: E2M2's final hypervolume 22% above the matched MOMA-TD3's."""
EARLY_SHARE = 0.25
"""The gap "emerges early" when E2M2's mean leads from this share of the budget on."""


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


def claim_final_improvement(row: Mapping[str, Any], n_seeds: int) -> dict[str, str]:
    """"Final hypervolume 22% higher": the candidate's row of
    :func:`e2m2.analysis.stats.summarize`."""
    value, low, high = (float(row.get(k, math.nan)) for k in (
        "hv_improvement", "hv_improvement_ci_low", "hv_improvement_ci_high"))
    p = float(row.get("hypervolume_welch_p", math.nan))
    measured = (f"{value:+.1%} (bootstrap 95% CI [{low:+.1%}, {high:+.1%}]), Welch p = {_p(p)}"
                if math.isfinite(value) else "n/a")
    if math.isfinite(p) and p < DETECTION_ALPHA and value > 0 and high >= PAPER_IMPROVEMENT:
        return {"measured": measured, "verdict": HOLDS,
                "why": f"higher at p < {DETECTION_ALPHA:g}, and 22% is within or below the "
                       "interval"}
    if math.isfinite(p) and p < DETECTION_ALPHA:
        return {"measured": measured, "verdict": FAILS,
                "why": "the difference is significant but " + (
                    "E2M2 ends lower" if value <= 0
                    else "smaller than 22% (22% lies above its interval)")}
    return {"measured": measured, "verdict": _unclear(n_seeds),
            "why": f"p >= {DETECTION_ALPHA:g}: the seeds' spread hides a difference of this "
                   "size (see the seeds needed below)"}


def claim_early_and_persistent(curves: pd.DataFrame, learning: pd.DataFrame,
                               n_seeds: int) -> dict[str, str]:
    """"The gap emerges early and persists to convergence": from the mean curves
    (:func:`e2m2.analysis.stats.aggregate`) the first step from which E2M2's mean stays ahead
    to the end, and P(E2M2 > MOMA-TD3) of the time-averaged hypervolume."""
    wide = curves.pivot_table(index="step", columns="method", values="mean").sort_index()
    if CANDIDATE not in wide or BASELINE not in wide:
        return {"measured": "n/a", "verdict": _unclear(n_seeds), "why": "one method only"}
    ahead = (wide[CANDIDATE] > wide[BASELINE]).to_numpy()
    steps = wide.index.to_numpy()
    behind = np.flatnonzero(~ahead)
    since = (steps[behind[-1] + 1] if behind.size and behind[-1] + 1 < steps.size
             else (steps[0] if not behind.size else math.nan))
    auc_c, auc_b = _values(learning, CANDIDATE, "auc"), _values(learning, BASELINE, "auc")
    poi = fewseeds.improvement_probability_interval([auc_c], [auc_b])
    lead = (f"E2M2's mean ahead from step {since:,.0f} to the end" if math.isfinite(since)
            else "E2M2's mean behind at the last evaluation")
    measured = (f"{lead} ({int(ahead.sum())} of {ahead.size} evaluations ahead); "
                f"P(E2M2 > MOMA-TD3) of the time-averaged HV {_interval(*poi)}")
    verdict = _from_probability(poi, auc_c, auc_b)
    early = math.isfinite(since) and since <= EARLY_SHARE * steps[-1]
    if verdict == HOLDS and early:
        return {"measured": measured, "verdict": HOLDS,
                "why": f"ahead from within the first {EARLY_SHARE:.0%} of the budget, and the "
                       "area's interval excludes 1/2"}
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


def claim_faster(learning: pd.DataFrame, n_seeds: int) -> dict[str, str]:
    """"E2M2 converges faster": steps to 90% of each run's final gain, P(E2M2 needs fewer)."""
    cand, base = _values(learning, CANDIDATE, "steps_to_90pct"), _values(
        learning, BASELINE, "steps_to_90pct")
    if cand.size == 0 or base.size == 0:
        return {"measured": "no run of one method gained", "verdict": _unclear(n_seeds),
                "why": "steps to 90% of the gain need a gain"}
    poi = fewseeds.improvement_probability_interval([-cand], [-base])
    measured = (f"steps to 90% of the final gain: E2M2 {cand.mean() / 1000:,.0f}k, MOMA-TD3 "
                f"{base.mean() / 1000:,.0f}k (means over the {cand.size} and {base.size} "
                f"seeds that gained); P(E2M2 sooner) {_interval(*poi)}")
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
    """Whether E2M2 learns faster (:func:`claim_faster`: steps to 90% of the final gain) and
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
    sooner = mean_of(CANDIDATE, "steps_to_90pct") - mean_of(BASELINE, "steps_to_90pct")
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
            f" (E2M2's means: {means})" if means else "")
    return {"faster": faster["measured"], "faster_verdict": faster["verdict"],
            "higher": higher["measured"], "higher_verdict": higher["verdict"],
            "steps": steps, "answer": answer}


def claim_front(front_row: Mapping[str, Any], base_row: Mapping[str, Any],
                best_returns: Mapping[str, np.ndarray], objective: str,
                n_seeds: int) -> dict[str, str]:
    """"Figure 2: a front more dominant and more diverse, with substantially higher speed":
    the final fronts' hypervolume (Welch), cardinality and best ``objective`` return
    (P(E2M2 > MOMA-TD3))."""
    p = float(front_row.get("hypervolume_welch_p", math.nan))
    diff = float(front_row.get("hypervolume_paired_diff_mean", math.nan))
    poi = fewseeds.improvement_probability_interval([best_returns[CANDIDATE]],
                                                    [best_returns[BASELINE]])
    measured = (f"HV paired difference {diff:+.3g} (Welch p = {_p(p)}); cardinality "
                f"{float(front_row['cardinality_mean']):.1f} vs "
                f"{float(base_row['cardinality_mean']):.1f}; best {objective} return "
                f"{np.mean(best_returns[CANDIDATE]):,.0f} vs "
                f"{np.mean(best_returns[BASELINE]):,.0f}, P(E2M2 > MOMA-TD3) "
                f"{_interval(*poi)}")
    faster = _from_probability(poi, best_returns[CANDIDATE], best_returns[BASELINE])
    if math.isfinite(p) and p < DETECTION_ALPHA and diff > 0 and faster == HOLDS:
        return {"measured": measured, "verdict": HOLDS,
                "why": "higher HV at p < 0.05 and faster best solutions (interval above 1/2)"}
    if (math.isfinite(p) and p < DETECTION_ALPHA and diff < 0) or faster == FAILS:
        return {"measured": measured, "verdict": FAILS,
                "why": "MOMA-TD3's fronts are higher or faster at these seeds"}
    return {"measured": measured, "verdict": _unclear(n_seeds),
            "why": "neither the HV difference nor the best speed separates the methods"}


def claim_specialisation(weights: pd.DataFrame | None) -> dict[str, str]:
    """"Experts specialise in distinct regions of the front": per (seed, agent), whether
    its dominant expert changes along w and its router is not frozen
    (:func:`e2m2.analysis.routing.collapse_diagnostic`)."""
    if weights is None or weights.empty:
        return {"measured": "no routing analysis in this set", "verdict": UNCLEAR,
                "why": "the router weights were not computed"}
    agents = routing.collapse_diagnostic(weights).agents
    special = agents[(agents["n_modes"] >= 2) & ~agents["frozen"]]
    measured = (f"{len(special)} of {len(agents)} (seed, agent) routers switch their dominant "
                f"expert along w and are not frozen; {int(agents['n_dead'].sum())} dead "
                "experts in all")
    if len(special) == len(agents):
        return {"measured": measured, "verdict": HOLDS,
                "why": "every agent of every seed routes different trade-offs to different "
                       "experts"}
    if 2 * len(special) < len(agents):
        return {"measured": measured, "verdict": FAILS,
                "why": "most routers keep one dominant expert or barely move with w"}
    return {"measured": measured, "verdict": UNCLEAR,
            "why": "some routers specialise, others do not"}


CLAIMS = ("final hypervolume 22% higher than the matched baseline",
          "the gap emerges early and persists to convergence",
          "E2M2 converges faster",
          "Figure 2: a front both more dominant and more diverse, with substantially higher "
          "speed at comparable or better efficiency",
          "experts specialise in distinct regions of the front")
"""The paper's claims, in the order of :func:`claims_table`."""


def claims_table(summary: pd.DataFrame, front_summary: pd.DataFrame, curves: pd.DataFrame,
                 learning: pd.DataFrame, best_returns: Mapping[str, np.ndarray],
                 objective: str, weights: pd.DataFrame | None) -> pd.DataFrame:
    """One row per claim (:data:`CLAIMS`): ``claim, measured, verdict, why``, for a set's
    env with both methods. ``front_summary`` is :func:`e2m2.analysis.stats.summarize` of the
    final fronts (the sweeps, else the last training evaluation), ``best_returns`` each
    method's per-seed best ``objective`` return on those fronts."""
    rows = {r["method"]: r for r in summary.to_dict("records")}
    fronts = {r["method"]: r for r in front_summary.to_dict("records")}
    n_seeds = int(min(rows[CANDIDATE]["n_seeds"], rows[BASELINE]["n_seeds"]))
    found = [claim_final_improvement(rows[CANDIDATE], n_seeds),
             claim_early_and_persistent(curves, learning, n_seeds),
             claim_faster(learning, n_seeds),
             claim_front(fronts[CANDIDATE], fronts[BASELINE], best_returns, objective, n_seeds),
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
