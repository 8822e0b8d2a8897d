"""Multi-objective metrics of a preference sweep: Pareto front, hypervolume, EUM, cardinality,
sparsity.

Pure functions on numpy arrays. A set of points (or returns) has shape ``(n, d)``: one row per
point, one column per objective, and **larger is better in every objective** (the returns of
our scenarios). moocore minimises by default, so every call below passes ``maximise=True``;
without it, maximisation data silently gives a hypervolume of 0.

Definitions follow MOMA-AC's evaluation protocol (Callaghan, Mason and Mannion, arXiv
2511.18181), which E2M2 (paper §5.2) reports:

- front: the distinct non-dominated points of the set (:func:`pareto_front`);
- hypervolume: Lebesgue measure of the region dominated by the front and bounded by a reference
  point (Zitzler and Thiele, 1998), computed by moocore; the paper's reference point is
  ``[0, -3000]`` (Figure 1);
- EUM: the expected utility of the policy over the sweep, ``mean_i w_i . V(pi(., w_i))``;
  for a finite set of policies (an outer loop's, :func:`coverage_set_utility`), the expected
  utility of the set, ``mean_j max_p w_j . V_p`` (Zintgraf et al., 2015);
- cardinality: the number of distinct non-dominated points;
- sparsity: ``1/(n-1) * sum_j sum_k (S_j(k) - S_j(k+1))^2`` over the front's sorted values in
  each objective ``j`` (as in PGMORL, Xu et al., ICML 2020, which MOMA-AC adopts).

Duplicates: a point repeated in the set is one point of the front. :func:`non_dominated` marks
only the first copy by default, so cardinality, sparsity and hypervolume are unchanged by
duplicates.
"""

from __future__ import annotations

from typing import Any

import moocore
import numpy as np

from e2m2.preferences import validate_preferences


def _as_points(points: Any, name: str = "points", d: int | None = None) -> np.ndarray:
    """A finite float64 array of shape ``(n, d)``; ``[]`` is accepted as ``n = 0``."""
    arr = np.asarray(points, dtype=np.float64)
    if arr.size == 0 and arr.ndim == 1:
        arr = arr.reshape(0, d if d is not None else 0)
    if arr.ndim != 2:
        raise ValueError(f"{name} must be a 2-D array of shape (n, d), one row per point; got "
                         f"shape {arr.shape} (wrap a single point as [[...]])")
    if d is not None and arr.shape[0] > 0 and arr.shape[1] != d:
        raise ValueError(f"{name} have {arr.shape[1]} objective(s) per row but the reference "
                         f"point has {d}")
    bad = ~np.isfinite(arr).all(axis=1)
    if bad.any():
        rows = np.flatnonzero(bad)
        raise ValueError(f"{name} contain NaN or inf in row(s) {rows[:10].tolist()} (e.g. "
                         f"{arr[rows[0]].tolist()}); every value must be finite")
    return arr


def non_dominated(points: Any, keep_duplicates: bool = False) -> np.ndarray:
    """Boolean mask of the rows of ``points`` that no other row Pareto-dominates.

    ``p`` dominates ``q`` when ``p >= q`` in every objective and ``p > q`` in at least one
    (maximisation). Computed by ``moocore.is_nondominated(points, maximise=True)``.

    Args:
        points: array ``(n, d)``.
        keep_duplicates: if False (the default, moocore's ``keep_weakly=False``), only the
            first copy of a repeated non-dominated point is True, so ``mask.sum()`` counts
            distinct front points. If True, every copy is True.

    Returns:
        bool array of shape ``(n,)``.
    """
    arr = _as_points(points)
    if arr.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    mask = moocore.is_nondominated(arr, maximise=True, keep_weakly=keep_duplicates)
    return np.asarray(mask, dtype=bool)


def pareto_front(points: Any) -> np.ndarray:
    """The distinct non-dominated points, sorted by the first objective (ascending).

    Returns:
        float64 array ``(m, d)``, ``m <= n``.
    """
    arr = _as_points(points)
    front = arr[non_dominated(arr)]
    # lexsort's last key is the primary one: sort by objective 0, ties by the next objectives
    return front[np.lexsort(front.T[::-1])] if len(front) else front


def hypervolume(points: Any, reference_point: Any) -> float:
    """Hypervolume of ``points`` with respect to ``reference_point`` (maximisation).

    The measure of the set of vectors ``y`` with ``reference_point < y <= p`` for some point
    ``p`` (Zitzler and Thiele, 1998). Points that do not strictly dominate the reference point
    (``p > ref`` in every objective) bound no volume and are dropped before moocore is called.

    Args:
        points: array ``(n, d)``; ``n = 0`` gives 0.0.
        reference_point: ``d`` finite numbers (the paper's: ``[0, -3000]``).

    Returns:
        The hypervolume, a float ``>= 0``.

    Raises:
        ValueError: on wrong shapes or a NaN/inf in the points or the reference point.
    """
    ref = np.asarray(reference_point, dtype=np.float64)
    if ref.ndim != 1 or ref.size == 0:
        raise ValueError(f"reference_point must be a flat list of d numbers, one per objective; "
                         f"got shape {ref.shape}")
    if not np.isfinite(ref).all():
        raise ValueError(f"reference_point {ref.tolist()} contains NaN or inf; every value "
                         "must be finite")
    arr = _as_points(points, d=ref.size)
    inside = arr[np.all(arr > ref, axis=1)]
    if inside.shape[0] == 0:
        return 0.0
    return float(moocore.hypervolume(inside, ref=ref, maximise=True))


