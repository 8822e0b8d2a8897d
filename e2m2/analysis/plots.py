"""Figures 1 and 2 of the paper and one run's plots, drawn from DataFrames and arrays only.

Every function takes tidy frames (as :func:`e2m2.runs.load_results` returns them) or plain
arrays and returns ``(fig, plotted)``: a :class:`matplotlib.figure.Figure` (not registered with
pyplot, so nothing is shown or kept alive behind the caller's back) and a DataFrame of exactly
the numbers drawn, so that tests and readers can check a figure against its data.

- :func:`figure1_hypervolume`: evaluation hypervolume over training, mean +- SEM across seeds
  per method (paper Figure 1);
- :func:`figure2_pareto_fronts`: the final fronts of one seed, every method (paper Figure 2);
- :func:`plot_training_curves`: one run's hypervolume and losses (and E2M2's router statistics);
- :func:`plot_sweep`: one policy's preference sweep (returns against w, and its front);
- :func:`save_figure`: a figure as reproducible PNG and PDF files.

The other figures sit beside it, one module per analysis: :mod:`e2m2.analysis.plots_fronts`
(Figure 2 for every seed), :mod:`e2m2.analysis.plots_reliability` (few-seed statistics),
:mod:`e2m2.analysis.plots_routing` (notebook 04) and :mod:`e2m2.analysis.plots_shift`
(notebook 05).

Each method looks the same in every figure (:func:`e2m2.methods.method_style`); sizes, fonts
and formats are :mod:`e2m2.analysis.style`'s. The files of a set's folder ``results/<set>/``
(figures and summary) are written by :func:`e2m2.analysis.report.make_figures`.

This module never imports torch (directly or through the package): it runs from the results
folder alone, e.g. on a laptop without the training stack.
"""

from __future__ import annotations

import io
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from e2m2.analysis.stats import aggregate
from e2m2.analysis.style import (
    COLUMN_HEIGHT_IN,
    COLUMN_WIDTH_IN,
    EXPERT_COLOURS,
    PNG_DPI,
    WIDE_WIDTH_IN,
    format_point,
    format_steps,
    objective_axis_label,
    paper_style,
    sci_axis,
    steps_axis,
)
from e2m2.io import atomic_write_bytes
from e2m2.methods import OKABE_ITO, MethodSpec, method_order, method_style
from e2m2.metrics import non_dominated
from e2m2.runs import TRAIN_LOG_COLUMNS, objectives_of, preference_column, return_column


def select(frame: pd.DataFrame, column: str, value: Any, what: str) -> pd.DataFrame:
    """Rows with ``column == value`` (all rows when value is None and only one value exists);
    a ValueError names ``what`` and the values it holds otherwise."""
    values = sorted(frame[column].unique().tolist())
    if value is None:
        if len(values) > 1:
            raise ValueError(f"{what} hold several {column}s {values}; pass {column}=... to "
                             "choose one")
        return frame
    if value not in values:
        raise ValueError(f"{column}={value!r} is not in the {what}; available: {values}")
    return frame[frame[column] == value]


def _objectives(frame: pd.DataFrame) -> list[str]:
    """The two objective names of a front plot (its ``w_*`` / ``return_*`` columns)."""
    names = objectives_of(frame)
    if len(names) != 2:
        raise ValueError(f"a Pareto-front plot needs exactly 2 objectives (return_<name> "
                         f"columns); got {names}")
    return names


def _legend_below(fig: Figure, ax) -> None:
    """The legend under the axes, one entry per line, where it never hides data."""
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=1)


