"""The report of a set: its figures and summary, from the results folder.

:func:`make_figures` reads the complete runs of a set's folder ``results/<set>/`` and writes
``figures/figure1_hypervolume.{png,pdf}``, ``figures/figure2_pareto_fronts.{png,pdf}`` and its
every-seed companion, ``figures/figure3_few_seeds.{png,pdf}``, ``summary.csv``
(:func:`e2m2.analysis.stats.summarize`) and ``summary.md`` (:func:`summary_document`'s tables,
then the claims, the few-seeds statistics, the fronts and the machines), each atomically. The
table of every set is :mod:`e2m2.analysis.sets`'s. Never imports torch.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from e2m2.analysis import (
    claims,
    plots,
    plots_fronts,
    plots_reliability,
    reliability,
)
from e2m2.analysis.stats import (
    COMPARED_METRICS,
    DETECTION_ALPHA,
    DETECTION_POWER,
    summarize,
    welch_detectable_difference,
)
from e2m2.analysis.style import format_point
from e2m2.config import ConfigError, RunConfig
from e2m2.io import atomic_write_text
from e2m2.methods import BASELINE, CANDIDATE, method_order, method_style
from e2m2.runs import (
    METRIC_NAMES,
    ResultsFileError,
    RunDir,
    load_results,
    score_sweep,
    set_folder,
)

FIGURES_DIR = "figures"
"""Folder of the figure files, in a set's folder ``results/<set>/``."""
FIGURE1_STEM = "figure1_hypervolume"
"""File name (without ``.png`` / ``.pdf``) of Figure 1."""
FIGURE2_STEM = "figure2_pareto_fronts"
"""File name (without ``.png`` / ``.pdf``) of Figure 2."""
FIGURE3_STEM = "figure3_few_seeds"
"""File name (without ``.png`` / ``.pdf``) of Figure 3 (performance profile, take-off, the
final fronts' episode lengths; :func:`e2m2.analysis.plots_reliability.figure3_few_seeds`)."""
SUMMARY_CSV = "summary.csv"
"""The summary table (:data:`e2m2.analysis.stats.SUMMARY_COLUMNS`), in a set's folder."""
SUMMARY_MD = "summary.md"
"""The summary as Markdown (:func:`summary_document`), in a set's folder."""
REPORT_FILES = (*(f"{FIGURES_DIR}/{stem}.{fmt}"
                  for stem in (FIGURE1_STEM, FIGURE2_STEM, plots_fronts.ALL_SEEDS_STEM,
                               FIGURE3_STEM)
                  for fmt in ("png", "pdf")), SUMMARY_CSV, SUMMARY_MD)
"""Every file :func:`make_figures` writes, relative to the set's folder."""


# --- the summary table -----------------------------------------------------------------------
def _format_number(value: float, magnitude: float) -> str:
    """One format for a mean and its SEM, chosen from the mean's magnitude so they align."""
    size = abs(magnitude) if math.isfinite(magnitude) else 0.0
    if size >= 1000:
        return f"{value:,.0f}"
    if size >= 10:
        return f"{value:.1f}"
    if size >= 1:
        return f"{value:.2f}"
    return f"{value:.3g}"


def _mean_pm_sem(mean: float, sem: float) -> str:
    if not math.isfinite(mean):
        return "n/a"
    text = _format_number(mean, mean)
    return f"{text} ± {_format_number(sem, mean)}" if math.isfinite(sem) else text


def _percent(value: float, signed: bool = True) -> str:
    return f"{value * 100:+.1f}%" if signed else f"{value * 100:.1f}%"


def _improvement_text(row: Mapping[str, Any]) -> str:
    """E.g. "+22.0% vs moma-td3 (paired +21.5% ± 3.1%, n=5; 95% CI [+10.2%, +35.0%])"."""
    value = row.get("hv_improvement")
    if value is None or not math.isfinite(float(value)):
        return "–"
    against = row.get("baseline")
    head = _percent(float(value)) + (f" vs {against}" if isinstance(against, str) else "")
    details = []
    paired, paired_sem = row.get("hv_improvement_paired_mean"), row.get(
        "hv_improvement_paired_sem")
    if paired is not None and math.isfinite(float(paired)):
        spread = (f" ± {_percent(float(paired_sem), signed=False)}"
                  if math.isfinite(float(paired_sem)) else "")
        details.append(f"paired {_percent(float(paired))}{spread}, "
                       f"n={int(row['n_paired_seeds'])}")
    low, high = row.get("hv_improvement_ci_low"), row.get("hv_improvement_ci_high")
    if low is not None and math.isfinite(float(low)) and math.isfinite(float(high)):
        details.append(f"95% CI [{_percent(float(low))}, {_percent(float(high))}]")
    return head + (f" ({'; '.join(details)})" if details else "")


