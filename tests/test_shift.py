"""Preferences that change within an episode: the schedule, the protocol's pure computations,
the protocol on the closed-form task (exact rewards and settling times), the command line's
checks, and shift.csv through its schema."""

from __future__ import annotations

import inspect
import json
import math

import numpy as np
import pandas as pd
import pytest

import e2m2.learn.policy as policy_module
from e2m2.config import ConfigError, build_config
from e2m2.envs.analytic import optimal_action
from e2m2.eval.shift import (
    ShiftEvaluator,
    evaluate_shift,
    leading_average,
    parse_shift,
    settling_time,
    shift_summary,
    switch_rows,
    switch_windows,
)
from e2m2.launch import notebook_support
from e2m2.launch import shift as pipeline
from e2m2.launch.cli import main
from e2m2.preferences import PreferenceError, PreferenceSchedule
from e2m2.runs import (
    METRICS_COLUMNS,
    SHIFT_COLUMNS,
    ResultsFileError,
    RunDir,
    shift_objective_columns,
)

SQRT_HALF = math.sqrt(0.5)
SYNTAX = ("segments 'w@step' (w in force from that step on) or 'w@start~end' (a linear ramp "
          "from the previous w to w, reached at step end), separated by ';', the first 'w@0', "
          "steps strictly increasing, e.g. '0.9,0.1@0;0.1,0.9@500' or "
          "'0.9,0.1@0;0.1,0.9@500~700'")


# --- the schedule ----------------------------------------------------------------------------
def test_step_schedule_parses_and_reads_back():
    s = PreferenceSchedule.parse(" 0.9, 0.1 @0 ; [0.1, 0.9]@500 ", 2, 1000)
    assert s.preferences == ((0.9, 0.1), (0.1, 0.9))
    assert (s.starts, s.ends) == ((0, 500), (0, 500))
    assert s.switch_steps == [500] and s.reached_steps == [500] and s.n_segments == 2
    assert str(s) == "0.9,0.1@0;0.1,0.9@500"
    assert PreferenceSchedule.parse(str(s), 2) == s
    np.testing.assert_array_equal(s.at(np.array([0, 499, 500, 999])),
                                  [[0.9, 0.1], [0.9, 0.1], [0.1, 0.9], [0.1, 0.9]])
    np.testing.assert_array_equal(s.segment_at([0, 499, 500]), [0, 0, 1])


def test_ramp_schedule_interpolates_linearly():
    s = PreferenceSchedule.parse("1,0@0;0,1@4~8;0.5,0.5@10", 2, 20)
    assert (s.starts, s.ends) == ((0, 4, 10), (0, 8, 10))
    assert s.switch_steps == [4, 10] and s.reached_steps == [8, 10]
    assert str(s) == "1.0,0.0@0;0.0,1.0@4~8;0.5,0.5@10"
    w = s.at(np.arange(12))
    np.testing.assert_array_equal(w[:, 1], [0, 0, 0, 0, 0, 0.25, 0.5, 0.75, 1, 1, 0.5, 0.5])
    np.testing.assert_array_equal(w.sum(axis=1), np.ones(12))
    with pytest.raises(PreferenceError, match="a 1-D array of integers >= 0"):
        s.at(np.array([-1]))


