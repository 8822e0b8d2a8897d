"""Statistics for few seeds (e2m2.analysis.fewseeds): each on a case computed by hand."""

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats as scipy_stats

from e2m2.analysis import fewseeds
from e2m2.analysis.stats import welch_detectable_difference


def test_interquartile_mean_cuts_a_quarter_from_each_end():
    assert fewseeds.interquartile_mean([1, 2, 3, 4, 100]) == 3.0  # int(1.25) = 1 cut per end
    assert fewseeds.interquartile_mean([4, 1, 3, 2]) == 2.5
    assert fewseeds.interquartile_mean(np.arange(1, 11)) == 5.5  # 3..8
    assert fewseeds.interquartile_mean([1, 2, 9]) == 4.0  # int(0.75) = 0: nothing cut
    assert math.isnan(fewseeds.interquartile_mean([]))
    rows = fewseeds.interquartile_mean(np.array([[1, 2, 3, 4, 100], [0, 0, 9, 9, 9]]), axis=1)
    np.testing.assert_array_equal(rows, [3.0, 6.0])


def test_probability_of_improvement_counts_pairs_and_half_ties():
    # pairs of [1, 2, 3] with [2, 2]: 1<2 twice, 2=2 twice (1/2 each), 3>2 twice: 3/6
    assert fewseeds.probability_of_improvement([1, 2, 3], [2, 2]) == 0.5
    assert fewseeds.probability_of_improvement([3, 4], [1, 2]) == 1.0
    assert fewseeds.probability_of_improvement([1, 2], [3, 4]) == 0.0
    assert fewseeds.probability_of_improvement([1, 5, 6], [4]) == pytest.approx(2 / 3)
    # the Mann-Whitney U statistic over n_x n_y, as rliable computes it
    x, y = [1.0, 5.0, 6.0, 2.0], [4.0, 2.0, 3.0]
    u = scipy_stats.mannwhitneyu(x, y).statistic
    assert fewseeds.probability_of_improvement(x, y) == pytest.approx(u / 12)


def test_stratified_bootstrap_resamples_within_each_task():
    # two tasks of constant runs: every stratified resample keeps three 0s and three 10s, so
    # the mean is 5 in every resample; an unstratified bootstrap would spread it over [0, 10]
    point, low, high = fewseeds.mean_interval([np.zeros(3), np.full(3, 10.0)],
                                              n_bootstrap=2_000)
    assert (point, low, high) == (5.0, 5.0, 5.0)
    # one run per task: nothing to resample, the interval is the point; 4 runs: int(0.25 * 4)
    # = 1 cut from each end, the mean of 2 and 7
    assert fewseeds.iqm_interval([[1.0], [2.0], [7.0], [9.0]], n_bootstrap=500) == (4.5, 4.5,
                                                                                    4.5)


def test_iqm_interval_is_a_percentile_interval_of_resampled_iqms():
    scores = np.array([1.0, 2.0, 3.0, 4.0, 100.0])
    point, low, high = fewseeds.iqm_interval([scores], n_bootstrap=4_000, seed=3)
    assert point == 3.0
    rng = np.random.default_rng(3)
    resampled = scores[rng.integers(0, 5, size=(4_000, 5))]
    expected = np.percentile(scipy_stats.trim_mean(resampled, 0.25, axis=1), [2.5, 97.5])
    assert (low, high) == (pytest.approx(expected[0]), pytest.approx(expected[1]))
    assert 1.0 <= low < point < high <= 100.0
    with pytest.raises(ValueError, match="n_bootstrap=0 is not allowed"):
        fewseeds.iqm_interval([scores], n_bootstrap=0)
    with pytest.raises(ValueError, match="every task needs at least one run"):
        fewseeds.iqm_interval([scores, []])


def test_improvement_probability_interval_averages_tasks():
    # task 1: X always above Y (1.0); task 2: X always below (0.0): 0.5, in every resample
    assert fewseeds.improvement_probability_interval(
        [[5.0, 6.0], [0.0, 1.0]], [[1.0, 2.0], [3.0, 4.0]], n_bootstrap=1_000) == (0.5, 0.5,
                                                                                  0.5)
    point, low, high = fewseeds.improvement_probability_interval([[1, 2, 3]], [[2, 2]])
    assert point == 0.5 and 0.0 <= low < 0.5 < high <= 1.0
    with pytest.raises(ValueError, match="X has 2 task"):
        fewseeds.improvement_probability_interval([[1], [2]], [[1]])


