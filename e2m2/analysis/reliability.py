"""The few-seeds sections of a set's ``summary.md`` and of ``results/README.md``.

:func:`few_seeds_markdown` writes, per env of a set, what :mod:`e2m2.analysis.fewseeds`
measures: the interquartile mean of the final hypervolume with its bootstrap interval, take-off,
speed of learning, ``P(E2M2 > MOMA-TD3)`` and the seeds a Welch test would need for the paper's
22%, with the command that trains them. :func:`front_markdown` says what the final fronts are
made of (episode lengths along the preference, early terminations). :func:`aggregate_markdown`
aggregates the sets as tasks. Never imports torch.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from e2m2.analysis import fewseeds
from e2m2.analysis.claims import PAPER_IMPROVEMENT
from e2m2.analysis.stats import DETECTION_ALPHA, DETECTION_POWER, sample_std
from e2m2.methods import BASELINE, CANDIDATE, method_order, method_style
from e2m2.runs import objectives_of, preference_column, return_column

LOW_SPEED_PREFERENCE = 0.2
"""The preferences :func:`front_markdown` calls low-speed: ``w`` of the first objective at most
this."""


def _number(value: float) -> str:
    if not math.isfinite(value):
        return "n/a"
    size = abs(value)
    if size >= 1e5:
        return f"{value:.3g}" if size < 1e6 else f"{value:.3e}".replace("e+0", "e")
    if size >= 1000:
        return f"{value:,.0f}"
    return f"{value:.3g}"


def _steps(value: float) -> str:
    return f"{value / 1000:,.0f}k" if math.isfinite(value) else "n/a"


def _with_interval(point: float, low: float, high: float, form=_number) -> str:
    if not math.isfinite(point):
        return "n/a"
    return f"{form(point)} [{form(low)}, {form(high)}]"


def _finite(values: pd.Series) -> np.ndarray:
    array = values.to_numpy(dtype=np.float64)
    return array[np.isfinite(array)]


def _mean_cell(values: pd.Series, form=_number) -> str:
    """The mean of the finite values with its bootstrap 95% interval, and how many of all."""
    finite = _finite(values)
    if finite.size == 0:
        return f"n/a (0 of {values.size})"
    point, low, high = fewseeds.mean_interval([finite])
    counted = "" if finite.size == values.size else f" ({finite.size} of {values.size})"
    return _with_interval(point, low, high, form) + counted


def _censored_median(steps: pd.Series) -> str:
    """The median step over every run, a run without one (NaN: never) counted after every
    run that has one: "never" when half or more never do."""
    values = np.nan_to_num(steps.to_numpy(dtype=np.float64), nan=math.inf)
    if values.size == 0:
        return "n/a"
    median = float(np.median(values))
    return "never" if median == math.inf else _steps(median)


def set_learning(metrics: pd.DataFrame, evaluations: pd.DataFrame
                 ) -> tuple[pd.DataFrame, float, str]:
    """:func:`e2m2.analysis.fewseeds.learning_speed` of every run of a set, the set's take-off
    threshold (:func:`e2m2.analysis.fewseeds.take_off_threshold`) and the objective watched."""
    objective = objectives_of(evaluations)[0]  # speed on the paper's tasks
    threshold = fewseeds.take_off_threshold(evaluations, objective)
    return (fewseeds.learning_speed(metrics, evaluations, objective, threshold), threshold,
            objective)


def cluster_command(profile: str, env: str, precision: str, total_steps: int, n_seeds: int,
                    methods: Sequence[str], set_name: str) -> str:
    """The ``make reproduce`` that trains ``n_seeds`` seeds per method under a set's protocol
    (its profile, env, precision and budget; the rest is the profile's) on Slurm, into a set
    of its own."""
    seeds = " ".join(str(s) for s in range(n_seeds)) if n_seeds <= 8 else (
        f"$(seq -s ' ' 0 {n_seeds - 1})")
    return (f"make reproduce PROFILE={profile} ENV_NAME={env} PRECISION={precision} "
            f"TOTAL_STEPS={total_steps} METHODS=\"{' '.join(methods)}\" SEEDS=\"{seeds}\" "
            f"RUNNER=slurm FLEET_SIZE=5 RESULTS=results/{set_name}-{n_seeds}-seeds")


def few_seeds_markdown(learning: pd.DataFrame, threshold: float, objective: str,
                       run_records: Sequence[Mapping[str, Any]], profile: str,
                       budgets: Mapping[str, int], precisions: Mapping[str, str],
                       set_name: str) -> str:
    """The set's section "Few seeds": per env, a row per method (IQM and mean of the final
    hypervolume with stratified bootstrap 95% intervals, take-off, steps to 50% and 90% of the
    final gain, the time-averaged hypervolume), then candidate against baseline: ``P(X > Y)``
    of the final hypervolume and of the AUC with intervals, and the seeds per method Welch's
    test needs to find the paper's 22% with 80% power at the spread measured here, with the
    command that trains them and their cost at this set's measured speed (``run.json``).
    ``budgets`` and ``precisions``: each env's steps and precision as its runs recorded (the
    command trains in them)."""
    header = ["method", "seeds", "final HV: IQM [95% CI]", "final HV: mean [95% CI]",
              f"take-off: seeds with best {objective} return > {threshold:,.0f}",
              "first take-off (median step over all seeds; never = after every seed that "
              "takes off)", "final HV of the seeds that take off (mean)",
              "steps to 50% of the final gain", "steps to 90%",
              "time-averaged HV (AUC / steps)"]
    sections = []
    for env, rows in learning.groupby("env", sort=True):
        lines = [f"### {env}\n", "| " + " | ".join(header) + " |",
                 "|" + "|".join(["---"] * len(header)) + "|"]
        by_method = {m: rows[rows["method"] == m]
                     for m in method_order(rows["method"].unique().tolist())}
        for method, runs in by_method.items():
            final = runs["final_hypervolume"].to_numpy(dtype=np.float64)
            took_off = runs[np.isfinite(runs["take_off_step"].to_numpy(dtype=np.float64))]
            lines.append("| " + " | ".join([
                method_style(method).label, str(len(runs)),
                _with_interval(*fewseeds.iqm_interval([final])),
                _with_interval(*fewseeds.mean_interval([final])),
                f"{len(took_off)} of {len(runs)}",
                _censored_median(runs["take_off_step"]),
                _number(float(took_off["final_hypervolume"].mean())) if len(took_off) else "–",
                _mean_cell(runs["steps_to_50pct"], _steps),
                _mean_cell(runs["steps_to_90pct"], _steps),
                _mean_cell(runs["auc"])]) + " |")
        text = "\n".join(lines) + "\n"
        if CANDIDATE in by_method and BASELINE in by_method:
            cand, base = by_method[CANDIDATE], by_method[BASELINE]
            label_c, label_b = method_style(CANDIDATE).label, method_style(BASELINE).label
            poi = {name: fewseeds.improvement_probability_interval(
                [_finite(cand[name])], [_finite(base[name])]) for name in ("final_hypervolume",
                                                                            "auc")}
            base_final = base["final_hypervolume"].to_numpy(dtype=np.float64)
            cand_final = cand["final_hypervolume"].to_numpy(dtype=np.float64)
            needed = fewseeds.seeds_for_difference(
                sample_std(cand_final), sample_std(base_final),
                PAPER_IMPROVEMENT * abs(float(np.mean(base_final))))
            text += (f"\n| {label_c} against {label_b} | value [95% CI] |\n|---|---|\n"
                     f"| P({label_c} > {label_b}), final HV | "
                     f"{_with_interval(*poi['final_hypervolume'], form=lambda v: f'{v:.2f}')} |\n"
                     f"| P({label_c} > {label_b}), time-averaged HV | "
                     f"{_with_interval(*poi['auc'], form=lambda v: f'{v:.2f}')} |\n")
            cost = fewseeds.core_hours_per_run(run_records, budgets[env])
            if needed is None:
                text += ("\nSeeds for the paper's 22%: not estimable from these seeds (fewer "
                         "than 2 per method, or more than 2,000 needed).\n")
            else:
                runs_cost = (f"; at this set's measured speed (`run.json`: each fleet's wall "
                             f"time over its runs) one run costs {cost:.1f} core-hours, so "
                             f"{2 * needed} runs cost about {2 * needed * cost:,.0f} core-hours"
                             if math.isfinite(cost) else "")
                text += (f"\nA true difference of the paper's {PAPER_IMPROVEMENT:.0%} of "
                         f"{label_b}'s mean final hypervolume would be found by Welch's test "
                         f"(p < {DETECTION_ALPHA:g}) {DETECTION_POWER:.0%} of the time with "
                         f"**{needed} seeds per method** at the spread measured here (normal "
                         "seeds with these standard deviations, simulated). On a Slurm cluster "
                         f"(`RUNNER=ray` for Ray):\n\n```\n"
                         + cluster_command(profile, str(env), precisions[env], budgets[env],
                                           needed, (CANDIDATE, BASELINE), set_name)
                         + f"\n```\n\n`make plan` with the same arguments prints the cost on "
                         f"the machine it runs on{runs_cost}.\n")
        sections.append(text)
    notes = (f"\nInterquartile mean: the mean of the middle 50% of the seeds (with 3 seeds "
             "nothing is cut, with 5 the lowest and highest are); intervals: percentile "
             "bootstrap over seeds (10,000 resamples), which with so few seeds are too narrow "
             "rather than too wide. Take-off: the first evaluation whose best "
             f"{objective} return over the preferences exceeds {threshold:,.0f}, the "
             "untrained policies' median best plus "
             f"{fewseeds.TAKE_OFF_MARGIN:,.0f} (on Ant-2x4 the untrained policy's "
             "best, about 1,000, is the survival bonus of an episode it survives standing; "
             "walking adds forward speed on top). Steps to a share of the final gain: the first "
             "evaluation where HV - HV(step 0) reaches that share of the run's final gain "
             "(seeds without a gain have none). Time-averaged HV: the trapezoid area under the "
             "hypervolume curve divided by the steps. P(X > Y): the share of seed pairs in which "
             "X's value is higher, ties half.\n")
    return "\n## Few seeds: robust statistics, take-off and speed of learning\n\n" + "\n".join(
        sections) + notes


def front_markdown(sweeps: pd.DataFrame, source: str) -> str:
    """What the final fronts are made of: per env and method, the mean episode length and the
    share of terminated episodes of the final episodes (``source``: the final policies'
    sweeps, or the last training evaluation), over all preferences and at the low-speed ones
    (``w`` of the first objective at most :data:`LOW_SPEED_PREFERENCE`)."""
    weight = preference_column(objectives_of(sweeps)[0])
    lines = ["| env | method | episode length, all preferences | terminated, all | "
             f"episode length, {weight} <= {LOW_SPEED_PREFERENCE:g} | terminated, "
             f"{weight} <= {LOW_SPEED_PREFERENCE:g} |", "|---|---|---|---|---|---|"]
    for (env, method), rows in sweeps.groupby(["env", "method"], sort=True):
        low = rows[rows[weight] <= LOW_SPEED_PREFERENCE + 1e-12]
        lines.append(f"| {env} | {method_style(method).label} | "
                     f"{rows['episode_length'].mean():.0f} | {rows['terminated'].mean():.0%} | "
                     f"{low['episode_length'].mean():.0f} | {low['terminated'].mean():.0%} |")
    return ("\n## What the final fronts are made of\n\n" + "\n".join(lines)
            + f"\n\nThe {source}, every seed: mean episode length (steps) and share of "
              "episodes that ended by termination rather than the time limit. Figure 3 draws "
              "the episode length along the preference.\n")


def task_scores(metrics: pd.DataFrame) -> dict[str, dict[str, np.ndarray]]:
    """Per env of a set's ``metrics.csv`` rows, per method: each run's final hypervolume
    normalised within the env (:func:`e2m2.analysis.fewseeds.normalise_per_task`: 0 at the
    mean first evaluation of the env's runs, 1 at the best final hypervolume any run of the
    env reached)."""
    out: dict[str, dict[str, np.ndarray]] = {}
    ordered = metrics.sort_values("step")
    for env, rows in ordered.groupby("env", sort=True):
        runs = rows.groupby(["method", "seed"], sort=True)["hypervolume"]
        first, last = runs.first(), runs.last()
        start, best = float(first.mean()), float(last.max())
        out[env] = {method: fewseeds.normalise_per_task(last.loc[method].to_numpy(
            dtype=np.float64), start, best) for method in last.index.get_level_values(0).unique()}
    return out


def paired_tasks(tasks: Mapping[str, Mapping[str, np.ndarray]]
                 ) -> dict[str, dict[str, np.ndarray]]:
    """The tasks that ran both the candidate and the baseline and could be normalised (some
    run gained over the untrained policies), with those two methods' scores."""
    return {name: {m: scores[m] for m in (CANDIDATE, BASELINE)} for name, scores in tasks.items()
            if CANDIDATE in scores and BASELINE in scores
            and all(np.isfinite(scores[m]).all() for m in (CANDIDATE, BASELINE))}


