"""The statistics of a measured comparison, on small cases computed by hand: the std over seeds
(MOMA-AC's "mean ± std"), the paired difference and its bootstrap interval, Welch's t-test, and
MOMA-AC's table in summary.md."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats as scipy_stats

from e2m2 import runs
from e2m2.analysis.report import (
    comparison_markdown,
    curve_markdown,
    make_figures,
    moma_table,
    summary_document,
)
from e2m2.analysis.stats import (
    SUMMARY_COLUMNS,
    aggregate,
    paired_bootstrap_ci,
    paired_differences,
    sample_std,
    summarize,
    welch_detectable_difference,
    welch_test,
)

ENV = "Ant-2x4"
# final values per method, one per seed 0, 1, 2 (an earlier step is added below)
FINAL = {
    "e2m2": dict(hypervolume=[10.0, 14.0, 18.0], eum=[-5.0, -3.0, -4.0],
                 cardinality=[2, 3, 4], sparsity=[0.5, 0.25, 0.75]),
    "moma-td3": dict(hypervolume=[8.0, 9.0, 13.0], eum=[-6.0, -6.0, -2.0],
                     cardinality=[2, 2, 2], sparsity=[0.1, 0.2, 0.3]),
}
# by hand: hypervolume e2m2 mean 14, var ((-4)^2 + 0 + 4^2) / 2 = 16 (std 4);
# moma-td3 mean 10, var ((-2)^2 + (-1)^2 + 3^2) / 2 = 7; paired differences 2, 5, 5 (mean 4).
# eum e2m2 mean -4, var 1; moma-td3 mean -14/3, var 16/3; paired differences 1, 3, -2 (mean 2/3)


def metrics_frame(final=FINAL, env=ENV, step=1000) -> pd.DataFrame:
    """A metrics.csv-like frame: each (method, seed) at step 0 (all zeros) and at ``step``."""
    rows = []
    for method, values in final.items():
        n = len(values["hypervolume"])
        for seed in range(n):
            rows.append(dict(env=env, method=method, seed=seed, step=0, hypervolume=0.0,
                             eum=0.0, cardinality=1, sparsity=0.0, wall_time_s=1.0))
            rows.append(dict(env=env, method=method, seed=seed, step=step,
                             **{name: column[seed] for name, column in values.items()},
                             wall_time_s=2.0))
    return pd.DataFrame(rows)


@pytest.fixture(scope="module")
def summary() -> pd.DataFrame:
    return summarize(metrics_frame(), n_bootstrap=10_000, seed=0)


# --- std across seeds ------------------------------------------------------------------------
def test_std_columns_are_the_sample_std_across_seeds(summary):
    assert list(summary.columns) == list(SUMMARY_COLUMNS)
    rows = summary.set_index("method")
    for method, values in FINAL.items():
        for name, column in values.items():
            assert rows.loc[method, f"{name}_std"] == pytest.approx(
                np.std(np.asarray(column, dtype=float), ddof=1))
    assert rows.loc["e2m2", "hypervolume_std"] == pytest.approx(4.0)
    assert rows.loc["moma-td3", "hypervolume_std"] == pytest.approx(math.sqrt(7.0))
    assert rows.loc["moma-td3", "cardinality_std"] == 0.0
    # mean and SEM unchanged: the SEM is the std / sqrt(n)
    assert rows.loc["e2m2", "hypervolume_sem"] == pytest.approx(4.0 / math.sqrt(3))
    # the std sits beside its metric's mean and SEM
    columns = list(SUMMARY_COLUMNS)
    assert columns.index("eum_std") == columns.index("eum_mean") + 1 == columns.index(
        "eum_sem") - 1
    assert math.isnan(sample_std(np.array([3.0]))) and sample_std(np.array([1.0, 3.0])) == (
        pytest.approx(math.sqrt(2.0)))
    assert sample_std(np.full(3, 0.1)) == 0.0  # np.std leaves ~1e-17 here


def test_one_seed_gives_nan_std_interval_and_test():
    one = {m: {k: v[:1] for k, v in values.items()} for m, values in FINAL.items()}
    cand = summarize(metrics_frame(one)).set_index("method").loc["e2m2"]
    assert math.isnan(cand["hypervolume_std"]) and math.isnan(cand["eum_std"])
    assert cand["hypervolume_paired_diff_mean"] == 2.0 and cand["n_common_seeds"] == 1
    for name in ("hypervolume", "eum"):
        for stat in ("paired_diff_ci_low", "paired_diff_ci_high", "welch_t", "welch_p"):
            assert math.isnan(cand[f"{name}_{stat}"]), f"{name}_{stat}"


# --- the paired difference -------------------------------------------------------------------
def test_paired_difference_mean_by_hand(summary):
    rows = summary.set_index("method")
    cand, base = rows.loc["e2m2"], rows.loc["moma-td3"]
    assert cand["n_common_seeds"] == 3
    assert cand["hypervolume_paired_diff_mean"] == pytest.approx(4.0)  # (2 + 5 + 5) / 3
    assert cand["eum_paired_diff_mean"] == pytest.approx(2.0 / 3.0)  # (1 + 3 - 2) / 3
    # an absolute difference: the mean of the differences is the difference of the means
    assert cand["eum_paired_diff_mean"] == pytest.approx(cand["eum_mean"] - base["eum_mean"])
    for name in ("hypervolume", "eum", "n_common"):
        column = f"{name}_paired_diff_mean" if name != "n_common" else "n_common_seeds"
        assert math.isnan(base[column])  # the baseline's rows have no comparison
    # the existing relative improvement is kept: (14 - 10) / 10
    assert cand["hv_improvement"] == pytest.approx(0.4)


def test_paired_differences_take_the_seeds_of_both_in_seed_order():
    cand = pd.Series([10.0, 30.0, 20.0], index=[0, 2, 1])
    base = pd.Series([1.0, 5.0, 9.0], index=[3, 1, 0])
    np.testing.assert_array_equal(paired_differences(cand, base), [1.0, 15.0])  # seeds 0, 1


def test_paired_diff_uses_common_seeds_and_welch_all_seeds():
    uneven = {"e2m2": FINAL["e2m2"],
              "moma-td3": {k: v[:2] for k, v in FINAL["moma-td3"].items()}}
    cand = summarize(metrics_frame(uneven)).set_index("method").loc["e2m2"]
    assert cand["n_common_seeds"] == 2
    assert cand["hypervolume_paired_diff_mean"] == pytest.approx(3.5)  # (2 + 5) / 2
    t, p = welch_test(np.array([10.0, 14.0, 18.0]), np.array([8.0, 9.0]))
    assert cand["hypervolume_welch_t"] == pytest.approx(t)
    assert cand["hypervolume_welch_p"] == pytest.approx(p)


# --- the paired bootstrap --------------------------------------------------------------------
def test_paired_bootstrap_interval_by_hand():
    # two pairs: resampled means 1, 2, 3 with probabilities 1/4, 1/2, 1/4 (each > 2.5%)
    low, high = paired_bootstrap_ci(np.array([1.0, 3.0]), 10_000, np.random.default_rng(0))
    assert (low, high) == (1.0, 3.0)


def test_paired_bootstrap_interval_contains_the_mean_and_is_reproducible():
    diffs = np.array([0.51, -1.13, 2.07, 4.42, 1.36, -0.28, 3.05])
    low, high = paired_bootstrap_ci(diffs, 500, np.random.default_rng(7))
    assert low < diffs.mean() < high
    assert diffs.min() <= low and high <= diffs.max()
    assert paired_bootstrap_ci(diffs, 500, np.random.default_rng(7)) == (low, high)
    assert paired_bootstrap_ci(diffs, 500, np.random.default_rng(8)) != (low, high)


def test_paired_bootstrap_interval_degenerate_and_undefined_cases():
    assert paired_bootstrap_ci(np.full(4, 3.25), 1_000, np.random.default_rng(0)) == (3.25, 3.25)
    for diffs in (np.array([2.0]), np.array([])):
        low, high = paired_bootstrap_ci(diffs, 1_000, np.random.default_rng(0))
        assert math.isnan(low) and math.isnan(high)


def test_summary_bootstrap_interval_by_hand_and_reproducible(summary):
    cand = summary.set_index("method").loc["e2m2"]
    # hypervolume differences 2, 5, 5: P(mean = 2) = 1/27 and P(mean = 5) = 8/27, both > 2.5%
    assert cand["hypervolume_paired_diff_ci_low"] == 2.0
    assert cand["hypervolume_paired_diff_ci_high"] == 5.0
    # eum differences 1, 3, -2: the extremes -2 and 3 have probability 1/27 each
    assert cand["eum_paired_diff_ci_low"] == -2.0 and cand["eum_paired_diff_ci_high"] == 3.0
    assert (cand["hypervolume_paired_diff_ci_low"] <= cand["hypervolume_paired_diff_mean"]
            <= cand["hypervolume_paired_diff_ci_high"])
    assert summarize(metrics_frame(), n_bootstrap=10_000, seed=0).equals(summary)
    same = {"e2m2": {**FINAL["e2m2"], "hypervolume": [11.0, 12.0, 16.0]},
            "moma-td3": FINAL["moma-td3"]}
    equal = summarize(metrics_frame(same), n_bootstrap=500).set_index("method").loc["e2m2"]
    assert equal["hypervolume_paired_diff_ci_low"] == equal["hypervolume_paired_diff_ci_high"]
    assert equal["hypervolume_paired_diff_mean"] == 3.0


# --- Welch's t-test --------------------------------------------------------------------------
def test_welch_t_equals_the_hand_formula(summary):
    a, b = np.array([10.0, 14.0, 18.0]), np.array([8.0, 9.0, 13.0])
    t, p = welch_test(a, b)
    va, vb, n = 16.0, 7.0, 3  # the sample variances by hand
    t_hand = (14.0 - 10.0) / math.sqrt(va / n + vb / n)
    df = (va / n + vb / n) ** 2 / ((va / n) ** 2 / (n - 1) + (vb / n) ** 2 / (n - 1))
    assert t == pytest.approx(t_hand) and t == pytest.approx(1.4446, abs=1e-4)
    assert p == pytest.approx(2 * scipy_stats.t.sf(t_hand, df))
    assert p == pytest.approx(scipy_stats.ttest_ind(a, b, equal_var=False).pvalue)
    assert welch_test(b, a) == pytest.approx((-t, p))  # candidate minus baseline
    cand = summary.set_index("method").loc["e2m2"]
    assert cand["hypervolume_welch_t"] == pytest.approx(t)
    assert cand["hypervolume_welch_p"] == pytest.approx(p)
    eum_t = (-4.0 + 14.0 / 3.0) / math.sqrt(1.0 / 3 + (16.0 / 3.0) / 3)
    assert cand["eum_welch_t"] == pytest.approx(eum_t)


def test_welch_undefined_cases():
    for a, b in ((np.array([1.0]), np.array([1.0, 2.0])), (np.array([1.0, 2.0]), np.array([3.0])),
                 (np.array([2.0, 2.0]), np.array([5.0, 5.0, 5.0])),
                 (np.full(3, 0.1), np.full(2, 0.7))):  # constant: no round-off variance
        t, p = welch_test(a, b)
        assert math.isnan(t) and math.isnan(p)
    # one constant sample is fine (and silent): t uses the other's variance only
    with_constant = welch_test(np.array([-5.0, -3.0, -4.0]), np.array([-6.0, -6.0, -6.0]))
    assert with_constant[0] == pytest.approx(2.0 / math.sqrt(1.0 / 3))


# --- MOMA-AC's table and summary.md ----------------------------------------------------------
MOMA_LINES = [
    "| env | method | seeds | final step | EUM | HV | cardinality | sparsity |",
    "|---|---|---|---|---|---|---|---|",
    "| Ant-2x4 | e2m2 | 3 | 1,000 | -4.00 ± 1.00 | 1.40e+01 ± 4.00e+00 | 3.00 ± 1.00 | "
    "0.5 ± 0.25 |",
    "| Ant-2x4 | moma-td3 | 3 | 1,000 | -4.67 ± 2.31 | 1.00e+01 ± 2.65e+00 | 2.00 ± 0.00 | "
    "0.2 ± 0.1 |",
]


def test_moma_table_exact_lines(summary):
    assert moma_table(summary).splitlines() == MOMA_LINES


def test_moma_table_large_hv_and_one_seed():
    one = {"e2m2": dict(hypervolume=[1_234_567.0], eum=[-1234.5], cardinality=[7],
                        sparsity=[12.5])}
    lines = moma_table(summarize(metrics_frame(one, env="Humanoid", step=500_000))).splitlines()
    assert lines[2] == "| Humanoid | e2m2 | 1 | 500,000 | -1,234 | 1.23e+06 | 7.00 | 12.5 |"


def test_comparison_section_exact_lines(summary):
    text = comparison_markdown(summary)
    t, p = welch_test(np.array([10.0, 14.0, 18.0]), np.array([8.0, 9.0, 13.0]))
    eum_t, eum_p = welch_test(np.array([-5.0, -3.0, -4.0]), np.array([-6.0, -6.0, -2.0]))
    assert f"{t:+.2f}" == "+1.44" and f"{eum_t:+.2f}" == "+0.46"
    lines = text.splitlines()
    assert lines[0] == "### E2M2 vs MOMA-AC (TD3, parameter-matched) on Ant-2x4"
    assert lines[2:6] == [
        "| metric | paired difference (e2m2 - moma-td3) | bootstrap 95% CI | Welch t | Welch p "
        "| seeds | detected with 80% power |",
        "|---|---|---|---|---|---|---|",
        # HV: std 4 and 2.65 over 3 seeds -> 12.28 (122.8% of the baseline's mean, 10);
        # EUM's baseline mean is negative, so no share of it is given
        f"| HV | +4.00e+00 | [+2.00e+00, +5.00e+00] | +1.44 | {p:.3g} | 3 vs 3 (3 paired) "
        "| ±1.23e+01 (122.8%) |",
        f"| EUM | +0.67 | [-2.00, +3.00] | +0.46 | {eum_p:.3g} | 3 vs 3 (3 paired) | ±6.99 |",
    ]
    assert welch_detectable_difference(4.0, 3, math.sqrt(7.0), 3) == pytest.approx(12.276,
                                                                                 abs=1e-3)
    assert "With 3 seeds per method, these tests have little power" in text
    # a summary without a baseline has no comparison
    assert comparison_markdown(summary[summary["method"] == "moma-td3"]) == ""


def test_summary_document_keeps_its_tables_and_appends_moma_and_the_comparison(summary):
    text = summary_document(summary, "smoke", (0.0, -3000.0), 3)
    assert text.startswith("# Summary: profile `smoke`")
    assert "| Ant-2x4 | e2m2 | 3 | 1,000 | 14.0 ± 2.3 |" in text  # the mean ± SEM table
    assert "## MOMA-AC's format: mean ± std over seeds (last training evaluation)" in text
    assert "\n".join(MOMA_LINES) in text
    assert "## Candidate vs baseline (last training evaluation)" in text
    assert "| HV | +4.00e+00 | [+2.00e+00, +5.00e+00] | +1.44 |" in text
    assert text.index("mean ± SEM (ddof=1)") < text.index("MOMA-AC's format")
    assert "final policies' sweeps" not in text
    with_sweep = summary_document(summary, "smoke", (0.0, -3000.0), 3, summary, 5)
    assert "## MOMA-AC's format: mean ± std over seeds (the final policies' sweeps)" in with_sweep
    assert with_sweep.count("### E2M2 vs MOMA-AC") == 2


def test_curve_tables_are_the_mean_and_sem_at_every_step():
    metrics = metrics_frame()
    # moma-td3 misses the step-500 evaluation that e2m2 has: its cell is a dash
    extra = metrics[(metrics["method"] == "e2m2") & (metrics["step"] == 1000)].assign(step=500)
    curves = aggregate(pd.concat([metrics, extra], ignore_index=True))
    assert curve_markdown(curves).splitlines() == [
        "### Ant-2x4", "",
        "| step | E2M2 | MOMA-AC (TD3, parameter-matched) |",
        "|---|---|---|",
        "| 0 | 0 ± 0 | 0 ± 0 |",
        "| 500 | 14.0 ± 2.3 | – |",
        "| 1,000 | 14.0 ± 2.3 | 10.0 ± 1.5 |",  # SEM sqrt(16 / 3) and sqrt(7 / 3)
    ]
    text = summary_document(summarize(metrics), "smoke", (0.0, -3000.0), 3,
                            curves=aggregate(metrics))
    assert text.endswith(curve_markdown(aggregate(metrics)))
    assert "## Hypervolume at every training evaluation (Figure 1's data)" in text
    assert curve_markdown(aggregate(metrics.iloc[:0])) == ""


def test_make_figures_writes_the_moma_table_into_summary_md(tmp_path: Path):
    prefs, objectives = [[0.01, 0.99], [0.99, 0.01]], ("speed", "efficiency")
    for method, offset in (("e2m2", 50.0), ("moma-td3", 0.0)):
        for seed in (0, 1):
            run_dir = tmp_path / "smoke" / ENV / method / f"seed{seed}"
            runs.write_config(run_dir, {"env": ENV, "seed": seed, "profile": "smoke",
                                        "reference_point": [0.0, -3000.0],
                                        "algorithm": {"method": method}})
            for step in (0, 100):
                returns = np.array([[100.0, -200.0], [300.0, -400.0]]) + offset + seed + step
                frame = runs.evaluation_frame(
                    env=ENV, method=method, seed=seed, step=step, objectives=objectives,
                    preferences=prefs, returns=returns, episode_lengths=[1000, 1000],
                    terminated=[0.0, 0.0])
                row = dict(env=ENV, method=method, seed=seed, step=step,
                           hypervolume=1000.0 * (seed + 1) + offset + step, eum=-1.0 - seed,
                           cardinality=2, sparsity=0.5, wall_time_s=1.0)
                runs.append_evaluation(run_dir, row, frame)
            runs.write_run_json(run_dir, {"env": ENV, "method": method, "seed": seed})
    written = make_figures(tmp_path / "smoke")
    text = written["summary_md"].read_text(encoding="utf-8")
    assert "| Ant-2x4 | e2m2 | 2 | 100 | -1.50 ± 0.71 | 1.65e+03 ± 7.07e+02 |" in text
    # hypervolume differences 50, 50: a degenerate interval; Welch t over equal spreads
    assert "| HV | +5.00e+01 | [+5.00e+01, +5.00e+01] |" in text
    assert "With 2 seeds per method, these tests have little power" in text
    summary_csv = pd.read_csv(written["summary_csv"])
    assert list(summary_csv.columns) == list(SUMMARY_COLUMNS)
    assert summary_csv.set_index("method").loc["e2m2", "hypervolume_welch_t"] == pytest.approx(
        50.0 / math.sqrt(500_000.0 / 2 + 500_000.0 / 2))


# --- every shipped set in one table ----------------------------------------------------------
def _fake_set(root: Path, commit: str, dirty: bool = False) -> None:
    """A set folder: summary.md and summary.csv (of FINAL) and one config.json per run."""
    import json

    root.mkdir(parents=True)
    (root / "summary.md").write_text("# Summary\n")
    summarize(metrics_frame(), n_bootstrap=100).to_csv(root / "summary.csv", index=False)
    for method in FINAL:
        for seed in range(3):
            run = root / ENV / method / f"seed{seed}"
            run.mkdir(parents=True)
            config = {"profile": "quick", "total_steps": 1000, "n_eval_preferences": 20,
                      "episodes_per_preference": 1, "observations": "paper",
                      "reference_point": [0.0, -3000.0], "algorithm": {"precision": "bf16"}}
            (run / "config.json").write_text(json.dumps({
                "config": config, "provenance": {"git_commit": commit, "git_dirty": dirty}}))


def test_sets_document_tabulates_every_set_with_its_budget_and_commit(tmp_path):
    from e2m2.analysis.sets import sets_document, write_sets_document

    _fake_set(tmp_path / "a" / "quick", "a" * 40)
    _fake_set(tmp_path / "b", "b" * 40)
    text = sets_document(tmp_path)
    # by hand (FINAL): e2m2 HV 14 ± 4, EUM -4 ± 1; moma-td3 HV 10 ± sqrt(7) = 2.65
    assert ("| `a/quick` | 1,000 steps, bf16 | Ant-2x4 | E2M2 | 3 | 1,000 | -4.00 ± 1.00 | "
            "1.40e+01 ± 4.00e+00 |") in text
    assert "| `b` | 1,000 steps, bf16 | Ant-2x4 | MOMA-AC (TD3, parameter-matched) | 3 |" in text
    assert "1.00e+01 ± 2.65e+00" in text
    assert "trained from commit `aaaaaaaaaa` (clean)" in text
    assert "### `a/quick`" in text and "Welch" in text
    assert write_sets_document(tmp_path).read_text() == text


def test_sets_document_refuses_a_mixed_set_and_an_empty_folder(tmp_path):
    from e2m2.analysis.sets import sets_document
    from e2m2.config import ConfigError

    with pytest.raises(ConfigError, match="no set"):
        sets_document(tmp_path)
    _fake_set(tmp_path / "dirty", "c" * 40, dirty=True)
    with pytest.raises(runs.ResultsFileError, match="not from one clean commit"):
        sets_document(tmp_path)


# --- what a few seeds can detect ----------------------------------------------------------------
@pytest.mark.parametrize("std_a, n_a, std_b, n_b", [
    (1.0, 3, 1.0, 3), (1.0, 2, 1.0, 2), (1.0, 3, 2.0, 3), (3.0, 4, 1.0, 6), (1.0, 2, 0.0, 2)])
def test_detectable_difference_is_found_by_welch_test_at_the_stated_power(std_a, n_a, std_b,
                                                                          n_b):
    # independent draws (not the function's own) through scipy's Welch test: the share of
    # p < 0.05 at that true difference is 0.8 up to Monte Carlo error (about 0.002 each)
    delta = welch_detectable_difference(std_a, n_a, std_b, n_b)
    rng = np.random.default_rng(12345)
    a = rng.normal(delta, std_a, size=(40_000, n_a))
    b = rng.normal(0.0, std_b, size=(40_000, n_b))
    with np.errstate(divide="ignore", invalid="ignore"):
        p = scipy_stats.ttest_ind(a, b, axis=1, equal_var=False).pvalue
    assert np.mean(p < 0.05) == pytest.approx(0.8, abs=0.01)


def test_detectable_difference_known_values_and_edges():
    # 3 seeds per method need 3.5 sigma with Welch's test; the pooled noncentral-t formula's
    # 3.07 sigma (Cohen's table) is too optimistic for it; 2 seeds need 10.4 sigma
    assert welch_detectable_difference(1.0, 3, 1.0, 3) == pytest.approx(3.51, abs=0.02)
    assert welch_detectable_difference(1.0, 2, 1.0, 2) == pytest.approx(10.4, abs=0.1)
    # large samples: (z_0.975 + z_0.8) * se (10,000 simulations: about 0.5% Monte Carlo error)
    se = math.sqrt(2 / 500)
    assert welch_detectable_difference(1.0, 500, 1.0, 500, n_simulations=10_000) == \
        pytest.approx((scipy_stats.norm.ppf(0.975) + scipy_stats.norm.ppf(0.8)) * se, rel=1.5e-2)
    # scale equivariance, determinism, the edges
    assert welch_detectable_difference(100.0, 3, 100.0, 3) == pytest.approx(
        100 * welch_detectable_difference(1.0, 3, 1.0, 3), rel=1e-9)
    assert welch_detectable_difference(2.0, 4, 1.0, 3) == welch_detectable_difference(2.0, 4,
                                                                                     1.0, 3)
    assert welch_detectable_difference(0.0, 3, 0.0, 3) == 0.0
    assert math.isnan(welch_detectable_difference(1.0, 1, 1.0, 3))
    assert math.isnan(welch_detectable_difference(math.nan, 3, 1.0, 3))
    with pytest.raises(ValueError, match="power=1.5 are not allowed"):
        welch_detectable_difference(1.0, 3, 1.0, 3, power=1.5)


# --- MOMA-AC's published MOMA-TD3 beside the suite sets ------------------------------------------
def _suite_set(root: Path, rows: list[dict]) -> None:
    """A suite set whose summary.csv is ``rows`` (hand-made), with one config.json per run."""
    import json

    root.mkdir(parents=True)
    (root / "summary.md").write_text("# Summary\n")
    pd.DataFrame(rows).to_csv(root / "summary.csv", index=False)
    for row in rows:
        run = root / row["env"] / row["method"] / "seed0"
        run.mkdir(parents=True)
        config = {"profile": "suite", "total_steps": 500_000, "n_eval_preferences": 100,
                  "episodes_per_preference": 5, "observations": "mamujoco",
                  "reference_point": [-1000.0, -1000.0], "algorithm": {"precision": "bf16"}}
        (run / "config.json").write_text(json.dumps({
            "config": config, "provenance": {"git_commit": "d" * 40, "git_dirty": False}}))


def _summary_row(method: str, eum: tuple[float, float], hv: tuple[float, float]) -> dict:
    return dict(env="HalfCheetah-2x3", method=method, n_seeds=3, final_step=500_000,
                eum_mean=eum[0], eum_std=eum[1], hypervolume_mean=hv[0], hypervolume_std=hv[1],
                cardinality_mean=10.0, cardinality_std=1.0, sparsity_mean=5.0, sparsity_std=1.0)


def test_sets_document_puts_the_published_moma_td3_beside_the_suite_sets(tmp_path):
    from e2m2.analysis.sets import sets_document

    _suite_set(tmp_path / "suite", [
        _summary_row("moma-td3", (2966.52, 300.0), (4.45e6, 3.0e5)),
        _summary_row("e2m2", (2500.0, 100.0), (5.0e6, 2.0e5))])
    text = sets_document(tmp_path)
    published = "| MOMA-TD3 (MOMA-AC's own runs) | published | 10 | 500,000 | "
    for cells in ("1966.52 ± 260.62 | - | 3.45e6 ± 2.12e5",
                  "1638.05 ± 586.89 | - | 2.94e6 ± 6.15e5",
                  "447.33 ± 224.99 | - | 2.193e6 ± 6.239e5",
                  "446.50 ± 338.22 | - | 1.867e6 ± 6.92e5"):
        assert published + cells + " | - | - |" in text
    for heading in ("### HalfCheetah-2x3 (MOMA-AC's HalfCheetah (x2))",
                    "### HalfCheetah-6x1 (MOMA-AC's HalfCheetah (x6))",
                    "### Hopper-3x1 (MOMA-AC's Hopper (x3))",
                    "### Walker2d-2x3 (MOMA-AC's Walker (x2))"):
        assert heading in text
    # by hand: EUM gap 1,000, Welch t = 1000 / sqrt(300^2 / 3 + 260.62^2 / 10) = 1000 / 191.81;
    # HV gap 1e6, t = 1e6 / sqrt(3e5^2 / 3 + 2.12e5^2 / 10) = 1e6 / 185,727
    # no eum_sweep.csv in this set: the EUM gap is the front's EUM's, and says so
    not_swept = "not swept: `python -m e2m2 moma-ac-eum --results-dir results/suite`"
    assert ("| MOMA-AC (TD3, parameter-matched) | `suite` (500,000 steps, bf16) | 3 | 500,000 | "
            f"{not_swept} | 2,967 ± 300 | 4.45e+06 ± 3.00e+05 | +1,000 (t = +5.2) (100 "
            "preferences) | +1.00e+06 (t = +5.4) |") in text
    assert ("| E2M2 | `suite` (500,000 steps, bf16) | 3 | 500,000 | "
            f"{not_swept} | 2,500 ± 100 | 5.00e+06 ± 2.00e+05 | - | - |") in text
    # one make per missing set folder, both cores busy: MA-TD3 (5 sub-policies a seed) first,
    # the baselines in runs of one seed
    baselines = ('not trained yet: `make -j2 reproduce PROFILE=suite ENV_NAME=HalfCheetah-2x3 '
                 'METHODS="ma-td3 ind-mo-td3" FLEET_SIZE=1 RESULTS=results/baselines` |')
    assert f"| IND MO-TD3 | {baselines}" in text and f"| Outer-loop MA-TD3 | {baselines}" in text
    assert ('| E2M2 | not trained yet: `make -j2 reproduce PROFILE=suite ENV_NAME=Walker2d-2x3 '
            'METHODS="moma-td3 e2m2" RESULTS=results/suite-walker2d` |') in text
    assert text.count("not trained yet") == 2 + 3 * 4
    assert ("EUM on our 100 preferences is 1.51 x the published one (t = +5.2), its HV 1.29 x "
            "(t = +5.4)") in text


def test_grid_eum_takes_the_last_evaluation_and_both_halves_of_its_grid():
    from e2m2.analysis.sets import grid_eum

    rows = []
    for step, returns in ((0, (0.0, 0.0, 0.0, 0.0)), (10, (4.0, 8.0, 12.0, 0.0))):
        for index, (w, r) in enumerate(zip((0.25, 0.5, 0.75, 1.0), returns, strict=True)):
            rows.append(dict(env="HalfCheetah-2x3", method="moma-td3", seed=0, step=step,
                             pref_index=index, w_speed=w, w_efficiency=1.0 - w,
                             return_speed=r, return_efficiency=-4.0))
    frame = pd.DataFrame(rows)
    # utilities at step 10: w r - (1 - w) 4 = 1 - 3, 4 - 2, 9 - 1, 0 - 0 = -2, 2, 8, 0
    grid = grid_eum(pd.concat([frame, frame.assign(method="ma-td3")]))
    assert grid.to_dict("records") == [dict(env="HalfCheetah-2x3", method="moma-td3", seed=0,
                                            step=10, n_preferences=4, eum=2.0, eum_even=3.0,
                                            eum_odd=1.0)]


def test_the_eum_gap_takes_moma_acs_50_weights_where_the_runs_have_them():
    from e2m2.analysis.sets import published_markdown

    summary = pd.DataFrame([_summary_row("moma-td3", (2700.0, 500.0), (4.45e6, 3.0e5)),
                            _summary_row("e2m2", (2500.0, 100.0), (5.0e6, 2.0e5))])
    protocol = dict(steps=500_000, precision="bf16", observations="mamujoco", episodes=5,
                    preferences=100)
    key = dict(set="suite", env="HalfCheetah-2x3", method="moma-td3")
    grid = pd.DataFrame([dict(key, seed=s, step=500_000, n_preferences=100, eum=e, eum_even=e,
                              eum_odd=e) for s, e in ((0, 2000.0), (1, 2500.0), (2, 3000.0))])
    weights = pd.DataFrame([dict(key, seed=s, n_weights=50, eum=e, swept_on="CPU X")
                            for s, e in ((0, 2010.0), (1, 2475.0), (2, 3000.0))])
    text = published_markdown([("suite", protocol, summary)], grid, weights)
    # by hand: mean 2,495, std sqrt((485^2 + 20^2 + 505^2) / 2) = 495.30; gap 528.48 and Welch
    # t = 528.48 / sqrt(495.30^2 / 3 + 260.62^2 / 10) = 528.48 / 297.60 = +1.8
    assert ("| MOMA-AC (TD3, parameter-matched) | `suite` (500,000 steps, bf16) | 3 | 500,000 | "
            "2,495 ± 495 | 2,700 ± 500 | 4.45e+06 ± 3.00e+05 | +528 (t = +1.8) |") in text
    assert ("| E2M2 | `suite` (500,000 steps, bf16) | 3 | 500,000 | not swept: `python -m e2m2 "
            "moma-ac-eum --results-dir results/suite` | 2,500 ± 100 |") in text
    assert "| MOMA-TD3 (MOMA-AC's own runs) | published | 10 | 500,000 | 1966.52 ± 260.62 | - |" \
        in text
    assert ("our MOMA-TD3's EUM on MOMA-AC's 50 weights is 1.27 x the published one (t = +1.8), "
            "its HV") in text
    # seed 0: 10 / 2,000 = 0.5%, seed 1: 25 / 2,500 = 1.0%, seed 2: 0
    assert "a run's EUM is at most 1.0% from its EUM on our 100 preferences" in text
    assert ("  - `suite` HalfCheetah-2x3 MOMA-AC (TD3, parameter-matched): EUM on the 50 weights "
            "2,495.0, on the 100 preferences 2,500.0 (mean over 3 seeds; at most 1.0% apart in "
            "any seed), rolled out on CPU X.") in text
    # without the rollouts the gap is the front's EUM, and says so
    # gap 733.48, t = 733.48 / sqrt(500^2 / 3 + 260.62^2 / 10) = 733.48 / 300.21 = +2.4
    bare = published_markdown([("suite", protocol, summary)], grid)
    assert "| 2,700 ± 500 | 4.45e+06 ± 3.00e+05 | +733 (t = +2.4) (100 preferences) |" in bare
    assert ("our MOMA-TD3's EUM on our 100 preferences is 1.37 x the published one (t = +2.4), "
            "its HV") in bare
    # two of the three seeds rolled out: the cell and the gap say so
    # mean 2,242.5, std 328.8; t = 276.0 / sqrt(328.8^2 / 2 + 260.62^2 / 10) = 276.0 / 246.7
    partial = published_markdown([("suite", protocol, summary)], grid, weights.iloc[:2])
    assert "| 2,242 ± 329 (2 seeds) | 2,700 ± 500 | 4.45e+06 ± 3.00e+05 | +276 (t = +1.1) (2 " \
        "seeds) |" in partial


def test_the_sets_say_whether_e2m2_learns_faster_and_ends_higher(tiny_set):
    """A row per (set, env) with both methods, from the runs' own metrics: the final HV
    difference of the means as the last evaluation gives it, and with one seed per method
    nothing can be shown."""
    from e2m2.analysis.sets import faster_higher_markdown, faster_higher_rows
    from e2m2.runs import load_results

    metrics, evaluations = load_results(tiny_set, complete_only=True)
    [row] = faster_higher_rows(metrics, evaluations, "tiny")
    final = metrics.sort_values("step").groupby("method")["hypervolume"].last()
    change = final["e2m2"] / final["moma-td3"] - 1
    assert (row["set"], row["env"], row["seeds"]) == ("tiny", "Analytic-2", "1 and 1")
    assert row["higher"].startswith(f"final HV {change:+.1%} (means); P(E2M2 higher) ")
    assert row["higher_verdict"] == row["faster_verdict"] == "cannot tell with 1 seed"
    assert row["answer"].startswith("neither can be told with 1 seed")
    text = faster_higher_markdown([row])
    assert text.startswith("\n## Learns faster, ends higher?\n")
    assert f"| `tiny` | Analytic-2 | 1 and 1 | {row['steps']} |" in text
    assert faster_higher_markdown([]) == ""


def test_the_command_for_a_missing_set_folder_trains_its_methods_in_one_make():
    from e2m2.analysis.published import train_command

    assert train_command("Hopper-3x1", ["e2m2"]) == (
        "make -j2 reproduce PROFILE=suite ENV_NAME=Hopper-3x1 METHODS=e2m2 "
        "RESULTS=results/suite-hopper")
    assert train_command("Hopper-3x1", ["ind-mo-td3", "ma-td3"]) == (
        'make -j2 reproduce PROFILE=suite ENV_NAME=Hopper-3x1 METHODS="ma-td3 ind-mo-td3" '
        "FLEET_SIZE=1 RESULTS=results/suite-hopper-baselines")
    with pytest.raises(ValueError, match=r"methods=\['e2m2', 'ma-td3'\] are not allowed "
                       "together: they train into results/suite-hopper, "
                       "results/suite-hopper-baselines, one set folder each"):
        train_command("Hopper-3x1", ["e2m2", "ma-td3"])
