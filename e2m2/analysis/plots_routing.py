"""What E2M2's router learned (notebook 04_routing), drawn from the routing tables only.

:func:`plot_routing_weights` (each agent's alpha_i(w) along the simplex, seeds as rows),
:func:`plot_routing_training` (router entropy and sorted expert utilisation over training) and
:func:`plot_expert_ablations` (the hypervolume change of every ablation), each returning
``(fig, plotted)`` as :mod:`e2m2.analysis.plots` does. Never imports torch.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from e2m2.analysis.style import EXPERT_COLOURS, WIDE_WIDTH_IN, paper_style, steps_axis
from e2m2.methods import OKABE_ITO


# --- routing: what E2M2's router learned (notebook 04_routing) --------------------------------
def _routing_rows(frame: pd.DataFrame) -> list[tuple[str, pd.DataFrame]]:
    """``(label, rows)`` per run of a stacked routing frame (``seed 0``, ...; one unnamed run
    when it has no run columns)."""
    from e2m2.runs import RUN_KEY

    runs = [c for c in RUN_KEY if c in frame.columns and frame[c].nunique() > 1] or [
        c for c in ("seed",) if c in frame.columns]
    if not runs:
        return [("", frame)]
    out = []
    for key, rows in frame.groupby(runs, sort=True):
        values = key if isinstance(key, tuple) else (key,)
        out.append((", ".join(f"{c} {v}" for c, v in zip(runs, values, strict=True)), rows))
    return out


def _routing_env(frame: pd.DataFrame, env: str | None) -> str | None:
    if env is None and "env" in frame.columns and frame["env"].nunique() == 1:
        return str(frame["env"].iloc[0])
    return env


def plot_routing_weights(weights: pd.DataFrame, env: str | None = None
                         ) -> tuple[Figure, pd.DataFrame]:
    """Each agent's router weights ``alpha_i(w)`` along the simplex: one panel per (run,
    agent), agents side by side, runs (seeds) as rows; one line per expert.

    Seeds are small multiples, never averaged: expert m of one seed has nothing to do with
    expert m of another (:mod:`e2m2.analysis.routing`).

    Args:
        weights: :func:`e2m2.eval.routing.router_weights` rows (``pref_index``,
            ``w_<objective>``..., agent, expert, alpha), stacked over runs with a ``seed``
            column (or other run columns) when there are several.
        env: names the agents (:data:`e2m2.analysis.routing.AGENT_LABELS`); default the
            frame's ``env`` column.

    Returns:
        ``(fig, plotted)``: the rows drawn (run, agent, expert, ``w_<objective 0>``, alpha),
        sorted.
    """
    from e2m2.analysis.routing import agent_label, weight_columns

    if weights.empty:
        raise ValueError("no router weights to plot")
    env = _routing_env(weights, env)
    first = weight_columns(weights)[0]
    runs = _routing_rows(weights)
    n_agents = int(weights["agent"].max()) + 1
    n_experts = int(weights["expert"].max()) + 1
    drawn = []
    with paper_style():
        fig = Figure(figsize=(WIDE_WIDTH_IN, 0.4 + 2.0 * len(runs)), layout="constrained")
        axes = fig.subplots(len(runs), n_agents, squeeze=False, sharex=True, sharey=True)
        for r, (label, rows) in enumerate(runs):
            for agent in range(n_agents):
                ax = axes[r, agent]
                for expert in range(n_experts):
                    line = rows[(rows["agent"] == agent) & (rows["expert"] == expert)]
                    line = line.sort_values(first, kind="stable")
                    ax.plot(line[first], line["alpha"], label=f"expert {expert}",
                            color=EXPERT_COLOURS[expert % len(EXPERT_COLOURS)])
                    drawn.append(line)
                ax.set_ylim(0.0, 1.0)
                ax.set_title(", ".join(x for x in (label, agent_label(env, agent)) if x))
                if agent == 0:
                    ax.set_ylabel("Router weight α")
                if r == len(runs) - 1:
                    ax.set_xlabel(f"Preference weight on {first[2:]}, {first}")
        handles, labels = axes[0, 0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="outside lower center", ncols=min(n_experts, 8))
        fig.suptitle(f"{env + ': ' if env else ''}router weights α_i(w) along the simplex")
    return fig, pd.concat(drawn, ignore_index=True)


def plot_routing_training(curves: pd.DataFrame, env: str | None = None
                          ) -> tuple[Figure, pd.DataFrame]:
    """Router entropy (top row) and sorted expert utilisation (bottom row) over training, one
    column per agent: mean over seeds, ± SEM bands where there are several.

    Args:
        curves: :func:`e2m2.analysis.routing.routing_training_curves`' table.
        env: names the agents.

    Returns:
        ``(fig, plotted)``: the ``router_entropy`` and ``expert_utilisation_sorted`` rows
        drawn.
    """
    from e2m2.analysis.routing import agent_label

    shown = curves[curves["name"].isin(["router_entropy", "expert_utilisation_sorted"])]
    if shown.empty:
        raise ValueError("no router statistics to plot: the training logs hold no "
                         "router_entropy / expert_utilisation (a method without experts?)")
    n_agents = int(shown["agent"].max()) + 1
    usage = shown[shown["name"] == "expert_utilisation_sorted"]
    n_experts = int(usage["expert"].max()) + 1 if len(usage) else 0
    seeds = int(shown["n_seeds"].max())
    with paper_style():
        fig = Figure(figsize=(WIDE_WIDTH_IN, 4.4), layout="constrained")
        axes = fig.subplots(2, n_agents, squeeze=False, sharex=True, sharey="row")
        for agent in range(n_agents):
            ax = axes[0, agent]
            rows = shown[(shown["name"] == "router_entropy") & (shown["agent"] == agent)]
            ax.plot(rows["step"], rows["mean"], color=OKABE_ITO["vermillion"],
                    label="mean over seeds")
            band = rows["sem"].notna().to_numpy()
            if band.any():
                ax.fill_between(rows["step"][band], (rows["mean"] - rows["sem"])[band],
                                (rows["mean"] + rows["sem"])[band],
                                color=OKABE_ITO["vermillion"], alpha=0.2, linewidth=0)
            if n_experts > 1:
                ax.axhline(math.log(n_experts), color=OKABE_ITO["black"], linestyle=":",
                           linewidth=0.8, label=f"uniform (log {n_experts})")
            ax.set_title(f"Router entropy, {agent_label(env, agent)}")
            ax.set_ylabel("Entropy of α (nats)" if agent == 0 else "")
            ax.set_ylim(0.0, 1.05 * max(math.log(max(n_experts, 2)), float(rows["mean"].max())))
            ax.legend(loc="lower left")
            ax = axes[1, agent]
            for rank in range(n_experts):
                rows = usage[(usage["agent"] == agent) & (usage["expert"] == rank)]
                colour = EXPERT_COLOURS[rank % len(EXPERT_COLOURS)]
                ax.plot(rows["step"], rows["mean"], color=colour,
                        label="most used" if rank == 0 else f"rank {rank}")
                band = rows["sem"].notna().to_numpy()
                if band.any():
                    ax.fill_between(rows["step"][band], (rows["mean"] - rows["sem"])[band],
                                    (rows["mean"] + rows["sem"])[band], color=colour,
                                    alpha=0.2, linewidth=0)
            ax.set_title(f"Expert utilisation by rank, {agent_label(env, agent)}")
            ax.set_ylabel("Mean router weight α" if agent == 0 else "")
            ax.set_ylim(0.0, 1.0)
            steps_axis(ax)
            if n_experts:
                ax.legend(loc="upper right", ncols=2)
        fig.suptitle(f"{env + ': ' if env else ''}routing over training (mean over {seeds} "
                     f"seed{'s' if seeds != 1 else ''})")
    return fig, shown.reset_index(drop=True)


def plot_expert_ablations(ablations: pd.DataFrame, env: str | None = None
                          ) -> tuple[Figure, pd.DataFrame]:
    """Hypervolume change of every expert ablation, as heat maps: one per kind (``only`` m,
    ``without`` m), a row per (run, agent) and a column per expert, each cell the change
    relative to the unablated policy's hypervolume (%), written in the cell.

    Args:
        ablations: :func:`e2m2.eval.routing.expert_ablations` rows, stacked over runs with a
            ``seed`` column when there are several (each run's own ``none`` is its base).
        env: names the agents.

    Returns:
        ``(fig, plotted)``: run label, ablation, agent, expert, hv_change, hv_change_rel and
        ``value`` (what the cell shows: the relative change in %, or the absolute change
        where the base hypervolume is 0).
    """
    from matplotlib.colors import TwoSlopeNorm

    from e2m2.analysis.routing import agent_label

    varied = ablations[ablations["ablation"] != "none"]
    if varied.empty:
        raise ValueError("no ablations to plot")
    env = _routing_env(ablations, env)
    kinds = [k for k in ("only", "without") if k in set(varied["ablation"])]
    n_experts = int(varied["expert"].max()) + 1
    relative = bool(varied["hv_change_rel"].notna().all())
    records = []
    for label, rows in _routing_rows(varied):
        for agent in sorted(rows["agent"].dropna().astype(int).unique()):
            row_label = ", ".join(x for x in (label, agent_label(env, agent)) if x)
            for kind in kinds:
                for expert in range(n_experts):
                    cell = rows[(rows["agent"] == agent) & (rows["expert"] == expert)
                                & (rows["ablation"] == kind)]
                    if cell.empty:
                        continue
                    change, rel = float(cell["hv_change"].iloc[0]), float(
                        cell["hv_change_rel"].iloc[0])
                    records.append({"run": row_label, "ablation": kind, "agent": agent,
                                    "expert": expert, "hv_change": change,
                                    "hv_change_rel": rel,
                                    "value": 100.0 * rel if relative else change})
    plotted = pd.DataFrame(records)
    row_labels = list(dict.fromkeys(plotted["run"]))
    limit = float(np.nanmax(np.abs(plotted["value"]))) or 1.0
    norm = TwoSlopeNorm(vcenter=0.0, vmin=-limit, vmax=limit)
    with paper_style():
        fig = Figure(figsize=(WIDE_WIDTH_IN, 1.2 + 0.45 * len(row_labels)),
                     layout="constrained")
        axes = fig.subplots(1, len(kinds), squeeze=False, sharey=True).ravel()
        image = None
        for ax, kind in zip(axes, kinds, strict=True):
            grid = np.full((len(row_labels), n_experts), np.nan)
            for rec in plotted[plotted["ablation"] == kind].itertuples():
                grid[row_labels.index(rec.run), rec.expert] = rec.value
            image = ax.imshow(grid, cmap="RdBu", norm=norm, aspect="auto")
            for (r, m), value in np.ndenumerate(grid):
                if np.isfinite(value):
                    text = f"{value:+.0f}%" if relative else f"{value:+.3g}"
                    text = "0%" if text in ("+0%", "-0%") else text
                    ax.text(m, r, text, ha="center", va="center", fontsize=6.5,
                            color="white" if abs(value) > 0.6 * limit else "black")
            ax.set_xticks(range(n_experts), [f"expert {m}" for m in range(n_experts)])
            ax.set_yticks(range(len(row_labels)), row_labels)
            ax.grid(False)
            ax.set_title({"only": "only expert m (one-hot α)",
                          "without": "without expert m (renormalised α)"}[kind])
        fig.colorbar(image, ax=list(axes), label="Hypervolume change (%)" if relative
                     else "Hypervolume change", shrink=0.9)
        fig.suptitle(f"{env + ': ' if env else ''}expert ablations, hypervolume change vs the "
                     "unablated policy")
    return fig, plotted