def expected_utility(returns: Any, preferences: Any) -> float:
    """MOMA-AC's expected utility metric over a sweep: ``EUM = mean_i w_i . V_i``.

    ``V_i`` is the return of the policy conditioned on ``w_i`` (row ``i`` of ``returns``) and
    it is scored under that same ``w_i`` (not the best point of the front for ``w_i``).

    Args:
        returns: array ``(n, d)``, ``n >= 1``.
        preferences: array ``(n, d)``, each row a valid preference (see
            :func:`e2m2.preferences.validate_preferences`).

    Raises:
        ValueError: when the shapes differ, a value is not finite, or a preference is invalid.
    """
    ret = _as_points(returns, "returns")
    if ret.shape[0] == 0 or ret.shape[1] == 0:
        raise ValueError(f"returns have shape {ret.shape}: the expected utility of an empty "
                         "sweep is undefined; at least one return row is needed")
    prefs = validate_preferences(preferences, ret.shape[1])
    if ret.shape != prefs.shape:
        raise ValueError(f"returns have shape {ret.shape} but preferences {prefs.shape}; one "
                         "preference per return row is needed")
    return float(np.mean(np.sum(ret * prefs, axis=1)))


def coverage_set_utility(returns: Any, preferences: Any) -> float:
    """The expected utility metric of a finite set of policies: ``mean_j max_p w_j . V_p``.

    The EUM of a coverage set (Zintgraf, Kanters, Roijers, Oliehoek and Beau, "Quality
    assessment of MORL policies using a utility-based approach", BNAIC 2015; see also Hayes
    et al., "A practical guide to multi-objective reinforcement learning and planning",
    Autonomous Agents and Multi-Agent Systems 36, 2022): a user with linear utility ``w . V``
    picks, for their ``w``, the best policy of the set, and the metric averages that best
    utility over the preferences ``w_j``. This is how an outer loop of separately trained
    policies (MOMA-AC's outer-loop MA-TD3) is scored; unlike :func:`expected_utility`, the
    policy that is scored under ``w_j`` need not be the one trained or conditioned on
    ``w_j``.

    Args:
        returns: array ``(m, d)``, ``m >= 1``: ``V_p``, the return of policy ``p`` of the set.
        preferences: array ``(n, d)``, ``n >= 1``, each row a valid preference (see
            :func:`e2m2.preferences.validate_preferences`); ``n`` need not equal ``m``.

    Raises:
        ValueError: an empty set, a value that is not finite, an invalid preference or a
            different number of objectives.
    """
    ret = _as_points(returns, "returns")
    if ret.shape[0] == 0 or ret.shape[1] == 0:
        raise ValueError(f"returns have shape {ret.shape}: the utility of an empty set of "
                         "policies is undefined; at least one return row is needed")
    prefs = validate_preferences(preferences, ret.shape[1])
    return float(np.mean(np.max(prefs @ ret.T, axis=1)))


def outer_loop_metrics(returns: Any, preferences: Any, reference_point: Any
                       ) -> dict[str, float | int]:
    """The four metrics of an outer loop's evaluation (the columns of ``metrics.csv``).

    ``returns[p]`` is the (episode-averaged) return of sub-policy ``p`` at its own fixed
    preference; hypervolume, cardinality and sparsity are those of these points (the union
    of the policies is the front), and EUM is :func:`coverage_set_utility` over the evaluation
    ``preferences`` (each scored by the set's best policy for it).

    Returns:
        ``{"hypervolume": float, "eum": float, "cardinality": int, "sparsity": float}``.
    """
    ret = _as_points(returns, "returns")
    return {
        "hypervolume": hypervolume(ret, reference_point),
        "eum": coverage_set_utility(ret, preferences),
        "cardinality": cardinality(ret),
        "sparsity": sparsity(ret),
    }


def cardinality(points: Any) -> int:
    """Number of distinct non-dominated points (MOMA-AC); a duplicate counts once."""
    return int(non_dominated(points).sum())


def sparsity(points: Any) -> float:
    """MOMA-AC's sparsity of the front of ``points`` (lower means a denser front).

    With ``S`` the ``n`` distinct non-dominated points and ``S_j(k)`` the ``k``-th smallest
    value of objective ``j`` among them (PGMORL, Xu et al., ICML 2020)::

        sparsity = 1 / (n - 1) * sum_j sum_{k=1}^{n-1} (S_j(k+1) - S_j(k)) ** 2

    A front of fewer than 2 points has no gaps: its sparsity is 0.0 (so a collapsed front looks
    dense; read sparsity together with cardinality). The values are in the objectives' units
    squared, not normalised.
    """
    front = pareto_front(points)
    n = front.shape[0]
    if n < 2:
        return 0.0
    gaps = np.diff(np.sort(front, axis=0), axis=0)
    return float(np.sum(gaps**2) / (n - 1))


def sweep_metrics(returns: Any, preferences: Any, reference_point: Any) -> dict[str, float | int]:
    """All four metrics of one evaluation sweep (the columns of ``metrics.csv``).

    ``returns[i]`` is the (episode-averaged) vector return under ``preferences[i]``. The front
    is taken over all the sweep's returns; hypervolume uses ``reference_point``.

    Returns:
        ``{"hypervolume": float, "eum": float, "cardinality": int, "sparsity": float}``.
    """
    ret = _as_points(returns, "returns")
    return {
        "hypervolume": hypervolume(ret, reference_point),
        "eum": expected_utility(ret, preferences),
        "cardinality": cardinality(ret),
        "sparsity": sparsity(ret),
    }
