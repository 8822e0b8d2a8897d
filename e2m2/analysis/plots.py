"""Figures 1 and 2 of the paper and the analysis plots, drawn from DataFrames and arrays only.

Every function takes tidy frames (as :func:`e2m2.runs.load_results` returns them) or plain
arrays and returns ``(fig, plotted)``: a :class:`matplotlib.figure.Figure` (not registered with
pyplot, so nothing is shown or kept alive behind the caller's back) and a DataFrame of exactly
the numbers drawn, so that tests and readers can check a figure against its data.

- :func:`figure1_hypervolume`: evaluation hypervolume over training, mean +- SEM across seeds
  per method (paper Figure 1);
- :func:`figure2_pareto_fronts`: the final fronts of one seed, every method (paper Figure 2);
- :func:`plot_training_curves`: one run's hypervolume and losses (and E2M2's router statistics);
- :func:`plot_router_weights`: E2M2's router output alpha against the preference;
- :func:`plot_sweep`: one policy's preference sweep (returns against w, and its front);
- :func:`make_figures`: ``results/<profile>/`` -> the figure files and the summary table.

Styles are consistent across figures (:data:`METHOD_STYLE`: one name, colour and marker per
method, from the Okabe-Ito colour-blind-safe palette), and Figures 1 and 2 are sized for one
column of a two-column paper (:data:`COLUMN_WIDTH_IN`).

This module never imports torch (directly or through the package): it runs from the results
folder alone, e.g. on a laptop without the training stack.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import matplotlib as mpl
import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, ScalarFormatter

from e2m2 import runs as results
from e2m2.metrics import non_dominated

# --- style ---------------------------------------------------------------------------------
OKABE_ITO = {
    "orange": "#E69F00", "sky_blue": "#56B4E9", "bluish_green": "#009E73",
    "yellow": "#F0E442", "blue": "#0072B2", "vermillion": "#D55E00",
    "reddish_purple": "#CC79A7", "black": "#000000",
}
"""The Okabe-Ito palette (Okabe and Ito, 2008): distinguishable under common colour-vision
deficiencies and in greyscale by lightness."""


class MethodStyle(NamedTuple):
    """How one method looks in every figure."""

    label: str
    """Name shown in legends (the paper's)."""
    colour: str
    """Line and marker colour (Okabe-Ito)."""
    marker: str
    """Marker of its points (a second cue besides colour)."""
    linestyle: str
    """Line style (DDPG variants dashed)."""


METHOD_STYLE: dict[str, MethodStyle] = {
    "e2m2": MethodStyle("E2M2", OKABE_ITO["vermillion"], "o", "-"),
    "moma-td3": MethodStyle("MOMA-AC (TD3, parameter-matched)", OKABE_ITO["blue"], "s", "-"),
    "e2m2-ddpg": MethodStyle("E2M2 (DDPG)", OKABE_ITO["orange"], "^", "--"),
    "moma-ddpg": MethodStyle("MOMA-AC (DDPG, parameter-matched)", OKABE_ITO["sky_blue"], "v",
                             "--"),
}
"""Legend name, colour, marker and line style of every method, in legend order."""

EXPERT_COLOURS = (OKABE_ITO["orange"], OKABE_ITO["sky_blue"], OKABE_ITO["bluish_green"],
                  OKABE_ITO["reddish_purple"], OKABE_ITO["yellow"], OKABE_ITO["blue"],
                  OKABE_ITO["vermillion"], OKABE_ITO["black"])
"""Colours of experts 0, 1, ... in the router plots (cycled beyond eight)."""

COLUMN_WIDTH_IN = 3.4
"""Width of one column of a two-column paper (ACM / IEEE), inches."""
COLUMN_HEIGHT_IN = 3.0
"""Height of Figures 1 and 2 (axes, plus the legend below them), inches."""
WIDE_WIDTH_IN = 7.0
"""Width of the analysis plots (a notebook or a full page width), inches."""
PNG_DPI = 300
"""Resolution of the PNG files (print quality)."""

PAPER_RC: dict[str, Any] = {
    "font.size": 8, "axes.titlesize": 8, "axes.labelsize": 8, "xtick.labelsize": 7,
    "ytick.labelsize": 7, "legend.fontsize": 7, "legend.frameon": False,
    "axes.spines.top": False, "axes.spines.right": False, "axes.grid": True,
    "grid.alpha": 0.3, "grid.linewidth": 0.5, "lines.linewidth": 1.4, "lines.markersize": 3.5,
    "savefig.bbox": "tight", "savefig.pad_inches": 0.02, "pdf.fonttype": 42,
    "ps.fonttype": 42,
}
"""Matplotlib settings of every figure: readable 7-8 pt fonts at column width, TrueType fonts
embedded in PDFs (editable, accepted by publishers)."""

OBJECTIVE_AXIS_LABELS = {
    "speed": "Speed return (forward + survival)",
    "efficiency": "Efficiency return (−control cost)",
}
"""Axis labels of the known objectives (undiscounted episode returns); others get
``"<Name> return"``."""

FIGURE1_STEM = "figure1_hypervolume"
FIGURE2_STEM = "figure2_pareto_fronts"
FIGURES_DIR = "figures"
SUMMARY_CSV = "summary.csv"
SUMMARY_MD = "summary.md"
BASELINE = "moma-td3"
"""The method the headline improvement is measured against (parameter-matched MOMA-AC)."""
CANDIDATE = "e2m2"
"""The method whose improvement is reported (E2M2)."""


def method_style(method: str) -> MethodStyle:
    """The style of ``method``; an unknown method gets its own name in grey (never an error:
    a figure of new methods must still draw)."""
    return METHOD_STYLE.get(method, MethodStyle(str(method), "#777777", "D", ":"))


def _method_order(methods: Sequence[str]) -> list[str]:
    """Known methods in :data:`METHOD_STYLE` order, then the others alphabetically."""
    known = [m for m in METHOD_STYLE if m in set(methods)]
    return known + sorted(set(methods) - set(known))


def objective_axis_label(name: str) -> str:
    """The axis label of objective ``name`` (its return, with what it measures)."""
    return OBJECTIVE_AXIS_LABELS.get(name, f"{name.capitalize()} return")


def format_steps(value: float, _position: Any = None) -> str:
    """Tick label of an environment-step count: ``0``, ``500``, ``50k``, ``1.5M``."""
    size = abs(value)
    if size >= 1e6:
        return f"{value / 1e6:.3g}M"
    if size >= 1e3:
        return f"{value / 1e3:.3g}k"
    return f"{value:.0f}"


def format_point(point: Sequence[float]) -> str:
    """``[0, -3000]``: a reference point as readers write it (integers without ``.0``)."""
    parts = [f"{x:g}" if not float(x).is_integer() else f"{int(x)}" for x in point]
    return "[" + ", ".join(parts) + "]"


@contextlib.contextmanager
def paper_style() -> Iterator[None]:
    """Apply :data:`PAPER_RC` while figures are built (matplotlib reads most settings then)."""
    with mpl.rc_context(PAPER_RC):
        yield


def _sci_axis(ax) -> None:
    """Large y values as ``x 10^6`` above the axis rather than long tick labels."""
    formatter = ScalarFormatter(useMathText=True)
    formatter.set_powerlimits((-3, 4))
    ax.yaxis.set_major_formatter(formatter)


def _legend_below(fig: Figure, ax) -> None:
    """The legend under the axes, one entry per line, where it never hides data."""
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=1)