def test_performance_profile_is_the_share_of_runs_above_each_threshold():
    share, low, high = fewseeds.performance_profile([[1.0, 2.0], [3.0, 4.0]],
                                                    np.array([0.0, 2.5, 5.0]),
                                                    n_bootstrap=1_000)
    np.testing.assert_array_equal(share, [1.0, 0.5, 0.0])
    # stratified: task 2's runs are both above 2.5 and task 1's both below in every resample
    np.testing.assert_array_equal(low, [1.0, 0.5, 0.0])
    np.testing.assert_array_equal(high, [1.0, 0.5, 0.0])


def test_normalise_per_task():
    np.testing.assert_array_equal(fewseeds.normalise_per_task(np.array([1.0, 3.0, 5.0]), 1, 5),
                                  [0.0, 0.5, 1.0])
    assert np.isnan(fewseeds.normalise_per_task(np.array([2.0]), 3, 3)).all()
    assert np.isnan(fewseeds.normalise_per_task(np.array([2.0]), 3, 2.5)).all()  # no gain


def test_steps_to_gain_share_and_auc():
    steps, hv = np.array([0, 10, 20, 30]), np.array([1.0, 2.0, 4.0, 5.0])
    assert fewseeds.steps_to_gain_share(steps, hv, 0.5) == 20.0  # gain 4: first >= 2 at 20
    assert fewseeds.steps_to_gain_share(steps, hv, 0.9) == 30.0  # first >= 3.6
    assert fewseeds.steps_to_gain_share(steps, hv, 0.25) == 10.0  # 1 >= 1
    assert math.isnan(fewseeds.steps_to_gain_share(steps, hv[::-1], 0.5))  # no gain
    with pytest.raises(ValueError, match="share=0 is not allowed"):
        fewseeds.steps_to_gain_share(steps, hv, 0)
    # trapezoids: 10 * (0 + 10) / 2 + 20 * 10 = 250 over 30 steps
    assert fewseeds.normalised_auc([0, 10, 30], [0.0, 10.0, 10.0]) == pytest.approx(250 / 30)
    assert math.isnan(fewseeds.normalised_auc([0], [1.0]))


def _evaluations(best_by_step: dict[int, float], seed: int = 0) -> pd.DataFrame:
    rows = []
    for step, best in best_by_step.items():
        for pref, value in enumerate((best - 7.0, best, best - 100.0)):
            rows.append({"env": "Ant-2x4", "method": "e2m2", "seed": seed, "step": step,
                         "pref_index": pref, "return_speed": value})
    return pd.DataFrame(rows)


def test_take_off_threshold_and_step():
    frames = pd.concat([_evaluations({0: 1000.0 + 2 * s, 50: 1200.0}, seed=s)
                        for s in range(3)])
    assert fewseeds.take_off_threshold(frames, "speed") == 1502.0  # median 1002 + 500
    run = _evaluations({0: 1000.0, 50: 1400.0, 100: 1600.0, 150: 1450.0})
    assert fewseeds.take_off_step(run, "speed", 1500.0) == 100.0
    assert math.isnan(fewseeds.take_off_step(run, "speed", 2000.0))


def test_convergence_level_and_steps_to_stay_above_it():
    # 90% of the way from 1 to the lower final mean 3
    assert fewseeds.convergence_level(1.0, [5.0, 3.0]) == pytest.approx(2.8)
    assert math.isnan(fewseeds.convergence_level(1.0, [0.5, 3.0]))  # one method lost ground
    assert math.isnan(fewseeds.convergence_level(math.nan, [2.0]))
    steps, values = [0, 50, 100, 150, 200], [1.0, 3.0, 2.0, 4.0, 5.0]
    # above at 50, back below at 100: it stays above only from 150
    assert fewseeds.steps_to_stay_above(steps, values, 3.0) == 150.0
    assert fewseeds.steps_to_stay_above(steps, values, 0.5) == 0.0
    assert fewseeds.steps_to_stay_above(steps, values, 6.0) == math.inf  # never settles
    assert fewseeds.steps_to_stay_above(steps, [1.0, 4.0, 4.0, 4.0, 2.0], 3.0) == math.inf
    assert math.isnan(fewseeds.steps_to_stay_above(steps, values, math.nan))