@pytest.mark.parametrize("text, message", [
    ("", f"shift='' is not allowed: it is empty; expected {SYNTAX}"),
    ("0.9,0.1", f"shift='0.9,0.1' is not allowed: segment 1 '0.9,0.1' has no '@step'; "
                f"expected {SYNTAX}"),
    ("0.9,0.1@0;;0.1,0.9@5", f"shift='0.9,0.1@0;;0.1,0.9@5' is not allowed: segment 2 is "
                             f"empty; expected {SYNTAX}"),
    ("0.9,0.1@5", "shift='0.9,0.1@5' is not allowed: segment 1 '0.9,0.1@5' starts at step 5, "
                  "but the first segment gives the preference at the episode's start; expected "
                  "the first segment at step 0 (e.g. '0.9,0.1@0')"),
    ("0.9,0.1@0~5", "shift='0.9,0.1@0~5' is not allowed: segment 1 '0.9,0.1@0~5' is a ramp, but "
                    "the first segment has no earlier preference to ramp from; expected "
                    "'0.9,0.1@0'"),
    ("0.9,0.1@0;0.1,0.9@x", "shift='0.9,0.1@0;0.1,0.9@x' is not allowed: segment 2 "
                            "'0.1,0.9@x' has step 'x', which is not an integer >= 0; expected "
                            "integer steps >= 0 and < 1000 (episodes last 1000 steps)"),
    ("0.9,0.1@0;0.1,0.9@-5", "shift='0.9,0.1@0;0.1,0.9@-5' is not allowed: segment 2 "
                             "'0.1,0.9@-5' has step '-5', which is not an integer >= 0; "
                             "expected integer steps >= 0 and < 1000 (episodes last 1000 "
                             "steps)"),
    ("0.9,0.1@0;0.1,0.9@7~7", "shift='0.9,0.1@0;0.1,0.9@7~7' is not allowed: segment 2 "
                              "'0.1,0.9@7~7' ramps from step 7 to step 7; expected a ramp "
                              "'w@start~end' with start < end"),
    ("0.9,0.1@0;0.1,0.9@500;0.5,0.5@400",
     "shift='0.9,0.1@0;0.1,0.9@500;0.5,0.5@400' is not allowed: segment 3 '0.5,0.5@400' starts "
     "at step 400, not after step 500 of segment 2; expected steps that increase strictly from "
     "segment to segment"),
    ("0.9,0.1@0;0.1,0.9@5~9;0.5,0.5@9",
     "shift='0.9,0.1@0;0.1,0.9@5~9;0.5,0.5@9' is not allowed: segment 3 '0.5,0.5@9' starts at "
     "step 9, not after the ramp end 9 of segment 2; expected steps that increase strictly "
     "from segment to segment"),
    ("0.9,0.1@0;0.1,0.9@1000", "shift='0.9,0.1@0;0.1,0.9@1000' is not allowed: segment 2 "
                               "'0.1,0.9@1000' has step 1000, past the episode's last step "
                               "999; expected integer steps >= 0 and < 1000 (episodes last "
                               "1000 steps)"),
    ("0.9,0.1@0;0.2,0.3,0.5@5", "shift='0.9,0.1@0;0.2,0.3,0.5@5' is not allowed: segment 2 "
                                "'0.2,0.3,0.5@5' has 3 weight(s), but Ant-2x4 has 2 "
                                "objectives; expected 2 weights per preference, e.g. "
                                "'0.5,0.5@0'"),
    ("0.9,0.2@0", "shift='0.9,0.2@0' is not allowed: segment 1 '0.9,0.2@0' has preference "
                  "'0.9,0.2': its weights sum to 1.1, not 1 (preferences are never "
                  "renormalised); expected 2 finite, non-negative weights that sum to 1 "
                  "(within 1e-06), e.g. [0.5, 0.5]"),
    ("1.1,-0.1@0", "shift='1.1,-0.1@0' is not allowed: segment 1 '1.1,-0.1@0' has preference "
                   "'1.1,-0.1': weight(s) [-0.1] are negative; expected 2 finite, non-negative "
                   "weights that sum to 1 (within 1e-06), e.g. [0.5, 0.5]"),
    ("0.9,x@0", "shift='0.9,x@0' is not allowed: segment 1 '0.9,x@0' has preference '0.9,x', "
                "which is not allowed: a list of numbers such as [0.3, 0.7]"),
])
def test_bad_schedules_are_named_with_what_is_allowed(text, message):
    with pytest.raises(PreferenceError) as info:
        PreferenceSchedule.parse(text, 2, 1000, scenario="Ant-2x4")
    assert str(info.value) == message


