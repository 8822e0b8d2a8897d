"""Every shipped set in one table: ``results/README.md`` (``make sets``).

:func:`sets_document` tabulates every set under a results folder (a folder with a
``summary.md``) in MOMA-AC's format, with its protocol and commit, each set's E2M2 vs MOMA-TD3
comparison, whether E2M2 learns faster and ends higher per set (:func:`faster_higher_markdown`),
every set as a task (:func:`e2m2.analysis.reliability.aggregate_markdown`) and
MOMA-AC's published MOMA-TD3 beside the suite's rows (:func:`published_markdown`);
:func:`write_sets_document` writes it with the sets' performance profile. Never imports torch.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from e2m2.analysis import claims, plots, plots_reliability, published, reliability
from e2m2.analysis.report import (
    FIGURES_DIR,
    MOMA_METRICS,
    SUMMARY_CSV,
    SUMMARY_MD,
    comparison_markdown,
    mean_pm_std,
    signed_difference,
)
from e2m2.analysis.stats import relative_change, sample_std
from e2m2.config import PROFILE_SEEDS, PROFILE_SWEEP_PREFERENCES, ConfigError
from e2m2.io import atomic_write_text
from e2m2.methods import BASELINE, CANDIDATE, METHOD_SPECS, method_style
from e2m2.runs import (
    CONFIG_FILE,
    RUN_FILE,
    SWEPT_ON_COLUMN,
    UTILITY_PREFERENCES_COLUMN,
    ResultsFileError,
    RunDir,
    load_results,
    objectives_of,
    preference_column,
    return_column,
    score_sweep,
    set_provenance,
    shipped_sets,
)

SETS_PROFILE_STEM = "performance_profile"
"""File name (without ``.png`` / ``.pdf``) of the sets' performance profile, under
``<results>/figures/`` (:func:`write_sets_document`)."""

# --- every shipped set in one table ------------------------------------------------------------
SETS_README = "README.md"
"""The table of every set under a results folder (:func:`write_sets_document`), there."""


def _set_protocol(root: Path) -> dict[str, Any]:
    """What a set's runs were trained with, read from one run's ``config.json`` (the set's
    runs share their commit, :func:`e2m2.runs.set_provenance`)."""
    run = RunDir(sorted(p.parent for p in root.rglob(CONFIG_FILE))[0])
    config = run.read_config()["config"]
    return {"profile": config.get("profile"), "steps": config.get("total_steps"),
            "preferences": config.get("n_eval_preferences"),
            "episodes": run.config_field("episodes_per_preference"),
            "precision": run.config_field("precision"),
            "observations": run.config_field("observations"),
            "reference_point": config.get("reference_point")}


def _task_scores(metrics: pd.DataFrame, name: str) -> dict[str, dict[str, Any]]:
    """Every env of the set ``name`` as a task, ``"<set>/<env>"``, with each method's per-task
    normalised final hypervolumes (:func:`e2m2.analysis.reliability.task_scores`) from its
    complete runs' ``metrics``."""
    return {f"{name}/{env}": scores
            for env, scores in reliability.task_scores(metrics).items()}


def faster_higher_rows(metrics: pd.DataFrame, evaluations: pd.DataFrame,
                       name: str) -> list[dict[str, str]]:
    """Per env of the set ``name`` that ran both E2M2 and the matched MOMA-TD3, from its
    complete runs' ``metrics`` and ``evaluations`` (:func:`e2m2.runs.load_results`): whether
    E2M2 learns faster and whether it ends higher
    (:func:`e2m2.analysis.claims.faster_and_higher`), with ``set``, ``env`` and ``seeds``."""
    rows = []
    for env, env_metrics in metrics.groupby("env", sort=True):
        counts = env_metrics.groupby("method")["seed"].nunique()
        if CANDIDATE not in counts or BASELINE not in counts:
            continue
        learning, _, _ = reliability.set_learning(
            env_metrics, evaluations[evaluations["env"] == env])
        n_seeds = int(min(counts[CANDIDATE], counts[BASELINE]))
        rows.append({"set": name, "env": str(env),
                     "seeds": f"{counts[CANDIDATE]} and {counts[BASELINE]}",
                     **claims.faster_and_higher(learning, n_seeds)})
    return rows


