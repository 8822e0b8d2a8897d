"""Preferences: weight vectors on the unit simplex that condition the policy and its utility.

A preference ``w`` has one non-negative weight per objective and its weights sum to 1; the
utility of a vector return ``V`` under it is linear, ``u = w . V`` (MOMA-AC, Callaghan et al.,
arXiv 2511.18181).

- :func:`sample_simplex` draws training preferences uniformly on the simplex; MOMA-AC samples
  one at the start of every training episode and holds it for the episode.
- :func:`evaluation_sweep` is E2M2's evaluation grid (paper §5.2): preferences linearly spaced
  along the 2-D simplex from ``[0.01, 0.99]`` to ``[0.99, 0.01]``.
- :func:`validate_preference` / :func:`validate_preferences` check user-given preferences
  (lists, tuples, arrays, or the JSON-like strings that papermill passes) and never renormalise:
  a preference that does not sum to 1 is a mistake to report, not to hide.

This module imports numpy only (figures and metrics depend on it and never import torch).
"""

from __future__ import annotations

import json
import numbers
from typing import Any

import numpy as np

SUM_TOLERANCE = 1e-6
"""How far from 1 the weights of a valid preference may sum (absolute)."""


class PreferenceError(ValueError):
    """A preference is not allowed; the message names the value and what is allowed."""


def _count(name: str, value: Any, minimum: int) -> int:
    """An integer argument ``>= minimum`` (``bool`` is not an integer here)."""
    ok = isinstance(value, numbers.Integral) and not isinstance(value, bool | np.bool_)
    if not ok or value < minimum:
        raise PreferenceError(f"{name}={value!r} is not allowed: an integer >= {minimum}")
    return int(value)


def sample_simplex(rng: np.random.Generator, n: int, n_objectives: int = 2) -> np.ndarray:
    """Draw ``n`` preferences uniformly on the unit simplex of ``n_objectives`` weights.

    For two objectives this is MOMA-AC's sampler: ``w0 ~ U(0, 1)`` and ``w1 = 1 - w0`` exactly
    (so every row sums to 1 to the last bit). For ``d > 2`` it is ``Dirichlet(1, ..., 1)``, the
    uniform distribution on the simplex. ``d = 1`` gives the only preference, ``[1.0]``.

    Args:
        rng: the caller's generator (the training seed decides the preference stream).
        n: number of preferences, ``>= 0``.
        n_objectives: ``d >= 1``.

    Returns:
        float64 array of shape ``(n, d)``.
    """
    n = _count("n", n, 0)
    d = _count("n_objectives", n_objectives, 1)
    if d == 1:
        return np.ones((n, 1), dtype=np.float64)
    if d == 2:
        w0 = rng.uniform(0.0, 1.0, size=n)
        return np.stack([w0, 1.0 - w0], axis=1).astype(np.float64, copy=False)
    return rng.dirichlet(np.ones(d), size=n).astype(np.float64, copy=False)


def evaluation_sweep(n: int, n_objectives: int = 2, low: float = 0.01,
                     high: float = 0.99) -> np.ndarray:
    """The evaluation preferences: ``n`` points linearly spaced along the 2-D simplex.

    E2M2 (paper §5.2) evaluates 100 preferences "swept linearly along the 2D simplex from
    [0.01, 0.99] to [0.99, 0.01]": ``w0 = linspace(low, high, n)`` and ``w1 = 1 - w0``. With
    the defaults (``low + high = 1``) the endpoints are exactly ``[low, high]`` and
    ``[high, low]``; in general they are ``[low, 1 - low]`` and ``[high, 1 - high]``.

    ``n = 1`` gives the single midpoint ``w0 = (low + high) / 2`` (``[0.5, 0.5]`` with the
    defaults) rather than ``linspace``'s lone ``low``, so that a one-point sweep is the
    balanced trade-off instead of an extreme one.

    Args:
        n: number of preferences, ``>= 1``.
        n_objectives: must be 2; the linear sweep is only defined for two objectives.
        low, high: first and last ``w0``, with ``0 <= low < high <= 1``.

    Returns:
        float64 array of shape ``(n, 2)``; row ``i`` is preference ``pref_index = i``.
    """
    n = _count("n", n, 1)
    if n_objectives != 2:
        raise PreferenceError(
            f"n_objectives={n_objectives!r} is not allowed: the evaluation sweep is a line on "
            "the 2-D simplex, so only 2 objectives are supported (sample more objectives with "
            "sample_simplex)")
    for name, value in (("low", low), ("high", high)):
        if not (isinstance(value, numbers.Real) and not isinstance(value, bool)
                and np.isfinite(value) and 0.0 <= value <= 1.0):
            raise PreferenceError(f"{name}={value!r} is not allowed: a number in [0, 1]")
    if not low < high:
        raise PreferenceError(f"low={low!r}, high={high!r} are not allowed: low < high")
    w0 = np.array([(low + high) / 2.0]) if n == 1 else np.linspace(low, high, n)
    return np.stack([w0, 1.0 - w0], axis=1).astype(np.float64, copy=False)


