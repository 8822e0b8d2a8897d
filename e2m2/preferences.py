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
- :class:`PreferenceSchedule` is a preference that changes while an episode runs (step changes
  and linear ramps, parsed from text such as ``"0.9,0.1@0;0.1,0.9@500~700"``), the input of
  the preference-shift protocol (:mod:`e2m2.eval.shift`).

This module imports numpy only (figures and metrics depend on it and never import torch).
"""

from __future__ import annotations

import json
import numbers
import re
from dataclasses import dataclass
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


# --- preferences that change within an episode -----------------------------------------------
SCHEDULE_SYNTAX = ("segments 'w@step' (w in force from that step on) or 'w@start~end' (a "
                   "linear ramp from the previous w to w, reached at step end), separated by "
                   "';', the first 'w@0', steps strictly increasing, e.g. "
                   "'0.9,0.1@0;0.1,0.9@500' or '0.9,0.1@0;0.1,0.9@500~700'")
"""What :meth:`PreferenceSchedule.parse` accepts (quoted in its error messages)."""
_STEP = re.compile(r"\d+")


@dataclass(frozen=True)
class PreferenceSchedule:
    """A preference that changes at given steps of an episode (piecewise constant or ramped).

    Segment ``k`` starts at step ``starts[k]``; from ``ends[k]`` on its preference
    ``preferences[k]`` is in force. ``starts[k] == ends[k]`` is a step change; ``starts[k] <
    ends[k]`` is a linear ramp from ``preferences[k - 1]`` (exactly that at ``starts[k]``) to
    ``preferences[k]`` (exactly that at ``ends[k]``). The first segment starts and ends at step
    0 (a policy needs a preference at the first step), and all the steps increase strictly:
    ``0 = starts[0] < starts[1] <= ends[1] < starts[2] <= ...`` (a ramp is over before the next
    change starts, so each change starts from one well-defined preference).

    Build one with :meth:`parse` (text such as ``"0.9,0.1@0;0.1,0.9@500~700"``, see
    :data:`SCHEDULE_SYNTAX`); ``str(schedule)`` gives that text back.
    """

    preferences: tuple[tuple[float, ...], ...]
    """Each segment's preference, on the simplex."""
    starts: tuple[int, ...]
    """The step at which each segment starts (its switch); ``starts[0] == 0``."""
    ends: tuple[int, ...]
    """The step from which each segment's preference is fully in force (== start unless it
    ramps)."""

    def __post_init__(self) -> None:
        n = len(self.preferences)
        if n == 0 or len(self.starts) != n or len(self.ends) != n:
            raise PreferenceError(f"a preference schedule needs one start and one end per "
                                  f"preference; got {n} preferences, {len(self.starts)} starts "
                                  f"and {len(self.ends)} ends")
        validate_preferences([list(w) for w in self.preferences], len(self.preferences[0]))
        ramps_ok = all(s <= e for s, e in zip(self.starts, self.ends, strict=True))
        apart = all(e < s for e, s in zip(self.ends[:-1], self.starts[1:], strict=True))
        if self.starts[0] != 0 or self.ends[0] != 0 or not (ramps_ok and apart):
            raise PreferenceError(f"starts={list(self.starts)}, ends={list(self.ends)} are not "
                                  "allowed: 0 = starts[0] = ends[0] < starts[1] <= ends[1] < "
                                  "starts[2] <= ...")

    # --- parsing ---
    @classmethod
    def parse(cls, text: Any, n_objectives: int, max_episode_steps: int | None = None,
              what: str = "shift", scenario: str | None = None) -> PreferenceSchedule:
        """Parse and check a schedule given as text (:data:`SCHEDULE_SYNTAX`).

        Args:
            text: e.g. ``"0.9,0.1@0;0.1,0.9@500"``: ``[0.9, 0.1]`` for steps 0-499, then
                ``[0.1, 0.9]``; ``"0.9,0.1@0;0.1,0.9@500~700"`` ramps linearly between steps
                500 and 700 instead. Weights may also be written ``[0.9, 0.1]``; spaces are
                ignored.
            n_objectives: the scenario's number of objectives (each w has that many weights).
            max_episode_steps: the episode limit ``T``; every step must be ``< T`` (a change at
                or after the last step would never be acted on). None: no limit.
            what: the parameter's name in messages (``--shift`` on the command line).
            scenario: the scenario's name, for the message about a wrong number of weights.

        Raises:
            PreferenceError: one line, ``<what>='<text>' is not allowed: segment <k> '<text>'
                ...``, naming the offending segment and what is allowed.
        """
        d = _count("n_objectives", n_objectives, 1)

        def fail(problem: str, expected: str = SCHEDULE_SYNTAX) -> PreferenceError:
            return PreferenceError(f"{what}={text!r} is not allowed: {problem}; expected "
                                   f"{expected}")

        if not isinstance(text, str):
            raise fail("it is not text")
        if not text.strip():
            raise fail("it is empty")
        limit = None if max_episode_steps is None else _count("max_episode_steps",
                                                               max_episode_steps, 1)
        steps_allowed = ("integer steps >= 0" + (f" and < {limit} (episodes last {limit} "
                                                 "steps)" if limit is not None else ""))
        preferences, starts, ends = [], [], []
        previous = None  # (the last step given, its description)
        for k, raw in enumerate(text.split(";"), start=1):
            segment = raw.strip()
            where = f"segment {k} {segment!r}"
            if not segment:
                raise fail(f"segment {k} is empty")
            weights, at, when = (part.strip() for part in segment.rpartition("@"))
            if not at:
                raise fail(f"{where} has no '@step'")
            if not weights:
                raise fail(f"{where} has no preference before '@'")
            start_text, tilde, end_text = (part.strip() for part in when.partition("~"))
            checks = [("step", start_text)] + ([("ramp end", end_text)] if tilde else [])
            for name, value in checks:
                if not _STEP.fullmatch(value):
                    raise fail(f"{where} has {name} {value!r}, which is not an integer >= 0",
                               steps_allowed)
            start = int(start_text)
            end = int(end_text) if tilde else start
            if k == 1 and start != 0:
                raise fail(f"{where} starts at step {start}, but the first segment gives the "
                           "preference at the episode's start", "the first segment at step 0 "
                           f"(e.g. '{weights}@0')")
            if k == 1 and tilde:
                raise fail(f"{where} is a ramp, but the first segment has no earlier "
                           "preference to ramp from", f"'{weights}@0'")
            if tilde and end <= start:
                raise fail(f"{where} ramps from step {start} to step {end}",
                           "a ramp 'w@start~end' with start < end")
            if previous is not None and start <= previous[0]:
                raise fail(f"{where} starts at step {start}, not after {previous[1]}",
                           "steps that increase strictly from segment to segment")
            if limit is not None and end >= limit:
                raise fail(f"{where} has step {end}, past the episode's last step {limit - 1}",
                           steps_allowed)
            try:
                given = _as_float_array(weights, "preference")
                if given.ndim == 1 and given.size != d:
                    example = ",".join(["0.5"] * 2 if d == 2 else ["1"] + ["0"] * (d - 1))
                    raise fail(f"{where} has {given.size} weight(s), but "
                               f"{scenario or 'the task'} has {d} objectives",
                               f"{d} weights per preference, e.g. '{example}@0'")
                w = validate_preference(weights, d)
            except PreferenceError as err:
                if str(err).startswith(f"{what}="):
                    raise
                reason = str(err).split(" is not allowed: ", 1)[-1]
                joint = ": " if "expected" in reason else ", which is not allowed: "
                raise PreferenceError(f"{what}={text!r} is not allowed: {where} has "
                                      f"preference {weights!r}{joint}{reason}") from None
            preferences.append(tuple(float(x) for x in w))
            starts.append(start)
            ends.append(end)
            previous = (end, f"{'the ramp end' if tilde else 'step'} {end} of segment {k}")
        return cls(tuple(preferences), tuple(starts), tuple(ends))

    def __str__(self) -> str:
        parts = []
        for w, start, end in zip(self.preferences, self.starts, self.ends, strict=True):
            when = f"{start}~{end}" if end > start else f"{start}"
            parts.append(",".join(repr(x) for x in w) + "@" + when)
        return ";".join(parts)

    # --- queries ---
    @property
    def n_objectives(self) -> int:
        """Weights per preference."""
        return len(self.preferences[0])

    @property
    def n_segments(self) -> int:
        """Segments (one more than the switches)."""
        return len(self.preferences)

    @property
    def switch_steps(self) -> list[int]:
        """The step at which each change starts (every segment's start but the first)."""
        return list(self.starts[1:])

    @property
    def reached_steps(self) -> list[int]:
        """The step from which each change's new preference is fully in force (its ramp's
        end; the switch step itself for a step change)."""
        return list(self.ends[1:])

    @property
    def segment_preferences(self) -> np.ndarray:
        """Each segment's preference, shape ``(n_segments, d)``."""
        return np.array(self.preferences, dtype=np.float64)

    def segment_at(self, steps: Any) -> np.ndarray:
        """The segment in force at each step (the last one started), shape ``(len,)``."""
        t = self._steps(steps)
        return np.searchsorted(np.asarray(self.starts), t, side="right") - 1

    def at(self, steps: Any) -> np.ndarray:
        """The preference at each step, shape ``(len(steps), d)``.

        Inside a ramp ``start <= t < end`` it is ``w_prev + (t - start) / (end - start) *
        (w - w_prev)``; elsewhere the segment's own ``w``. Steps past the episode keep the last
        preference.
        """
        t = self._steps(steps)
        prefs = self.segment_preferences
        k = self.segment_at(t)
        out = prefs[k].copy()
        starts, ends = np.asarray(self.starts)[k], np.asarray(self.ends)[k]
        ramp = t < ends
        if ramp.any():
            fraction = ((t[ramp] - starts[ramp]) / (ends[ramp] - starts[ramp]))[:, None]
            before = prefs[k[ramp] - 1]
            out[ramp] = before + fraction * (prefs[k[ramp]] - before)
        return out

    @staticmethod
    def _steps(steps: Any) -> np.ndarray:
        t = np.asarray(steps)
        if t.ndim != 1 or (t.size and (t.dtype.kind not in "iu" or t.min() < 0)):
            raise PreferenceError(f"steps {steps!r} are not allowed: a 1-D array of integers "
                                  ">= 0")
        return t.astype(np.int64)


def parse_schedule(text: Any, n_objectives: int, max_episode_steps: int | None = None,
                   what: str = "shift", scenario: str | None = None) -> PreferenceSchedule:
    """:meth:`PreferenceSchedule.parse`."""
    return PreferenceSchedule.parse(text, n_objectives, max_episode_steps, what, scenario)