# --- Figure 1 --------------------------------------------------------------------------------
def figure1_hypervolume(metrics: pd.DataFrame, reference_point: Sequence[float],
                        env: str | None = None) -> tuple[Figure, pd.DataFrame]:
    """Paper Figure 1: evaluation hypervolume over training, mean +- SEM across seeds.

    Args:
        metrics: ``metrics.csv`` rows of several runs (env, method, seed, step, hypervolume,
            ...), e.g. the first frame of :func:`e2m2.runs.load_results`.
        reference_point: the hypervolume reference point of these runs (stated in the title).
        env: the scenario to draw; None when the frame holds one only.

    Returns:
        ``(fig, plotted)``; ``plotted`` is :func:`e2m2.analysis.stats.aggregate`'s table for the env
        (env, method, step, mean, sem, n_seeds) plus ``label``, ``lower`` and ``upper``
        (mean -+ SEM; NaN where a single seed gives no SEM, then no band is drawn).

    Raises:
        ValueError: when the frame is empty, holds several envs and ``env`` is None, or a seed
            misses evaluation steps of the others (see :func:`e2m2.analysis.stats.aggregate`).
    """
    if metrics.empty:
        raise ValueError("no metrics to plot: the results folder holds no complete run")
    metrics = select(metrics, "env", env, "metrics")
    stats = aggregate(metrics, "hypervolume")
    order = method_order(stats["method"].unique().tolist())
    stats = stats.assign(method=pd.Categorical(stats["method"], order, ordered=True))
    stats = stats.sort_values(["method", "step"]).assign(method=lambda f: f["method"].astype(str))
    stats["label"] = [method_style(m).label for m in stats["method"]]
    stats["lower"] = stats["mean"] - stats["sem"]
    stats["upper"] = stats["mean"] + stats["sem"]
    env_name = str(stats["env"].iloc[0])
    seeds = sorted(set(stats["n_seeds"].tolist()))
    seed_text = f"{seeds[0]} seed{'s' if seeds[0] != 1 else ''}" if len(seeds) == 1 else (
        f"{seeds[0]}-{seeds[-1]} seeds")

    with paper_style():
        fig = Figure(figsize=(COLUMN_WIDTH_IN, COLUMN_HEIGHT_IN), layout="constrained")
        ax = fig.add_subplot()
        for method in order:
            rows = stats[stats["method"] == method]
            style = method_style(method)
            # seed counts go in the title; in the legend only when they differ by method
            n = f", n={int(rows['n_seeds'].max())}" if len(seeds) > 1 else ""
            ax.plot(rows["step"], rows["mean"], color=style.colour, marker=style.marker,
                    linestyle=style.linestyle, label=style.label + n)
            band = rows["sem"].notna().to_numpy()
            if band.any():
                ax.fill_between(rows["step"][band], rows["lower"][band], rows["upper"][band],
                                color=style.colour, alpha=0.2, linewidth=0)
        steps_axis(ax)
        ax.set_ylabel("Hypervolume")
        sci_axis(ax)
        ax.set_title(f"{env_name}: evaluation hypervolume, mean ± SEM over {seed_text}\n"
                     f"(reference point {format_point(reference_point)})")
        _legend_below(fig, ax)
    return fig, stats.reset_index(drop=True)


# --- Figure 2 --------------------------------------------------------------------------------
def _common_final_step(frame: pd.DataFrame) -> int:
    """The largest step evaluated for every method of ``frame`` (its final step when the
    budgets are equal)."""
    steps = [set(rows["step"].tolist()) for _, rows in frame.groupby("method")]
    shared = set.intersection(*steps) if steps else set()
    if not shared:
        raise ValueError("the methods share no evaluation step; pass step=... or compare runs "
                         "of the same profile")
    return int(max(shared))


def front_points(sweep: pd.DataFrame, objectives: Sequence[str]) -> pd.DataFrame:
    """``sweep`` plus a boolean ``non_dominated`` column (duplicates marked once), sorted by
    the first objective so that the front's points connect left to right."""
    points = sweep[[return_column(o) for o in objectives]].to_numpy(dtype=np.float64)
    out = sweep.assign(non_dominated=non_dominated(points))
    return out.sort_values([return_column(objectives[0]), "pref_index"], kind="stable")


def _draw_front(ax, points: pd.DataFrame, objectives: Sequence[str], style: MethodSpec,
                label: str) -> None:
    """All points faint, the non-dominated ones marked and joined in the method's style."""
    x, y = (return_column(o) for o in objectives)
    ax.scatter(points[x], points[y], s=9, color=style.colour, alpha=0.25, linewidths=0,
               marker=style.marker)
    front = points[points["non_dominated"]]
    ax.plot(front[x], front[y], color=style.colour, marker=style.marker,
            linestyle=style.linestyle, markeredgecolor="white", markeredgewidth=0.4,
            label=label)