def summary_markdown(summary: pd.DataFrame) -> str:
    """A Markdown table of :func:`e2m2.analysis.stats.summarize`'s output: "mean ± SEM" across
    seeds per metric.

    The last column is the candidate's relative hypervolume improvement over the baseline,
    with the paired per-seed mean ± SEM and the bootstrap 95% interval when available.
    """
    header = ["env", "method", "seeds", "final step", "hypervolume", "EUM", "cardinality",
              "sparsity", "HV vs baseline"]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] * len(header)) + "|"]
    for row in summary.to_dict("records"):
        improvement = _improvement_text(row)
        cells = [str(row["env"]), str(row["method"]), str(int(row["n_seeds"])),
                 f"{int(row['final_step']):,}",
                 *(_mean_pm_sem(float(row[f"{name}_mean"]), float(row[f"{name}_sem"]))
                   for name in METRIC_NAMES),
                 improvement]
        lines.append("| " + " | ".join(cells) + " |")
    notes = ("Final evaluation of each run; mean ± SEM (ddof=1) across seeds. HV vs baseline: "
             "(mean_candidate - mean_baseline) / |mean_baseline|; paired: mean ± SEM of the "
             "per-seed ratios; 95% CI: percentile bootstrap over seeds.")
    return "\n".join(lines) + "\n\n" + notes + "\n"


def _scientific(value: float) -> str:
    """A hypervolume (or its spread) in MOMA-AC's table: 3 significant figures, e.g.
    ``3.12e+06``; HVs of MuJoCo returns span many orders of magnitude."""
    return f"{value:.2e}"


def mean_pm_std(mean: float, std: float, scientific: bool = False) -> str:
    """"mean ± std" in one format (the mean's magnitude, or scientific); the mean alone when the
    std is NaN (one seed), "n/a" without a mean."""
    if not math.isfinite(mean):
        return "n/a"
    if scientific:
        text, spread = _scientific(mean), _scientific(std)
    else:
        text, spread = _format_number(mean, mean), _format_number(std, mean)
    return f"{text} ± {spread}" if math.isfinite(std) else text


MOMA_METRICS = (("eum", "EUM"), ("hypervolume", "HV"), ("cardinality", "cardinality"),
                ("sparsity", "sparsity"))
"""The metrics of :func:`moma_table`, in MOMA-AC's column order, with their headers."""


