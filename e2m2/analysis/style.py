"""How every figure looks: palette, matplotlib settings, sizes, axis labels and formatters.

Method labels, colours, markers and line styles are those of :mod:`e2m2.methods`
(:func:`e2m2.methods.method_style`, from the Okabe-Ito colour-blind-safe palette); this module
adds what is not a method's: the experts' colours, the paper's font sizes, the figure sizes
(Figures 1 and 2 fit one column of a two-column paper) and the tick and label formats.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence
from typing import Any

import matplotlib as mpl
from matplotlib.ticker import FuncFormatter, ScalarFormatter

from e2m2.methods import OKABE_ITO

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
    "speed": "Speed return",
    "efficiency": "Efficiency return (−control cost)",
    "height": "Height return (10 x rise − control cost + survival)",
    "forward": "Forward return (x velocity − control cost)",
    "backward": "Backward return (−x velocity − control cost)",
}
"""Axis labels of the known objectives (undiscounted episode returns); others get
``"<Name> return"``."""
SPEED_TERMS = {
    "Ant": "forward + survival", "Walker2d": "forward + survival",
    "Hopper": "forward − control cost + survival", "HalfCheetah": "forward velocity",
}
"""What ``speed`` sums on each robot (the scenario registry's objectives; this module cannot
import the registry): the part of an env name before its first ``-``."""


@contextlib.contextmanager
def paper_style() -> Iterator[None]:
    """Apply :data:`PAPER_RC` while figures are built (matplotlib reads most settings then)."""
    with mpl.rc_context(PAPER_RC):
        yield


def objective_axis_label(name: str, env: str | None = None) -> str:
    """The axis label of objective ``name`` of scenario ``env`` (its return, with what it
    measures: ``speed`` sums other terms on each robot)."""
    label = OBJECTIVE_AXIS_LABELS.get(name, f"{name.capitalize()} return")
    terms = SPEED_TERMS.get(str(env).split("-")[0]) if name == "speed" and env else None
    return f"{label} ({terms})" if terms else label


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


def steps_axis(ax) -> None:
    """The x-axis of environment steps, ticks as :func:`format_steps` writes them."""
    ax.xaxis.set_major_formatter(FuncFormatter(format_steps))
    ax.set_xlabel("Environment steps")


def sci_axis(ax) -> None:
    """Large y values as ``x 10^6`` above the axis rather than long tick labels."""
    formatter = ScalarFormatter(useMathText=True)
    formatter.set_powerlimits((-3, 4))
    ax.yaxis.set_major_formatter(formatter)
