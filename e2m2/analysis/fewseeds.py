"""Statistics that can speak with a few seeds, and how fast and how often a run learns.

A comparison of 3 or 5 seeds per method cannot rest on the mean alone. This module follows
Agarwal et al. (2021), "Deep Reinforcement Learning at the Edge of the Statistical Precipice"
(NeurIPS), and the definitions of its library ``rliable``:

- the interquartile mean (IQM): the mean of the middle 50% of the runs' scores
  (``scipy.stats.trim_mean(scores, 0.25)`` over every run of every task, ``rliable``'s
  ``aggregate_iqm``), less noisy than the median; it trims ``int(n / 4)`` runs from each
  end, so with 5 runs it is the mean of the middle 3 (robust to one seed that never learns)
  and with fewer than 4 it is the plain mean;
- stratified bootstrap intervals: the runs of each task (a set's env) are resampled with
  replacement within that task, independently of the other tasks; the 95% interval is the
  2.5th and 97.5th percentiles of the statistic over the resamples (``rliable``'s
  ``StratifiedBootstrap`` with ``method="percentile"``);
- the probability of improvement ``P(X > Y)``: for a task, the share of (run of X, run of Y)
  pairs in which X's score is higher, ties counted half (the Mann-Whitney U statistic over
  ``n_x n_y``), averaged over tasks; its interval resamples X's and Y's runs independently
  within each task;
- performance profiles: the share of runs whose score exceeds each threshold ``tau``, with a
  stratified bootstrap band.

``rliable`` itself is not a dependency: its last release (1.2.0) requires ``arch < 8``, whose
import fails under pandas 3 (a removed ``deprecate_kwarg`` signature), while ``arch >= 8`` no
longer accepts the ``random_state`` keyword that ``rliable`` passes; the few lines below are its
definitions, each tested on a small case computed by hand.

Speed of learning, from a run's hypervolume curve (``metrics.csv``):

- steps to a share ``q`` of the final gain: the first evaluation step at which
  ``HV(t) - HV(0) >= q (HV(T) - HV(0))``; undefined (NaN) for a run whose final hypervolume
  is not above its first. Each run is measured against its own end, so this describes the
  shape of a curve, not how fast two methods get anywhere: a run still rising at the budget
  reaches 90% of its gain near the end whatever its speed;
- steps to the common level (what the claim "converges faster" is decided by): the first
  evaluation step from which a run's hypervolume stays at or above one level for the rest of
  its budget, the level being the same for E2M2 and MOMA-TD3 of an env
  (:func:`convergence_level`); a run that ends below it has not settled there within the
  budget and counts as later than every run that has (``inf``: censored at the budget);
- the normalised area under the curve: the trapezoid area under ``HV(t)`` divided by
  ``T - t_0``, i.e. the time-averaged hypervolume, in hypervolume units;
- take-off: the first evaluation at which the best return of the first objective over the
  evaluation's preferences (on Ant-2x4, the speed return) exceeds a walking threshold.

Pure functions of numpy arrays and pandas frames; no torch, no MuJoCo.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Mapping, Sequence

import numpy as np
import pandas as pd
from scipy import stats as scipy_stats

from e2m2.analysis.stats import DETECTION_ALPHA, DETECTION_POWER, welch_detectable_difference
from e2m2.methods import BASELINE, CANDIDATE

CONFIDENCE = 0.95
"""Coverage of every interval of this module."""
N_BOOTSTRAP = 10_000
"""Bootstrap resamples per interval (``rliable`` uses 2,000 to 50,000)."""
IQM_TRIM = 0.25
"""Share of the scores cut from each end by the interquartile mean."""
TAKE_OFF_MARGIN = 500.0
"""How much more first-objective return than the untrained policy's best counts as walking.