def faster_higher_markdown(rows: Sequence[Mapping[str, str]]) -> str:
    """The section "Learns faster, ends higher?" of ``results/README.md``: a row per (set,
    env) of :func:`faster_higher_rows`; empty without rows."""
    if not rows:
        return ""
    lines = ["| set | env | seeds (E2M2 and MOMA-TD3) | mean steps to 50% / 90% of the final "
             "gain, time-averaged HV (E2M2 vs MOMA-TD3) | learns faster? | ends higher? | "
             "so |", "|---|---|---|---|---|---|---|"]
    lines += [f"| `{r['set']}` | {r['env']} | {r['seeds']} | {r['steps']} | "
              f"**{r['faster_verdict']}**: {r['faster']} | **{r['higher_verdict']}**: "
              f"{r['higher']} | {r['answer']} |" for r in rows]
    return ("\n## Learns faster, ends higher?\n\nPer set and env that ran both methods, from "
            "its complete runs: \"learns faster\" holds when E2M2's runs reach and hold a "
            "hypervolume level common to both methods sooner (90% of the way from the runs' "
            "start to the lower method's mean final HV; a run that never settles there ranks "
            "last; this mixes speed with how high each ends), \"ends higher\" when its final "
            "hypervolume (last training evaluation) is higher; each holds, or its opposite is "
            "shown, only when the 95% bootstrap interval of P(E2M2 better) excludes 1/2 and a "
            "two-sided Mann-Whitney test gives p < 0.05 (3 seeds per method can never reach "
            f"that: its smallest p is {claims.smallest_rank_p(3, 3):.2g}; with 5 seeds per "
            f"method it is {claims.smallest_rank_p(5, 5):.2g}). The steps to 50% and the "
            "time-averaged HV (the "
            "area under the curve over the steps) are given beside them.\n\n"
            + "\n".join(lines) + "\n")


# --- MOMA-AC's published MOMA-TD3 beside this project's suite sets ------------------------------
def grid_eum(evaluations: pd.DataFrame) -> pd.DataFrame:
    """Each run's EUM at its last evaluation over all its preferences and over the two halves of
    its grid that are each equally spaced (every second preference from the first, ``even``, and
    from the second, ``odd``): one row per (env, method, seed) with ``eum``, ``eum_even``,
    ``eum_odd`` and ``n_preferences``.

    The EUM of a run is ``mean_i w_i . V_i`` over its preferences in ``pref_index`` order
    (:func:`e2m2.metrics.expected_utility`); outer-loop methods (whose EUM is the coverage-set
    utility) are left out. An empty frame gives an empty frame."""
    columns = ["env", "method", "seed", "step", "n_preferences", "eum", "eum_even", "eum_odd"]
    rows = []
    if evaluations.empty:
        return pd.DataFrame(columns=columns)
    objectives = objectives_of(evaluations)
    for (env, method, seed), run in evaluations.groupby(["env", "method", "seed"], sort=True):
        spec = METHOD_SPECS.get(str(method))
        if spec is not None and spec.outer_loop:
            continue
        last = run[run["step"] == run["step"].max()].sort_values("pref_index")
        utility = sum(last[preference_column(o)].to_numpy() * last[return_column(o)].to_numpy()
                      for o in objectives)
        rows.append(dict(env=env, method=method, seed=int(seed), step=int(last["step"].iloc[0]),
                         n_preferences=len(last), eum=float(utility.mean()),
                         eum_even=float(utility[0::2].mean()),
                         eum_odd=float(utility[1::2].mean())))
    return pd.DataFrame(rows, columns=columns)


def weights_eum(folder: str | os.PathLike) -> pd.DataFrame:
    """Each complete run's EUM on MOMA-AC's weights, from its ``eum_sweep.csv`` (written by
    ``python -m e2m2 moma-ac-eum``; runs without one are left out): one row per
    (env, method, seed) with ``n_weights``, ``eum`` (:func:`e2m2.runs.score_sweep`, as every
    sweep is scored) and ``swept_on`` (the processor of the rollouts, None if not recorded)."""
    columns = ["env", "method", "seed", "n_weights", "eum", "swept_on"]
    rows = []
    for run_json in sorted(Path(folder).rglob(RUN_FILE)):
        run = RunDir(run_json.parent)
        if not run.has_eum_sweep():
            continue
        frame = run.read_eum_sweep()
        n_weights = (int(frame[UTILITY_PREFERENCES_COLUMN].iloc[0])
                     if UTILITY_PREFERENCES_COLUMN in frame else int(frame["pref_index"].nunique()))
        swept_on = frame[SWEPT_ON_COLUMN].iloc[0] if SWEPT_ON_COLUMN in frame else None
        rows.append(dict(env=str(frame["env"].iloc[0]), method=str(frame["method"].iloc[0]),
                         seed=int(frame["seed"].iloc[0]), n_weights=n_weights,
                         eum=float(score_sweep(frame, run.config_field("reference_point"))["eum"]),
                         swept_on=None if pd.isna(swept_on) else str(swept_on)))
    return pd.DataFrame(rows, columns=columns)


