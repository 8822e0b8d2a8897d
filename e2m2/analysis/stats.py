"""Statistics over runs: mean +- SEM across seeds, final-step summaries and the bootstrap.

Aggregation follows the paper's Figure 1 (mean +- SEM across seeds on a common step grid) and
its headline number (the relative hypervolume improvement of E2M2 over the parameter-matched
MOMA-AC baseline, "22%"), reported here with its spread across seeds and a bootstrap interval.
Also MOMA-AC's format (mean and standard deviation over seeds) and the tests of a measured
comparison: the paired difference of the final hypervolume and EUM with its bootstrap interval,
and Welch's unequal-variance t-test. Inputs are tidy ``metrics.csv`` frames
(:func:`e2m2.runs.load_results`).
"""

from __future__ import annotations

import math
import numbers
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats as scipy_stats

from e2m2.methods import BASELINE, CANDIDATE
from e2m2.runs import METRIC_NAMES, RUN_KEY


def _require_columns(frame: pd.DataFrame, columns: Sequence[str]) -> None:
    missing = [c for c in columns if c not in frame.columns]
    if missing:
        raise ValueError(f"metrics lack column(s) {missing}; got {list(frame.columns)}")


def _run_name(env: Any, method: Any, seed: Any) -> str:
    return f"{env}/{method}/seed{seed}"


def _check_unique(metrics: pd.DataFrame) -> None:
    """One row per (env, method, seed, step): otherwise two result sets are mixed."""
    repeated = metrics[metrics.duplicated([*RUN_KEY, "step"], keep=False)]
    if not repeated.empty:
        first = repeated.iloc[0]
        raise ValueError(
            f"{len(repeated)} metrics rows repeat an (env, method, seed, step), e.g. "
            f"{_run_name(first['env'], first['method'], first['seed'])} step {first['step']}; "
            "are several profiles or results folders mixed? Load one profile's folder")


def aggregate(metrics: pd.DataFrame, metric: str = "hypervolume") -> pd.DataFrame:
    """Mean and standard error of ``metric`` across seeds at every evaluation step.

    The paper's Figure 1 statistic: for each (env, method, step), ``mean`` over the seeds and
    ``sem = std(ddof=1) / sqrt(n_seeds)`` (NaN for a single seed).

    Every seed of an (env, method) must have been evaluated at the same steps; a seed that
    misses a step of the others (an unfinished or differently configured run) would bias the
    mean at that step, so it is an error rather than silently averaged over fewer seeds.

    Returns:
        columns ``env, method, step, mean, sem, n_seeds``, sorted by env, method, step.

    Raises:
        ValueError: naming the run (env/method/seed) and its missing steps, or repeated rows.
    """
    _require_columns(metrics, (*RUN_KEY, "step", metric))
    columns = ["env", "method", "step", "mean", "sem", "n_seeds"]
    if metrics.empty:
        return pd.DataFrame(columns=columns)
    _check_unique(metrics)
    problems = []
    for (env, method), group in metrics.groupby(["env", "method"], sort=True):
        grid = set(group["step"].tolist())
        for seed, run in group.groupby("seed", sort=True):
            missing = sorted(grid - set(run["step"].tolist()))
            if missing:
                shown = ", ".join(str(s) for s in missing[:20])
                more = f" and {len(missing) - 20} more" if len(missing) > 20 else ""
                problems.append(f"{_run_name(env, method, seed)} lacks step(s) {shown}{more}")
            bad = run[~np.isfinite(run[metric].to_numpy(dtype=np.float64))]
            if not bad.empty:
                problems.append(f"{_run_name(env, method, seed)} has a non-finite {metric} at "
                                f"step(s) {bad['step'].tolist()}")
    if problems:
        raise ValueError(f"cannot aggregate {metric} across seeds on a common step grid: "
                         + "; ".join(problems))
    stats = metrics.groupby(["env", "method", "step"], sort=True)[metric].agg(
        ["mean", "sem", "count"])
    out = stats.reset_index().rename(columns={"count": "n_seeds"})
    out["mean"] = out["mean"].astype(np.float64)
    out["sem"] = out["sem"].astype(np.float64)
    return out[columns]