def moma_table(summary: pd.DataFrame) -> str:
    """MOMA-AC's table of :func:`e2m2.analysis.stats.summarize`'s output: one row per
    (env, method), each metric as "mean ± std" over seeds (ddof=1; the mean alone for one seed).

    HV is written in scientific notation with 3 significant figures (``3.12e+06 ± 4.50e+04``);
    EUM, cardinality and sparsity in the format of :func:`summary_markdown` (thousands
    separators from 1,000 up, 3 significant figures below 1), the std in its mean's format.
    """
    header = ["env", "method", "seeds", "final step", *(label for _, label in MOMA_METRICS)]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] * len(header)) + "|"]
    for row in summary.to_dict("records"):
        cells = [str(row["env"]), str(row["method"]), str(int(row["n_seeds"])),
                 f"{int(row['final_step']):,}",
                 *(mean_pm_std(float(row[f"{name}_mean"]), float(row[f"{name}_std"]),
                                scientific=name == "hypervolume")
                   for name, _ in MOMA_METRICS)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def signed_difference(value: float, scientific: bool, magnitude: float) -> str:
    """A difference with its sign (``+`` for >= 0): scientific (HV) or in the magnitude's
    format."""
    if not math.isfinite(value):
        return "n/a"
    text = _scientific(value) if scientific else _format_number(value, magnitude)
    return text if text.startswith("-") else "+" + text


def _detectable(row: dict[str, Any], base: dict[str, Any], name: str, scientific: bool,
                magnitude: float) -> str:
    """The cell of the 80%-power difference of metric ``name`` (candidate ``row`` against
    ``base``, from their std and seeds; :func:`e2m2.analysis.stats.welch_detectable_difference`),
    with its share of the baseline's mean where that is positive."""
    delta = welch_detectable_difference(float(row[f"{name}_std"]), int(row["n_seeds"]),
                                        float(base[f"{name}_std"]), int(base["n_seeds"]))
    if not math.isfinite(delta):
        return "n/a"
    text = _scientific(delta) if scientific else _format_number(delta, magnitude)
    return f"±{text} ({delta / magnitude:.1%})" if magnitude > 0 else f"±{text}"


def comparison_markdown(summary: pd.DataFrame) -> str:
    """Per env, the candidate against its baseline (the rows of
    :func:`e2m2.analysis.stats.summarize` that name a baseline): for HV and EUM the paired
    difference (candidate - baseline, mean over the common seeds) with its bootstrap 95%
    interval and Welch's t and p, the seeds, and a warning on the power of so few seeds.
    "" when no row has a baseline."""
    sections = []
    by_key = {(row["env"], row["method"]): row for row in summary.to_dict("records")}
    for row in by_key.values():
        baseline = row.get("baseline")
        if not isinstance(baseline, str) or (row["env"], baseline) not in by_key:
            continue
        base = by_key[(row["env"], baseline)]
        n_cand, n_base = int(row["n_seeds"]), int(base["n_seeds"])
        n_common = row.get("n_common_seeds")
        n_common = int(n_common) if n_common is not None and math.isfinite(n_common) else 0
        header = ["metric", f"paired difference ({row['method']} - {baseline})",
                  "bootstrap 95% CI", "Welch t", "Welch p", "seeds",
                  f"detected with {DETECTION_POWER:.0%} power"]
        lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] * len(header)) + "|"]
        for name in COMPARED_METRICS:
            scientific = name == "hypervolume"
            magnitude = float(base[f"{name}_mean"])
            low, high = (float(row[f"{name}_paired_diff_ci_{end}"]) for end in ("low", "high"))
            interval = (f"[{signed_difference(low, scientific, magnitude)}, "
                        f"{signed_difference(high, scientific, magnitude)}]"
                        if math.isfinite(low) and math.isfinite(high) else "n/a")
            welch_t, welch_p = float(row[f"{name}_welch_t"]), float(row[f"{name}_welch_p"])
            cells = [dict(MOMA_METRICS)[name],
                     signed_difference(float(row[f"{name}_paired_diff_mean"]), scientific,
                                       magnitude),
                     interval,
                     f"{welch_t:+.2f}" if math.isfinite(welch_t) else "n/a",
                     f"{welch_p:.3g}" if math.isfinite(welch_p) else "n/a",
                     f"{n_cand} vs {n_base} ({n_common} paired)",
                     _detectable(row, base, name, scientific, magnitude)]
            lines.append("| " + " | ".join(cells) + " |")
        seeds = (f"{n_cand} seeds per method" if n_cand == n_base
                 else f"{n_cand} seeds of {row['method']} and {n_base} of {baseline}")
        warning = (f"With {seeds}, these tests have little power. The last column is the "
                   "smallest true difference (either sign) that Welch's test at "
                   f"p < {DETECTION_ALPHA:g} finds {DETECTION_POWER:.0%} of the time if the "
                   "seeds' spread seen here were the true one (simulated; that spread is itself "
                   "estimated from these few seeds); smaller true differences mostly give a "
                   "large p. A large p is not evidence that the methods perform alike, and the "
                   "percentile bootstrap interval over so few seeds is too narrow.")
        sections.append(f"### {method_style(row['method']).label} vs "
                        f"{method_style(baseline).label} on {row['env']}\n\n"
                        + "\n".join(lines) + "\n\n" + warning + "\n")
    return "\n".join(sections)


def _moma_sections(summary: pd.DataFrame, source: str) -> str:
    """MOMA-AC's table and the comparisons of one summary, under headings naming ``source``."""
    text = (f"\n## MOMA-AC's format: mean ± std over seeds ({source})\n\n"
            + moma_table(summary)
            + "\nFinal evaluation of each run; mean ± standard deviation (ddof=1) across "
              "seeds.\n")
    comparisons = comparison_markdown(summary)
    if comparisons:
        text += (f"\n## Candidate vs baseline ({source})\n\n"
                 "Paired difference: mean over the seeds run by both methods of "
                 "(candidate - baseline) at the final evaluation, with its percentile "
                 "bootstrap 95% interval (the seeds resampled as pairs); Welch's "
                 "unequal-variance t-test of the two methods' seeds, two-sided.\n\n"
                 + comparisons)
    return text