def test_learning_speed_per_run():
    metrics = pd.DataFrame({"env": "Ant-2x4", "method": "e2m2", "seed": 0,
                            "step": [0, 50, 100], "hypervolume": [2.0, 3.0, 6.0]})
    table = fewseeds.learning_speed(metrics, _evaluations({0: 1000.0, 50: 1600.0,
                                                           100: 2000.0}), "speed", 1500.0)
    row = table.iloc[0]
    assert list(table.columns) == list(fewseeds.LEARNING_COLUMNS)
    assert (row["start_hypervolume"], row["final_hypervolume"]) == (2.0, 6.0)
    assert row["steps_to_50pct"] == 100.0  # gain 4: 1 < 2 at 50, 4 >= 2 at 100
    assert row["auc"] == pytest.approx((50 * 2.5 + 50 * 4.5) / 100)
    assert (row["take_off_step"], row["final_best_return"]) == (50.0, 2000.0)
    # one method only: no common level
    assert math.isnan(row["convergence_level"]) and math.isnan(row["steps_to_level"])


def test_learning_speed_sets_one_level_for_both_methods():
    metrics = pd.DataFrame({"env": "Ant-2x4", "method": ["e2m2"] * 3 + ["moma-td3"] * 3,
                            "seed": 0, "step": [0, 50, 100] * 2,
                            "hypervolume": [2.0, 6.0, 7.0, 2.0, 3.0, 4.0]})
    evaluations = pd.concat([_evaluations({0: 1000.0, 50: 1000.0, 100: 1000.0}).assign(
        method=m) for m in ("e2m2", "moma-td3")])
    table = fewseeds.learning_speed(metrics, evaluations, "speed", 1500.0)
    # start 2, lower final mean 4: level 2 + 0.9 x 2 = 3.8, reached by E2M2 at 50 and by
    # MOMA-TD3 at 100; an ablation in the same env would not move it
    assert table["convergence_level"].tolist() == pytest.approx([3.8, 3.8])
    assert table["steps_to_level"].tolist() == [50.0, 100.0]


def test_seeds_for_difference_is_the_smallest_that_suffices():
    n = fewseeds.seeds_for_difference(1.0, 1.0, 1.0)
    def detectable(k):
        return welch_detectable_difference(1.0, k, 1.0, k, n_simulations=20_000, seed=0)
    assert detectable(n) <= 1.0 < detectable(n - 1)
    # the normal approximation 2 (z_0.975 + z_0.8)^2 sigma^2 / delta^2 = 15.7 seeds, plus
    # the t distribution's heavier tails at so few
    assert 16 <= n <= 19
    # more seeds: the normal approximation (62.8 at delta = 0.5 sigma) holds within a few
    # percent
    more = fewseeds.seeds_for_difference(1.0, 1.0, 0.5)
    assert more == pytest.approx(2 * (1.959964 + 0.841621) ** 2 / 0.5 ** 2, rel=0.05)
    assert fewseeds.seeds_for_difference(0.0, 0.0, 1.0) == 2
    assert fewseeds.seeds_for_difference(1.0, 1.0, 1e-3, max_seeds=50) is None
    assert fewseeds.seeds_for_difference(math.nan, 1.0, 1.0) is None


def test_core_hours_per_run_charges_a_fleet_per_run():
    records = [{"wall_time_s": 7200.0, "total_steps": 1000, "fleet_seeds": [0, 1]},
               {"wall_time_s": 7200.0, "total_steps": 1000, "fleet_seeds": [0, 1]},
               {"wall_time_s": 3600.0, "total_steps": 1000, "seed": 5}]
    # per step: 3.6 s, 3.6 s and 3.6 s -> 2,000 steps cost 7,200 s = 2 core-hours
    assert fewseeds.core_hours_per_run(records, 2000) == pytest.approx(2.0)
    assert math.isnan(fewseeds.core_hours_per_run([{"total_steps": 10}], 10))


