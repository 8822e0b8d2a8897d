"""A preference that changes within an episode (notebook 05_preference_shift): the scalarised
reward around each switch against the constant-w baselines, drawn from the per-step frame of
:meth:`e2m2.eval.shift.ShiftResult.step_frame` only; ``(fig, plotted)`` as
:mod:`e2m2.analysis.plots` returns. Never imports torch.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from e2m2.analysis.style import WIDE_WIDTH_IN, paper_style
from e2m2.methods import OKABE_ITO, method_order, method_style


# --- preference shift: w changes within the episode (notebook 05_preference_shift) -----------
def _schedule_text(starts: pd.DataFrame, ramps: pd.DataFrame, weights: Sequence[str]) -> str:
    """``(0.9, 0.1) from step 0, (0.1, 0.9) from 500-700``: each segment's preference and
    where it takes over (a ramp's steps), from the first row of each segment."""
    parts = []
    for _, start in starts.iterrows():
        w = ", ".join(f"{start[c]:g}" for c in weights)
        ramp = ramps[ramps["segment"] == start["segment"]]
        when = (f"{int(start['step'])}-{int(ramp['step'].max()) + 1}" if not ramp.empty
                else f"{int(start['step'])}")
        parts.append(f"({w}) from {'step ' if not parts else ''}{when}")
    return ", ".join(parts)


def plot_preference_shift(steps: pd.DataFrame, window: int = 20) -> tuple[Figure, pd.DataFrame]:
    """Per-step scalarised reward of the shift episodes against their constant-w baselines,
    one panel per method, with the switches marked (:mod:`e2m2.eval.shift`).

    The solid line is the shift episodes' ``w(t) . r_t``; the dashed one the baseline that ran
    with the preference of the segment in force from the start (``w_k . r_t``); both are
    trailing moving averages over ``window`` steps (fewer at the start) of the means over
    episodes, restarted at every switch so that one segment's rewards do not blur into the
    next. Vertical lines mark the switches (shaded: a ramp); a line that stops is an episode
    that ended (fell).

    Args:
        steps: :meth:`e2m2.eval.shift.ShiftResult.step_frame` rows with a ``method`` column,
            stacked over methods (``env`` optional): method, step, segment, ramping,
            ``w_<objective>``..., shift_utility, baseline_utility.
        window: steps of the moving average (1: the per-step rewards themselves).

    Returns:
        ``(fig, plotted)``: method, step, segment, shift_average, baseline_average.
    """
    if steps.empty:
        raise ValueError("no preference-shift steps to plot")
    if not (isinstance(window, int) and not isinstance(window, bool) and window >= 1):
        raise ValueError(f"window={window!r} is not allowed: an integer >= 1")
    weights = [c for c in steps.columns if c.startswith("w_")]
    order = method_order(steps["method"].unique().tolist())
    drawn = []
    for method in order:
        rows = steps[steps["method"] == method].sort_values("step")
        by_segment = rows.groupby("segment", sort=True)
        averages = {}
        for name, column in (("shift_average", "shift_utility"),
                             ("baseline_average", "baseline_utility")):
            mean = by_segment[column].transform(
                lambda s: s.rolling(window, min_periods=1).mean())
            averages[name] = mean.where(rows[column].notna()).to_numpy()  # none past an end
        drawn.append(pd.DataFrame({"method": method, "step": rows["step"].to_numpy(),
                                   "segment": rows["segment"].to_numpy(), **averages}))
    plotted = pd.concat(drawn, ignore_index=True)
    first = steps[steps["method"] == order[0]].sort_values("step")
    # each segment's first step, and its own w (a ramp's first step still has the old one)
    starts = first.groupby("segment", sort=True).agg(
        step=("step", "min"), **{c: (c, "last") for c in weights}).reset_index()
    ramps = first[first["ramping"].astype(bool)]
    env = f"{steps['env'].iloc[0]}: " if "env" in steps and steps["env"].nunique() == 1 else ""
    with paper_style():
        fig = Figure(figsize=(WIDE_WIDTH_IN, 2.6), layout="constrained")
        axes = np.atleast_1d(fig.subplots(1, len(order), sharex=True, sharey=True)).ravel()
        axes[0].set_xlim(0, int(steps["step"].max()) + 1)
        for ax, method in zip(axes, order, strict=True):
            style = method_style(method)
            rows = plotted[plotted["method"] == method]
            for k, segment in rows.groupby("segment", sort=True):
                ax.plot(segment["step"], segment["shift_average"], color=style.colour,
                        linestyle="-", label="preference shift" if k == 0 else None)
                ax.plot(segment["step"], segment["baseline_average"], color=OKABE_ITO["black"],
                        linestyle="--", linewidth=1.0,
                        label="baseline (segment's w from the start)" if k == 0 else None)
            for step in starts["step"][starts["step"] > 0]:
                ax.axvline(step, color="#777777", linestyle=":", linewidth=1.0)
            if not ramps.empty:
                for _, ramp in ramps.groupby("segment"):
                    ax.axvspan(ramp["step"].min(), ramp["step"].max() + 1, color="#777777",
                               alpha=0.15, linewidth=0)
            ax.set_title(style.label)
            ax.set_xlabel("Step of the episode")
            ax.legend(loc="best", fontsize="small")
        axes[0].set_ylabel(f"Scalarised reward w·r ({window}-step mean)")
        fig.suptitle(f"{env}preference shift against constant-w baselines\n"
                     f"w = {_schedule_text(starts, ramps, weights)}")
    return fig, plotted