The untrained policy stands or falls: on Ant-2x4 its best speed return is about 1,000, the
survival bonus of a full episode (1 per step for 1,000 steps) at almost no forward speed. A
policy that walks adds forward velocity on top; 500 more is half a metre per second for the
whole episode (the return's velocity term is in m/s per step). The threshold of a set is the
median over its runs of the best first-objective return at step 0, plus this margin."""
GAIN_SHARES = (0.5, 0.9)
"""The shares of the final gain whose first step :func:`learning_speed` reports."""
CONVERGENCE_SHARE = 0.9
"""The common level of an env (:func:`convergence_level`) lies this share of the way from the
runs' mean hypervolume at step 0 to the lower of E2M2's and MOMA-TD3's mean final hypervolumes:
a level both methods reach on average. The time to reach and hold it still mixes speed with
how high each ends: of two curves of one shape, the higher settles above a fixed level sooner
(how high each ends is :func:`e2m2.analysis.claims.ends_higher`'s)."""


# --- the estimators (rliable's definitions) ---------------------------------------------------
def interquartile_mean(scores: np.ndarray, axis: int | None = None) -> np.ndarray | float:
    """The mean of the middle 50% of ``scores`` (``scipy.stats.trim_mean(scores, 0.25)``;
    flattened when ``axis`` is None): ``int(0.25 n)`` values are cut from each end, so 5
    scores keep their middle 3 and 4 scores their middle 2."""
    values = np.asarray(scores, dtype=np.float64)
    if axis is None:
        values = values.ravel()
        if values.size == 0:
            return math.nan
        return float(scipy_stats.trim_mean(values, IQM_TRIM))
    return scipy_stats.trim_mean(values, IQM_TRIM, axis=axis)


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> np.ndarray | float:
    """``P(X > Y) + P(X = Y) / 2`` over all pairs of a score of ``x`` and one of ``y`` (the
    Mann-Whitney U statistic divided by ``n_x n_y``). With 2-D inputs (resamples, runs), one
    value per row."""
    a, b = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if a.ndim == 1:
        if a.size == 0 or b.size == 0:
            return math.nan
        return float(probability_of_improvement(a[None, :], b[None, :])[0])
    greater = (a[:, :, None] > b[:, None, :]).mean(axis=(1, 2))
    ties = (a[:, :, None] == b[:, None, :]).mean(axis=(1, 2))
    return greater + 0.5 * ties


def _check_bootstrap(n_bootstrap: int) -> None:
    if not isinstance(n_bootstrap, numbers.Integral) or n_bootstrap < 1:
        raise ValueError(f"n_bootstrap={n_bootstrap!r} is not allowed: an integer >= 1")


def _tasks(scores_by_task: Sequence[np.ndarray], what: str) -> list[np.ndarray]:
    tasks = [np.asarray(task, dtype=np.float64).ravel() for task in scores_by_task]
    if not tasks or any(task.size == 0 for task in tasks):
        raise ValueError(f"{what}: every task needs at least one run; got sizes "
                         f"{[task.size for task in tasks]}")
    return tasks


def _resample(task: np.ndarray, n_bootstrap: int, rng: np.random.Generator) -> np.ndarray:
    """``(n_bootstrap, n)`` resamples of one task's ``n`` runs, with replacement."""
    return task[rng.integers(0, task.size, size=(n_bootstrap, task.size))]


def _interval(values: np.ndarray) -> tuple[float, float]:
    tail = 100 * (1 - CONFIDENCE) / 2
    low, high = np.percentile(values, [tail, 100 - tail])
    return float(low), float(high)


def stratified_bootstrap(scores_by_task: Sequence[np.ndarray],
                         statistic: Callable[[np.ndarray], np.ndarray],
                         n_bootstrap: int = N_BOOTSTRAP, seed: int = 0
                         ) -> tuple[float, float, float]:
    """``(point, low, high)``: ``statistic`` of every run of every task, and its stratified
    percentile bootstrap interval (each task's runs resampled within the task).

    ``statistic`` maps a ``(resamples, runs)`` array (the tasks' runs side by side) to one
    value per row, e.g. ``lambda s: interquartile_mean(s, axis=1)``. A task of one run adds
    no spread; with one run in every task the interval is the point.
    """
    _check_bootstrap(n_bootstrap)
    tasks = _tasks(scores_by_task, "stratified bootstrap")
    point = float(np.asarray(statistic(np.concatenate(tasks)[None, :]))[0])
    rng = np.random.default_rng(seed)
    resampled = np.concatenate([_resample(t, int(n_bootstrap), rng) for t in tasks], axis=1)
    low, high = _interval(np.asarray(statistic(resampled), dtype=np.float64))
    return point, low, high


def iqm_interval(scores_by_task: Sequence[np.ndarray], n_bootstrap: int = N_BOOTSTRAP,
                 seed: int = 0) -> tuple[float, float, float]:
    """The interquartile mean of every run of every task with its stratified bootstrap 95%
    interval (:func:`stratified_bootstrap`)."""
    return stratified_bootstrap(scores_by_task, lambda s: interquartile_mean(s, axis=1),
                                n_bootstrap, seed)


def mean_interval(scores_by_task: Sequence[np.ndarray], n_bootstrap: int = N_BOOTSTRAP,
                  seed: int = 0) -> tuple[float, float, float]:
    """The mean of every run of every task with its stratified bootstrap 95% interval."""
    return stratified_bootstrap(scores_by_task, lambda s: np.mean(s, axis=1), n_bootstrap,
                                seed)


def improvement_probability_interval(x_by_task: Sequence[np.ndarray],
                                     y_by_task: Sequence[np.ndarray],
                                     n_bootstrap: int = N_BOOTSTRAP, seed: int = 0
                                     ) -> tuple[float, float, float]:
    """``P(X > Y)`` averaged over tasks (:func:`probability_of_improvement` per task) with
    its 95% interval: X's and Y's runs resampled independently within each task."""
    _check_bootstrap(n_bootstrap)
    xs, ys = _tasks(x_by_task, "P(X > Y), X"), _tasks(y_by_task, "P(X > Y), Y")
    if len(xs) != len(ys):
        raise ValueError(f"P(X > Y): X has {len(xs)} task(s) and Y {len(ys)}; pair them")
    point = float(np.mean([probability_of_improvement(a, b) for a, b in zip(xs, ys,
                                                                             strict=True)]))
    rng = np.random.default_rng(seed)
    per_task = [probability_of_improvement(_resample(a, int(n_bootstrap), rng),
                                           _resample(b, int(n_bootstrap), rng))
                for a, b in zip(xs, ys, strict=True)]
    low, high = _interval(np.mean(per_task, axis=0))
    return point, low, high


def performance_profile(scores_by_task: Sequence[np.ndarray], thresholds: np.ndarray,
                        n_bootstrap: int = N_BOOTSTRAP, seed: int = 0
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(share, low, high)`` at each threshold ``tau``: the share of all runs whose score is
    above ``tau`` (``rliable``'s run-score distribution), with its stratified bootstrap 95%
    band, one value per threshold."""
    _check_bootstrap(n_bootstrap)
    tasks = _tasks(scores_by_task, "performance profile")
    taus = np.asarray(thresholds, dtype=np.float64)
    runs = np.concatenate(tasks)
    share = (runs[:, None] > taus[None, :]).mean(axis=0)
    rng = np.random.default_rng(seed)
    resampled = np.concatenate([_resample(t, int(n_bootstrap), rng) for t in tasks], axis=1)
    shares = (resampled[:, :, None] > taus[None, None, :]).mean(axis=1)
    tail = 100 * (1 - CONFIDENCE) / 2
    low, high = np.percentile(shares, [tail, 100 - tail], axis=0)
    return share, low, high


def normalise_per_task(scores: np.ndarray, start: float, best: float) -> np.ndarray:
    """``(score - start) / (best - start)``: 0 at the untrained policy's score, 1 at the best
    final score any run of the task reached (the gain over the start, as a share of the best
    gain seen). Scores of tasks of different scales (hypervolumes of 3e6 and 4e8) then
    aggregate; NaN where ``best <= start`` (no run of the task gained: nothing to scale by)."""
    values = np.asarray(scores, dtype=np.float64)
    span = float(best) - float(start)
    if not (math.isfinite(span) and span > 0):
        return np.full_like(values, math.nan)
    return (values - float(start)) / span


# --- speed of learning ------------------------------------------------------------------------
def steps_to_gain_share(steps: np.ndarray, values: np.ndarray, share: float) -> float:
    """The first step at which ``values - values[0]`` reaches ``share`` of the final gain
    ``values[-1] - values[0]`` (steps ascending); NaN when the final gain is not positive."""
    if not 0 < share <= 1:
        raise ValueError(f"share={share!r} is not allowed: a number in (0, 1]")
    steps, values = np.asarray(steps), np.asarray(values, dtype=np.float64)
    if steps.size < 2:
        return math.nan
    gain = values[-1] - values[0]
    if not gain > 0:
        return math.nan
    reached = np.flatnonzero(values - values[0] >= share * gain)
    return float(steps[reached[0]])


def convergence_level(start: float, final_means: Sequence[float],
                      share: float = CONVERGENCE_SHARE) -> float:
    """``start + share * (min(final_means) - start)``: the common level of
    :func:`steps_to_stay_above` (``start``: the runs' mean hypervolume at step 0,
    ``final_means``: each compared method's mean final hypervolume); NaN when the lower final
    mean is not above ``start`` (a method that did not gain on average sets no level) or an
    input is not finite."""
    if not 0 < share <= 1:
        raise ValueError(f"share={share!r} is not allowed: a number in (0, 1]")
    finals = np.asarray(final_means, dtype=np.float64)
    if finals.size == 0 or not (math.isfinite(start) and np.isfinite(finals).all()):
        return math.nan
    lower = float(finals.min())
    return start + share * (lower - start) if lower > start else math.nan


def steps_to_stay_above(steps: np.ndarray, values: np.ndarray, level: float) -> float:
    """The first step from which ``values`` stay at or above ``level`` through the last
    (steps ascending; a NaN value counts as below): a curve that crosses the level on one
    evaluation and falls back has not got there yet. ``inf`` when the last value is below the
    level (not settled within the budget: later than any run that has); NaN when ``level`` is
    NaN or there are no steps."""
    steps, values = np.asarray(steps), np.asarray(values, dtype=np.float64)
    if steps.size == 0 or not math.isfinite(level):
        return math.nan
    below = np.flatnonzero(~(values >= level))
    if below.size == 0:
        return float(steps[0])
    if below[-1] == steps.size - 1:
        return math.inf
    return float(steps[below[-1] + 1])


def normalised_auc(steps: np.ndarray, values: np.ndarray) -> float:
    """The trapezoid area under ``values`` over ``steps``, divided by the span of the steps:
    the time-averaged value (NaN with fewer than 2 steps)."""
    steps, values = np.asarray(steps, dtype=np.float64), np.asarray(values, dtype=np.float64)
    if steps.size < 2 or steps[-1] == steps[0]:
        return math.nan
    return float(np.trapezoid(values, steps) / (steps[-1] - steps[0]))


def take_off_threshold(evaluations: pd.DataFrame, objective: str) -> float:
    """The walking threshold of a set (:data:`TAKE_OFF_MARGIN`): the median over the runs of
    their best ``return_<objective>`` at their first evaluation, plus the margin."""
    column = f"return_{objective}"
    first = evaluations[evaluations["step"] == evaluations.groupby(
        ["env", "method", "seed"])["step"].transform("min")]
    best = first.groupby(["env", "method", "seed"])[column].max()
    return float(best.median()) + TAKE_OFF_MARGIN


def take_off_step(evaluations: pd.DataFrame, objective: str, threshold: float) -> float:
    """One run's first evaluation step whose best ``return_<objective>`` over the
    preferences exceeds ``threshold``; NaN when it never does."""
    best = evaluations.groupby("step")[f"return_{objective}"].max().sort_index()
    above = best[best > threshold]
    return float(above.index[0]) if not above.empty else math.nan


LEARNING_COLUMNS = ("env", "method", "seed", "start_hypervolume", "final_hypervolume",
                    *(f"steps_to_{round(100 * q)}pct" for q in GAIN_SHARES),
                    "convergence_level", "steps_to_level", "auc", "take_off_step",
                    "final_best_return")
"""Columns of :func:`learning_speed`."""


def learning_speed(metrics: pd.DataFrame, evaluations: pd.DataFrame, objective: str,
                   threshold: float) -> pd.DataFrame:
    """Per run (env, method, seed): its first and final hypervolume, the steps to 50% and 90%
    of its final gain (:func:`steps_to_gain_share`), its env's common level
    (:func:`convergence_level` of E2M2 and MOMA-TD3; NaN unless the env ran both) and the
    steps to stay above it (:func:`steps_to_stay_above`), its normalised AUC
    (:func:`normalised_auc`), its take-off step (:func:`take_off_step`) and its best
    ``return_<objective>`` at the last evaluation. Columns :data:`LEARNING_COLUMNS`."""
    curves = {}
    for key, run in metrics.groupby(["env", "method", "seed"], sort=True):
        run = run.sort_values("step")
        curves[key] = (run["step"].to_numpy(), run["hypervolume"].to_numpy(dtype=np.float64))
    levels = {}
    for env in {env for env, _, _ in curves}:
        ends = {m: [hv[-1] for (e, method, _), (_, hv) in curves.items()
                    if e == env and method == m] for m in (CANDIDATE, BASELINE)}
        starts = [hv[0] for (e, method, _), (_, hv) in curves.items()
                  if e == env and method in (CANDIDATE, BASELINE)]
        levels[env] = (convergence_level(float(np.mean(starts)),
                                         [np.mean(ends[m]) for m in ends])
                       if all(ends.values()) else math.nan)
    rows = []
    for (env, method, seed), (steps, hv) in curves.items():
        episodes = evaluations[(evaluations["env"] == env) & (evaluations["method"] == method)
                               & (evaluations["seed"] == seed)]
        last = episodes[episodes["step"] == episodes["step"].max()]
        rows.append({
            "env": env, "method": method, "seed": seed, "start_hypervolume": hv[0],
            "final_hypervolume": hv[-1],
            **{f"steps_to_{round(100 * q)}pct": steps_to_gain_share(steps, hv, q)
               for q in GAIN_SHARES},
            "convergence_level": levels[env],
            "steps_to_level": steps_to_stay_above(steps, hv, levels[env]),
            "auc": normalised_auc(steps, hv),
            "take_off_step": take_off_step(episodes, objective, threshold),
            "final_best_return": (float(last[f"return_{objective}"].max()) if not last.empty
                                  else math.nan)})
    return pd.DataFrame(rows, columns=list(LEARNING_COLUMNS))


# --- the seeds a test needs -------------------------------------------------------------------
def seeds_for_difference(std_a: float, std_b: float, difference: float,
                         max_seeds: int = 2_000, n_simulations: int = 20_000,
                         seed: int = 0) -> int | None:
    """The smallest number of seeds per method at which Welch's two-sided test at level
    :data:`e2m2.analysis.stats.DETECTION_ALPHA` finds a true ``difference`` of the means with
    probability :data:`e2m2.analysis.stats.DETECTION_POWER`, if the seeds were normal with
    standard deviations ``std_a`` and ``std_b`` (:func:`welch_detectable_difference`, simulated
    with ``n_simulations`` pairs of samples). None when even ``max_seeds`` do not suffice or
    the inputs are not finite; 2 when both spreads are 0."""
    if not (math.isfinite(std_a) and math.isfinite(std_b) and math.isfinite(difference)
            and difference > 0):
        return None

    def enough(n: int) -> bool:
        return welch_detectable_difference(std_a, n, std_b, n, DETECTION_ALPHA,
                                           DETECTION_POWER, n_simulations, seed) <= difference

    low = 2
    if enough(low):
        return low
    high = 4  # doubling first: the simulation's cost grows with the seeds
    while not enough(min(high, max_seeds)):
        if high >= max_seeds:
            return None
        low, high = high, 2 * high
    high = min(high, max_seeds)
    while high - low > 1:  # enough(high) and not enough(low)
        middle = (low + high) // 2
        low, high = (low, middle) if enough(middle) else (middle, high)
    return high


def core_hours_per_run(run_records: Sequence[Mapping], total_steps: int) -> float:
    """The measured cost of one run of ``total_steps``, in core-hours, from the runs'
    ``run.json`` records (``wall_time_s`` over all its segments, ``total_steps`` and
    ``fleet_seeds``): a fleet trains its runs side by side on one core, so each run costs its
    fleet's wall time divided by the fleet's size; scaled to ``total_steps`` and averaged over
    the runs. NaN when no record holds a wall time."""
    per_step = []
    for record in run_records:
        wall, steps = record.get("wall_time_s"), record.get("total_steps")
        if not (isinstance(wall, numbers.Real) and isinstance(steps, numbers.Integral)
                and wall > 0 and steps > 0):
            continue
        fleet = record.get("fleet_seeds") or [record.get("seed")]
        per_step.append(float(wall) / len(fleet) / int(steps))
    if not per_step:
        return math.nan
    return float(np.mean(per_step)) * int(total_steps) / 3600.0