def figure2_pareto_fronts(evaluations: pd.DataFrame, seed: int, step: int | None = None,
                          env: str | None = None,
                          reference_point: Sequence[float] | None = None
                          ) -> tuple[Figure, pd.DataFrame]:
    """Paper Figure 2: the final Pareto fronts of one seed, every method on one axes.

    Every point of each method's evaluation sweep is drawn faint; its non-dominated points are
    marked and connected (sorted by the first objective).

    Args:
        evaluations: ``evaluations.csv`` rows (env, method, seed, step, pref_index,
            ``w_*``, ``return_*``, ...) of several runs, or ``sweep.csv`` rows.
        seed: the seed whose fronts are compared (the same seed for every method).
        step: the evaluation to draw; None = the last step evaluated by every method.
        env: the scenario; None when the frame holds one only.
        reference_point: if given, the hypervolume reference point is marked (only points
            above and to the right of it add hypervolume).

    Returns:
        ``(fig, plotted)``; ``plotted`` holds the drawn rows: method, label, seed, step,
        pref_index, ``w_*``, ``return_*`` and ``non_dominated``.
    """
    if evaluations.empty:
        raise ValueError("no evaluations to plot: the results folder holds no complete run")
    frame = select(evaluations, "env", env, "evaluations")
    frame = select(frame, "seed", seed, "evaluations")
    objectives = _objectives(frame)
    step = _common_final_step(frame) if step is None else int(step)
    order = method_order(frame["method"].unique().tolist())
    env_name = str(frame["env"].iloc[0])
    drawn = []
    with paper_style():
        fig = Figure(figsize=(COLUMN_WIDTH_IN, COLUMN_HEIGHT_IN), layout="constrained")
        ax = fig.add_subplot()
        for method in order:
            rows = frame[(frame["method"] == method) & (frame["step"] == step)]
            if rows.empty:
                steps = sorted(set(frame.loc[frame["method"] == method, "step"].tolist()))
                raise ValueError(f"{method} seed {seed} has no evaluation at step {step:,}; "
                                 f"its steps: {steps}")
            points = front_points(rows, objectives)
            style = method_style(method)
            n_front = int(points["non_dominated"].sum())
            _draw_front(ax, points, objectives, style,
                        f"{style.label}, {n_front} of {len(points)} on front")
            drawn.append(points.assign(label=style.label))
        if reference_point is not None:
            ax.scatter([reference_point[0]], [reference_point[1]], marker="x", s=18,
                       color=OKABE_ITO["black"], linewidths=0.8,
                       label=f"HV reference {format_point(reference_point)}")
        ax.set_xlabel(objective_axis_label(objectives[0], env_name))
        ax.set_ylabel(objective_axis_label(objectives[1], env_name))
        ax.set_title(f"{env_name}: final Pareto fronts (episode returns),\n"
                     f"seed {seed}, {format_steps(step)} steps")
        _legend_below(fig, ax)
    columns = ["method", "label", "seed", "step", "pref_index",
               *(preference_column(o) for o in objectives),
               *(return_column(o) for o in objectives), "non_dominated"]
    return fig, pd.concat(drawn, ignore_index=True)[columns]


# --- one run: training curves, router, sweep -------------------------------------------------
TRAINING_PANELS = (("critic_loss", "Critic loss", "TD error² (sum of critics)"),
                   ("actor_loss", "Actor loss", "−w·Q (+ entropy term)"),
                   ("q_scalarised", "Scalarised Q", "w·Q₁(s, a, w)"))
"""Team-wide statistics of ``train_log.csv`` drawn by :func:`plot_training_curves` (name,
panel title, y label)."""


def _line(rows: pd.DataFrame, panel: str, series: str) -> pd.DataFrame:
    """The drawn points of one line: long-form rows with a value, in step order."""
    rows = rows[rows["value"].notna()].sort_values("step", kind="stable")
    return pd.DataFrame({"panel": panel, "series": series,
                         "agent": rows["agent"].to_numpy(dtype=np.float64),
                         "expert": rows["expert"].to_numpy(dtype=np.float64),
                         "step": rows["step"].to_numpy(),
                         "value": rows["value"].to_numpy(dtype=np.float64)})