def _steps_axis(ax) -> None:
    ax.xaxis.set_major_formatter(FuncFormatter(format_steps))
    ax.set_xlabel("Environment steps")


def _only(frame: pd.DataFrame, column: str, value: Any, what: str) -> pd.DataFrame:
    """Rows with ``column == value`` (all rows when value is None and only one value exists)."""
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
    """Objective names, from the ``return_<objective>`` columns in file order."""
    names = [c[len("return_"):] for c in frame.columns if c.startswith("return_")]
    if len(names) != 2:
        raise ValueError(f"a Pareto-front plot needs exactly 2 objectives (return_<name> "
                         f"columns); got {names}")
    return names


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
        ``(fig, plotted)``; ``plotted`` is :func:`e2m2.runs.aggregate`'s table for the env
        (env, method, step, mean, sem, n_seeds) plus ``label``, ``lower`` and ``upper``
        (mean -+ SEM; NaN where a single seed gives no SEM, then no band is drawn).

    Raises:
        ValueError: when the frame is empty, holds several envs and ``env`` is None, or a seed
            misses evaluation steps of the others (see :func:`e2m2.runs.aggregate`).
    """
    if metrics.empty:
        raise ValueError("no metrics to plot: the results folder holds no complete run")
    metrics = _only(metrics, "env", env, "metrics")
    stats = results.aggregate(metrics, "hypervolume")
    order = _method_order(stats["method"].unique().tolist())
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
        _steps_axis(ax)
        ax.set_ylabel("Hypervolume")
        _sci_axis(ax)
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
    points = sweep[[f"return_{o}" for o in objectives]].to_numpy(dtype=np.float64)
    out = sweep.assign(non_dominated=non_dominated(points))
    return out.sort_values([f"return_{objectives[0]}", "pref_index"], kind="stable")


def _draw_front(ax, points: pd.DataFrame, objectives: Sequence[str], style: MethodStyle,
                label: str) -> None:
    """All points faint, the non-dominated ones marked and joined in the method's style."""
    x, y = (f"return_{o}" for o in objectives)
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
    frame = _only(evaluations, "env", env, "evaluations")
    frame = _only(frame, "seed", seed, "evaluations")
    objectives = _objectives(frame)
    step = _common_final_step(frame) if step is None else int(step)
    order = _method_order(frame["method"].unique().tolist())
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
        ax.set_xlabel(objective_axis_label(objectives[0]))
        ax.set_ylabel(objective_axis_label(objectives[1]))
        ax.set_title(f"{env_name}: final Pareto fronts (episode returns),\n"
                     f"seed {seed}, {format_steps(step)} steps")
        _legend_below(fig, ax)
    columns = ["method", "label", "seed", "step", "pref_index",
               *(c for c in frame.columns if c.startswith("w_")),
               *(f"return_{o}" for o in objectives), "non_dominated"]
    return fig, pd.concat(drawn, ignore_index=True)[columns]