def _weights_row(weights: pd.DataFrame | None, name: str, env: str, method: str
                 ) -> dict[str, Any] | None:
    """The EUM on MOMA-AC's weights of one (set, env, method) as a summary row (``eum_mean``,
    ``eum_std``, ``n_seeds``; :func:`_published_t` reads it), or None without runs."""
    if weights is None or weights.empty:
        return None
    runs = weights[(weights["set"] == name) & (weights["env"] == env)
                   & (weights["method"] == method)]
    if runs.empty:
        return None
    return dict(eum_mean=float(runs["eum"].mean()), eum_std=sample_std(runs["eum"].to_numpy()),
                n_seeds=len(runs))


def _front_preferences(suite_sets: Sequence[tuple[str, Mapping[str, Any], pd.DataFrame]]
                       ) -> str:
    """The preferences of the suite sets' training evaluations (the summary's EUM), ``/``-joined
    where they differ; the suite profile's sweep size without a set."""
    values = sorted({str(p["preferences"]) for _, p, _ in suite_sets})
    return "/".join(values) or str(PROFILE_SWEEP_PREFERENCES[published.PROFILE])


def _published_cells(entry: published.Published) -> list[str]:
    return [f"{entry.eum_mean} ± {entry.eum_std}", "-", f"{entry.hv_mean} ± {entry.hv_std}"]


def _published_t(row: Mapping[str, Any], entry: published.Published, metric: str,
                 cell: str) -> tuple[float, float]:
    """Ours minus the published mean of ``metric`` (``cell`` in :class:`Published`), and Welch's
    t from the two means, stds and seed counts (NaN for one seed or no spread)."""
    mean, std, n = float(row[f"{metric}_mean"]), float(row[f"{metric}_std"]), int(row["n_seeds"])
    diff = mean - entry.value(f"{cell}_mean")
    scale = math.sqrt(std ** 2 / n + entry.value(f"{cell}_std") ** 2 / published.SEEDS)
    return diff, (diff / scale if n > 1 and scale > 0 else math.nan)


def _welch_against_published(row: Mapping[str, Any], entry: published.Published,
                             metric: str, cell: str) -> str:
    """The gap cell: ours minus the published mean, with Welch's t (:func:`_published_t`)."""
    diff, t = _published_t(row, entry, metric, cell)
    text = signed_difference(diff, metric == "hypervolume", abs(entry.value(f"{cell}_mean")))
    return f"{text} (t = {t:+.1f})" if math.isfinite(t) else text