def test_schedule_checks_its_fields_and_the_scenario():
    with pytest.raises(PreferenceError, match="0 = starts"):
        PreferenceSchedule(((1.0, 0.0), (0.0, 1.0)), (0, 2), (0, 1))
    with pytest.raises(PreferenceError, match=r"shift=5 is not allowed: it is not text"):
        PreferenceSchedule.parse(5, 2)
    with pytest.raises(PreferenceError) as info:
        parse_shift("0.9,0.1@0", "Analytic-2", what="--shift")
    assert str(info.value) == ("--shift='0.9,0.1@0' is not allowed: it has no switch; expected "
                               "at least two segments, e.g. '0.9,0.1@0;0.1,0.9@500'")
    with pytest.raises(PreferenceError, match="past the episode's last step 4"):
        parse_shift("1,0@0;0,1@5", "Analytic-2")


# --- pure computations on hand-made arrays ----------------------------------------------------
def test_leading_average():
    np.testing.assert_array_equal(leading_average([1, 2, 3, 4], 2), [1.5, 2.5, 3.5])
    np.testing.assert_array_equal(leading_average([1, 2, 3], 5), [2.0])  # cut to the series
    assert leading_average([], 3).shape == (0,)
    with pytest.raises(ValueError, match="window=0 is not allowed"):
        leading_average([1.0], 0)


def test_settling_time():
    base = np.ones(6)
    assert settling_time(base, base, window=3) == 0
    assert settling_time([0, 1, 1, 1, 1, 1], base, window=1) == 1
    assert settling_time([0, 1, 1, 1, 1, 1], base, window=2) == 1  # the window adds no delay
    assert settling_time([0, 0, 0, 1, 1, 1], base, window=2) == 3
    assert settling_time([1, 1, 1, 1, 1, 0], base, window=2) is None  # off at the end
    assert settling_time([0.95, 1, 1, 1, 1, 1], base, window=1, rtol=0.1) == 0  # within 10%
    assert settling_time([0.85, 1, 1, 1, 1, 1], base, window=1, rtol=0.1) == 1
    # a blip after a good stretch restarts the count
    assert settling_time([0, 1, 1, 0, 1, 1], base, window=1) == 4
    assert settling_time([], [], window=2) is None
    # a baseline whose own (1-step) average swings between 0 and 1 (std 0.5): the band is
    # 2 x 0.5 = 1.0, not 10% of its mean 0.5, so a shift episode 0.8 off has settled, 1.2 not
    swinging = np.array([0.0, 1.0] * 3)
    assert settling_time(swinging - 0.8, swinging, window=1) == 0
    assert settling_time(np.r_[swinging[:2] - 1.2, swinging[2:]], swinging, window=1) == 2
    # the band is one-sided: doing better than the baseline is no deficit, so a policy that
    # overtakes the constant-w episode has settled (2 above for ever would never be "near" it)
    assert settling_time([0, 3, 3, 3, 3, 3], base, window=1) == 1
    assert settling_time(base + 2.0, base, window=2) == 0
    assert settling_time([3, 3, 3, 3, 3, 0.5], base, window=1) is None  # lagging at the end
    with pytest.raises(ValueError, match="same length"):
        settling_time([1.0], [1.0, 1.0])


def test_switch_windows():
    before, after = switch_windows(500, 500, 0, 1000, 1000, window=100)
    assert (before, after) == (range(400, 500), range(500, 600))
    # cut at the previous switch, the next switch and the episode's end
    before, after = switch_windows(500, 520, 450, 560, 1000, window=100)
    assert (before, after) == (range(450, 500), range(520, 560))
    before, after = switch_windows(500, 500, 0, 1000, 530, window=100)
    assert after == range(500, 530)
    before, after = switch_windows(500, 500, 0, 1000, 300, window=100)  # ended before
    assert len(before) == 0 and len(after) == 0