def mean_sem(values: np.ndarray) -> tuple[float, float]:
    """Mean and SEM (ddof=1) of a 1-D sample; SEM is NaN below 2 values."""
    if values.size == 0:
        return math.nan, math.nan
    sem = float(np.std(values, ddof=1) / math.sqrt(values.size)) if values.size > 1 else math.nan
    return float(np.mean(values)), sem


def sample_std(values: np.ndarray) -> float:
    """Sample standard deviation (ddof=1, Bessel's correction) of a 1-D sample; NaN below 2
    values (one seed has no spread), exactly 0 for equal values (where ``np.std`` can leave a
    round-off residue, e.g. 1.4e-17 for three 0.1s)."""
    values = np.asarray(values, dtype=np.float64)
    if values.size < 2:
        return math.nan
    return 0.0 if np.ptp(values) == 0 else float(np.std(values, ddof=1))


def relative_change(candidate: np.ndarray | float, baseline: np.ndarray | float) -> Any:
    """``(c - b) / |b|``; NaN where the baseline is 0 (a relative change is undefined)."""
    c, b = np.asarray(candidate, dtype=np.float64), np.asarray(baseline, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(b != 0, (c - b) / np.abs(b), np.nan)
    return float(out) if out.ndim == 0 else out


def bootstrap_ci(candidate: np.ndarray, baseline: np.ndarray, n_bootstrap: int,
                 rng: np.random.Generator) -> tuple[float, float]:
    """Percentile bootstrap 95% interval of ``(mean_c - mean_b) / |mean_b|``.

    The seeds of each method are resampled independently with replacement (Efron and
    Tibshirani, 1993, ch. 13). Fewer than 2 seeds in either method gives NaNs: a single seed
    has no spread to resample, and a degenerate interval would look like certainty.
    """
    if candidate.size < 2 or baseline.size < 2:
        return math.nan, math.nan
    cand = candidate[rng.integers(0, candidate.size, size=(n_bootstrap, candidate.size))]
    base = baseline[rng.integers(0, baseline.size, size=(n_bootstrap, baseline.size))]
    ratios = relative_change(cand.mean(axis=1), base.mean(axis=1))
    ratios = ratios[np.isfinite(ratios)]
    if ratios.size == 0:
        return math.nan, math.nan
    low, high = np.percentile(ratios, [2.5, 97.5])
    return float(low), float(high)


def paired_differences(candidate: pd.Series, baseline: pd.Series) -> np.ndarray:
    """``candidate[s] - baseline[s]`` for every seed ``s`` (the index) present in both, in seed
    order: the per-seed differences of a paired comparison (the same seed is one pair)."""
    seeds = candidate.index.intersection(baseline.index).sort_values()
    return (candidate.loc[seeds].to_numpy(dtype=np.float64)
            - baseline.loc[seeds].to_numpy(dtype=np.float64))


def paired_bootstrap_ci(diffs: np.ndarray, n_bootstrap: int,
                        rng: np.random.Generator) -> tuple[float, float]:
    """Percentile bootstrap 95% interval of the mean of paired differences.

    The pairs (seeds) are resampled with replacement, each resample taking the same seed of
    both methods, i.e. the per-seed differences are resampled as one sample; the interval is
    the 2.5th and 97.5th percentiles of the ``n_bootstrap`` resampled means (Efron and
    Tibshirani, 1993, *An Introduction to the Bootstrap*, ch. 13). Fewer than 2 differences
    give NaNs: one pair has no spread to resample. Equal differences give ``low == high``.
    With a handful of seeds the percentile interval is too narrow (its coverage is below 95%).
    """
    diffs = np.asarray(diffs, dtype=np.float64)
    if diffs.size < 2:
        return math.nan, math.nan
    means = diffs[rng.integers(0, diffs.size, size=(n_bootstrap, diffs.size))].mean(axis=1)
    low, high = np.percentile(means, [2.5, 97.5])
    return float(low), float(high)


def welch_test(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Welch's unequal-variance two-sample t-test of ``a`` against ``b``, two-sided.

    ``t = (mean_a - mean_b) / sqrt(var_a / n_a + var_b / n_b)`` (sample variances, ddof=1) with
    the Welch-Satterthwaite degrees of freedom (Welch, 1947, Biometrika 34:28-35), computed by
    ``scipy.stats.ttest_ind(a, b, equal_var=False)``. Returns ``(t, p)``; NaNs when either
    sample has fewer than 2 values or both have zero variance (t is undefined).
    """
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.size < 2 or b.size < 2 or (np.ptp(a) == 0 and np.ptp(b) == 0):
        return math.nan, math.nan
    with warnings.catch_warnings():
        if np.ptp(a) == 0 or np.ptp(b) == 0:  # scipy warns of "catastrophic cancellation" for
            # an exactly constant sample, whose variance (0) is exact
            warnings.filterwarnings("ignore", message="Precision loss occurred",
                                    category=RuntimeWarning)
        result = scipy_stats.ttest_ind(a, b, equal_var=False)
    return float(result.statistic), float(result.pvalue)


DETECTION_ALPHA = 0.05
"""Level of the two-sided tests whose power :func:`welch_detectable_difference` reports."""
DETECTION_POWER = 0.8
"""Power at which :func:`welch_detectable_difference` reports the detectable difference."""


def welch_detectable_difference(std_a: float, n_a: int, std_b: float, n_b: int,
                                alpha: float = DETECTION_ALPHA,
                                power: float = DETECTION_POWER,
                                n_simulations: int = 100_000, seed: int = 0) -> float:
    """The smallest true difference of two means that Welch's two-sided test at level
    ``alpha`` (:func:`welch_test`) detects (p < ``alpha``) with probability ``power``, if the
    two samples of ``n_a`` and ``n_b`` values were normal with standard deviations ``std_a``
    and ``std_b``: what a set of that many seeds with that spread can and cannot resolve.

    Welch's test estimates both variances and its degrees of freedom from the samples, so with
    a few seeds its power is well below the noncentral-t formula of the pooled test (Cohen,
    1988, ch. 2): at 3 seeds per method that formula's 80%-power difference (3.07 sigma) is
    detected 69% of the time. The power is therefore computed by simulation, with common random
    numbers: ``n_simulations`` pairs of normal samples (``np.random.default_rng(seed)``) whose
    t statistic, degrees of freedom (Welch-Satterthwaite) and critical value do not depend on
    the true difference ``delta``; sample ``i`` rejects at ``delta`` when ``|m_i + delta| >
    t_{1-alpha/2, df_i} se_i``, and the returned ``delta`` is where the share of rejections
    reaches ``power`` (bisection). Deterministic for a given ``seed``; its Monte Carlo error in
    power is about ``sqrt(power (1 - power) / n_simulations)`` (0.0013 by default). For large
    samples it tends to ``(z_{1-alpha/2} + z_{power}) se = 2.80 se``.

    Returns NaN when either sample has fewer than 2 values or a non-finite standard deviation,
    and 0 when both standard deviations are 0 (every difference is detected). With a few
    seeds the standard deviations are themselves rough estimates: the result is an order of
    magnitude, not a guarantee.
    """
    if not (0 < alpha < 1 and 0 < power < 1):
        raise ValueError(f"alpha={alpha!r}, power={power!r} are not allowed: both in (0, 1)")
    if not isinstance(n_simulations, numbers.Integral) or n_simulations < 100:
        raise ValueError(f"n_simulations={n_simulations!r} is not allowed: an integer >= 100")
    if n_a < 2 or n_b < 2 or not (math.isfinite(std_a) and math.isfinite(std_b)):
        return math.nan
    std_a, std_b = abs(float(std_a)), abs(float(std_b))
    if std_a == 0 and std_b == 0:
        return 0.0
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((int(n_simulations), int(n_a))) * std_a
    b = rng.standard_normal((int(n_simulations), int(n_b))) * std_b
    var_a, var_b = a.var(axis=1, ddof=1) / n_a, b.var(axis=1, ddof=1) / n_b
    with np.errstate(divide="ignore", invalid="ignore"):
        df = (var_a + var_b) ** 2 / (var_a ** 2 / (n_a - 1) + var_b ** 2 / (n_b - 1))
    cutoff = scipy_stats.t.ppf(1 - alpha / 2, df) * np.sqrt(var_a + var_b)
    centred = a.mean(axis=1) - b.mean(axis=1)

    def detected(delta: float) -> float:
        return float(np.mean(np.abs(centred + delta) > cutoff))

    scale = math.sqrt(std_a ** 2 / n_a + std_b ** 2 / n_b)
    low, high = 0.0, 4.0 * scale
    while detected(high) < power:  # few seeds: heavy tails need a large difference
        low, high = high, 2.0 * high
    for _ in range(60):
        middle = 0.5 * (low + high)
        low, high = (low, middle) if detected(middle) >= power else (middle, high)
    return float(high)


COMPARED_METRICS = ("hypervolume", "eum")
"""Metrics whose candidate-minus-baseline difference :func:`summarize` tests."""
COMPARISON_STATS = ("paired_diff_mean", "paired_diff_ci_low", "paired_diff_ci_high", "welch_t",
                    "welch_p")
"""Per compared metric ``m``, the columns ``<m>_<stat>`` of :func:`summarize`."""

SUMMARY_COLUMNS = (
    "env", "method", "n_seeds", "final_step",
    *(f"{name}_{stat}" for name in METRIC_NAMES for stat in ("mean", "std", "sem")),
    "baseline", "hv_improvement", "hv_improvement_paired_mean", "hv_improvement_paired_sem",
    "n_paired_seeds", "hv_improvement_ci_low", "hv_improvement_ci_high",
    "n_common_seeds",
    *(f"{name}_{stat}" for name in COMPARED_METRICS for stat in COMPARISON_STATS),
)
"""Columns of :func:`summarize` (and of a set's ``summary.csv``)."""


def summarize(metrics: pd.DataFrame, baseline: str = BASELINE, candidate: str = CANDIDATE,
              n_bootstrap: int = 10_000, seed: int = 0) -> pd.DataFrame:
    """Final-step metrics per (env, method) and the candidate's comparison with the baseline.

    For each run the last evaluation (largest step) is its final result; all seeds of an
    (env, method), and the candidate and baseline of an env, must end at the same step.

    Columns (:data:`SUMMARY_COLUMNS`): ``<metric>_mean`` / ``<metric>_std`` /
    ``<metric>_sem`` across seeds (std and SEM with ddof=1, NaN for one seed) for hypervolume,
    eum, cardinality, sparsity; then, on the candidate's rows only (NaN elsewhere), against
    ``baseline`` of the same env:

    - ``hv_improvement``: ``(mean_c - mean_b) / |mean_b|`` of the final hypervolume (the
      paper's "22% higher"), a fraction;
    - ``hv_improvement_paired_mean`` / ``_sem``: mean and SEM of the per-seed improvements
      ``(hv_c[s] - hv_b[s]) / |hv_b[s]|`` over the ``n_paired_seeds`` seeds present in both;
    - ``hv_improvement_ci_low`` / ``_high``: percentile bootstrap 95% interval of the ratio of
      means, resampling each method's seeds independently (``n_bootstrap`` resamples from
      ``np.random.default_rng(seed)``, fresh per env); NaN with fewer than 2 seeds each;
    - ``n_common_seeds``: the seeds run by both methods (the pairs of the paired difference);
    - for ``m`` in hypervolume and eum, ``<m>_paired_diff_mean``: the mean over those seeds of
      ``m_c[s] - m_b[s]`` (an absolute difference: EUM can be negative, so a relative one is
      meaningless), and ``<m>_paired_diff_ci_low`` / ``_high``: its percentile bootstrap 95%
      interval resampling the seeds as pairs (:func:`paired_bootstrap_ci`, ``n_bootstrap``
      resamples from a fresh ``np.random.default_rng(seed)`` per env and metric; NaN with
      fewer than 2 common seeds);
    - ``<m>_welch_t`` / ``<m>_welch_p``: Welch's two-sided t-test of all the candidate's seeds
      against all the baseline's (:func:`welch_test`; NaN with fewer than 2 seeds in either,
      or zero variance in both).

    ``<metric>_std`` is the sample standard deviation across seeds (ddof=1, NaN for one seed),
    MOMA-AC's "mean and standard deviation over seeds". A baseline mean (or seed) of exactly 0
    makes the relative improvement NaN.
    """
    _require_columns(metrics, (*RUN_KEY, "step", *METRIC_NAMES))
    if not isinstance(n_bootstrap, numbers.Integral) or n_bootstrap < 1:
        raise ValueError(f"n_bootstrap={n_bootstrap!r} is not allowed: an integer >= 1")
    if metrics.empty:
        return pd.DataFrame(columns=list(SUMMARY_COLUMNS))
    _check_unique(metrics)
    table = metrics.reset_index(drop=True)
    final = table.loc[table.groupby(list(RUN_KEY), sort=True)["step"].idxmax()]

    rows: dict[tuple[str, str], dict[str, Any]] = {}
    finals: dict[tuple[str, str], pd.DataFrame] = {}
    for (env, method), runs in final.groupby(["env", "method"], sort=True):
        steps = sorted(set(runs["step"].tolist()))
        if len(steps) > 1:
            last = max(steps)
            short = runs[runs["step"] != last]
            names = ", ".join(f"{_run_name(env, method, r.seed)} (step {r.step})"
                              for r in short.itertuples())
            raise ValueError(f"seeds of {env}/{method} end at different steps: {names} vs "
                             f"{last}; final metrics must compare equal budgets")
        row: dict[str, Any] = {"env": env, "method": method, "n_seeds": len(runs),
                               "final_step": steps[0]}
        for name in METRIC_NAMES:
            values = runs[name].to_numpy(dtype=np.float64)
            row[f"{name}_mean"], row[f"{name}_sem"] = mean_sem(values)
            row[f"{name}_std"] = sample_std(values)
        rows[(env, method)] = row
        finals[(env, method)] = runs.set_index("seed")

    for (env, method), row in rows.items():
        if method != candidate or (env, baseline) not in rows:
            continue
        cand_runs, base_runs = finals[(env, candidate)], finals[(env, baseline)]
        if row["final_step"] != rows[(env, baseline)]["final_step"]:
            raise ValueError(
                f"{env}: {candidate} ends at step {row['final_step']} but {baseline} at step "
                f"{rows[(env, baseline)]['final_step']}; the improvement needs equal budgets")
        cand_hv = cand_runs["hypervolume"].to_numpy(dtype=np.float64)
        base_hv = base_runs["hypervolume"].to_numpy(dtype=np.float64)
        paired = cand_runs.index.intersection(base_runs.index)
        per_seed = relative_change(
            cand_runs.loc[paired, "hypervolume"].to_numpy(dtype=np.float64),
            base_runs.loc[paired, "hypervolume"].to_numpy(dtype=np.float64))
        per_seed = np.asarray(per_seed, dtype=np.float64)
        per_seed = per_seed[np.isfinite(per_seed)]
        paired_mean, paired_sem = mean_sem(per_seed)
        low, high = bootstrap_ci(cand_hv, base_hv, int(n_bootstrap),
                                 np.random.default_rng(seed))
        row.update(baseline=baseline,
                   hv_improvement=relative_change(row["hypervolume_mean"],
                                                  rows[(env, baseline)]["hypervolume_mean"]),
                   hv_improvement_paired_mean=paired_mean, hv_improvement_paired_sem=paired_sem,
                   n_paired_seeds=per_seed.size, hv_improvement_ci_low=low,
                   hv_improvement_ci_high=high, n_common_seeds=paired.size)
        for name in COMPARED_METRICS:
            diffs = paired_differences(cand_runs[name], base_runs[name])
            diff_low, diff_high = paired_bootstrap_ci(diffs, int(n_bootstrap),
                                                      np.random.default_rng(seed))
            welch_t, welch_p = welch_test(cand_runs[name].to_numpy(dtype=np.float64),
                                          base_runs[name].to_numpy(dtype=np.float64))
            row.update({f"{name}_paired_diff_mean": (float(np.mean(diffs)) if diffs.size
                                                     else math.nan),
                        f"{name}_paired_diff_ci_low": diff_low,
                        f"{name}_paired_diff_ci_high": diff_high,
                        f"{name}_welch_t": welch_t, f"{name}_welch_p": welch_p})
    return pd.DataFrame(list(rows.values())).reindex(columns=list(SUMMARY_COLUMNS))