def published_markdown(suite_sets: Sequence[tuple[str, Mapping[str, Any], pd.DataFrame]],
                       grid: pd.DataFrame | None = None,
                       weights: pd.DataFrame | None = None) -> str:
    """Markdown: per MOMA-AC task (:data:`e2m2.analysis.published.MOMA_TD3`), its published
    MOMA-TD3 final EUM and HV (mean ± std over its 10 seeds) beside this project's
    :data:`e2m2.analysis.published.COMPARED_METHODS` from every suite set that holds the
    scenario (final training evaluation, mean ± std over seeds, from its ``summary.csv``), a
    "not trained yet" row with the command that would train it for every method no set holds,
    then the notes: what differs from MOMA-AC's setup and whether it can explain the gap.

    Args:
        suite_sets: ``(set name, protocol, summary)`` of each set of profile ``suite``: the
            name relative to the results folder, :func:`_set_protocol`'s dict and the set's
            ``summary.csv``.
        grid: :func:`grid_eum` of those sets' runs with a ``set`` column, or None.
        weights: :func:`weights_eum` of those sets' runs with a ``set`` column, or None: the
            EUM on MOMA-AC's weights, which the EUM gap compares with the published EUM where
            a row has it (else the gap is the EUM on the front's preferences, marked so).
    """
    front = _front_preferences(suite_sets)
    lines = ["## MOMA-AC's published MOMA-TD3 beside the suite sets", "",
             f"MOMA-AC's MOMA-TD3 as published ({published.PAPER}: [arXiv]"
             f"({published.PAPER_URL}); mean ± std over its {published.SEEDS} seeds after "
             f"{published.STEPS:,} steps) beside this project's runs of the same scenario under "
             "the `suite` profile (each set's `summary.csv`: the last training evaluation, mean "
             "± std over seeds). The EUM is the policy's utility averaged over "
             f"{published.EUM_WEIGHTS} equally spaced weights (MOMA-AC's grid as we read it, "
             "unconfirmed: see the notes; each final policy rolled out again, `python -m e2m2 "
             f"moma-ac-eum`) and over the front's {front} preferences (the last training "
             "evaluation). A gap column is this project's mean minus the published one, with "
             "Welch's t from the two means, stds and seed counts; the EUM gap uses the "
             f"{published.EUM_WEIGHTS} weights where a row has them.", ""]
    header = ["method", "source", "seeds", "final step", f"EUM, {published.EUM_WEIGHTS} weights",
              f"EUM, {front} preferences", "HV", "EUM gap (t)", "HV gap (t)"]
    for entry in published.MOMA_TD3:
        lines += [f"### {entry.env} (MOMA-AC's {entry.task})", "",
                  "| " + " | ".join(header) + " |", "|" + "|".join(["---"] * len(header)) + "|",
                  "| MOMA-TD3 (MOMA-AC's own runs) | published | "
                  f"{published.SEEDS} | {published.STEPS:,} | "
                  + " | ".join(_published_cells(entry)) + " | - | - |"]
        holders = [(name, protocol, summary[summary["env"] == entry.env])
                   for name, protocol, summary in suite_sets
                   if (summary["env"] == entry.env).any()]
        missing = [method for method in published.COMPARED_METHODS
                   if not any((rows["method"] == method).any() for _, _, rows in holders)]
        for method in published.COMPARED_METHODS:
            label = method_style(method).label
            for name, protocol, rows in holders:
                for row in rows[rows["method"] == method].to_dict("records"):
                    steps = (f"{int(protocol['steps']):,} steps" if protocol.get("steps")
                             else "?")
                    on_weights = _weights_row(weights, name, entry.env, method)
                    gaps = (["-", "-"] if method != BASELINE else
                            [_welch_against_published(on_weights, entry, "eum", "eum")
                             + ("" if on_weights["n_seeds"] == int(row["n_seeds"]) else
                                f" ({on_weights['n_seeds']} seeds)")
                             if on_weights else
                             _welch_against_published(row, entry, "eum", "eum")
                             + f" ({protocol['preferences']} preferences)",
                             _welch_against_published(row, entry, "hypervolume", "hv")])
                    lines.append("| " + " | ".join([
                        label, f"`{name}` ({steps}, {protocol['precision']})",
                        str(int(row["n_seeds"])), f"{int(row['final_step']):,}",
                        _weights_cell(on_weights, int(row["n_seeds"]), name),
                        mean_pm_std(float(row["eum_mean"]), float(row["eum_std"])),
                        mean_pm_std(float(row["hypervolume_mean"]),
                                     float(row["hypervolume_std"]), scientific=True),
                        *gaps]) + " |")
            if method in missing:  # one command for the missing methods of its set folder
                folder = published.results_folder(entry.env, method)
                command = published.train_command(entry.env, [
                    m for m in missing if published.results_folder(entry.env, m) == folder])
                lines.append(f"| {label} | not trained yet: `{command}` | - | - | - | - | - | "
                             "- | - |")
        lines += ["", _scenario_verdict(entry, holders, grid, weights), ""]
    lines += _published_notes(suite_sets, grid, weights)
    return "\n".join(lines) + "\n"


def _weights_cell(on_weights: Mapping[str, Any] | None, n_seeds: int, name: str) -> str:
    """The EUM-on-MOMA-AC's-weights cell of a row: mean ± std (with its seed count where fewer
    runs than the row's have it), or the command that makes it."""
    if on_weights is None:
        return f"not swept: `python -m e2m2 moma-ac-eum --results-dir results/{name}`"
    text = mean_pm_std(on_weights["eum_mean"], on_weights["eum_std"])
    return text if on_weights["n_seeds"] == n_seeds else f"{text} ({on_weights['n_seeds']} seeds)"


