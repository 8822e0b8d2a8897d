r"""Preferences that change while an episode runs: how a policy copes with a switch of ``w``.

A preference-conditioned policy is trained with one ``w`` held for a whole episode; a user may
change their mind mid-episode. This protocol runs a trained policy on a
:class:`e2m2.preferences.PreferenceSchedule` (``w`` changes at given steps, at once or along a
linear ramp) and compares each change with *baseline* episodes that ran with the new ``w``
from the start.

**Episodes.** For ``episodes`` deterministic episodes ``e = 0..episodes-1`` there is one
*shift* episode (the policy gets ``w(t)`` of the schedule at step ``t``) and, for every
segment ``k`` of the schedule, one *baseline* episode with ``w_k`` held from the start. All
of them are copies of one batched stepper run in lockstep with one policy call per step
(finished episodes drop out), as in :mod:`e2m2.eval.sweep`; copy ``b * episodes + e`` (block
``b = 0`` the shift episodes, ``b = 1 + k`` the baselines of segment ``k``) is reset with seed
``eval_seed + e``, so a shift episode and its baselines start from the same state.

**Per switch** (segment ``k >= 1``, starting at ``s`` = ``switch_step``, its ``w_k`` fully in
force from ``r`` = ``reached_step``, the end of its ramp or ``s`` itself; the segment ends at
``n``, the next switch or the episode limit), with the per-step scalarised reward
:math:`u_t = w(t) \cdot r_t` of the shift episode and :math:`b_t = w_k \cdot r^{(k)}_t` of
its baseline:

- *windows* (:func:`switch_windows`): the vector return and the summed :math:`u_t` over the
  last ``window`` steps before ``s`` (not before the previous switch) and the first
  ``window`` steps from ``r`` (not past ``n`` or the episode's end), and the baseline's over
  its own steps of that after-window;
- *falls*: the step at which the shift episode terminated, if it did so in ``[s, n)``, is a
  fall after the switch; it is *caused by the switch* when the baseline episode with
  ``w_k`` (same seed) did not terminate at all;
- *settling time* (:func:`settling_time`): the steps from ``r`` until the leading
  ``settle_window``-step average of :math:`u_t` no longer falls below the same average
  ``bbar_t`` of :math:`b_t` by more than ``max(settle_rtol * mean|b_t|, SETTLE_NOISE *
  std(bbar_t)) + SETTLE_ATOL`` (10% of the baseline's level, or twice the baseline's own
  swings where its gait swings by more than that: a reward near 0 per step would otherwise ask
  for a band narrower than the constant-w episode itself keeps). The band is one-sided: a
  shift episode that does *better* than the episode that held the new w from the start has
  no deficit left to recover (a two-sided band would call a policy that overtakes its
  baseline unsettled for ever). Compared over
  the steps from ``r`` at which both episodes still run and before ``n``. A *leading* average
  (steps ``t .. t + window - 1``) is used so that a window does not delay the settling time
  by its own length, as a trailing one would: a policy whose reward matches the baseline's
  from the first step after the switch settles in 0 steps, one step late in 1, whatever the
  window. Averages are taken only where the whole window fits (the window is cut to the
  compared steps when they are fewer). A shift episode still off at its last window never
  settled (``None``, an empty cell in ``shift.csv``).

The pure computations (:func:`leading_average`, :func:`settling_time`,
:func:`switch_windows`, :func:`switch_rows`) work on plain arrays;
:class:`ShiftEvaluator` rolls the episodes out for any policy callable, :func:`parse_shift`
checks a schedule for a scenario, and :func:`shift_summary` condenses the rows of a
``shift.csv`` (:data:`e2m2.runs.SHIFT_COLUMNS`). A trained run folder's entry point (its
``policy.pt`` loaded, its ``shift.csv`` written) is :func:`e2m2.learn.policy.shift_trained_run`.
"""

from __future__ import annotations

import numbers
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from e2m2.envs import get_scenario, make_batched
from e2m2.eval.rollout import Policy, lockstep_rollout
from e2m2.preferences import PreferenceError, PreferenceSchedule
from e2m2.runs import preference_column

