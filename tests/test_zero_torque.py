"""The zero-torque reference of a set: written once with the set's protocol, then read by the
summary, which counts the preferences whose point the zero-torque policy dominates."""

from __future__ import annotations

import numpy as np
import pandas as pd

from e2m2.analysis import reliability
from e2m2.analysis.report import ZERO_TORQUE_FILE, make_figures
from e2m2.eval.sweep import SweepEvaluator, zero_policy
from e2m2.launch.cli import main
from e2m2.launch.zero_torque import run_front_size, write_zero_torque
from e2m2.preferences import evaluation_sweep
from e2m2.runs import RunDir


def test_dominated_by_is_pareto_dominance_row_by_row():
    points = np.array([[1.0, -1.0], [1.0, 0.0], [2.0, -5.0], [0.5, 0.0]])
    reference = np.array([[1.0, 0.0]] * 4)
    # equal in speed and better in efficiency; equal; faster; slower at equal efficiency
    np.testing.assert_array_equal(reliability.dominated_by(points, reference),
                                  [True, False, False, True])


def test_zero_torque_markdown_counts_dominated_preferences_per_seed():
    front = pd.DataFrame({
        "env": "Ant-2x4", "method": "e2m2", "seed": [0, 0, 0, 0, 1, 1, 1, 1],
        "pref_index": [0, 1, 2, 3] * 2, "w_speed": [0.1, 0.2, 0.6, 0.9] * 2,
        "w_efficiency": [0.9, 0.8, 0.4, 0.1] * 2,
        "return_speed": [10.0, 20.0, 2000.0, 3000.0, 10.0, 1500.0, 900.0, 3000.0],
        "return_efficiency": [-5.0, -5.0, -500.0, -900.0, -5.0, -50.0, -1.0, -900.0]})
    zero = {"Ant-2x4": pd.DataFrame({"env": "Ant-2x4", "pref_index": [0, 1, 2, 3],
                                     "return_speed": [1000.0] * 4,
                                     "return_efficiency": [0.0] * 4})}
    text = reliability.zero_torque_markdown(front, zero, "final policies' sweeps")
    # seed 0: preferences 0 and 1 dominated (2 of 4); seed 1: 0 and 2 (2 of 4); w <= 0.2:
    # seed 0 both (100%), seed 1 one of two (50%)
    assert "| Ant-2x4 | E2M2 | (1,000.0, 0.0) | 50% (50%-50%) | 75% (50%-100%) |" in text
    assert reliability.zero_torque_markdown(front, {}, "x") == ""


def test_each_front_is_compared_with_the_zero_torque_sweep_of_its_own_size():
    """An outer-loop MA-TD3 front has its P points, whose evaluation seeds are those of a
    P-preference sweep: it is compared with that sweep, not with the first P rows of the
    100-preference one; a front size without a sweep is named, not guessed."""
    def front_of(method, n, speed):
        return pd.DataFrame({"env": "Ant-2x4", "method": method, "seed": 0,
                             "pref_index": range(n), "w_speed": np.linspace(0.1, 0.9, n),
                             "w_efficiency": 1 - np.linspace(0.1, 0.9, n),
                             "return_speed": speed, "return_efficiency": -1.0})
    zero = pd.DataFrame({"env": "Ant-2x4", "n_preferences": [4] * 4 + [2] * 2,
                         "pref_index": [0, 1, 2, 3, 0, 1],
                         "return_speed": [900.0] * 4 + [1100.0] * 2,
                         "return_efficiency": 0.0})
    sweeps = reliability.zero_torque_sweeps(zero)
    assert sorted(sweeps) == [2, 4] and len(sweeps[2]) == 2
    legacy = zero[zero["n_preferences"] == 4].drop(columns="n_preferences")
    assert list(reliability.zero_torque_sweeps(legacy)) == [4]
    # 1,000 beats the 4-preference sweep's 900 but not the 2-preference sweep's 1,100
    front = pd.concat([front_of("e2m2", 4, 1000.0), front_of("ma-td3", 2, 1000.0),
                       front_of("moma-td3", 3, 1000.0)])
    text = reliability.zero_torque_markdown(front, {"Ant-2x4": zero}, "sweeps")
    assert "| Ant-2x4 | E2M2 | (900.0, 0.0) | 0% (0%-0%) | 0% (0%-0%) |" in text
    assert "| Ant-2x4 | Outer-loop MA-TD3 | (1,100.0, 0.0) | 100% (100%-100%) | 100% " in text
    assert ("no zero-torque sweep of its 3 preferences (`python -m e2m2 zero-torque` adds "
            "it)") in text


