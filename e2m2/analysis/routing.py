"""What an E2M2 router learned, from tables alone: training curves and a collapse diagnostic.

Inputs are the long-form frames of the run folders (``train_log.csv``) and of
:func:`e2m2.eval.routing.router_weights` (``pref_index, w_<objective>..., agent, expert,
alpha``), each optionally with run columns (``env``, ``method``, ``seed``) when several runs are
stacked. Pure pandas / numpy: no torch, no MuJoCo.

Experts are *not* identifiable across seeds: expert 0 of seed 0 and expert 0 of seed 1 share
nothing but an index (each run's experts start from their own random draw and specialise in
whatever order training makes them). So everything per expert here is per run; what is
averaged over seeds is invariant to relabelling the experts (router entropy, and expert
utilisation sorted by rank).

The collapse diagnostic (:func:`collapse_diagnostic`) flags the two ways a mixture of experts
degenerates:

- a **dead expert**: its weight never exceeds :data:`DEAD_THRESHOLD` anywhere on the simplex,
  so it contributes at most that share to any action (with 4 experts the uniform blend gives
  each 0.25; 0.05 is a fifth of that);
- a **frozen agent**: its blend barely moves with the preference, i.e. the largest
  total-variation distance ``TV(alpha(w), alpha(w')) = 0.5 * sum_m |alpha_m(w) - alpha_m(w')|``
  over all pairs of grid points stays below :data:`FROZEN_THRESHOLD` (less than 10% of the
  blend's mass moves between any two preferences): the router then routes nothing, and the
  agent is one fixed mixture, a single-head actor in disguise.

The dominant expert per preference (:func:`dominant_experts`) and its runs along the simplex
(:func:`dominant_segments`) show specialisation into modes: an agent whose dominant expert
changes along ``w`` uses different experts for different trade-offs.

How much the blend moves with ``w`` means something only against a router that learned
nothing: an untrained router ``softmax(W w + b)`` already blends differently at different
preferences (with 4 experts, 2 objectives and 101 preferences its ``tv_max`` has median ~0.19).
:func:`untrained_tv_max` simulates that reference from the router's initial distribution
(:data:`ROUTER_INIT`), so that a trained router's movement can be tested against it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import pandas as pd

from e2m2.runs import RUN_KEY

DEAD_THRESHOLD = 0.05
"""An expert whose router weight never exceeds this anywhere on the simplex is dead."""
FROZEN_THRESHOLD = 0.1
"""An agent whose blend moves by less than this total-variation distance between any two
preferences is frozen (its router ignores w)."""

ROUTER_INIT = "U(-1/sqrt(d), 1/sqrt(d))"
"""The distribution of every initial router weight and bias, ``d`` the number of objectives
(``torch.nn.Linear``'s default, which E2M2's router is drawn from; the tests check it
against the network)."""
N_UNTRAINED_ROUTERS = 2_000
"""Untrained routers (each agent's drawn independently) :func:`untrained_tv_max` simulates."""

ROUTING_STATISTICS = ("router_entropy", "expert_utilisation")
"""The per-agent statistics of ``train_log.csv`` these curves read."""

AGENT_LABELS = {
    "Ant-2x4": ("front legs", "back legs"),
    "Ant-4x2": ("front left leg", "front right leg", "back left leg", "back right leg"),
    "HalfCheetah-2x3": ("back leg", "front leg"),
    "HalfCheetah-2x3-FwdBwd": ("back leg", "front leg"),
    "HalfCheetah-6x1": ("back thigh", "back shin", "back foot", "front thigh", "front shin",
                        "front foot"),
}
"""What each agent controls, from MaMuJoCo's partitions (agent i is partition i: Ant 2x4 is
(hip1, ankle1, hip2, ankle2) = the front legs, then the back legs; HalfCheetah 2x3 is
(bthigh, bshin, bfoot), then the front leg)."""


def agent_label(env: str | None, agent: int) -> str:
    """``agent 0 (front legs)`` where the scenario's partition is known, else ``agent 0``."""
    names = AGENT_LABELS.get(str(env), ())
    return f"agent {agent} ({names[agent]})" if agent < len(names) else f"agent {agent}"


def _run_columns(frame: pd.DataFrame) -> list[str]:
    """The run columns (:data:`e2m2.runs.RUN_KEY`) a stacked frame carries."""
    return [c for c in RUN_KEY if c in frame.columns]


def _require(frame: pd.DataFrame, columns: Sequence[str], what: str) -> None:
    missing = [c for c in columns if c not in frame.columns]
    if missing:
        raise ValueError(f"{what} lack column(s) {missing}; got {list(frame.columns)}")


def weight_columns(weights: pd.DataFrame) -> list[str]:
    """The ``w_<objective>`` columns of a router-weights frame, in order (at least one)."""
    columns = [c for c in weights.columns if c.startswith("w_")]
    if not columns:
        raise ValueError(f"router weights need w_<objective> columns; got "
                         f"{list(weights.columns)}")
    return columns


# --- training curves --------------------------------------------------------------------------
CURVE_COLUMNS = ("name", "agent", "expert", "step", "mean", "sem", "n_seeds")
"""Columns of :func:`routing_training_curves`."""


def routing_training_curves(train_logs: pd.DataFrame) -> pd.DataFrame:
    """Router entropy and expert utilisation over training, per agent, mean over seeds.

    Args:
        train_logs: long-form ``train_log.csv`` rows (step, name, agent, expert, value) of one
            or several runs, told apart by their run columns (``seed``, ...) when stacked.

    Returns:
        :data:`CURVE_COLUMNS`, one row per (name, agent, expert, step), where name is

        - ``router_entropy`` (expert empty): the entropy of the agent's blend, nats;
        - ``expert_utilisation``: the mean router weight of expert ``expert`` (per expert
          index; across seeds that index is arbitrary, see the module docstring);
        - ``expert_utilisation_sorted``: the same weights sorted per run and step, ``expert``
          the rank (0 = the most used at that step): a relabelling-invariant view of how
          concentrated the agent's use of its experts is, fit to average over seeds.

        ``mean`` and ``sem`` (NaN with one seed) are over the runs that logged that step
        (``n_seeds``).
    """
    _require(train_logs, ("step", "name", "agent", "expert", "value"), "train logs")
    runs = _run_columns(train_logs)
    rows = train_logs[train_logs["name"].isin(ROUTING_STATISTICS) & train_logs["value"].notna()]
    rows = rows.assign(agent=rows["agent"].astype("Int64"), expert=rows["expert"].astype(
        "Int64"))
    usage = rows[rows["name"] == "expert_utilisation"]
    if not usage.empty:
        ranked = usage.sort_values([*runs, "step", "agent", "value"],
                                   ascending=[True] * (len(runs) + 2) + [False], kind="stable")
        ranked = ranked.assign(name="expert_utilisation_sorted", expert=ranked.groupby(
            [*runs, "step", "agent"]).cumcount().astype("Int64"))
        rows = pd.concat([rows, ranked], ignore_index=True)
    if rows.empty:
        return pd.DataFrame(columns=list(CURVE_COLUMNS))
    keys = ["name", "agent", "expert", "step"]
    grouped = rows.groupby(keys, dropna=False, sort=True)["value"]
    out = grouped.agg(mean="mean", sem="sem", n_seeds="count").reset_index()
    out.loc[out["n_seeds"] < 2, "sem"] = np.nan
    return out[list(CURVE_COLUMNS)]


# --- collapse diagnostic ----------------------------------------------------------------------
class RoutingDiagnostic(NamedTuple):
    """:func:`collapse_diagnostic`'s tables (every one keyed by the run columns, if any)."""

    experts: pd.DataFrame
    """Per (run, agent, expert): ``min_alpha``, ``mean_alpha``, ``max_alpha`` over the grid,
    ``dominant_share`` (fraction of the grid where it is the largest weight) and ``dead``."""
    agents: pd.DataFrame
    """Per (run, agent): ``tv_ends`` (TV distance of alpha between the grid's two ends),
    ``tv_max`` (largest over all pairs of grid points, >= tv_ends), ``frozen``, ``n_dead``,
    ``n_modes`` (distinct dominant experts along the grid) and ``modes`` (their order
    along w_0, e.g. ``"2 > 0"``)."""
    dominant: pd.DataFrame
    """:func:`dominant_experts`."""
    segments: pd.DataFrame
    """:func:`dominant_segments`."""
    ends: pd.DataFrame
    """:func:`router_ends`."""
    dead_threshold: float
    frozen_threshold: float


def _alpha_cube(weights: pd.DataFrame) -> tuple[list, np.ndarray, np.ndarray]:
    """``(run keys, w [n, d], alpha [runs, n, A, M])`` of a router-weights frame (every run on
    the same grid)."""
    _require(weights, ("pref_index", "agent", "expert", "alpha"), "router weights")
    runs = _run_columns(weights)
    w_cols = weight_columns(weights)
    keys = [()] if not runs else list(weights[runs].drop_duplicates().itertuples(
        index=False, name=None))
    grid = weights.drop_duplicates("pref_index").sort_values("pref_index")[w_cols].to_numpy(
        dtype=np.float64)
    n_agents = int(weights["agent"].max()) + 1
    n_experts = int(weights["expert"].max()) + 1
    cube = np.full((len(keys), len(grid), n_agents, n_experts), np.nan)
    for k, key in enumerate(keys):
        rows = weights
        for column, value in zip(runs, key, strict=True):
            rows = rows[rows[column] == value]
        cube[k, rows["pref_index"].to_numpy(int), rows["agent"].to_numpy(int),
             rows["expert"].to_numpy(int)] = rows["alpha"].to_numpy(dtype=np.float64)
    if np.isnan(cube).any():
        raise ValueError("router weights are incomplete: every run needs every (pref_index, "
                         "agent, expert) of one common grid")
    return keys, grid, cube


def dominant_experts(weights: pd.DataFrame) -> pd.DataFrame:
    """Which expert has the largest weight at each preference, per run and agent.

    Returns:
        Run columns, ``agent``, ``pref_index``, the ``w_<objective>`` columns,
        ``dominant_expert`` (ties: the lower index), ``alpha`` (its weight) and ``margin``
        (its lead over the second largest; 1 with a single expert).
    """
    keys, grid, cube = _alpha_cube(weights)
    runs, w_cols = _run_columns(weights), weight_columns(weights)
    order = np.sort(cube, axis=-1)
    top = order[..., -1]
    second = order[..., -2] if cube.shape[-1] > 1 else np.zeros_like(top)
    best = cube.argmax(axis=-1)  # [runs, n, A]
    frames = []
    for k, key in enumerate(keys):
        for agent in range(cube.shape[2]):
            frame = pd.DataFrame({c: v for c, v in zip(runs, key, strict=True)},
                                 index=range(len(grid)))
            frame["agent"] = agent
            frame["pref_index"] = np.arange(len(grid))
            for j, column in enumerate(w_cols):
                frame[column] = grid[:, j]
            frame["dominant_expert"] = best[k, :, agent]
            frame["alpha"] = top[k, :, agent]
            frame["margin"] = top[k, :, agent] - second[k, :, agent]
            frames.append(frame)
    return pd.concat(frames, ignore_index=True)


def dominant_segments(dominant: pd.DataFrame) -> pd.DataFrame:
    """The runs of one dominant expert along the grid (w_0 ascending), per run and agent.

    Returns:
        Run columns, ``agent``, ``segment`` (0, 1, ... along w_0), ``dominant_expert``,
        ``w_start`` and ``w_end`` (the first and last ``w_<objective 0>`` of the segment),
        ``points`` and ``mean_alpha`` (the dominant expert's mean weight over it).
    """
    runs = _run_columns(dominant)
    first = weight_columns(dominant)[0]
    frames = []
    for key, rows in dominant.groupby([*runs, "agent"], sort=True):
        rows = rows.sort_values(first, kind="stable")
        expert = rows["dominant_expert"].to_numpy()
        segment = np.concatenate(([0], np.cumsum(expert[1:] != expert[:-1])))
        grouped = rows.assign(segment=segment).groupby("segment", sort=True)
        frame = grouped.agg(dominant_expert=("dominant_expert", "first"),
                            w_start=(first, "min"), w_end=(first, "max"),
                            points=("alpha", "size"), mean_alpha=("alpha", "mean"))
        frame = frame.reset_index()
        values = key if isinstance(key, tuple) else (key,)
        for column, value in zip([*runs, "agent"], values, strict=True):
            frame.insert(0, column, value)
        frames.append(frame)
    columns = [*runs, "agent", "segment", "dominant_expert", "w_start", "w_end", "points",
               "mean_alpha"]
    return pd.concat(frames, ignore_index=True)[columns] if frames else pd.DataFrame(
        columns=columns)


def router_ends(weights: pd.DataFrame) -> pd.DataFrame:
    """The blends at the two ends of the grid (its first and last ``pref_index``), wide.

    Returns:
        Run columns, ``agent``, the ``w_<objective>`` columns of the end, ``alpha_<m>`` for
        each expert, and ``dominant_expert``; two rows per (run, agent).
    """
    keys, grid, cube = _alpha_cube(weights)
    runs, w_cols = _run_columns(weights), weight_columns(weights)
    rows = []
    for k, key in enumerate(keys):
        for agent in range(cube.shape[2]):
            for point in (0, len(grid) - 1):
                alpha = cube[k, point, agent]
                row = {**dict(zip(runs, key, strict=True)), "agent": agent}
                row.update(dict(zip(w_cols, grid[point], strict=True)))
                row.update({f"alpha_{m}": float(a) for m, a in enumerate(alpha)})
                row["dominant_expert"] = int(alpha.argmax())
                rows.append(row)
    return pd.DataFrame(rows)


def _pairwise_tv(alpha: np.ndarray) -> np.ndarray:
    """``TV(alpha(w_i), alpha(w_j))`` for every pair of grid points: ``alpha [..., n, M]`` ->
    ``[..., n, n]``."""
    return 0.5 * np.abs(alpha[..., :, None, :] - alpha[..., None, :, :]).sum(axis=-1)


def untrained_tv_max(grid: np.ndarray, n_experts: int, n_agents: int = 1,
                     n_routers: int = N_UNTRAINED_ROUTERS, seed: int = 0) -> np.ndarray:
    """The largest TV distance between the blends of two grid points (``tv_max`` of
    :func:`collapse_diagnostic`) of ``n_routers`` untrained routers on ``grid [n, d]``, each
    the mean over ``n_agents`` agents' independently drawn routers (as a seed's agents are
    averaged by :func:`e2m2.analysis.claims.claim_specialisation`); weights and biases drawn
    from :data:`ROUTER_INIT` with a generator seeded by ``seed``."""
    grid = np.asarray(grid, dtype=np.float64)
    if grid.ndim != 2 or grid.shape[0] < 2 or n_experts < 1 or n_agents < 1 or n_routers < 1:
        raise ValueError(f"an untrained router needs a grid of at least 2 preferences, experts "
                         f"and agents; got a grid of shape {grid.shape}, n_experts={n_experts}"
                         f", n_agents={n_agents}, n_routers={n_routers}")
    bound = 1.0 / math.sqrt(grid.shape[1])
    rng = np.random.default_rng(seed)
    weight = rng.uniform(-bound, bound, (n_routers, n_agents, grid.shape[1], n_experts))
    bias = rng.uniform(-bound, bound, (n_routers, n_agents, 1, n_experts))
    out = np.empty(n_routers)
    chunk = max(1, 2_000_000 // (grid.shape[0] ** 2 * n_experts * n_agents))
    for start in range(0, n_routers, chunk):
        logits = grid @ weight[start:start + chunk] + bias[start:start + chunk]
        alpha = np.exp(logits - logits.max(axis=-1, keepdims=True))
        alpha /= alpha.sum(axis=-1, keepdims=True)
        out[start:start + chunk] = _pairwise_tv(alpha).max(axis=(-1, -2)).mean(axis=-1)
    return out


def router_grid(weights: pd.DataFrame) -> np.ndarray:
    """The preference grid ``[n, d]`` of a router-weights frame (every run on the same
    grid)."""
    return _alpha_cube(weights)[1]


def collapse_diagnostic(weights: pd.DataFrame, dead_threshold: float = DEAD_THRESHOLD,
                        frozen_threshold: float = FROZEN_THRESHOLD) -> RoutingDiagnostic:
    """Dead experts, frozen agents and the dominant expert per preference, from router
    weights on a grid of the simplex (module docstring: what the thresholds mean).

    Args:
        weights: :func:`e2m2.eval.routing.router_weights` rows, optionally stacked over runs
            with run columns (``seed``, ...); every run on the same grid. The two ends of
            the simplex are the grid's first and last ``pref_index``.
        dead_threshold: an expert is dead when ``max_w alpha_m(w) <= dead_threshold``.
        frozen_threshold: an agent is frozen when ``tv_max < frozen_threshold``.
    """
    for name, value in (("dead_threshold", dead_threshold),
                        ("frozen_threshold", frozen_threshold)):
        if not (isinstance(value, int | float) and 0.0 <= value <= 1.0):
            raise ValueError(f"{name}={value!r} is not allowed: a number in [0, 1]")
    keys, grid, cube = _alpha_cube(weights)
    runs = _run_columns(weights)
    dominant = dominant_experts(weights)
    segments = dominant_segments(dominant)
    n_runs, n_points, n_agents, n_experts = cube.shape
    best = cube.argmax(axis=-1)  # [runs, n, A]
    expert_rows, agent_rows = [], []
    for k, key in enumerate(keys):
        head = dict(zip(runs, key, strict=True))
        for agent in range(n_agents):
            alpha = cube[k, :, agent, :]  # [n, M]
            dead = alpha.max(axis=0) <= dead_threshold
            for expert in range(n_experts):
                expert_rows.append({**head, "agent": agent, "expert": expert,
                                    "min_alpha": alpha[:, expert].min(),
                                    "mean_alpha": alpha[:, expert].mean(),
                                    "max_alpha": alpha[:, expert].max(),
                                    "dominant_share": float(np.mean(best[k, :, agent] == expert)),
                                    "dead": bool(dead[expert])})
            pairwise = _pairwise_tv(alpha)
            tv_max = float(pairwise.max())
            order = segments
            for column, value in head.items():
                order = order[order[column] == value]
            modes = order[order["agent"] == agent]["dominant_expert"].tolist()
            agent_rows.append({**head, "agent": agent,
                               "tv_ends": float(pairwise[0, n_points - 1]), "tv_max": tv_max,
                               "frozen": tv_max < frozen_threshold, "n_dead": int(dead.sum()),
                               "n_modes": len(set(modes)),
                               "modes": " > ".join(str(m) for m in modes)})
    return RoutingDiagnostic(pd.DataFrame(expert_rows), pd.DataFrame(agent_rows), dominant,
                             segments, router_ends(weights), float(dead_threshold),
                             float(frozen_threshold))