def curve_markdown(curves: pd.DataFrame) -> str:
    """Figure 1's data as tables, one per env: a row per evaluation step, a column per method,
    each cell the mean ± SEM across seeds (:func:`e2m2.analysis.stats.aggregate`'s frame;
    "–" where a method was not evaluated at that step). "" for an empty frame."""
    sections = []
    for env, rows in curves.groupby("env", sort=True):
        methods = list(dict.fromkeys(rows["method"]))
        cells = {(r.method, int(r.step)): _mean_pm_sem(float(r.mean), float(r.sem))
                 for r in rows.itertuples()}
        header = ["step", *(method_style(m).label for m in methods)]
        lines = [f"### {env}\n", "| " + " | ".join(header) + " |",
                 "|" + "|".join(["---"] * len(header)) + "|"]
        for step in sorted(set(rows["step"].astype(int))):
            lines.append(f"| {step:,} | "
                         + " | ".join(cells.get((m, step), "–") for m in methods) + " |")
        sections.append("\n".join(lines) + "\n")
    return "\n".join(sections)


def summary_document(summary: pd.DataFrame, profile: str, reference_point: Sequence[float],
                     n_preferences: int | None = None,
                     sweep_summary: pd.DataFrame | None = None,
                     sweep_preferences: int | None = None,
                     curves: pd.DataFrame | None = None) -> str:
    """``summary.md``: a heading, :func:`summary_markdown`'s table of the runs' last training
    evaluation and, when every run has one, a second table of the final policies' own sweeps
    (``sweep.csv``, the data of Figure 2); then, for each of these summaries, MOMA-AC's table
    (:func:`moma_table`) and the candidate-vs-baseline tests per env
    (:func:`comparison_markdown`); last, with ``curves`` (:func:`e2m2.analysis.stats.aggregate`
    of the hypervolume), the mean ± SEM at every evaluation (:func:`curve_markdown`)."""
    prefs = f", {n_preferences} preferences" if n_preferences else ""
    text = (f"# Summary: profile `{profile}`\n\n"
            f"Hypervolume reference point {format_point(reference_point)}; "
            f"improvement of {method_style(CANDIDATE).label} over "
            f"{method_style(BASELINE).label}.\n\n"
            f"## Last training evaluation (Figure 1's last point{prefs})\n\n"
            + summary_markdown(summary))
    if sweep_summary is not None:
        text += (f"\n## Final policies' sweeps (`sweep.csv`, {sweep_preferences} preferences; "
                 "Figure 2)\n\n" + summary_markdown(sweep_summary))
    text += _moma_sections(summary, "last training evaluation")
    if sweep_summary is not None:
        text += _moma_sections(sweep_summary, "the final policies' sweeps")
    if curves is not None and not curves.empty:
        text += ("\n## Hypervolume at every training evaluation (Figure 1's data)\n\n"
                 "Mean ± SEM (ddof=1) across seeds at each evaluation step.\n\n"
                 + curve_markdown(curves))
    return text


def training_segments(run: RunDir) -> tuple[pd.DataFrame, bool]:
    """A run's training segments, and whether they were recorded (``segments.csv``); a run
    trained before they were gets one segment: the machine of its last start (config.json)."""
    segments = run.read_segments()
    if not segments.empty:
        return segments, True
    document = run.read_config()
    last_step = run.read_metrics()["step"].max()
    return pd.DataFrame([{
        "start_step": 0, "end_step": int(last_step) if pd.notna(last_step) else 0,
        "cpu_model": document.get("provenance", {}).get("cpu_model"),
        "cpu_capability": None, "native_bf16": None,
        "precision": run.config_field("precision"),
        "torch": document.get("torch", {}).get("version")}]), False


