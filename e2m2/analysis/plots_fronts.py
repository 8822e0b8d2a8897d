"""Figure 2's companion: the final Pareto fronts of every seed, one panel per seed.

The paper shows one seed's fronts (Figure 2); with a handful of seeds the choice of the seed
can make either method look better, so every set also draws each seed's fronts of every
method side by side (:func:`figure2_all_seeds`). Never imports torch.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import pandas as pd
from matplotlib.figure import Figure

from e2m2.analysis.plots import _common_final_step, _draw_front, _objectives, front_points
from e2m2.analysis.style import (
    COLUMN_HEIGHT_IN,
    WIDE_WIDTH_IN,
    format_steps,
    objective_axis_label,
    paper_style,
)
from e2m2.methods import method_order, method_style

PANELS_PER_ROW = 3
"""Seeds per row of :func:`figure2_all_seeds`."""


def figure2_all_seeds(evaluations: pd.DataFrame, env: str) -> Figure:
    """Every seed's final fronts, one panel per seed with every method that ran it (the
    last step every method evaluated; ``evaluations.csv`` or ``sweep.csv`` rows), on shared
    axes so that panels compare."""
    frame = evaluations[evaluations["env"] == env]
    objectives = _objectives(frame)
    step = _common_final_step(frame)
    frame = frame[frame["step"] == step]
    seeds = sorted(frame["seed"].unique().tolist())
    methods = method_order(frame["method"].unique().tolist())
    rows = math.ceil(len(seeds) / PANELS_PER_ROW)
    columns = min(len(seeds), PANELS_PER_ROW)
    with paper_style():
        fig = Figure(figsize=(WIDE_WIDTH_IN, 0.85 * COLUMN_HEIGHT_IN * rows + 0.6),
                     layout="constrained")
        axes = fig.subplots(rows, columns, sharex=True, sharey=True, squeeze=False)
        for index, seed in enumerate(seeds):
            ax = axes[index // columns][index % columns]
            for method in methods:
                run = frame[(frame["method"] == method) & (frame["seed"] == seed)]
                if run.empty:
                    continue
                points = front_points(run, objectives)
                _draw_front(ax, points, objectives, method_style(method),
                            method_style(method).label)
            ax.set_title(f"seed {seed}")
            if index % columns == 0:
                ax.set_ylabel(objective_axis_label(objectives[1], env))
            if index // columns == rows - 1:
                ax.set_xlabel(objective_axis_label(objectives[0], env))
        for index in range(len(seeds), rows * columns):
            axes[index // columns][index % columns].set_visible(False)
        handles, labels = axes[0][0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="outside lower center", ncol=len(labels),
                   frameon=False)
        fig.suptitle(f"{env}: final Pareto fronts of every seed, {format_steps(step)} steps")
    return fig


def figure2_seed_text(seed: int, seeds: Sequence[int], by_rule: bool = True,
                      ranks: Mapping[str, tuple[int, int]] | None = None) -> str:
    """Why Figure 2 shows ``seed``: the rule of :func:`e2m2.analysis.report.make_figures`
    (``by_rule``), else the caller's choice; ``ranks``: per method label, the seed's rank by
    its front's hypervolume among the method's seeds (1 = highest) and their number."""
    why = ("the smallest seed every method ran (a rule fixed before the results, so the seed "
           "is not picked for its look)" if by_rule else "the seed asked for (seed=...)")
    where = ""
    if ranks:
        where = (" Its front's hypervolume ranks " + ", ".join(
            f"{rank} of {count} for {label}" for label, (rank, count) in ranks.items())
                 + " (1 = the highest).")
    return (f"Figure 2 shows seed {seed}: {why}.{where} "
            f"`figures/{ALL_SEEDS_STEM}.png` shows all {len(seeds)} seeds' fronts.")


ALL_SEEDS_STEM = "figure2_pareto_fronts_all_seeds"
"""File name (without ``.png`` / ``.pdf``) of :func:`figure2_all_seeds`."""