def _grid_shift(grid: pd.DataFrame | None, env: str) -> float | None:
    """The largest relative change of a run's EUM of ``env`` between all its preferences and
    either half of its grid (:func:`grid_eum`), or None without runs."""
    if grid is None or grid.empty:
        return None
    runs = grid[grid["env"] == env]
    return None if runs.empty else _relative_shift(runs)


def _relative_shift(runs: pd.DataFrame) -> float:
    """The largest ``|EUM of a half - EUM| / |EUM|`` over the runs of :func:`grid_eum`."""
    shifts = pd.concat([abs(runs["eum_even"] - runs["eum"]), abs(runs["eum_odd"] - runs["eum"])],
                       axis=1).max(axis=1) / abs(runs["eum"])
    return float(shifts.max())


def _scenario_verdict(entry: published.Published,
                      holders: Sequence[tuple[str, Mapping[str, Any], pd.DataFrame]],
                      grid: pd.DataFrame | None, weights: pd.DataFrame | None = None) -> str:
    """One paragraph under a scenario's table: what differs for its rows and whether that can
    explain the MOMA-TD3 gap."""
    hopper = (" Its second objective may not be MOMA-AC's (see the notes), so even a trained "
              "row would compare other numbers." if entry.env.startswith("Hopper") else "")
    rows = [(name, protocol, row) for name, protocol, frame in holders
            for row in frame[frame["method"] == BASELINE].to_dict("records")]
    if not rows:
        return f"No MOMA-TD3 run of {entry.env} here yet: nothing to compare.{hopper}"
    texts = []
    for name, protocol, row in rows:
        on_weights = _weights_row(weights, name, entry.env, BASELINE)
        eum_row = on_weights or row
        which = (f"on MOMA-AC's {published.EUM_WEIGHTS} weights" if on_weights else
                 f"on our {protocol['preferences']} preferences")
        ts = [_published_t(eum_row, entry, "eum", "eum")[1],
              _published_t(row, entry, "hypervolume", "hv")[1]]
        ratio = float(eum_row["eum_mean"]) / entry.value("eum_mean")
        verdict = ("within what the seeds allow" if all(math.isfinite(t) and abs(t) < 2
                                                        for t in ts) else
                   "far more than the seeds allow (|t| > 2 with both seed counts counted)")
        texts.append(f"our MOMA-TD3's EUM {which} is {ratio:.2f} x the published one "
                     f"(t = {ts[0]:+.1f}), its HV "
                     f"{float(row['hypervolume_mean']) / entry.value('hv_mean'):.2f} x "
                     f"(t = {ts[1]:+.1f}): {verdict}")
    measured = _weights_shift(grid, weights, entry.env)
    shift = _grid_shift(grid, entry.env)
    front = _front_preferences(holders)
    grid_text = (f"; on MOMA-AC's {published.EUM_WEIGHTS} weights a run's EUM is at most "
                 f"{100 * measured:.1f}% from its EUM on our {front} preferences"
                 if measured is not None else
                 "" if shift is None else
                 f"; taking 50 of our equally spaced weights instead of 100 moves a run's EUM by "
                 f"at most {100 * shift:.1f}%")
    return (f"Here {'; '.join(texts)}{grid_text}. Same steps (500k), observations "
            "and evaluation of the final policy; what differs and is not measured: our width-"
            "matched actor, bf16 matmuls, and what MOMA-AC does not state (hyperparameters, "
            f"reward scales, versions).{hopper}")


def _weights_beside_grid(grid: pd.DataFrame | None, weights: pd.DataFrame | None
                         ) -> pd.DataFrame:
    """The runs with both EUMs: :func:`weights_eum`'s rows (``eum_weights``) joined with
    :func:`grid_eum`'s of the same (set, env, method, seed), with ``apart``, their relative
    difference."""
    if weights is None or weights.empty or grid is None or grid.empty:
        return pd.DataFrame(columns=["set", "env", "method", "seed", "eum_weights", "eum",
                                     "apart"])
    both = weights.merge(grid, on=["set", "env", "method", "seed"], suffixes=("_weights", ""))
    return both.assign(apart=abs(relative_change(both["eum_weights"], both["eum"])))


def _weights_shift(grid: pd.DataFrame | None, weights: pd.DataFrame | None,
                   env: str) -> float | None:
    """The largest relative difference between a run's EUM on MOMA-AC's weights and on the
    front's preferences over the runs of ``env``, or None without such runs."""
    both = _weights_beside_grid(grid, weights)
    runs = both[both["env"] == env]
    return None if runs.empty else float(runs["apart"].max())