RETURN_WINDOW = 100
"""Steps of the windows before and after a switch whose returns are reported (5 s of Ant)."""
SETTLE_WINDOW = 20
"""Steps of the leading average that settling compares (about one Ant gait cycle)."""
SETTLE_RTOL = 0.1
"""Settling tolerance, relative to the baseline's mean absolute per-step scalarised reward."""
SETTLE_NOISE = 2.0
"""The settling band is at least this many standard deviations of the baseline's own leading
average over the compared steps (a gait's reward swings step to step; the shift episode is
settled once it no longer lags by more than the swings of the episode that held the new w
from the start)."""
SETTLE_ATOL = 1e-9
"""Absolute slack of the settling tolerance (float rounding when the rewards are equal)."""


def _count(name: str, value: Any, minimum: int) -> int:
    if not isinstance(value, numbers.Integral) or isinstance(value, bool) or value < minimum:
        raise ValueError(f"{name}={value!r} is not allowed: an integer >= {minimum}")
    return int(value)


# --- pure computations -----------------------------------------------------------------------
def leading_average(values: Any, window: int) -> np.ndarray:
    """``m[t] = mean(values[t : t + window])`` for every ``t`` whose whole window fits, so
    ``len(values) - window + 1`` values; with fewer values than ``window`` the window is cut to
    their number (one average). Empty in, empty out. Each window is summed on its own (no
    running sum), so equal stretches give exactly equal averages."""
    x = np.asarray(values, dtype=np.float64)
    if x.ndim != 1:
        raise ValueError(f"values of shape {x.shape} are not allowed: a 1-D series")
    width = min(_count("window", window, 1), len(x))
    if width == 0:
        return np.zeros(0)
    return np.lib.stride_tricks.sliding_window_view(x, width).mean(axis=1)


def settling_time(shift: Any, baseline: Any, window: int = SETTLE_WINDOW,
                  rtol: float = SETTLE_RTOL, atol: float = SETTLE_ATOL) -> int | None:
    """Steps after which the shift episode's scalarised reward no longer lags the baseline's.

    Args:
        shift, baseline: per-step scalarised rewards of the two episodes over the compared
            steps (index 0 = the step from which the new preference is in force), same length.
        window: steps of the leading average (:func:`leading_average`).
        rtol, atol: the tolerance is ``max(rtol * mean(|baseline|), SETTLE_NOISE *
            std(leading average of baseline)) + atol``.

    Returns:
        The first index ``k`` such that the shift episode's leading average is at least the
        baseline's minus the tolerance at every ``t >= k`` (above the baseline is settled);
        ``None`` when it lags at the last one (the shift episode did not settle in the
        compared steps) or there is nothing to compare.
    """
    a, b = np.asarray(shift, dtype=np.float64), np.asarray(baseline, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"shift {a.shape} and baseline {b.shape} must be 1-D series of the "
                         "same length")
    if not (rtol >= 0 and atol >= 0):
        raise ValueError(f"rtol={rtol!r}, atol={atol!r} are not allowed: numbers >= 0")
    if len(a) == 0:
        return None
    level = leading_average(b, window)
    tolerance = max(rtol * float(np.mean(np.abs(b))), SETTLE_NOISE * float(np.std(level))) + atol
    off = leading_average(a, window) < level - tolerance  # one-sided: a lead is no deficit
    if not off.any():
        return 0
    last = int(np.flatnonzero(off)[-1])
    return None if last == len(off) - 1 else last + 1


def switch_windows(switch_step: int, reached_step: int, previous_start: int, segment_end: int,
                   length: int, window: int = RETURN_WINDOW) -> tuple[range, range]:
    """The steps of the windows before and after one switch.

    ``before``: the last ``window`` steps before ``switch_step``, none before
    ``previous_start`` (where the previous segment started) nor at or past the episode's end
    (``length`` steps ran). ``after``: the first ``window`` steps from ``reached_step``, none
    at or past ``segment_end`` (the next switch, or the episode limit) nor the episode's end.
    Either is empty when the episode ended before it.
    """
    window = _count("window", window, 1)
    before = range(max(previous_start, switch_step - window), min(switch_step, length))
    after = range(reached_step, min(reached_step + window, segment_end, length))
    return before, after


def _fall_step(length: int, terminated: bool) -> int | None:
    """The step whose transition terminated the episode, None when it was not terminated."""
    return int(length) - 1 if terminated else None