def plot_training_curves(metrics: pd.DataFrame,
                         train_log: pd.DataFrame | None) -> tuple[Figure, pd.DataFrame]:
    """One run's learning curves: evaluation hypervolume, critic and actor losses, the
    scalarised Q, and for E2M2 the router entropy and each agent's expert utilisation.

    Args:
        metrics: the run's ``metrics.csv`` (step, hypervolume, ...).
        train_log: the run's ``train_log.csv`` in long form (:data:`e2m2.runs.TRAIN_LOG_COLUMNS`:
            step, name, agent, expert, value; e.g. :meth:`e2m2.runs.RunDir.read_train_log`),
            averaged over each logging interval: ``critic_loss``, ``actor_loss``,
            ``q_scalarised``, ... with no agent; ``router_entropy`` per agent;
            ``expert_utilisation`` per agent and expert. None or empty before the first
            update.

    Returns:
        ``(fig, plotted)``; ``plotted`` is long: panel (``hypervolume`` or the log's name),
        series (the legend entry), agent, expert, step, value (rows without a value dropped:
        actor statistics are empty on critic-only intervals).
    """
    if train_log is None:
        train_log = pd.DataFrame(columns=list(TRAIN_LOG_COLUMNS))
    missing = [c for c in TRAIN_LOG_COLUMNS if c not in train_log.columns]
    if missing:
        raise ValueError(f"train_log lacks column(s) {missing}: expected the long form of "
                         f"train_log.csv ({', '.join(TRAIN_LOG_COLUMNS)})")
    if metrics.empty and train_log.empty:
        raise ValueError("nothing to plot: the run has neither evaluations nor a training log")
    method = str(metrics["method"].iloc[0]) if "method" in metrics and len(metrics) else ""
    style = method_style(method)
    by_name = {name: rows for name, rows in train_log.groupby("name", sort=False)}
    panels: list[tuple[str, str, list[tuple[str, pd.DataFrame]]]] = []  # title, ylabel, lines
    if not metrics.empty:
        evaluations = metrics.assign(value=metrics["hypervolume"], agent=np.nan, expert=np.nan)
        panels.append(("Evaluation hypervolume", "Hypervolume",
                       [("hypervolume", _line(evaluations, "hypervolume", "hypervolume"))]))
    for name, title, ylabel in TRAINING_PANELS:
        rows = by_name.get(name)
        if rows is not None and rows["value"].notna().any():
            panels.append((title, ylabel, [(name, _line(rows, name, name))]))
    entropy = by_name.get("router_entropy")
    if entropy is not None:
        lines = []
        for agent, rows in entropy.groupby("agent", sort=True):
            label = f"agent {int(agent)}"
            lines.append((label, _line(rows, "router_entropy", label)))
        panels.append(("Router entropy", "Entropy of α (nats)", lines))
    usage = by_name.get("expert_utilisation")
    n_experts = 0 if usage is None else usage["expert"].nunique()
    if usage is not None:
        for agent, per_agent in usage.groupby("agent", sort=True):
            lines = []
            for expert, rows in per_agent.groupby("expert", sort=True):
                label = f"expert {int(expert)}"
                lines.append((label, _line(rows, "expert_utilisation", label)))
            panels.append((f"Expert utilisation, agent {int(agent)}", "Mean router weight α",
                           lines))

    n_cols = 2 if len(panels) > 1 else 1
    n_rows = math.ceil(len(panels) / n_cols)
    with paper_style():
        fig = Figure(figsize=(WIDE_WIDTH_IN, 2.2 * n_rows), layout="constrained")
        axes = fig.subplots(n_rows, n_cols, squeeze=False).ravel()
        for ax, (title, ylabel, lines) in zip(axes, panels, strict=False):
            for k, (name, data) in enumerate(lines):
                colour = style.colour if len(lines) == 1 else EXPERT_COLOURS[
                    k % len(EXPERT_COLOURS)]
                ax.plot(data["step"], data["value"], color=colour, label=name,
                        marker=style.marker if title.startswith("Evaluation") else None)
            if title == "Router entropy" and n_experts > 1:
                ax.axhline(math.log(n_experts), color=OKABE_ITO["black"], linestyle=":",
                           linewidth=0.8, label=f"uniform (log {n_experts})")
            if len(lines) > 1 or title == "Router entropy":
                ax.legend(loc="best", ncol=2)
            if title == "Critic loss" and (lines[0][1]["value"] > 0).all():
                ax.set_yscale("log")
            elif title.startswith("Evaluation"):
                sci_axis(ax)
            ax.set_title(title)
            ax.set_ylabel(ylabel)
            steps_axis(ax)
        for ax in axes[len(panels):]:
            ax.set_visible(False)
        run = (f"{metrics['env'].iloc[0]} / {style.label} / seed {metrics['seed'].iloc[0]}"
               if {"env", "seed"} <= set(metrics.columns) and len(metrics) else style.label)
        fig.suptitle(f"Training curves: {run}")
    plotted = [data for _, _, lines in panels for _, data in lines]
    return fig, pd.concat(plotted, ignore_index=True)