def test_a_front_size_the_stored_file_lacks_is_swept_and_added(tiny_set, tmp_path):
    import shutil

    root = tmp_path / "results"
    shutil.copytree(tiny_set, root)
    env_dir = root / "Analytic-2"
    (env_dir / ZERO_TORQUE_FILE).unlink(missing_ok=True)
    [(path, written)] = write_zero_torque(root, progress=False)
    # a file written before the column: one sweep of the runs' 3 preferences
    legacy = pd.read_csv(path).drop(columns="n_preferences")
    legacy.to_csv(path, index=False)
    assert write_zero_torque(root, progress=False) == [(path, False)]
    # a run whose last evaluation (no sweep) has 2 points, as an outer-loop MA-TD3 run has
    # its P sub-policies' whatever n_eval_preferences says, joins the set
    shutil.copytree(env_dir / "e2m2" / "seed0", env_dir / "e2m2" / "seed9")
    joined = RunDir(env_dir / "e2m2" / "seed9")
    evaluations = joined.read_evaluations()
    last = evaluations["step"] == evaluations["step"].max()
    evaluations[~last | (evaluations["pref_index"] < 2)].to_csv(
        joined.path / "evaluations.csv", index=False)
    assert not joined.has_sweep() and joined.config_field("n_eval_preferences") == 3
    assert run_front_size(joined) == 2
    assert write_zero_torque(root, progress=False) == [(path, True)]
    stored = pd.read_csv(path)
    assert list(stored.columns[:2]) == ["env", "n_preferences"]
    assert stored["n_preferences"].tolist() == [2, 2, 3, 3, 3]
    pd.testing.assert_frame_equal(
        stored[stored["n_preferences"] == 3].drop(columns="n_preferences").reset_index(
            drop=True), legacy, check_dtype=False)
    run = RunDir(env_dir / "e2m2" / "seed0")
    evaluator = SweepEvaluator("Analytic-2", evaluation_sweep(2, 2),
                               run.config_field("episodes_per_preference"),
                               run.config_field("eval_seed"))
    two = evaluator.run(zero_policy(evaluator.env.action_dim)).to_frame()
    pd.testing.assert_frame_equal(
        stored[stored["n_preferences"] == 2].drop(columns=["env", "n_preferences"]).reset_index(
            drop=True), two, check_dtype=False)
    assert write_zero_torque(root, progress=False) == [(path, False)]
    # the same sizes written at once, fresh: the same bytes (sorted by size, not by arrival)
    both = path.read_bytes()
    path.unlink()
    assert write_zero_torque(root, progress=False) == [(path, True)]
    assert path.read_bytes() == both


def test_zero_torque_file_is_the_zero_policy_under_the_sets_protocol(tiny_set, capsys,
                                                                     monkeypatch):
    import e2m2.launch.zero_torque

    made = []

    class Recorded(SweepEvaluator):
        def __init__(self, env, preferences, episodes, eval_seed, **kwargs):
            made.append((env, len(preferences), episodes, eval_seed, kwargs))
            super().__init__(env, preferences, episodes, eval_seed, **kwargs)

    monkeypatch.setattr(e2m2.launch.zero_torque, "SweepEvaluator", Recorded)
    [(path, written)] = write_zero_torque(tiny_set, progress=False)
    monkeypatch.undo()
    assert written and path == tiny_set / "Analytic-2" / ZERO_TORQUE_FILE
    stored = pd.read_csv(path)
    run = RunDir(tiny_set / "Analytic-2" / "e2m2" / "seed0")  # the set's protocol: 2 episodes
    assert run.config_field("episodes_per_preference") == 2
    # the Analytic task is deterministic, so only the arguments can show the protocol
    assert made == [("Analytic-2", 3, 2, run.config_field("eval_seed"),
                     {"observations": run.config_field("observations")})]
    evaluator = SweepEvaluator("Analytic-2", evaluation_sweep(3, 2), 2,
                               run.config_field("eval_seed"))
    expected = evaluator.run(zero_policy(evaluator.env.action_dim)).to_frame()
    assert len(stored) == 3 and (stored["n_preferences"] == 3).all()
    pd.testing.assert_frame_equal(stored.drop(columns=["env", "n_preferences"]), expected,
                                  check_dtype=False)
    before = path.read_bytes()
    assert main(["zero-torque", "--results-dir", str(tiny_set), "--no-progress"]) == 0
    assert "is stored: left as it is" in capsys.readouterr().out
    assert path.read_bytes() == before
    make_figures(tiny_set)
    text = (tiny_set / "summary.md").read_text()
    assert "### Dominated by the zero-torque policy" in text
    assert "| Analytic-2 | E2M2 |" in text


def test_zero_torque_refuses_a_missing_folder(tmp_path, capsys):
    assert main(["zero-torque", "--results-dir", str(tmp_path / "nope")]) == 2
    assert "--results-dir=" in capsys.readouterr().err