# --- one run: training curves, router, sweep -------------------------------------------------
def _long(step: pd.Series, values: pd.Series, panel: str, series: str) -> pd.DataFrame:
    ok = values.notna().to_numpy()
    return pd.DataFrame({"panel": panel, "series": series, "step": step[ok].to_numpy(),
                         "value": values[ok].to_numpy(dtype=np.float64)})


def plot_training_curves(metrics: pd.DataFrame,
                         train_log: pd.DataFrame | None) -> tuple[Figure, pd.DataFrame]:
    """One run's learning curves: evaluation hypervolume, critic and actor losses, the
    scalarised Q, and for E2M2 the router entropy and each agent's expert utilisation.

    Args:
        metrics: the run's ``metrics.csv`` (step, hypervolume, ...).
        train_log: the run's ``train_log.csv`` (step, critic_loss, actor_loss, q_scalarised,
            router_entropy_agent{i}, expert_util_agent{i}_expert{m}, ...), averaged over each
            logging interval; None or empty before the first update.

    Returns:
        ``(fig, plotted)``; ``plotted`` is long: panel, series, step, value (NaNs dropped:
        actor columns are empty on critic-only intervals).
    """
    train_log = train_log if train_log is not None else pd.DataFrame(columns=["step"])
    if metrics.empty and train_log.empty:
        raise ValueError("nothing to plot: the run has neither evaluations nor a training log")
    method = str(metrics["method"].iloc[0]) if "method" in metrics and len(metrics) else ""
    style = method_style(method)
    panels: list[tuple[str, str, list[tuple[str, pd.DataFrame]]]] = []  # title, ylabel, lines
    if not metrics.empty:
        panels.append(("Evaluation hypervolume", "Hypervolume",
                       [("hypervolume", _long(metrics["step"], metrics["hypervolume"],
                                              "hypervolume", "hypervolume"))]))
    for column, title, ylabel in (("critic_loss", "Critic loss", "TD error² (sum of critics)"),
                                  ("actor_loss", "Actor loss", "−w·Q (+ entropy term)"),
                                  ("q_scalarised", "Scalarised Q", "w·Q₁(s, a, w)")):
        if column in train_log and train_log[column].notna().any():
            panels.append((title, ylabel, [(column, _long(train_log["step"], train_log[column],
                                                          column, column))]))
    entropy = sorted(c for c in train_log.columns if c.startswith("router_entropy_agent"))
    n_experts = len({c.rsplit("expert", 1)[1] for c in train_log.columns
                     if c.startswith("expert_util_agent")})
    if entropy:
        panels.append(("Router entropy", "Entropy of α (nats)",
                       [(f"agent {c.removeprefix('router_entropy_agent')}",
                         _long(train_log["step"], train_log[c], "router_entropy", c))
                        for c in entropy]))
    usage = [c for c in train_log.columns if c.startswith("expert_util_agent")]
    agents = sorted({c.split("_")[2].removeprefix("agent") for c in usage}, key=int)
    for agent in agents:
        columns = sorted((c for c in usage if c.split("_")[2] == f"agent{agent}"),
                         key=lambda c: int(c.rsplit("expert", 1)[1]))
        panels.append((f"Expert utilisation, agent {agent}", "Mean router weight α",
                       [(f"expert {c.rsplit('expert', 1)[1]}",
                         _long(train_log["step"], train_log[c], f"expert_util_agent{agent}", c))
                        for c in columns]))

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
                _sci_axis(ax)
            ax.set_title(title)
            ax.set_ylabel(ylabel)
            _steps_axis(ax)
        for ax in axes[len(panels):]:
            ax.set_visible(False)
        run = (f"{metrics['env'].iloc[0]} / {style.label} / seed {metrics['seed'].iloc[0]}"
               if {"env", "seed"} <= set(metrics.columns) and len(metrics) else style.label)
        fig.suptitle(f"Training curves: {run}")
    plotted = [data for _, _, lines in panels for _, data in lines]
    return fig, pd.concat(plotted, ignore_index=True)