def machines_markdown(runs: Sequence[RunDir]) -> str:
    """The machines a set was trained on (``summary.md``'s last section): one row per CPU,
    capability, native bf16, precision and torch version, with the runs and steps each ran
    (:data:`e2m2.runs.SEGMENTS_FILE`)."""
    keys = ("cpu_model", "cpu_capability", "native_bf16", "precision", "torch")
    # machine -> run -> its merged step spans there
    machines: dict[tuple[str, ...], dict[tuple[str, int], list[list[int]]]] = {}
    unrecorded = False
    for run in runs:
        key = run.run_key()
        segments, recorded = training_segments(run)
        unrecorded |= not recorded
        for row in segments.to_dict("records"):
            machine = tuple("not recorded" if pd.isna(row.get(k)) else str(row[k])
                            for k in keys)
            spans = machines.setdefault(machine, {}).setdefault(
                (key["method"], int(key["seed"])), [])
            start, end = int(row["start_step"]), int(row["end_step"])
            if spans and spans[-1][1] == start:  # a resume on the same machine
                spans[-1][1] = end
            else:
                spans.append([start, end])
    cells = {}
    for machine, per_run in machines.items():
        by_spans: dict[str, dict[str, list[str]]] = {}
        for (method, seed), spans in per_run.items():
            text = ", ".join(f"{a:,}-{b:,}" for a, b in spans)
            by_spans.setdefault(text, {}).setdefault(method, []).append(str(seed))
        cells[machine] = "; ".join(
            ", ".join(f"{method} seed{'s' if len(seeds) > 1 else ''} {' '.join(seeds)}"
                      for method, seeds in methods.items()) + f": steps {text}"
            for text, methods in by_spans.items())
    lines = ["| CPU | torch CPU capability | native bf16 | precision | torch | runs and steps |",
             "|---|---|---|---|---|---|"]
    lines += [f"| {' | '.join(machine)} | {cell} |" for machine, cell in cells.items()]
    note = ("\nRuns without `segments.csv` were trained before each segment recorded its "
            "machine: they show the machine of their last start (`config.json`), and their "
            "earlier segments may have run elsewhere.\n" if unrecorded else "")
    return "\n## Machines\n\n" + "\n".join(lines) + "\n" + note


def sweep_metrics_frame(sweeps: pd.DataFrame, reference_point: Sequence[float]) -> pd.DataFrame:
    """``metrics.csv``-like rows (one per run) scored from the runs' ``sweep.csv`` rows by
    :func:`e2m2.runs.score_sweep` (the scorer of training and of the sweep itself)."""
    rows = []
    for (env_name, method, seed, step), run in sweeps.groupby(["env", "method", "seed", "step"]):
        rows.append({"env": env_name, "method": method, "seed": seed, "step": step,
                     **score_sweep(run, reference_point), "wall_time_s": float("nan")})
    return pd.DataFrame(rows)


# --- the files of a set ----------------------------------------------------------------------
def _run_reference_point(run: RunDir) -> tuple[float, ...]:
    """A run's hypervolume reference point (its ``config.json``), as floats."""
    point = run.config_field("reference_point")
    if not (isinstance(point, list) and point and all(
            isinstance(x, int | float) and not isinstance(x, bool) for x in point)):
        raise ResultsFileError(f"{run.config} has reference_point={point!r}; expected a list "
                               "of numbers, one per objective")
    return tuple(float(x) for x in point)


def _reference_point(runs: Sequence[RunDir]) -> tuple[float, ...]:
    """The one reference point of these runs (read from their ``config.json``)."""
    points = {run.path: _run_reference_point(run) for run in runs}
    distinct = sorted(set(points.values()))
    if len(distinct) != 1:
        raise ValueError(f"the runs use different hypervolume reference points {distinct}; "
                         "their hypervolumes cannot be compared in one figure")
    return distinct[0]


ZERO_TORQUE_FILE = "zero_torque.csv"
"""The zero-torque policy's sweep of an env of a set, ``<set>/<env>/zero_torque.csv``
(written by ``python -m e2m2 zero-torque``, :mod:`e2m2.launch.zero_torque`)."""


def _zero_torque(runs: Sequence[RunDir]) -> dict[str, pd.DataFrame]:
    """Per env, the stored zero-torque sweep beside the runs (``<set>/<env>/``), if any."""
    found = {}
    for run in runs:
        path = run.path.parent.parent / ZERO_TORQUE_FILE
        env = str(run.config_field("env"))
        if env not in found and path.is_file():
            found[env] = pd.read_csv(path)
    return found