def aggregate_markdown(tasks: Mapping[str, Mapping[str, np.ndarray]]) -> str:
    """The sets as tasks (``results/README.md``): per method, the IQM of the per-task
    normalised final hypervolume over every task that ran both the candidate and the baseline
    and could be normalised (:func:`paired_tasks`; stratified bootstrap 95% interval), and
    ``P(E2M2 > MOMA-TD3)`` averaged over them; the tasks left out are named."""
    both = {name: scores for name, scores in tasks.items()
            if CANDIDATE in scores and BASELINE in scores}
    paired = paired_tasks(tasks)
    if not paired:
        return ""
    left_out = [name for name in both if name not in paired]
    left_out_text = (f" Left out, because no run of the task ends above the untrained "
                     f"policies' mean: {', '.join(f'`{n}`' for n in left_out)}."
                     if left_out else "")
    lines = ["| method | tasks | runs | normalised final HV: IQM [95% CI] | mean [95% CI] |",
             "|---|---|---|---|---|"]
    for method in (CANDIDATE, BASELINE):
        scores = [paired[name][method] for name in paired]
        lines.append(f"| {method_style(method).label} | {len(scores)} | "
                     f"{sum(s.size for s in scores)} | "
                     f"{_with_interval(*fewseeds.iqm_interval(scores), form=_share)} | "
                     f"{_with_interval(*fewseeds.mean_interval(scores), form=_share)} |")
    point, low, high = fewseeds.improvement_probability_interval(
        [paired[name][CANDIDATE] for name in paired], [paired[name][BASELINE] for name in paired])
    label_c, label_b = method_style(CANDIDATE).label, method_style(BASELINE).label
    return ("\n## Every set as a task\n\n"
            f"The tasks: {', '.join(f'`{name}`' for name in paired)}. Each run's final "
            "hypervolume (last training evaluation) is normalised within its task: 0 at the "
            "mean first evaluation of the task's runs (the untrained policies), 1 at the best "
            "final hypervolume any run of the task reached; intervals are stratified bootstrap "
            "(runs resampled within their task)." + left_out_text + "\n\n" + "\n".join(lines)
            + f"\n\nP({label_c} > {label_b}) over the tasks: {point:.2f} [{low:.2f}, "
              f"{high:.2f}] (per task the share of seed pairs in which {label_c} ends higher, "
              "averaged over the tasks). The tasks differ in budget and robot; the aggregate "
              "says how often and by how much, not why.\n")