def plot_router_weights(preferences: Any, alpha: Any,
                        objective_names: Sequence[str] = ("speed", "efficiency"),
                        title: str = "E2M2 router weights against the preference"
                        ) -> tuple[Figure, pd.DataFrame]:
    """E2M2's router output against the preference: one stacked panel per agent.

    The router sees only ``w`` (paper eq. 1), so alpha is a function of the preference alone;
    stacked areas show how each agent blends its experts (they sum to 1) as ``w`` moves along
    the simplex. Which expert takes over where is the "divergent expertise" of the title.

    Args:
        preferences: ``(n, d)`` preferences (e.g. :func:`e2m2.preferences.evaluation_sweep`).
        alpha: ``(n, agents, experts)`` router weights for those preferences, e.g.
            ``learner.actor.route(torch.as_tensor(w, dtype=torch.float32))`` (computed by the
            caller: this module never imports torch).
        objective_names: names of the d objectives; the x-axis is the weight on the first.

    Returns:
        ``(fig, plotted)``; ``plotted`` is long: agent, expert, ``w_<objective 0>``, alpha.
    """
    prefs = np.asarray(preferences, dtype=np.float64)
    weights = np.asarray(alpha, dtype=np.float64)
    if prefs.ndim != 2 or weights.ndim != 3 or weights.shape[0] != prefs.shape[0]:
        raise ValueError(f"preferences must be (n, d) and alpha (n, agents, experts) with the "
                         f"same n; got {prefs.shape} and {weights.shape}")
    if len(objective_names) != prefs.shape[1]:
        raise ValueError(f"{len(objective_names)} objective names for {prefs.shape[1]} weights")
    order = np.argsort(prefs[:, 0], kind="stable")
    x = prefs[order, 0]
    n_agents, n_experts = weights.shape[1:]
    first = objective_names[0]
    rows = [pd.DataFrame({"agent": i, "expert": m, f"w_{first}": x,
                          "alpha": weights[order, i, m]})
            for i in range(n_agents) for m in range(n_experts)]
    colours = [EXPERT_COLOURS[m % len(EXPERT_COLOURS)] for m in range(n_experts)]
    with paper_style():
        fig = Figure(figsize=(WIDE_WIDTH_IN, 2.4), layout="constrained")
        axes = fig.subplots(1, n_agents, squeeze=False, sharey=True).ravel()
        for i, ax in enumerate(axes):
            ax.stackplot(x, weights[order, i, :].T, colors=colours, alpha=0.85,
                         labels=[f"expert {m}" for m in range(n_experts)])
            ax.set_xlim(x.min(), x.max())
            ax.set_ylim(0.0, 1.0)
            ax.set_xlabel(f"Preference weight on {first}, w_{first}")
            ax.set_title(f"agent {i}")
        axes[0].set_ylabel("Router weight α (stacked)")
        axes[-1].legend(loc="center left", bbox_to_anchor=(1.0, 0.5))
        fig.suptitle(title)
    return fig, pd.concat(rows, ignore_index=True)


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
    by_w = points.sort_values(f"w_{objectives[0]}")
    with paper_style():
        fig = Figure(figsize=(WIDE_WIDTH_IN, 2.4), layout="constrained")
        axes = fig.subplots(1, 3).ravel()
        for ax, objective in zip(axes[:2], objectives, strict=True):
            ax.plot(by_w[f"w_{objectives[0]}"], by_w[f"return_{objective}"], color=style.colour,
                    marker=style.marker, linestyle=style.linestyle)
            ax.set_xlabel(f"Preference weight on {objectives[0]}, w_{objectives[0]}")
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
def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Replace ``path`` with ``data`` atomically (temporary file in the same folder, fsync,
    ``os.replace``), as :func:`e2m2.runs.atomic_write_text` does for text."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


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