def _paper_setting(env: str, budget: int, reference_point: Sequence[float],
                   n_seeds: Mapping[str, int]) -> str:
    """One sentence: how this set's env, budget, reference point and seeds stand to the
    paper's (:class:`e2m2.config.RunConfig`'s defaults are the paper's protocol), since a
    relative hypervolume gain depends on all of them."""
    paper = RunConfig()
    differs = [what for what, here, there in (
        (f"env {env} (the paper: {paper.env})", env, paper.env),
        (f"{budget:,} steps (the paper: {paper.total_steps:,})", budget, paper.total_steps),
        (f"reference point {format_point(reference_point)} (the paper: "
         f"{format_point(paper.reference_point)})", tuple(reference_point),
         tuple(paper.reference_point))) if here != there]
    seeds = " and ".join(str(n_seeds[m]) for m in (CANDIDATE, BASELINE))
    if not differs:
        return (f"The paper's setting ({env}, {budget:,} steps, reference point "
                f"{format_point(reference_point)}), with {seeds} seeds (the paper: 5).")
    return ("Not the paper's setting: " + "; ".join(differs) + f"; {seeds} seeds (the paper: "
            "5). A relative hypervolume gain depends on the task, the budget and the reference "
            "point, so the paper's 22% is a yardstick here, not a prediction.")


def _claims_section(root: Path, env: str, summary: pd.DataFrame, front_runs: pd.DataFrame,
                    from_sweeps: bool, curves: pd.DataFrame, learning: pd.DataFrame,
                    front: pd.DataFrame, objective: str,
                    reference_point: Sequence[float]) -> str:
    """The paper's claims against this set (:func:`e2m2.analysis.claims.claims_table`), with
    the routing analysis's router weights when the set has them; "" unless both the candidate
    and the baseline ran. ``front_runs``: per (method, seed) the final front's metrics (the
    sweeps when ``from_sweeps``, else the last training evaluation)."""
    methods = set(summary["method"])
    if not {CANDIDATE, BASELINE} <= methods:
        return ""
    best = front.groupby(["method", "seed"])[f"return_{objective}"].max()
    best_returns = {m: best.loc[m].to_numpy(dtype=float) for m in (CANDIDATE, BASELINE)}
    weights_file = root / f"routing_{env}_weights.csv"
    weights = pd.read_csv(weights_file) if weights_file.is_file() else None
    env_learning = learning[learning["env"] == env]
    table = claims.claims_table(summary[summary["env"] == env],
                                front_runs[front_runs["env"] == env], curves,
                                env_learning, best_returns, objective, weights)
    counts = env_learning.groupby("method")["seed"].nunique()
    both = claims.faster_and_higher(env_learning, int(min(counts[CANDIDATE],
                                                          counts[BASELINE])))
    reach = claims.rank_test_reach(int(counts[CANDIDATE]), int(counts[BASELINE]))
    budget = int(curves["step"].max())
    return ("\n## The paper's claims against this set\n\n"
            + _paper_setting(env, budget, reference_point, counts) + " "
            "Verdicts: holds / does not hold only where a test separates the methods at these "
            "seeds (Welch p < 0.05 with at least "
            f"{claims.MIN_WELCH_SEEDS} seeds per method, or a probability of improvement whose "
            "95% interval excludes 1/2 with a two-sided Mann-Whitney p < 0.05, "
            f"{reach}); otherwise cannot tell. Each claim is tested on its own at 0.05, "
            "without a correction for the five together. "
            "HV: last training evaluation; fronts: "
            + ("the final policies' sweeps" if from_sweeps else "the last training evaluation")
            + ".\n\n"
            + claims.claims_markdown(table, env)
            + f"\n**Does E2M2 learn faster, and does it end higher?** "
              f"{both['answer'][0].upper()}{both['answer'][1:]}. Learns "
              f"faster: {both['faster_verdict']} ({both['faster']}). Ends higher: "
              f"{both['higher_verdict']} ({both['higher']}). Beside them: {both['steps']}.\n")


def _seed_ranks(front_runs: pd.DataFrame, seed: int) -> dict[str, tuple[int, int]]:
    """Per method (its label) that ran ``seed``: the seed's rank by its final front's
    hypervolume among the method's seeds (1 = the highest; ties share the better rank) and
    how many seeds the method has."""
    ranks = {}
    for method in method_order(front_runs["method"].unique().tolist()):
        runs = front_runs[front_runs["method"] == method]
        mine = runs.loc[runs["seed"] == seed, "hypervolume"]
        if mine.empty:
            continue
        rank = 1 + int((runs["hypervolume"] > float(mine.iloc[0])).sum())
        ranks[method_style(method).label] = (rank, len(runs))
    return ranks