def _as_float_array(value: Any, what: str) -> np.ndarray:
    """Parse lists, tuples, arrays or JSON-like strings (``"[0.3, 0.7]"``) into float64."""
    raw = value
    if isinstance(value, str):
        text = value.strip()
        # papermill's `-p w "[0.3, 0.7]"` arrives as a string; accept "0.3, 0.7" as well
        try:
            value = json.loads(text if text.startswith("[") else f"[{text}]")
        except json.JSONDecodeError:
            raise PreferenceError(f"{what} {raw!r} is not allowed: a list of numbers such as "
                                  "[0.3, 0.7]") from None
    arr = np.asarray(value, dtype=object) if not isinstance(value, np.ndarray) else value
    if arr.dtype == object:
        flat = list(arr.ravel()) if arr.ndim else [arr.item()]
        if any(isinstance(x, bool | np.bool_) or not isinstance(x, numbers.Real) for x in flat):
            raise PreferenceError(f"{what} {raw!r} is not allowed: every weight must be a "
                                  "number")
    elif arr.dtype.kind not in "iuf":
        raise PreferenceError(f"{what} {raw!r} is not allowed: every weight must be a number "
                              f"(got dtype {arr.dtype})")
    try:
        return np.array(arr, dtype=np.float64)
    except (TypeError, ValueError):
        raise PreferenceError(f"{what} {raw!r} is not allowed: a rectangular list of numbers"
                              ) from None


def _check_row(w: np.ndarray, raw: Any, d: int, what: str) -> None:
    example = [0.5, 0.5] if d == 2 else [1.0] + [0.0] * (d - 1)
    allowed = (f"{d} finite, non-negative weights that sum to 1 (within {SUM_TOLERANCE:g}), "
               f"e.g. {example}")
    shown = raw if isinstance(raw, str) else w.tolist()
    if w.shape != (d,):
        raise PreferenceError(f"{what} {shown!r} is not allowed: it has {w.size} weight(s); "
                              f"expected {allowed}")
    if not np.all(np.isfinite(w)):
        raise PreferenceError(f"{what} {shown!r} is not allowed: it contains NaN or inf; "
                              f"expected {allowed}")
    if np.any(w < 0):
        raise PreferenceError(f"{what} {shown!r} is not allowed: weight(s) "
                              f"{w[w < 0].tolist()} are negative; expected {allowed}")
    total = float(w.sum())
    if abs(total - 1.0) > SUM_TOLERANCE:
        raise PreferenceError(f"{what} {shown!r} is not allowed: its weights sum to {total:.9g}, "
                              f"not 1 (preferences are never renormalised); expected {allowed}")


def validate_preference(w: Any, n_objectives: int) -> np.ndarray:
    """Check one preference and return it as a float64 vector of shape ``(n_objectives,)``.

    Valid means: ``n_objectives`` weights, all finite, all ``>= 0``, summing to 1 within
    :data:`SUM_TOLERANCE`. The values are returned as given (never renormalised).

    Args:
        w: a list, tuple or array, or a JSON-like string such as ``"[0.3, 0.7]"``.
        n_objectives: number of objectives ``d >= 1``.

    Raises:
        PreferenceError: naming the offending value and what is allowed.
    """
    d = _count("n_objectives", n_objectives, 1)
    arr = _as_float_array(w, "preference")
    if arr.ndim != 1:
        raise PreferenceError(f"preference {w!r} is not allowed: expected one flat list of {d} "
                              f"weights; got shape {arr.shape} (use validate_preferences for a "
                              "batch)")
    _check_row(arr, w, d, "preference")
    return arr


def validate_preferences(ws: Any, n_objectives: int) -> np.ndarray:
    """Check a batch of preferences and return it as a float64 array of shape ``(n, d)``.

    Each row must pass :func:`validate_preference`; there must be at least one row.

    Args:
        ws: a list of lists, a 2-D array, or a JSON-like string such as
            ``"[[0.3, 0.7], [0.5, 0.5]]"``.
        n_objectives: number of objectives ``d >= 1``.

    Raises:
        PreferenceError: naming the offending row (index and value) and what is allowed.
    """
    d = _count("n_objectives", n_objectives, 1)
    arr = _as_float_array(ws, "preferences")
    if arr.ndim != 2 or arr.shape[0] == 0:
        shown = ws if isinstance(ws, str) else arr.tolist()
        raise PreferenceError(f"preferences {shown!r} is not allowed: expected a non-empty list "
                              f"of preferences, shape (n, {d}); got shape {arr.shape}")
    for i, row in enumerate(arr):
        _check_row(row, row, d, f"preference {i}")
    return arr