def _reference_point(run_dirs: Sequence[str]) -> tuple[float, ...]:
    """The one reference point of these runs (read from their ``config.json``)."""
    points = {}
    for run_dir in run_dirs:
        with open(Path(run_dir) / results.CONFIG_FILE, encoding="utf-8") as handle:
            points[run_dir] = tuple(float(x) for x in json.load(handle)["config"]
                                    ["reference_point"])
    distinct = sorted(set(points.values()))
    if len(distinct) != 1:
        raise ValueError(f"the runs use different hypervolume reference points {distinct}; "
                         "their hypervolumes cannot be compared in one figure")
    return distinct[0]


def summary_document(summary: pd.DataFrame, profile: str, reference_point: Sequence[float],
                     n_preferences: int | None = None,
                     sweep_summary: pd.DataFrame | None = None,
                     sweep_preferences: int | None = None) -> str:
    """``summary.md``: a heading, :func:`e2m2.runs.summary_markdown`'s table of the runs'
    last training evaluation and, when every run has one, a second table of the final
    policies' own sweeps (``sweep.csv``, the data of Figure 2)."""
    prefs = f", {n_preferences} preferences" if n_preferences else ""
    text = (f"# Summary: profile `{profile}`\n\n"
            f"Hypervolume reference point {format_point(reference_point)}; "
            f"improvement of {method_style(CANDIDATE).label} over "
            f"{method_style(BASELINE).label}.\n\n"
            f"## Last training evaluation (Figure 1's last point{prefs})\n\n"
            + results.summary_markdown(summary))
    if sweep_summary is not None:
        text += (f"\n## Final policies' sweeps (`sweep.csv`, {sweep_preferences} preferences; "
                 "Figure 2)\n\n" + results.summary_markdown(sweep_summary))
    return text


def sweep_metrics_frame(sweeps: pd.DataFrame, reference_point: Sequence[float]) -> pd.DataFrame:
    """``metrics.csv``-like rows (one per run) scored from the runs' ``sweep.csv`` rows."""
    from e2m2.metrics import sweep_metrics

    rows = []
    for (env_name, method, seed, step), run in sweeps.groupby(["env", "method", "seed", "step"]):
        objectives = _objectives(run)
        scores = sweep_metrics(run[[f"return_{o}" for o in objectives]].to_numpy(),
                               run[[f"w_{o}" for o in objectives]].to_numpy(), reference_point)
        rows.append({"env": env_name, "method": method, "seed": seed, "step": step, **scores,
                     "wall_time_s": float("nan")})
    return pd.DataFrame(rows)