def _set_name(root: str | os.PathLike) -> str:
    """A set's name in the commands its summary prints: its folder under ``results/`` (else
    the folder's own name)."""
    parts = Path(root).resolve().parts
    if "results" in parts:
        below = parts[len(parts) - parts[::-1].index("results"):]
        if below:
            return "/".join(below)
    return Path(root).resolve().name


def _profile(runs: Sequence[RunDir]) -> str:
    """The one profile these runs were trained with (their ``config.json``)."""
    profiles = sorted({str(run.config_field("profile")) for run in runs})
    if len(profiles) != 1:
        raise ValueError(f"the runs were trained with different profiles {profiles}; a set "
                         "is one profile's runs")
    return profiles[0]


def make_figures(results_dir: str | os.PathLike, env: str | None = None,
                 seed: int | None = None) -> dict[str, Path]:
    """Draw Figures 1 and 2 and write the summary table of the set ``<results_dir>/``.

    Reads only the complete runs (those with ``run.json``) under ``<results_dir>/``
    (``<env>/<method>/seed<k>/``, :func:`e2m2.runs.set_folder`),
    all of them before anything is drawn, and then writes, each file atomically:

    - ``figures/figure1_hypervolume.{png,pdf}`` (:func:`e2m2.analysis.plots.figure1_hypervolume`),
    - ``figures/figure2_pareto_fronts.{png,pdf}``
      (:func:`e2m2.analysis.plots.figure2_pareto_fronts`, the smallest seed that every method
      has unless ``seed`` is given), from the final policies' sweeps (``sweep.csv``) when every
      run has one, else from their last training evaluation,
    - ``figures/figure2_pareto_fronts_all_seeds.{png,pdf}``
      (:func:`e2m2.analysis.plots_fronts.figure2_all_seeds`): every seed's fronts,
    - ``figures/figure3_few_seeds.{png,pdf}``
      (:func:`e2m2.analysis.plots_reliability.figure3_few_seeds`): performance profile,
      take-off and the final fronts' episode lengths,
    - ``summary.csv`` and ``summary.md`` (:func:`e2m2.analysis.stats.summarize` and
      :func:`summary_document`: final metrics per method, E2M2's relative hypervolume
      improvement over MOMA-TD3 with its bootstrap interval over seeds).

    Args:
        env: the scenario; None when the set holds one only.

    Returns:
        ``{"figure1_png", "figure1_pdf", "figure2_png", "figure2_pdf",
        "figure2_all_seeds_png", "figure2_all_seeds_pdf", "figure3_png", "figure3_pdf",
        "summary_csv",
        "summary_md"}`` -> written path.

    Raises:
        ConfigError: a path that is not a set's folder, or no complete run in it; a
            :class:`e2m2.runs.ResultsFileError` (one line naming the file and the line or
            column) when a file of a run is damaged or holds another run's rows. Nothing is
            written then.
        ConfigError: no complete run, damaged files (:class:`e2m2.runs.ResultsFileError`),
            several envs without ``env``, or runs that cannot be compared (different steps,
            reference points or profiles, no seed shared by every method).
    """
    root = set_folder(results_dir)
    metrics, evaluations = load_results(root, complete_only=True)
    if metrics.empty:
        raise ConfigError(f"results_dir={os.fspath(results_dir)!r} is not allowed: {root} "
                          "holds no complete run (no run folder with run.json)")
    try:  # runs that cannot be compared are bad input too: one line, exit 2
        metrics = plots.select(metrics, "env", env, f"runs under {root}")
        evaluations = evaluations[evaluations["env"].isin(metrics["env"].unique())]
        runs = [RunDir(d) for d in sorted(metrics["run_dir"].unique())]
        reference_point = _reference_point(runs)
        profile = _profile(runs)
        seed_by_rule = seed is None
        if seed is None:
            seeds_per_method = [set(rows["seed"]) for _, rows in metrics.groupby("method")]
            shared = set.intersection(*seeds_per_method)
            if not shared:
                raise ValueError("no seed was run by every method; pass seed=...")
            seed = int(min(shared))

        # Figure 2 shows the final policies' own sweeps (sweep.csv, the paper's 100
        # preferences) when every run has one; otherwise the last training evaluation
        final = evaluations[evaluations["step"] == evaluations["step"].max()]
        n_preferences = int(final.groupby(["method", "seed"])["pref_index"].nunique().max())
        learning, threshold, objective = reliability.set_learning(
            metrics.drop(columns="run_dir"), evaluations)
        training_evaluations = evaluations
        sweeps = None
        if all(run.has_sweep() for run in runs):
            sweeps = pd.concat([run.read_sweep() for run in runs], ignore_index=True)
            evaluations = sweeps
        # everything is read and computed before the first file is written: a damaged input
        # leaves the previous figures and summary as they were
        fig1, curves = plots.figure1_hypervolume(metrics, reference_point)
        fig2, _ = plots.figure2_pareto_fronts(evaluations, seed=seed,
                                              reference_point=reference_point)
        summary = summarize(metrics.drop(columns="run_dir"), baseline=BASELINE,
                            candidate=CANDIDATE)
        sweep_summary, sweep_preferences = None, None
        front_runs = None
        if sweeps is not None:
            front_runs = sweep_metrics_frame(sweeps, reference_point)
            sweep_summary = summarize(front_runs, baseline=BASELINE, candidate=CANDIDATE)
            sweep_preferences = int(
                sweeps.groupby(["method", "seed"])["pref_index"].nunique().max())
        env_name = str(metrics["env"].iloc[0])
        front = sweeps if sweeps is not None else final
        source = ("final policies' sweeps" if sweeps is not None
                  else "last training evaluation")
        fig2_all = plots_fronts.figure2_all_seeds(evaluations, env_name)
        final_training = metrics[metrics["step"] == metrics.groupby(
            ["env", "method", "seed"])["step"].transform("max")]
        front_runs = front_runs if front_runs is not None else final_training
        seed_text = plots_fronts.figure2_seed_text(
            seed, sorted(set(metrics["seed"])), seed_by_rule, _seed_ranks(front_runs, seed))
        fig3 = plots_reliability.figure3_few_seeds(learning, training_evaluations, sweeps,
                                                   threshold, objective, env_name)
        claims_text = _claims_section(
            root, env_name, summary, front_runs, sweeps is not None,
            curves, learning, front, objective, reference_point)
        few_seeds = reliability.few_seeds_markdown(
            learning, threshold, objective, [run.read_run_json() for run in runs], profile,
            {str(env): int(step) for env, step in metrics.groupby("env")["step"].max().items()},
            {str(fields["env"]): str(fields["precision"])
             for fields in (run.config_fields(("env", "precision")) for run in runs)},
            _set_name(root))
        few_seeds = f"\n## Figure 2's seed\n\n{seed_text}\n" + claims_text + few_seeds
        document = (summary_document(summary, profile, reference_point, n_preferences,
                                     sweep_summary, sweep_preferences, curves=curves)
                    + few_seeds
                    + reliability.front_markdown(front, source)
                    + reliability.zero_torque_markdown(front, _zero_torque(runs), source)
                    + machines_markdown(runs))
    except ConfigError:
        raise
    except ValueError as err:
        raise ConfigError(f"the runs under {root} cannot be compared: {err}") from None

    figures_dir = root / FIGURES_DIR
    written: dict[str, Path] = {}
    for name, fig, stem in (("figure1", fig1, FIGURE1_STEM), ("figure2", fig2, FIGURE2_STEM),
                            ("figure2_all_seeds", fig2_all, plots_fronts.ALL_SEEDS_STEM),
                            ("figure3", fig3, FIGURE3_STEM)):
        for fmt, path in plots.save_figure(fig, figures_dir / stem).items():
            written[f"{name}_{fmt}"] = path
    written["summary_csv"] = root / SUMMARY_CSV
    atomic_write_text(written["summary_csv"], summary.to_csv(index=False, lineterminator="\n"))
    written["summary_md"] = root / SUMMARY_MD
    atomic_write_text(written["summary_md"], document)
    return written


def written_paths_table(written: Mapping[str, Path]) -> pd.DataFrame:
    """The files :func:`make_figures` wrote, with their sizes (for a notebook to show)."""
    return pd.DataFrame([{"file": str(path), "bytes": Path(path).stat().st_size}
                         for path in written.values()])