def _weights_notes(grid: pd.DataFrame | None, weights: pd.DataFrame | None) -> list[str]:
    """Per (set, env, method) with runs swept on MOMA-AC's weights: their EUM there beside
    the EUM on the front's preferences of the same seeds (:func:`grid_eum`), and where the
    rollouts ran."""
    notes = []
    both = _weights_beside_grid(grid, weights)
    for (name, env, method), runs in both.groupby(["set", "env", "method"], sort=True):
        apart = runs["apart"].max()
        machines = sorted({str(m) for m in runs["swept_on"].dropna()}) or ["an unrecorded CPU"]
        notes.append(
            f"  - `{name}` {env} {method_style(str(method)).label}: EUM on the "
            f"{int(runs['n_weights'].iloc[0])} weights {runs['eum_weights'].mean():,.1f}, on "
            f"the {int(runs['n_preferences'].iloc[0])} preferences "
            f"{runs['eum'].mean():,.1f} (mean over {len(runs)} seeds; at most "
            f"{100 * apart:.1f}% apart in any seed), rolled out on {', '.join(machines)}.")
    return notes


def _published_notes(suite_sets: Sequence[tuple[str, Mapping[str, Any], pd.DataFrame]],
                     grid: pd.DataFrame | None,
                     weights: pd.DataFrame | None = None) -> list[str]:
    """The notes under :func:`published_markdown`'s tables."""
    observations = sorted({str(p["observations"]) for _, p, _ in suite_sets}) or ["mamujoco"]
    episodes = sorted({str(p["episodes"]) for _, p, _ in suite_sets}) or ["5"]
    notes = [
        "What differs from MOMA-AC's setup and whether it can explain a gap (each scenario's "
        "paragraph above applies this to its rows):", "",
        f"- Seeds: {published.SEEDS} per task there, {len(PROFILE_SEEDS['suite'])} per method "
        f"here (the suite profile's seeds {', '.join(map(str, PROFILE_SEEDS['suite']))}). "
        "Fewer seeds widen the interval of our mean, they do not move it: Welch's t "
        "in the gap columns already counts both seed counts, so a |t| far above 2 is a gap the "
        "seeds cannot explain.",
        f"- EUM: here the mean of w . V(pi(., w)) over the same {_front_preferences(suite_sets)} "
        f"preferences x {'/'.join(episodes)} deterministic episodes (returns averaged) as the "
        "front, w_speed linearly spaced from 0.01 to 0.99 (`e2m2.metrics.expected_utility`). "
        "MOMA-AC scores the policy conditioned on each weight under that weight too (not the "
        f"best point of the front), but as we read its setup takes its EUM over "
        f"{published.EUM_WEIGHTS} equally spaced weights while its front comes from 100 "
        "preferences x 5 episodes; the stored "
        "copy of the paper searched for this table (its arXiv HTML, v1) returned only the "
        "abstract and the start of the introduction, so neither the 50 nor the grid's ends are "
        "confirmed here. A 50-weight grid is not a subset of our 100 (spacing 0.98/99 against "
        "1/49 or 0.98/49), so the stored sweeps cannot give MOMA-AC's EUM: the column "
        f"`EUM, {published.EUM_WEIGHTS} weights` rolls each final policy (`policy.pt`) out again "
        f"on {published.EUM_WEIGHTS} weights, w_speed linearly spaced from 0.01 to 0.99 (our "
        "grid's ends), x the run's episodes per preference from its evaluation seeds (`python "
        "-m e2m2 moma-ac-eum`, each run's `eum_sweep.csv`: 50 x 5 episodes per suite run; an "
        "outer-loop run's coverage-set EUM is over the 50 weights, from its sub-policies' "
        "rollouts).",
    ]
    notes += _weights_notes(grid, weights)
    notes += [
        "  What the stored evaluations give without a rollout is how much the choice of "
        "50 out of a fine grid moves the EUM: every second preference of ours is itself an "
        "equally spaced grid of 50.",
    ]
    envs = {entry.env for entry in published.MOMA_TD3}
    grid = None if grid is None else grid[grid["env"].isin(envs)]
    if grid is not None and not grid.empty:
        for (name, env, method), runs in grid.groupby(["set", "env", "method"], sort=True):
            shift = max(abs(runs["eum_even"] - runs["eum"]).max(),
                        abs(runs["eum_odd"] - runs["eum"]).max())
            relative = _relative_shift(runs)
            notes.append(
                f"  - `{name}` {env} {method_style(str(method)).label}: EUM over all "
                f"{int(runs['n_preferences'].iloc[0])} preferences {runs['eum'].mean():,.1f}, "
                f"over the 50 from the first {runs['eum_even'].mean():,.1f}, over the 50 from "
                f"the second {runs['eum_odd'].mean():,.1f} (mean over {len(runs)} seeds; at "
                f"most {shift:,.1f} apart in any seed, "
                f"{100 * relative:.1f}% of that seed's EUM at most).")
        worst = _relative_shift(grid)
        notes.append(f"  The choice of 50 equally spaced weights out of a fine grid moves a "
                     f"run's EUM by at most {100 * worst:.1f}% here: the number of weights alone "
                     "cannot make a gap larger than about that.")
    notes += [
        f"- Observations: the suite profile's `observations` field is "
        f"`{'/'.join(observations)}` (MaMuJoCo's default observations: observation depth 1, "
        "each agent also sees its neighbours' joints), the suite profile's reading of MOMA-AC's "
        "setup; the paper profile's observations (own joints and the torso) are not used. No "
        "difference that we know of, so no explanation of a gap.",
        "- Evaluation schedule: MOMA-AC reports each seed's final policy after 500k steps; "
        "ours is the last training evaluation (step 500,000: 100 preferences x 5 episodes, "
        "every 50k steps, fixed evaluation seeds), a final value too, not the best over "
        "training, so the schedule does not explain a gap either.",
        "- Networks: our MOMA-TD3 is parameter-matched to E2M2 (actor trunk 265 wide instead "
        "of 256, so both actors have about the same number of parameters); MOMA-AC's is 256 "
        "wide and its paper lists no hyperparameters (ours are the standard TD3 values). "
        "Our suite sets train with bf16 matmuls (fp32 master weights). Neither is measured "
        "against MOMA-AC here; the `precision` sets found E2M2's bf16 within the seeds' "
        "spread of fp32 at 100k steps, which says nothing about 500k steps or MOMA-TD3.",
        "- Objectives: HalfCheetah's are forward velocity and -0.1 sum(a^2) (HalfCheetah-v5's "
        "control cost), Walker2d's forward velocity + 1 per healthy step and -1e-3 sum(a^2); "
        "Hopper's second objective here is MO-Gymnasium's `mo-hopper-2obj-v5` height "
        "10 (z - z_0) with the control cost and the healthy reward added to both objectives "
        "(`e2m2/envs/registry.py`), MOMA-AC's is \"height\" without a version or scaling "
        "stated here: Hopper's EUM and HV may be on another scale, so a Hopper gap says "
        "little until the definitions are matched.",
        "- IND MO-TD3 and outer-loop MA-TD3 have no published row in this table (MOMA-AC "
        "reports them; only its MOMA-TD3 cells are copied here). Our MA-TD3's EUM is the "
        "coverage-set utility mean_w max_p w . V_p of its fixed-preference sub-policies "
        "(`outer_loop_preferences`, 5 by default), not a conditioned policy's EUM.",
        "",
        "Where a MOMA-TD3 gap stays many t above zero, nothing listed above accounts for it; "
        "what remains unmeasured is the part of MOMA-AC's setup its paper does not give "
        "(hyperparameters, network widths, reward scales, software versions).",
        ""]
    return notes