def switch_rows(schedule: PreferenceSchedule, objective_names: Sequence[str],
                rewards: np.ndarray, lengths: np.ndarray, terminated: np.ndarray,
                baseline_rewards: np.ndarray, baseline_lengths: np.ndarray,
                baseline_terminated: np.ndarray, window: int = RETURN_WINDOW,
                settle_window: int = SETTLE_WINDOW, settle_rtol: float = SETTLE_RTOL
                ) -> pd.DataFrame:
    """One row per (episode, switch) of ``shift.csv`` (all but the run's columns and
    ``episode_seed``), from the per-step rewards (see the module docstring).

    Args:
        rewards: the shift episodes' per-step vector rewards, ``(episodes, T, d)`` (anything
            past an episode's end is ignored); ``lengths``, ``terminated``: ``(episodes,)``.
        baseline_rewards: the baselines', ``(n_segments, episodes, T, d)`` (segment ``k``'s
            preference held from the start); ``baseline_lengths``, ``baseline_terminated``:
            ``(n_segments, episodes)``.
    """
    rewards = np.asarray(rewards, dtype=np.float64)
    base = np.asarray(baseline_rewards, dtype=np.float64)
    episodes, horizon, d = rewards.shape
    n = schedule.n_segments
    if base.shape != (n, episodes, horizon, d) or d != len(objective_names):
        raise ValueError(f"rewards {rewards.shape} and baseline_rewards {base.shape} do not fit "
                         f"{n} segments and objectives {list(objective_names)}: expected "
                         "(episodes, T, d) and (n_segments, episodes, T, d)")
    w_t = schedule.at(np.arange(horizon))
    prefs = schedule.segment_preferences
    starts, ends = schedule.starts, schedule.ends
    rows = []
    for e in range(episodes):
        length = int(lengths[e])
        utility = np.einsum("td,td->t", rewards[e], w_t)
        fall = _fall_step(length, bool(terminated[e]))
        for k in range(1, n):
            s, r = starts[k], ends[k]
            end = starts[k + 1] if k + 1 < n else horizon
            before, after = switch_windows(s, r, starts[k - 1], end, length, window)
            base_length = int(baseline_lengths[k, e])
            base_fall = _fall_step(base_length, bool(baseline_terminated[k, e]))
            base_after = range(r, min(r + window, end, base_length))
            base_utility = base[k, e] @ prefs[k]
            compared = slice(r, max(r, min(end, length, base_length)))
            settle = settling_time(utility[compared], base_utility[compared], settle_window,
                                   settle_rtol)
            fell_here = fall is not None and s <= fall < end
            row: dict[str, Any] = {
                "episode": e, "switch": k, "schedule": str(schedule), "switch_step": s,
                "reached_step": r, "episode_length": length, "fall_step": fall,
                "baseline_fall_step": base_fall,
                "caused_by_switch": bool(fell_here and base_fall is None), "window": window,
                "before_steps": len(before), "after_steps": len(after),
                "baseline_after_steps": len(base_after),
                "before_utility": float(utility[before.start:before.stop].sum()),
                "after_utility": float(utility[after.start:after.stop].sum()),
                "baseline_after_utility": float(base_utility[base_after.start:
                                                             base_after.stop].sum()),
                "settle_window": settle_window, "settle_rtol": settle_rtol,
                "settling_steps": settle}
            vectors = {
                "from_w_": w_t[s - 1], "to_w_": prefs[k],
                "before_return_": rewards[e, before.start:before.stop].sum(axis=0),
                "after_return_": rewards[e, after.start:after.stop].sum(axis=0),
                "baseline_after_return_": base[k, e, base_after.start:base_after.stop].sum(
                    axis=0)}
            for prefix, vector in vectors.items():
                row.update({prefix + o: float(vector[i]) for i, o in enumerate(objective_names)})
            rows.append(row)
    frame = pd.DataFrame(rows)
    for col in ("fall_step", "baseline_fall_step", "settling_steps"):
        frame[col] = pd.array(frame[col].tolist(), dtype="Int64")  # whole steps, empty = none
    return frame


def shift_summary(frame: pd.DataFrame) -> pd.DataFrame:
    """Per (method, switch) of ``shift.csv`` rows: the switch, its episodes, the mean
    utilities of the windows, the falls caused by the switch, how many episodes settled and
    their median settling time (in steps; NaN when none settled)."""
    keys = [c for c in ("env", "method") if c in frame] + ["switch"]
    settle = pd.to_numeric(frame["settling_steps"], errors="coerce")
    table = frame.assign(settled=settle.notna(), settling=settle).groupby(
        keys, sort=False).agg(
        switch_step=("switch_step", "first"), reached_step=("reached_step", "first"),
        episodes=("episode", "nunique"), before_utility=("before_utility", "mean"),
        after_utility=("after_utility", "mean"),
        baseline_after_utility=("baseline_after_utility", "mean"),
        falls_caused=("caused_by_switch", "sum"), settled=("settled", "sum"),
        median_settling_steps=("settling", "median"))
    return table.reset_index()