def plot_sweep(sweep: pd.DataFrame) -> tuple[Figure, pd.DataFrame]:
    """One policy's preference sweep: each objective's return against the preference, and the
    front (every point faint, non-dominated ones marked and connected).

    Args:
        sweep: one run's sweep rows (``sweep.csv`` or one step of ``evaluations.csv``):
            method, pref_index, ``w_*``, ``return_*``.

    Returns:
        ``(fig, plotted)``: the rows with ``non_dominated`` added, sorted by the first
        objective's return.
    """
    if sweep.empty:
        raise ValueError("the sweep is empty")
    objectives = _objectives(sweep)
    method = str(sweep["method"].iloc[0]) if "method" in sweep else ""
    style = method_style(method)
    points = front_points(sweep, objectives)
    weight = preference_column(objectives[0])
    by_w = points.sort_values(weight)
    with paper_style():
        fig = Figure(figsize=(WIDE_WIDTH_IN, 2.4), layout="constrained")
        axes = fig.subplots(1, 3).ravel()
        for ax, objective in zip(axes[:2], objectives, strict=True):
            ax.plot(by_w[weight], by_w[return_column(objective)], color=style.colour,
                    marker=style.marker, linestyle=style.linestyle)
            ax.set_xlabel(f"Preference weight on {objectives[0]}, {weight}")
            ax.set_ylabel(objective_axis_label(objective).split(" (")[0])
            ax.set_title(f"{objective} return vs preference")
        n_front = int(points["non_dominated"].sum())
        _draw_front(axes[2], points, objectives, style, f"non-dominated ({n_front})")
        axes[2].set_xlabel(objective_axis_label(objectives[0]).split(" (")[0])
        axes[2].set_ylabel(objective_axis_label(objectives[1]).split(" (")[0])
        axes[2].set_title("Front (faint: all points)")
        axes[2].legend(loc="best")
        head = [str(sweep[c].iloc[0]) for c in ("env", "method") if c in sweep]
        seed = f"seed {sweep['seed'].iloc[0]}" if "seed" in sweep else ""
        fig.suptitle(f"Preference sweep of {' / '.join([*head, seed]).strip(' /')}: "
                     f"{len(sweep)} preferences")
    return fig, points.reset_index(drop=True)


# --- files -----------------------------------------------------------------------------------
def stored_image(png: str | os.PathLike) -> Figure:
    """A stored PNG figure as a figure to show (its pixels at their own size, no axes), for a
    notebook that shows a stored result instead of drawing it again."""
    import matplotlib.image

    pixels = matplotlib.image.imread(os.fspath(png))
    height, width = pixels.shape[:2]
    fig = Figure(figsize=(width / PNG_DPI, height / PNG_DPI), dpi=PNG_DPI)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.imshow(pixels)
    ax.set_axis_off()
    return fig


def save_figure(fig: Figure, stem: str | os.PathLike) -> dict[str, Path]:
    """Write ``<stem>.png`` (:data:`PNG_DPI`) and ``<stem>.pdf`` atomically; reproducible bytes
    (no creation date in the metadata). Returns ``{"png": path, "pdf": path}``."""
    written = {}
    for fmt in ("png", "pdf"):
        buffer = io.BytesIO()
        metadata = {"CreationDate": None} if fmt == "pdf" else {}
        with paper_style():
            fig.savefig(buffer, format=fmt, dpi=PNG_DPI, metadata=metadata)
        path = Path(f"{os.fspath(stem)}.{fmt}")
        atomic_write_bytes(path, buffer.getvalue())
        written[fmt] = path
    return written