def _share(value: float) -> str:
    return f"{value:.2f}" if math.isfinite(value) else "n/a"


def dominated_by(points: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Row by row, whether ``reference[i]`` Pareto-dominates ``points[i]`` (maximisation: at
    least as good in every objective and better in one)."""
    points, reference = np.asarray(points, dtype=np.float64), np.asarray(reference,
                                                                         dtype=np.float64)
    return (reference >= points).all(axis=1) & (reference > points).any(axis=1)


ZERO_TORQUE_SWEEP_COLUMN = "n_preferences"
"""The column of ``zero_torque.csv`` that names each row's sweep by its number of preferences
(:mod:`e2m2.launch.zero_torque`)."""


def zero_torque_sweeps(table: pd.DataFrame) -> dict[int, pd.DataFrame]:
    """The zero-torque sweeps of one env's ``zero_torque.csv``, by number of preferences, each
    with its :data:`ZERO_TORQUE_SWEEP_COLUMN`; a file written before it held several is one
    sweep of its rows' preferences."""
    if ZERO_TORQUE_SWEEP_COLUMN not in table:
        n = int(table["pref_index"].nunique())
        return {n: table.assign(**{ZERO_TORQUE_SWEEP_COLUMN: n})}
    return {int(n): rows for n, rows in table.groupby(ZERO_TORQUE_SWEEP_COLUMN, sort=True)}


def zero_torque_markdown(front: pd.DataFrame, zero: Mapping[str, pd.DataFrame], source: str
                         ) -> str:
    """Per env and method: the share of preferences whose point (the ``source`` episodes of a
    seed) is dominated by the zero-torque policy's point on the same episodes (``zero``: per
    env, :data:`e2m2.launch.zero_torque.ZERO_TORQUE_FILE`'s rows; each seed's front is
    compared with the zero-torque sweep of its own number of preferences, whose evaluation
    seeds are its own), mean over seeds with the lowest and highest seed, over all preferences
    and at the low-speed ones. "" without any zero-torque sweep; a method whose front size
    has no zero-torque sweep is named as such."""
    envs = [env for env in sorted(front["env"].unique()) if env in zero]
    if not envs:
        return ""
    objectives = objectives_of(front)
    returns = [return_column(o) for o in objectives]
    weight = preference_column(objectives[0])
    lines = ["| env | method | zero-torque point | dominated, all preferences (seeds: mean, "
             f"lowest-highest) | dominated, {weight} <= {LOW_SPEED_PREFERENCE:g} |",
             "|---|---|---|---|---|"]
    for env in envs:
        sweeps = {n: rows.set_index("pref_index") for n, rows in
                  zero_torque_sweeps(zero[env]).items()}
        for method, rows in front[front["env"] == env].groupby("method", sort=True):
            shares, low_shares, used = [], [], []
            for _, run in rows.groupby("seed", sort=True):
                run = run.set_index("pref_index")
                reference = sweeps.get(len(run))
                if reference is None:
                    continue
                hit = dominated_by(run[returns].to_numpy(),
                                   reference.loc[run.index, returns].to_numpy())
                low = (run[weight] <= LOW_SPEED_PREFERENCE + 1e-12).to_numpy()
                shares.append(hit.mean())
                low_shares.append(hit[low].mean() if low.any() else math.nan)
                used.append(len(run))
            label = method_style(method).label
            if not shares:
                sizes = ", ".join(str(n) for n in sorted({len(r) for _, r in
                                                          rows.groupby("seed")}))
                lines.append(f"| {env} | {label} | no zero-torque sweep of its {sizes} "
                             f"preferences (`python -m e2m2 zero-torque` adds it) | - | - |")
                continue
            reference_rows = pd.concat([sweeps[n] for n in sorted(set(used))])
            mean_point = ", ".join(f"{reference_rows[c].mean():,.1f}" for c in returns)
            low_part = (f"{np.nanmean(low_shares):.0%} ({np.nanmin(low_shares):.0%}-"
                        f"{np.nanmax(low_shares):.0%})" if np.isfinite(low_shares).any()
                        else "no such preference")
            lines.append(
                f"| {env} | {label} | ({mean_point}) | "
                f"{np.mean(shares):.0%} ({min(shares):.0%}-{max(shares):.0%}) | {low_part} |")
    return ("\n### Dominated by the zero-torque policy\n\n" + "\n".join(lines)
            + f"\n\nEach preference's point of the {source} against the point of the policy "
              "that applies no torque on the same episodes (same evaluation seeds; "
              "`zero_torque.csv`, made by `python -m e2m2 zero-torque`; the zero-torque point "
              "shown is its mean over the preferences). A dominated point is one the learner "
              "would have matched by doing nothing: on Ant-2x4 the zero-torque policy stands "
              "for the whole episode at no control cost, while a policy that ends its episode "
              "early loses the survival bonus. The protocol is the paper's (reward and "
              "termination unchanged).\n")