# --- the rollout -----------------------------------------------------------------------------
@dataclass
class ShiftResult:
    """The episodes of one schedule: shift episodes and their constant-``w`` baselines."""

    schedule: PreferenceSchedule
    objective_names: tuple[str, ...]
    rewards: np.ndarray
    """Shift episodes' per-step vector rewards, ``(episodes, T, d)``; zeros past the end."""
    lengths: np.ndarray
    """Steps of each shift episode, ``(episodes,)``."""
    terminated: np.ndarray
    """Whether each shift episode ended by termination (a fall), ``(episodes,)``."""
    baseline_rewards: np.ndarray
    """Baselines' per-step vector rewards, ``(n_segments, episodes, T, d)``."""
    baseline_lengths: np.ndarray
    """``(n_segments, episodes)``."""
    baseline_terminated: np.ndarray
    """``(n_segments, episodes)``."""
    eval_seed: int
    """Episode ``e`` was reset with seed ``eval_seed + e``."""
    env_steps: int
    """Environment steps simulated in total."""

    def to_frame(self, window: int = RETURN_WINDOW, settle_window: int = SETTLE_WINDOW,
                 settle_rtol: float = SETTLE_RTOL) -> pd.DataFrame:
        """:func:`switch_rows` with ``episode_seed``: one row per (episode, switch)."""
        frame = switch_rows(self.schedule, self.objective_names, self.rewards, self.lengths,
                            self.terminated, self.baseline_rewards, self.baseline_lengths,
                            self.baseline_terminated, window, settle_window, settle_rtol)
        frame.insert(frame.columns.get_loc("episode_length"), "episode_seed",
                     self.eval_seed + frame["episode"])
        return frame

    def step_frame(self) -> pd.DataFrame:
        """One row per step: ``step, segment, ramping, w_<o>..., shift_utility,
        baseline_utility, running``: the mean over the episodes still running of the shift
        episodes' scalarised reward ``w(t) . r_t``, and of the baseline of the segment in
        force (its ``w_k . r_t``), and the fraction of shift episodes still running (what
        :func:`e2m2.analysis.plots_shift.plot_preference_shift` draws)."""
        episodes, horizon, _ = self.rewards.shape
        t = np.arange(horizon)
        w_t = self.schedule.at(t)
        segment = self.schedule.segment_at(t)
        running = t[None, :] < self.lengths[:, None]
        shift = np.where(running, np.einsum("etd,td->et", self.rewards, w_t), np.nan)
        prefs = self.schedule.segment_preferences
        base_running = t[None, None, :] < self.baseline_lengths[:, :, None]
        base = np.where(base_running, np.einsum("ketd,kd->ket", self.baseline_rewards, prefs),
                        np.nan)
        in_force = base[segment, :, t].T  # (episodes, T): the baseline of the segment in force
        with warnings.catch_warnings():  # a step no episode reached is NaN on purpose
            warnings.simplefilter("ignore", RuntimeWarning)
            columns: dict[str, Any] = {"step": t, "segment": segment,
                                       "ramping": t < np.asarray(self.schedule.ends)[segment]}
            columns.update({preference_column(o): w_t[:, i]
                            for i, o in enumerate(self.objective_names)})
            columns["shift_utility"] = np.nanmean(shift, axis=0)
            columns["baseline_utility"] = np.nanmean(in_force, axis=0)
            columns["running"] = running.mean(axis=0)
        return pd.DataFrame(columns)