def test_switch_rows_count_falls_caused_by_a_switch():
    """Two episodes of 6 steps, a switch at 3: episode 0 falls at step 4 where its baseline
    ran to the end (caused by the switch); episode 1 falls at step 4 and so does its baseline
    (not caused)."""
    schedule = PreferenceSchedule.parse("1,0@0;0,1@3", 2)
    rewards = np.zeros((2, 6, 2))
    rewards[:, :, 1] = 1.0
    rewards[:, 5] = 0.0  # past the falls
    base = np.zeros((2, 2, 6, 2))
    base[:, :, :, 1] = 1.0
    frame = switch_rows(schedule, ("x", "y"), rewards, np.array([5, 5]), np.array([True, True]),
                        base, np.array([[6, 6], [6, 5]]),
                        np.array([[False, False], [False, True]]), window=2, settle_window=1)
    assert frame["fall_step"].tolist() == [4, 4]
    assert frame["baseline_fall_step"].isna().tolist() == [True, False]
    assert frame["baseline_fall_step"].iloc[1] == 4
    assert frame["caused_by_switch"].tolist() == [True, False]
    assert frame["after_steps"].tolist() == [2, 2]
    assert frame["after_utility"].tolist() == [2.0, 2.0]
    assert frame["before_utility"].tolist() == [0.0, 0.0]  # w = (1, 0) scores y = 0
    assert frame["settling_steps"].tolist() == [0, 0]