def test_task_scores_normalise_within_each_env_and_the_aggregate_names_what_it_leaves_out():
    from e2m2.analysis import reliability

    rows = []
    for method, seed, first, last in (("e2m2", 0, 2.0, 10.0), ("e2m2", 1, 2.0, 6.0),
                                      ("moma-td3", 0, 4.0, 4.0), ("moma-td3", 1, 4.0, 8.0)):
        rows += [{"env": "A", "method": method, "seed": seed, "step": 0, "hypervolume": first},
                 {"env": "A", "method": method, "seed": seed, "step": 50, "hypervolume": last}]
    # task B: nobody gains over the untrained policies' mean, so it cannot be normalised
    rows += [{"env": "B", "method": m, "seed": 0, "step": s, "hypervolume": v}
             for m in ("e2m2", "moma-td3") for s, v in ((0, 5.0), (50, 4.0))]
    scores = reliability.task_scores(pd.DataFrame(rows))
    # task A: start = mean first HV = 3, best final = 10: (10-3)/7, (6-3)/7, (4-3)/7, (8-3)/7
    np.testing.assert_allclose(scores["A"]["e2m2"], [1.0, 3 / 7])
    np.testing.assert_allclose(scores["A"]["moma-td3"], [1 / 7, 5 / 7])
    assert list(reliability.paired_tasks(scores)) == ["A"]
    text = reliability.aggregate_markdown(scores)
    # P(E2M2 > MOMA-TD3) on A: pairs (1 > 1/7, 1 > 5/7, 3/7 > 1/7, 3/7 < 5/7) = 3/4
    assert "over the tasks: 0.75 [" in text and "Left out" in text and "`B`" in text
    # IQM of 2 runs cuts nothing: the mean (1 + 3/7) / 2 = 0.71
    assert "| E2M2 | 1 | 2 | 0.71 [" in text


def test_front_markdown_reads_lengths_and_terminations_at_low_speed_preferences():
    from e2m2.analysis import reliability

    sweeps = pd.DataFrame({"env": "Ant-2x4", "method": "e2m2", "seed": 0,
                           "w_speed": [0.1, 0.2, 0.5, 0.9],
                           "w_efficiency": [0.9, 0.8, 0.5, 0.1],
                           "return_speed": [5.0, 9.0, 1500.0, 2500.0],
                           "return_efficiency": [-1.0, -2.0, -300.0, -900.0],
                           "episode_length": [10.0, 30.0, 1000.0, 1000.0],
                           "terminated": [1.0, 1.0, 0.0, 0.0]})
    text = reliability.front_markdown(sweeps, "final policies' sweeps")
    # all: mean length (10 + 30 + 1000 + 1000) / 4 = 510, 50% terminated; w <= 0.2: 20, 100%
    assert "| Ant-2x4 | E2M2 | 510 | 50% | 20 | 100% |" in text


def test_the_cluster_command_trains_under_the_sets_protocol():
    """The seeds-needed command names the set's env and precision (make's defaults are
    Ant-2x4 and fp32: without them a HalfCheetah set's command trained Ant-2x4), and make
    reads each of its variables as the plan's flags."""
    import os
    import shlex
    import subprocess
    from pathlib import Path

    from e2m2.analysis.reliability import cluster_command

    command = cluster_command("suite", "HalfCheetah-2x3-FwdBwd", "bf16", 500_000, 2,
                              ("e2m2", "moma-td3"), "fwdbwd")
    assert command == (
        'make reproduce PROFILE=suite ENV_NAME=HalfCheetah-2x3-FwdBwd PRECISION=bf16 '
        'TOTAL_STEPS=500000 METHODS="e2m2 moma-td3" SEEDS="0 1" RUNNER=slurm FLEET_SIZE=5 '
        'RESULTS=results/fwdbwd-2-seeds')
    assert "SEEDS=\"$(seq -s ' ' 0 58)\"" in cluster_command(
        "paper", "Ant-2x4", "fp32", 10, 59, ("e2m2", "moma-td3"), "ant-1m")
    variables = [word for word in shlex.split(command)[2:] if not word.startswith("RUNNER")]
    env = {k: v for k, v in os.environ.items() if not k.startswith(("MAKE", "MFLAGS"))}
    repo = Path(__file__).resolve().parents[1]
    dry = subprocess.run(["make", "--no-print-directory", "-C", str(repo), "-n", "plan",
                          "-o", ".venv/.installed",
                          "-o", ".venv/share/jupyter/kernels/e2m2/kernel.json", *variables],
                         capture_output=True, text=True, timeout=120, check=False, env=env)
    assert dry.returncode == 0, dry.stderr
    assert ("--profile suite --env HalfCheetah-2x3-FwdBwd --methods \"e2m2 moma-td3\" "
            "--seeds \"0 1\" --results-dir results/fwdbwd-2-seeds --fleet-size 5 "
            "--precision bf16 --total-steps 500000") in dry.stdout, dry.stdout