class ShiftEvaluator:
    """One batched environment holding every shift and baseline episode of a schedule."""

    def __init__(self, env_name: str, schedule: PreferenceSchedule | str, episodes: int = 1,
                 eval_seed: int = 1_000_000, env_options: dict | None = None,
                 observations: str = "paper") -> None:
        self.episodes = _count("episodes", episodes, 1)
        self.eval_seed = _count("eval_seed", eval_seed, 0)
        scenario = get_scenario(env_name)
        if isinstance(schedule, str):
            schedule = PreferenceSchedule.parse(schedule, scenario.n_objectives,
                                                scenario=env_name)
        if schedule.n_objectives != scenario.n_objectives:
            raise PreferenceError(f"schedule {str(schedule)!r} is not allowed: its preferences "
                                  f"have {schedule.n_objectives} weights, but {env_name} has "
                                  f"{scenario.n_objectives} objectives")
        if schedule.n_segments < 2:
            raise PreferenceError(f"schedule {str(schedule)!r} is not allowed: it has no "
                                  "switch; expected at least two segments, e.g. "
                                  "'0.9,0.1@0;0.1,0.9@500'")
        copies = self.episodes * (1 + schedule.n_segments)
        self.env = make_batched(env_name, copies, autoreset=False, observations=observations,
                                **(env_options or {}))
        horizon = self.env.max_episode_steps
        if schedule.ends[-1] >= horizon:
            raise PreferenceError(f"schedule {str(schedule)!r} is not allowed: step "
                                  f"{schedule.ends[-1]} is past the episode's last step "
                                  f"{horizon - 1} ({env_name} episodes last {horizon} steps)")
        self.schedule = schedule
        self.env_name = env_name
        # copy b * episodes + e: block 0 runs the schedule, block 1 + k segment k's w throughout
        self._held = np.repeat(schedule.segment_preferences, self.episodes, axis=0)

    def run(self, policy: Policy, progress: bool = False) -> ShiftResult:
        """Run every shift and baseline episode to its end; see the module docstring."""
        env, k = self.env, self.episodes
        copies, horizon, d = env.num_envs, env.max_episode_steps, env.n_objectives
        w_t = self.schedule.at(np.arange(horizon))
        preferences = np.zeros((copies, d))
        preferences[k:] = self._held

        def preferences_at(t: int) -> np.ndarray:
            # block 0 follows the schedule; the baseline blocks hold their segment's w
            preferences[:k] = w_t[t]
            return preferences

        with tqdm(total=horizon, desc="preference shift", unit="step", leave=False,
                  mininterval=1.0, miniters=max(1, horizon // 20), disable=not progress) as bar:
            rollout = lockstep_rollout(
                env, policy, [self.eval_seed + c % k for c in range(copies)], preferences_at,
                keep_rewards=True, on_step=lambda t, ended: bar.update(1))
        rewards, lengths, terminated = rollout.rewards, rollout.lengths, rollout.terminated
        n = self.schedule.n_segments
        return ShiftResult(
            schedule=self.schedule, objective_names=tuple(env.objective_names),
            rewards=rewards[:k], lengths=lengths[:k], terminated=terminated[:k],
            baseline_rewards=rewards[k:].reshape(n, k, horizon, d),
            baseline_lengths=lengths[k:].reshape(n, k),
            baseline_terminated=terminated[k:].reshape(n, k),
            eval_seed=self.eval_seed, env_steps=rollout.env_steps)


def evaluate_shift(env_name: str, policy: Policy, schedule: PreferenceSchedule | str,
                   episodes: int = 1, eval_seed: int = 1_000_000,
                   env_options: dict | None = None, progress: bool = False,
                   observations: str = "paper") -> ShiftResult:
    """One-shot :class:`ShiftEvaluator` run (builds the batched environment each call)."""
    evaluator = ShiftEvaluator(env_name, schedule, episodes, eval_seed, env_options,
                               observations)
    return evaluator.run(policy, progress=progress)


# --- a trained run ---------------------------------------------------------------------------
def parse_shift(text: Any, env_name: str, what: str = "shift") -> PreferenceSchedule:
    """The schedule ``text`` checked for the scenario ``env_name`` (its number of objectives and
    episode limit) and for at least one switch; a one-line PreferenceError naming ``what``
    otherwise (:meth:`e2m2.preferences.PreferenceSchedule.parse`). Does no work."""
    scenario = get_scenario(env_name)
    schedule = PreferenceSchedule.parse(text, scenario.n_objectives, scenario.max_episode_steps,
                                        what=what, scenario=env_name)
    if schedule.n_segments < 2:
        raise PreferenceError(f"{what}={text!r} is not allowed: it has no switch; expected at "
                              "least two segments, e.g. '0.9,0.1@0;0.1,0.9@500'")
    return schedule