# --- the protocol on the closed-form task ------------------------------------------------------
def optimal_policy(obs: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The analytic optimum for the w it is given: reacts to a switch at once."""
    return np.repeat(optimal_action(w)[:, None, None], obs.shape[1], axis=1)


class LaggingPolicy:
    """The optimum for the w of the previous step (every copy runs all 5 steps, so the rows
    of consecutive calls are the same copies)."""

    def __init__(self):
        self.previous = None

    def __call__(self, obs: np.ndarray, w: np.ndarray) -> np.ndarray:
        use = w if self.previous is None else self.previous
        self.previous = w.copy()
        return optimal_policy(obs, use)


def test_optimal_policy_settles_at_once():
    """w = (1, 0) for steps 0-1, (0, 1) from step 2: the optimum earns (1, 0) then (0, 1) per
    step, the utility 1 at every step, exactly what the baseline with (0, 1) earns after the
    switch: settling time 0."""
    result = evaluate_shift("Analytic-2", optimal_policy, "1,0@0;0,1@2", episodes=2,
                            eval_seed=7)
    expected = np.array([[1, 0], [1, 0], [0, 1], [0, 1], [0, 1]], dtype=float)
    np.testing.assert_allclose(result.rewards, np.stack([expected] * 2), atol=1e-12)
    np.testing.assert_allclose(result.baseline_rewards[1, 0], [[0, 1]] * 5, atol=1e-12)
    np.testing.assert_allclose(result.baseline_rewards[0, 1], [[1, 0]] * 5, atol=1e-12)
    assert result.lengths.tolist() == [5, 5] and not result.terminated.any()
    assert result.env_steps == 2 * 3 * 5
    frame = result.to_frame(window=2, settle_window=2)
    assert frame["episode_seed"].tolist() == [7, 8]
    assert frame["settling_steps"].tolist() == [0, 0]
    row = frame.iloc[0]
    assert (row["switch_step"], row["reached_step"], row["before_steps"],
            row["after_steps"]) == (2, 2, 2, 2)
    assert row["before_utility"] == pytest.approx(2.0, abs=1e-12)
    assert row["after_utility"] == pytest.approx(2.0, abs=1e-12)
    assert row["baseline_after_utility"] == pytest.approx(2.0, abs=1e-12)
    assert [row["before_return_x"], row["before_return_y"]] == pytest.approx([2, 0], abs=1e-12)
    assert [row["after_return_x"], row["after_return_y"]] == pytest.approx([0, 2], abs=1e-12)
    assert (row["from_w_x"], row["to_w_y"]) == (1.0, 1.0)
    assert not frame["caused_by_switch"].any() and frame["fall_step"].isna().all()
    steps = result.step_frame()
    assert steps["shift_utility"].to_numpy() == pytest.approx([1.0] * 5)
    assert steps["baseline_utility"].to_numpy() == pytest.approx([1.0] * 5)
    assert steps["segment"].tolist() == [0, 0, 1, 1, 1]


def test_lagging_policy_settles_one_step_late():
    """Acting on the previous step's w, the policy plays (1, 0)'s optimum at step 2: reward
    (1, 0), utility 0 under (0, 1); from step 3 on it matches the baseline: settling time 1
    with any window that leaves a whole window after the late step (1 or 2 of the 3 steps
    compared); a window as long as the segment always holds the late step (never settles)."""
    for window in (1, 2):
        result = evaluate_shift("Analytic-2", LaggingPolicy(), "1,0@0;0,1@2")
        np.testing.assert_allclose(result.rewards[0, 2], [1, 0], atol=1e-12)
        frame = result.to_frame(window=2, settle_window=window)
        assert frame["settling_steps"].tolist() == [1]
        assert frame["after_utility"].iloc[0] == pytest.approx(1.0, abs=1e-12)
        assert frame["baseline_after_utility"].iloc[0] == pytest.approx(2.0, abs=1e-12)
    long = evaluate_shift("Analytic-2", LaggingPolicy(), "1,0@0;0,1@2").to_frame(
        settle_window=3)
    assert long["settling_steps"].isna().tolist() == [True]
    summary = shift_summary(frame)
    assert summary[["switch", "episodes", "settled", "median_settling_steps"]].values.tolist(
        ) == [[1, 1, 1, 1.0]]


def test_ramp_on_the_closed_form_task():
    """Ramp from (1, 0) to (0, 1) over steps 1-3: at step 2 the optimum for (0.5, 0.5) earns
    (sqrt(1/2), sqrt(1/2)); the new w is in force from step 3, where it settles at once."""
    result = evaluate_shift("Analytic-2", optimal_policy, "1,0@0;0,1@1~3")
    np.testing.assert_allclose(result.rewards[0, 2], [SQRT_HALF, SQRT_HALF], atol=1e-12)
    np.testing.assert_allclose(result.rewards[0, 3:], [[0, 1], [0, 1]], atol=1e-12)
    frame = result.to_frame(window=5, settle_window=2)
    row = frame.iloc[0]
    assert (row["switch_step"], row["reached_step"], row["after_steps"]) == (1, 3, 2)
    assert row["settling_steps"] == 0
    assert row["before_utility"] == pytest.approx(1.0)
    assert result.step_frame()["ramping"].tolist() == [False, True, True, False, False]


def test_evaluator_refuses_schedules_that_do_not_fit():
    with pytest.raises(PreferenceError, match="it has no switch"):
        ShiftEvaluator("Analytic-2", PreferenceSchedule.parse("1,0@0", 2))
    with pytest.raises(PreferenceError, match="past the episode's last step 4"):
        ShiftEvaluator("Analytic-2", PreferenceSchedule.parse("1,0@0;0,1@7", 2))
    with pytest.raises(PreferenceError, match="have 3 weights, but Analytic-2 has 2"):
        ShiftEvaluator("Analytic-2", PreferenceSchedule.parse("1,0,0@0;0,1,0@2", 3))
    with pytest.raises(ValueError, match="episodes=0 is not allowed"):
        ShiftEvaluator("Analytic-2", "1,0@0;0,1@2", episodes=0)


# --- run folders --------------------------------------------------------------------------------
def _untrained_run(root, method: str = "e2m2", seed: int = 0) -> RunDir:
    """A complete run of Analytic-2 whose policy.pt is a freshly initialised actor (what a run
    folder holds, without the training: a second instead of ten)."""
    from e2m2.envs import make_batched
    from e2m2.envs.dims import Dims
    from e2m2.io import atomic_torch_save
    from e2m2.learn.build import build_learner

    cfg = build_config("smoke", env="Analytic-2", method=method, seed=seed,
                       hidden_sizes="[16, 16]", critic_hidden_sizes="[16, 16]",
                       results_dir=str(root), reference_point="[0, 0]")
    run = RunDir(cfg.run_dir())
    dims = Dims.of(make_batched(cfg.env, 1))
    learner = build_learner(cfg.algorithm, dims, seeds=seed)
    run.write_config(cfg.to_dict())
    pd.DataFrame([{"env": cfg.env, "method": method, "seed": seed, "step": 300,
                   **{c: 0.0 for c in METRICS_COLUMNS[4:]}}]).to_csv(run.metrics, index=False)
    atomic_torch_save({"config_json": json.dumps(cfg.flat_json()),
                       "dims": learner.dims.as_list(), "actor": learner.actor_state(0)},
                      run.policy)
    run.write_run_json({"env": cfg.env, "method": method, "seed": seed})
    return run


@pytest.fixture(scope="module")
def analytic_run(tmp_path_factory):
    return _untrained_run(tmp_path_factory.mktemp("shift-runs"))


def _snapshot(folder) -> dict:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


@pytest.fixture
def no_work(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("work started although a value is wrong")

    monkeypatch.setattr(policy_module, "shift_trained_run", refuse)


def _one_line_error(capsys, argv) -> str:
    try:
        code = main(argv)
    except SystemExit as exit_:
        code = exit_.code
    err = capsys.readouterr().err
    assert code == 2, (argv, code, err)
    assert len(err.splitlines()) == 1 and err.startswith("error: "), err
    return err.strip()


def test_cli_checks_everything_before_any_work(analytic_run, tmp_path, capsys, no_work):
    run = str(analytic_run.path)
    before = _snapshot(analytic_run.path)
    cases = [
        (["--run-dir", run, "--shift", "1,0@0;0,1,0@2"],
         "error: --shift='1,0@0;0,1,0@2' is not allowed: segment 2 '0,1,0@2' has 3 weight(s), "
         "but Analytic-2 has 2 objectives; expected 2 weights per preference, e.g. '0.5,0.5@0'"),
        (["--run-dir", run, "--shift", "1,0@0;0,1@9"],
         "error: --shift='1,0@0;0,1@9' is not allowed: segment 2 '0,1@9' has step 9, past the "
         "episode's last step 4; expected integer steps >= 0 and < 5 (episodes last 5 steps)"),
        (["--run-dir", run, "--shift", "1,0@0"],
         "error: --shift='1,0@0' is not allowed: it has no switch; expected at least two "
         "segments, e.g. '0.9,0.1@0;0.1,0.9@500'"),
        (["--run-dir", run, "--shift", "1,0@0;0,1@2", "--episodes", "0"],
         "error: --episodes=0 is not allowed: an integer >= 1"),
        (["--run-dir", run, "--episodes", "2"],
         "error: --episodes=2 goes with --shift (episodes of a preference schedule); a sweep "
         "takes --episodes-per-preference"),
        (["--policy", "zero", "--shift", "1,0@0;0,1@2"],
         "error: --shift='1,0@0;0,1@2' needs --run-dir RUN (a trained run's policy), not "
         "--policy"),
    ]
    for argv, message in cases:
        assert _one_line_error(capsys, ["evaluate", *argv]) == message
    assert _snapshot(analytic_run.path) == before
    # a run without its policy.pt
    bare = tmp_path / "bare"
    bare.mkdir()
    for name in ("config.json", "metrics.csv", "run.json"):
        (bare / name).write_bytes(before[name])
    line = _one_line_error(capsys, ["evaluate", "--run-dir", str(bare), "--shift",
                                    "1,0@0;0,1@2"])
    assert line == (f"error: --run-dir={str(bare)!r} is not a complete run with its policy: it "
                    "has no policy.pt (every shipped run has its own: restore it with git, or "
                    "retrain the run here)")
    assert sorted(p.name for p in bare.iterdir()) == ["config.json", "metrics.csv", "run.json"]


def test_cli_writes_shift_csv_that_reads_back_through_its_schema(analytic_run, capsys):
    code = main(["evaluate", "--run-dir", str(analytic_run.path), "--shift",
                 "0.9,0.1@0;0.5,0.5@2~3", "--episodes", "2"])
    out = capsys.readouterr().out
    assert code == 0
    assert "e2m2 seed 0 on Analytic-2, schedule 0.9,0.1@0;0.5,0.5@2~3, 2 episode(s)" in out
    assert f"wrote {analytic_run.shift}" in out
    frame = analytic_run.read_shift()
    objectives = shift_objective_columns(("x", "y"))
    assert list(frame.columns) == [*SHIFT_COLUMNS, *objectives]
    assert frame[["env", "method", "seed", "step"]].drop_duplicates().values.tolist() == [
        ["Analytic-2", "e2m2", 0, 300]]
    assert frame["episode"].tolist() == [0, 1] and frame["switch"].tolist() == [1, 1]
    # a second evaluation leaves the run's shift.csv as it is: the reader's copy gets it
    stored = analytic_run.shift.read_bytes()
    with pytest.MonkeyPatch.context() as patch:
        from e2m2.runs import READER_DIR_VARIABLE

        patch.setenv(READER_DIR_VARIABLE, str(analytic_run.path.parent / "reader"))
        assert main(["evaluate", "--run-dir", str(analytic_run.path), "--shift",
                     "0.9,0.1@0;0.5,0.5@2~3"]) == 0
    assert "left as it is" in capsys.readouterr().out
    assert analytic_run.shift.read_bytes() == stored
    assert list((analytic_run.path.parent / "reader").rglob("shift.csv"))
    assert frame["schedule"].tolist() == ["0.9,0.1@0;0.5,0.5@2~3"] * 2
    assert frame["episode_seed"].tolist() == [1_000_000, 1_000_001]
    assert (frame["reached_step"] == 3).all() and (frame["episode_length"] == 5).all()
    # written and read back: the same numbers
    again = pd.read_csv(analytic_run.shift)
    pd.testing.assert_frame_equal(frame, again)

    # the schema names a damaged file's line and column
    damaged = pd.read_csv(analytic_run.shift, dtype=str)
    damaged.loc[0, "after_utility"] = "lots"
    damaged.to_csv(analytic_run.shift, index=False)
    header = list(damaged.columns)
    with pytest.raises(ResultsFileError, match=r"shift.csv line 2: column 'after_utility' holds "
                                               r"'lots'; expected a number"):
        analytic_run.read_shift()
    missing = [c for c in header if c != "to_w_y"]
    analytic_run.shift.write_text(",".join(missing) + "\n")
    with pytest.raises(ResultsFileError, match="lacks its objective columns"):
        analytic_run.read_shift()
    analytic_run.shift.unlink()
    with pytest.raises(FileNotFoundError, match="preference-shift evaluation is not made"):
        analytic_run.read_shift()


def test_write_shift_checks_its_rows(analytic_run):
    with pytest.raises(ValueError, match="shift rows lack the column"):
        analytic_run.write_shift(pd.DataFrame({"env": ["Analytic-2"]}))
    assert not analytic_run.has_shift()


# --- notebook 05 --------------------------------------------------------------------------------
def test_notebook_parameters_are_checked_before_any_work(tmp_path, no_work):
    root = tmp_path / "results"
    for method in pipeline.SHIFT_METHODS:
        _untrained_run(root, method)
    good = dict(results_dir=str(root), env="Analytic-2", seed=0,
                shift="1,0@0;0,1@2", episodes=1)
    runs, schedule, episodes, stem = pipeline.check_shift_parameters(**good)
    assert sorted(runs) == ["e2m2", "moma-td3"] and schedule.switch_steps == [2]
    assert stem == root / "figures" / "preference_shift_Analytic-2"
    cases = [
        (dict(env="Ant-9x9"), "env='Ant-9x9' is not allowed: one of "),
        (dict(seed=-1), "seed=-1 is not allowed: an integer >= 0"),
        (dict(episodes="0"), "episodes='0' is not allowed: an integer >= 1"),
        (dict(results_dir=str(root / "smoke")), f"results_dir={str(root / 'smoke')!r} is not "
                                                "allowed: every set is now results/<set>/"),
        (dict(shift="1,0@0;0,1@5"), "shift='1,0@0;0,1@5' is not allowed: segment 2 '0,1@5' has "
                                    "step 5, past the episode's last step 4"),
        (dict(seed=3), "env='Analytic-2', seed=3: the e2m2 run is missing: run_dir="),
    ]
    for change, message in cases:
        with pytest.raises(ConfigError) as info:
            pipeline.check_shift_parameters(**{**good, **change})
        assert str(info.value).startswith(message), str(info.value)
    assert not (root / "figures").exists()


def test_notebook_helper_writes_both_runs_and_the_figure(tmp_path):
    root = tmp_path / "results"
    runs = [_untrained_run(root, method) for method in pipeline.SHIFT_METHODS]
    outcome = pipeline.run_preference_shift(str(root), "Analytic-2", 0,
                                            "1,0@0;0,1@2", 1, progress=False)
    assert all(run.has_shift() for run in runs)
    assert outcome.summary["method"].tolist() == ["e2m2", "moma-td3"]
    assert sorted(p.name for p in (root / "figures").iterdir()) == [
        "preference_shift_Analytic-2.pdf", "preference_shift_Analytic-2.png"]
    assert set(outcome.steps["method"]) == {"e2m2", "moma-td3"} and len(outcome.steps) == 10


def test_the_shift_command_is_the_notebooks_pipeline(tmp_path, capsys):
    arguments = list(inspect.signature(pipeline.run_preference_shift).parameters)
    assert [a for a in arguments if a != "progress"] == list(notebook_support.SHIFT_PARAMETERS)
    root = tmp_path / "results"
    runs = [_untrained_run(root, method) for method in pipeline.SHIFT_METHODS]
    code = main(["preference-shift", "--results-dir", str(root),
                 "--env", "Analytic-2", "--shift", "1,0@0;0,1@2", "--no-progress"])
    out = capsys.readouterr().out
    assert code == 0 and all(run.has_shift() for run in runs)
    figure = root / "figures" / "preference_shift_Analytic-2.png"
    assert str(figure) in out and figure.is_file()
    assert "settling_steps" in out and "moma-td3" in out
    assert _one_line_error(capsys, ["preference-shift", "--results-dir", str(root),
                                    "--env", "Analytic-2", "--episodes", "0"]
                           ) == "error: episodes=0 is not allowed: an integer >= 1"


def test_plot_preference_shift_draws_restarted_moving_averages():
    """Two methods, 4 steps, a switch at 2: the 2-step trailing mean restarts at the switch,
    and nothing is drawn past an episode's end (NaN)."""
    from e2m2.analysis.plots_shift import plot_preference_shift

    steps = pd.DataFrame({
        "method": ["moma-td3"] * 4 + ["e2m2"] * 4, "step": [0, 1, 2, 3] * 2,
        "segment": [0, 0, 1, 1] * 2, "ramping": [False] * 8,
        "w_x": [1, 1, 0, 0] * 2, "w_y": [0, 0, 1, 1] * 2,
        "shift_utility": [1, 3, 10, 20, 1, 1, 2, np.nan],
        "baseline_utility": [1, 3, 4, 4, 1, 1, 2, 2]})
    fig, plotted = plot_preference_shift(steps, window=2)
    assert plotted["method"].tolist() == ["e2m2"] * 4 + ["moma-td3"] * 4  # E2M2 first
    np.testing.assert_array_equal(plotted["shift_average"],
                                  [1, 1, 2, np.nan, 1, 2, 10, 15])
    np.testing.assert_array_equal(plotted["baseline_average"], [1, 1, 2, 2, 1, 2, 4, 4])
    assert [ax.get_title() for ax in fig.axes] == ["E2M2", "MOMA-AC (TD3, parameter-matched)"]
    with pytest.raises(ValueError, match="window=0 is not allowed"):
        plot_preference_shift(steps, window=0)