def make_figures(results_dir: str | os.PathLike, profile: str, env: str | None = None,
                 seed: int | None = None) -> dict[str, Path]:
    """Draw Figures 1 and 2 and write the summary table of ``<results_dir>/<profile>/``.

    Reads only the complete runs (those with ``run.json``) under ``<results_dir>/<profile>/``
    and writes, each file atomically:

    - ``figures/figure1_hypervolume.{png,pdf}`` (:func:`figure1_hypervolume`),
    - ``figures/figure2_pareto_fronts.{png,pdf}`` (:func:`figure2_pareto_fronts`, the smallest
      seed that every method has unless ``seed`` is given), from the final policies' sweeps
      (``sweep.csv``) when every run has one, else from their last training evaluation,
    - ``summary.csv`` and ``summary.md`` (:func:`e2m2.runs.summarize` and
      :func:`e2m2.runs.summary_markdown`: final metrics per method, E2M2's relative
      hypervolume improvement over MOMA-TD3 with its bootstrap interval over seeds).

    Args:
        env: the scenario; None when the profile folder holds one only.

    Returns:
        ``{"figure1_png", "figure1_pdf", "figure2_png", "figure2_pdf", "summary_csv",
        "summary_md"}`` -> written path.

    Raises:
        ValueError: no complete run, several envs without ``env``, or runs that cannot be
            compared (different steps or reference points).
    """
    from e2m2.config import PROFILES, ConfigError

    if profile not in PROFILES:
        raise ConfigError(f"profile={profile!r} is not allowed: one of {', '.join(PROFILES)}")
    root = Path(results_dir) / profile
    if not root.is_dir():
        raise ConfigError(f"results_dir={os.fspath(results_dir)!r} is not allowed: {root} does "
                          "not exist (train some runs first, e.g. `make reproduce "
                          f"PROFILE={profile}`)")
    metrics, evaluations = results.load_results(root, complete_only=True)
    if metrics.empty:
        raise ConfigError(f"results_dir={os.fspath(results_dir)!r} is not allowed: {root} "
                          "holds no complete run (no run folder with run.json)")
    metrics = _only(metrics, "env", env, f"runs under {root}")
    evaluations = evaluations[evaluations["env"].isin(metrics["env"].unique())]
    reference_point = _reference_point(sorted(metrics["run_dir"].unique()))
    if seed is None:
        seeds_per_method = [set(rows["seed"]) for _, rows in metrics.groupby("method")]
        shared = set.intersection(*seeds_per_method)
        if not shared:
            raise ValueError(f"no seed was run by every method under {root}; pass seed=...")
        seed = int(min(shared))

    figures_dir = root / FIGURES_DIR
    written: dict[str, Path] = {}
    fig1, _ = figure1_hypervolume(metrics, reference_point)
    for fmt, path in save_figure(fig1, figures_dir / FIGURE1_STEM).items():
        written[f"figure1_{fmt}"] = path
    # Figure 2 shows the final policies' own sweeps (sweep.csv, the paper's 100 preferences)
    # when every run has one; otherwise the last training evaluation
    final = evaluations[evaluations["step"] == evaluations["step"].max()]
    n_preferences = int(final.groupby(["method", "seed"])["pref_index"].nunique().max())
    sweep_files = [Path(d) / results.SWEEP_FILE for d in sorted(metrics["run_dir"].unique())]
    sweeps = None
    if all(f.exists() for f in sweep_files):
        sweeps = pd.concat([pd.read_csv(f) for f in sweep_files], ignore_index=True)
        evaluations = sweeps
    fig2, _ = figure2_pareto_fronts(evaluations, seed=seed, reference_point=reference_point)
    for fmt, path in save_figure(fig2, figures_dir / FIGURE2_STEM).items():
        written[f"figure2_{fmt}"] = path

    summary = results.summarize(metrics.drop(columns="run_dir"), baseline=BASELINE,
                                candidate=CANDIDATE)
    written["summary_csv"] = root / SUMMARY_CSV
    results.atomic_write_text(written["summary_csv"],
                              summary.to_csv(index=False, lineterminator="\n"))
    written["summary_md"] = root / SUMMARY_MD
    sweep_summary, sweep_preferences = None, None
    if sweeps is not None:
        sweep_summary = results.summarize(sweep_metrics_frame(sweeps, reference_point),
                                          baseline=BASELINE, candidate=CANDIDATE)
        sweep_preferences = int(sweeps.groupby(["method", "seed"])["pref_index"].nunique().max())
    results.atomic_write_text(written["summary_md"],
                              summary_document(summary, profile, reference_point,
                                               n_preferences, sweep_summary, sweep_preferences))
    return written


def written_paths_table(written: Mapping[str, Path]) -> pd.DataFrame:
    """The files :func:`make_figures` wrote, with their sizes (for a notebook to show)."""
    return pd.DataFrame([{"file": str(path), "bytes": Path(path).stat().st_size}
                         for path in written.values()])