def sets_document(results_dir: str | os.PathLike) -> str:
    """Markdown: one table of every shipped set under ``results_dir`` (a folder with a
    ``summary.md``; :func:`e2m2.runs.shipped_sets`), MOMA-AC's format (final EUM, HV,
    cardinality and sparsity as mean ± std over seeds, from each set's ``summary.csv``), with
    the set's budget, protocol and the one commit it was trained from, then each set's E2M2 vs
    MOMA-TD3 comparison, the sets as tasks, and MOMA-AC's published MOMA-TD3 beside the sets of
    profile ``suite`` (:func:`published_markdown`).

    Raises:
        ConfigError: no set under ``results_dir``; a :class:`e2m2.runs.ResultsFileError`
            when a set is not from one clean commit or lacks its ``summary.csv``.
    """
    return _sets_document_and_tasks(results_dir)[0]


def _sets_document_and_tasks(results_dir: str | os.PathLike
                             ) -> tuple[str, dict[str, dict[str, Any]]]:
    """:func:`sets_document` and every env of every set as a task (:func:`_task_scores`),
    each set's results read once."""
    root = Path(results_dir)
    sets = shipped_sets(root)
    if not sets:
        raise ConfigError(f"results_dir={os.fspath(results_dir)!r} is not allowed: no set "
                          f"(a folder with {SUMMARY_MD}) under it")
    header = ["set", "budget", "env", "method", "seeds", "final step",
              *(label for _, label in MOMA_METRICS)]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] * len(header)) + "|"]
    protocols, comparisons, suite_sets, grids, weight_frames = [], [], [], [], []
    faster_higher: list[dict[str, str]] = []
    tasks: dict[str, dict[str, Any]] = {}
    for folder in sets:
        commit = set_provenance(folder)
        name = folder.relative_to(root).as_posix()
        csv = folder / SUMMARY_CSV
        if not csv.is_file():
            raise ResultsFileError(f"{csv} not found; run make figures for {folder}")
        summary = pd.read_csv(csv)
        protocol = _set_protocol(folder)
        budget = (f"{int(protocol['steps']):,} steps, {protocol['precision']}"
                  if protocol["steps"] else "?")
        for row in summary.to_dict("records"):
            cells = [f"`{name}`", budget, str(row["env"]), method_style(row["method"]).label,
                     str(int(row["n_seeds"])), f"{int(row['final_step']):,}",
                     *(mean_pm_std(float(row[f"{metric}_mean"]),
                                    float(row.get(f"{metric}_std", math.nan)),
                                    scientific=metric == "hypervolume")
                       for metric, _ in MOMA_METRICS)]
            lines.append("| " + " | ".join(cells) + " |")
        protocols.append(
            f"- `{name}`: profile `{protocol['profile']}`, {protocol['observations']} "
            f"observations, evaluation on {protocol['preferences']} preferences x "
            f"{protocol['episodes']} episode(s), reference point {protocol['reference_point']}, "
            f"trained from commit `{commit[:10]}` (clean)")
        metrics, evaluations = load_results(folder, complete_only=True)
        if protocol["profile"] == published.PROFILE:
            suite_sets.append((name, protocol, summary))
            grids.append(grid_eum(evaluations).assign(set=name))
            weight_frames.append(weights_eum(folder).assign(set=name))
        if "hypervolume_paired_diff_mean" in summary.columns:
            text = comparison_markdown(summary)
            if text:
                comparisons.append(f"### `{name}`\n\n{text.replace('### ', '#### ')}")
        faster_higher += faster_higher_rows(metrics, evaluations, name)
        tasks.update(_task_scores(metrics, name))
    document = ("# Shipped results\n\nEvery set under `results/` (a folder with a "
                "`summary.md`), written by `python -m e2m2 sets`. Final metrics at the last "
                "training evaluation, mean ± std over seeds (MOMA-AC's format; HV in "
                "scientific notation).\n\n" + "\n".join(lines) + "\n\n## Protocols\n\n"
                + "\n".join(protocols) + "\n")
    if comparisons:
        document += "\n## E2M2 against the parameter-matched MOMA-TD3\n\n" + "\n".join(
            comparisons)
    document += faster_higher_markdown(faster_higher)
    aggregate = reliability.aggregate_markdown(tasks)
    if aggregate:
        document += (aggregate + f"\n![Performance profile of every set as a task]"
                     f"({FIGURES_DIR}/{SETS_PROFILE_STEM}.png)\n")
    grids = [g for g in grids if not g.empty]
    grid = pd.concat(grids, ignore_index=True) if grids else None
    weight_frames = [w for w in weight_frames if not w.empty]
    weights = pd.concat(weight_frames, ignore_index=True) if weight_frames else None
    return document + "\n" + published_markdown(suite_sets, grid, weights), tasks


def write_sets_document(results_dir: str | os.PathLike) -> Path:
    """Write :func:`sets_document` to ``<results_dir>/README.md`` and, when some sets ran both
    methods, their performance profile to ``<results_dir>/figures/performance_profile.{png,pdf}``
    (:func:`e2m2.analysis.plots_reliability.figure_sets_profile`), each atomically; the
    README's path."""
    path = Path(results_dir) / SETS_README
    document, tasks = _sets_document_and_tasks(results_dir)
    paired = reliability.paired_tasks(tasks)
    if paired:
        plots.save_figure(plots_reliability.figure_sets_profile(paired),
                          Path(results_dir) / FIGURES_DIR / SETS_PROFILE_STEM)
    atomic_write_text(path, document)
    return path
