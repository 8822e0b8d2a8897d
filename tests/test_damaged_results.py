"""Damaged or foreign results files: one clear line, exit 2, nothing half-written.

A copy of the shipped ``results/quick/Ant-2x4`` runs is damaged one way at a time (a file cut
off mid-row, an empty file, a missing column, a value that is not a number, another run's
rows, invalid JSON, an empty results folder, ...). ``python -m e2m2 figures`` must then exit 2
with exactly one stderr line naming the file and its line or column, and write nothing; every
other reader of run files (the notebooks' helpers, the plan, ``evaluate --run-dir``, a
training appending to its files) stops with the same :class:`ResultsFileError`.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pandas as pd
import pytest

from e2m2 import runs
from e2m2.config import ConfigError, build_config
from e2m2.launch import notebook_support, plan
from e2m2.launch.cli import main
from e2m2.runs import ResultsFileError, RunDir

REPO = Path(__file__).resolve().parent.parent
SHIPPED = REPO / "results" / "quick" / "Ant-2x4"
PROFILE = "quick"


@pytest.fixture
def results(tmp_path) -> Path:
    """A results root holding a copy of the shipped quick runs (no figures, no summary)."""
    root = tmp_path / "results"
    shutil.copytree(SHIPPED, root / PROFILE / SHIPPED.name)
    return root


def _run(results: Path, method: str = "e2m2", seed: int = 0) -> RunDir:
    return RunDir(results / PROFILE / SHIPPED.name / method / f"seed{seed}")


def _snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file()}


def _figures(results: Path, capsys) -> tuple[int, list[str], str]:
    """``python -m e2m2 figures`` in-process: exit code, stderr lines, stdout."""
    code = main(["figures", "--results-dir", str(results / PROFILE)])
    captured = capsys.readouterr()
    return code, captured.err.splitlines(), captured.out


# --- the damage, one way at a time -------------------------------------------------------------
def _lines(path: Path) -> list[str]:
    return path.read_text().splitlines(keepends=True)


def _write_lines(path: Path, lines: list[str]) -> None:
    path.write_text("".join(lines))


def _cut_mid_row(path: Path) -> str:
    lines = _lines(path)
    last = lines[-1]
    _write_lines(path, [*lines[:-1], last[: len(last) // 3]])
    return f"{path} line {len(lines)} has "


def _cut_in_last_field(path: Path) -> str:
    text = path.read_text()
    path.write_text(text[:-3])  # "...,0.0\n" -> "...,0." : as many fields, but cut off
    return f"{path} line {len(text.splitlines())} does not end with a newline"


def _set_cell(path: Path, line: int, column: str, value: str) -> None:
    lines = _lines(path)
    header = lines[0].rstrip("\n").split(",")
    cells = lines[line - 1].rstrip("\n").split(",")
    cells[header.index(column)] = value
    lines[line - 1] = ",".join(cells) + "\n"
    _write_lines(path, lines)


def _drop_column(path: Path, column: str) -> None:
    pd.read_csv(path).drop(columns=column).to_csv(path, index=False, lineterminator="\n")


Damage = Callable[[Path], str]
"""Damages a results root in place; returns what the error line must contain."""


def _in(method: str, seed: int, file: str, change: Callable[[Path], str]) -> Damage:
    """``change`` applied to the run's file ``file`` (a RunDir property name)."""
    return lambda results: change(getattr(_run(results, method, seed), file))


def _cell(method, seed, file, line, column, value, expected) -> Damage:
    def change(path):
        _set_cell(path, line, column, value)
        return f"{path} line {line}: {expected}"
    return _in(method, seed, file, change)


def _without(method, seed, file, column, expected) -> Damage:
    def change(path):
        _drop_column(path, column)
        return f"{path} {expected}"
    return _in(method, seed, file, change)


def _holding(method, seed, file, data: bytes, expected) -> Damage:
    def change(path):
        path.write_bytes(data)
        return f"{path} {expected}"
    return _in(method, seed, file, change)


def _copied(method, seed, file, source: tuple[str, int], expected) -> Damage:
    def damage(results):
        path = getattr(_run(results, method, seed), file)
        shutil.copy(getattr(_run(results, *source), file), path)
        return f"{path} {expected}"
    return damage


def _blank_line(path):
    lines = _lines(path)
    _write_lines(path, [*lines[:3], "\n", *lines[3:]])
    return f"{path} line 4 is empty; expected the header's 9 comma-separated fields"


def _extra_field(path):
    lines = _lines(path)
    lines[6] = lines[6].rstrip("\n") + ",1.0\n"
    _write_lines(path, lines)
    return f"{path} line 7 has 12 fields; expected the header's 11"


def _without_reference_point(path):
    document = json.loads(path.read_text())
    del document["config"]["reference_point"]
    path.write_text(json.dumps(document))
    return f"{path} has no 'reference_point' in its \"config\""


def _cut_json(path):
    path.write_text(path.read_text()[:200])
    return f"{path} is not valid JSON (line "


def _lost_metrics(results):
    run = _run(results, seed=1)
    run.metrics.unlink()
    return f"{run.metrics} not found, but run.json is there"


def _no_runs(results):
    shutil.rmtree(results / PROFILE / SHIPPED.name)
    return (f"results_dir={str(results / PROFILE)!r} is not allowed: {results / PROFILE} holds no "
            "complete run")


def _no_profile_folder(results):
    shutil.rmtree(results / PROFILE)
    return (f"results_dir={str(results / PROFILE)!r} is not allowed: {results / PROFILE} does not "
            "exist")


DAMAGES: dict[str, Damage] = {
    # cut off
    "cut_metrics": _in("e2m2", 0, "metrics", _cut_mid_row),
    "cut_evaluations": _in("moma-td3", 1, "evaluations", _cut_mid_row),
    "cut_sweep": _in("moma-td3", 0, "sweep", _cut_mid_row),
    "cut_in_the_last_field": _in("e2m2", 0, "metrics", _cut_in_last_field),
    "blank_line": _in("e2m2", 0, "metrics", _blank_line),
    "extra_field": _in("e2m2", 0, "evaluations", _extra_field),
    # empty, not text
    "empty_metrics": _holding("e2m2", 0, "metrics", b"", "is empty (0 bytes); expected a CSV "
                              "header with the columns env, method"),
    "empty_sweep": _holding("e2m2", 1, "sweep", b"", "is empty (0 bytes)"),
    "not_text": _holding("e2m2", 0, "metrics", b"\xff\xfe\x00garbage",
                         "is not UTF-8 text (byte 0)"),
    # a missing column
    "missing_metric_column": _without("e2m2", 0, "metrics", "hypervolume",
                                      "lacks the column(s) hypervolume; expected the columns "
                                      "env, method, seed"),
    "missing_key_column": _without("moma-td3", 0, "evaluations", "pref_index",
                                   "lacks the column(s) pref_index"),
    "missing_objective_column": _without("e2m2", 0, "sweep", "return_speed",
                                         "lacks its objective columns: expected one "
                                         "w_<objective> and one return_"),
    # a value that is not a number, an empty key
    "not_a_number": _cell("e2m2", 0, "metrics", 3, "hypervolume", "abc",
                          "column 'hypervolume' holds 'abc'; expected a number"),
    "not_a_number_in_an_objective": _cell("moma-td3", 1, "sweep", 40, "return_efficiency",
                                          "-12x", "column 'return_efficiency' holds '-12x'; "
                                          "expected a number"),
    "empty_key_cell": _cell("e2m2", 0, "evaluations", 9, "step", "", "column 'step' is empty"),
    # another run's rows
    "another_runs_row": _cell("e2m2", 0, "evaluations", 5, "method", "moma-td3",
                              "method='moma-td3', but this run is Ant-2x4/e2m2/seed0 ("),
    "another_runs_file": _copied("e2m2", 0, "sweep", ("e2m2", 1),
                                 "line 2: seed=1, but this run is Ant-2x4/e2m2/seed0"),
    "another_methods_metrics": _copied("moma-td3", 1, "metrics", ("e2m2", 1),
                                       "line 2: method='e2m2', but this run is "
                                       "Ant-2x4/moma-td3/seed1"),
    # JSON
    "invalid_config_json": _in("e2m2", 0, "config", _cut_json),
    "config_json_not_an_object": _holding("e2m2", 1, "config", b"[1, 2]\n",
                                          "holds a JSON list; expected a JSON object"),
    "config_without_reference_point": _in("e2m2", 0, "config", _without_reference_point),
    "invalid_run_json": _holding("moma-td3", 0, "run_json", b'{"env": "Ant-2x4", ',
                                 "is not valid JSON (line 1 column 20: Expecting property"),
    "empty_run_json": _holding("moma-td3", 0, "run_json", b"",
                               "is empty (0 bytes); expected a JSON object"),
    # folders
    "lost_metrics": _lost_metrics,
    "empty_results_folder": _no_runs,
    "no_profile_folder": _no_profile_folder,
}


@pytest.mark.parametrize("damage", sorted(DAMAGES))
def test_figures_stop_with_one_line_naming_the_file_and_write_nothing(results, capsys, damage):
    expected = DAMAGES[damage](results)
    before = _snapshot(results)
    code, err, out = _figures(results, capsys)
    assert code == 2, err
    assert len(err) == 1 and err[0].startswith("error: "), err
    assert expected in err[0], err[0]
    assert out == ""
    assert _snapshot(results) == before  # no figure, no summary, no file touched


def test_the_undamaged_copy_draws(results, capsys):
    """The copy is complete: the damage alone makes the runs above fail."""
    code, err, out = _figures(results, capsys)
    assert code == 0, err
    assert (results / PROFILE / "figures" / "figure1_hypervolume.png").is_file()
    assert (results / PROFILE / "summary.md").is_file()


def test_previous_figures_are_left_as_they_were(results, capsys):
    assert _figures(results, capsys)[0] == 0
    before = {p: (p.stat().st_ino, p.stat().st_mtime_ns) for p in results.rglob("*")
              if p.is_file()}
    DAMAGES["not_a_number"](results)
    assert _figures(results, capsys)[0] == 2
    after = {p: (p.stat().st_ino, p.stat().st_mtime_ns) for p in results.rglob("*")
             if p.is_file()}
    damaged = _run(results).metrics
    assert {p: v for p, v in after.items() if p != damaged} == {
        p: v for p, v in before.items() if p != damaged}


def test_the_command_line_exits_2_without_a_traceback(results):
    expected = DAMAGES["cut_metrics"](results)
    done = subprocess.run([sys.executable, "-m", "e2m2", "figures", "--results-dir",
                           str(results / PROFILE)], capture_output=True, text=True,
                          timeout=120, check=False, cwd=REPO)
    assert done.returncode == 2, done.stderr[-2000:]
    assert done.stderr.splitlines() == [done.stderr.strip()] and expected in done.stderr
    assert "Traceback" not in done.stderr and done.stdout == ""
    assert not (results / PROFILE / "figures").exists()


# --- every reader: the same error --------------------------------------------------------------
def test_the_error_is_a_config_error():
    assert issubclass(ResultsFileError, ConfigError)


def test_run_folder_readers_check_each_file(results):
    run = _run(results)
    DAMAGES["cut_metrics"](results)
    for read in (run.read_metrics, run.read, lambda: runs.load_results(results)):
        with pytest.raises(ResultsFileError, match=r"metrics\.csv line \d+ has"):
            read()
    DAMAGES["invalid_config_json"](results)
    with pytest.raises(ResultsFileError, match=r"config\.json is not valid JSON"):
        run.read_config()
    other = _run(results, "moma-td3", 0)
    DAMAGES["invalid_run_json"](results)
    with pytest.raises(ResultsFileError, match=r"run\.json is not valid JSON"):
        other.read_run_json()
    assert not other.is_complete()  # completeness stays a question, not an error


def test_train_log_and_episodes_are_checked(tmp_path):
    run = RunDir(tmp_path)
    run.write_config({"env": "Analytic-2", "seed": 0, "algorithm": {"method": "e2m2"}})
    run.write_train_log([{"step": 10, "name": "critic_loss", "agent": None, "expert": None,
                          "value": 1.5},
                         {"step": 10, "name": "router_entropy", "agent": 0, "expert": None,
                          "value": 0.7}])
    assert run.read_train_log()["value"].tolist() == [1.5, 0.7]
    _set_cell(run.train_log, 3, "value", "oops")
    with pytest.raises(ResultsFileError, match=r"train_log\.csv line 3: column 'value' holds "
                                               "'oops'; expected a number"):
        notebook_support.read_training_logs(run.path)
    # the first release's wide form is read into the long form the figures draw...
    pd.DataFrame({"step": [10, 20], "critic_loss": [1.5, 1.2], "router_entropy_agent1": [
        None, 0.6], "expert_util_agent1_expert2": [None, 0.25]}).to_csv(run.train_log,
                                                                        index=False)
    long = run.read_train_log()
    assert long["name"].tolist() == ["critic_loss", "critic_loss", "router_entropy",
                                     "expert_utilisation"]
    assert long["agent"].tolist()[2:] == [1, 1] and long["expert"].tolist()[3] == 2
    assert long["value"].tolist() == [1.5, 1.2, 0.6, 0.25]
    # ...and checked like it
    _set_cell(run.train_log, 2, "critic_loss", "oops")
    with pytest.raises(ResultsFileError, match=r"train_log\.csv line 2: column 'critic_loss'"):
        run.read_train_log()
    run.write_episodes([{"step": 5, "length": 5, "terminated": True, "w_x": 0.5, "w_y": 0.5,
                         "return_x": 1.0, "return_y": 2.0}] * 2)
    assert run.read_episodes()["terminated"].tolist() == [True, True]
    _cut_mid_row(run.episodes)
    with pytest.raises(ResultsFileError, match=r"episodes\.csv line 3 has 3 fields \(cut off"):
        run.read_episodes()


def test_a_training_does_not_append_to_a_damaged_file(tmp_path):
    frame = runs.evaluation_frame(env="Analytic-2", method="e2m2", seed=0, step=0,
                                  objectives=("x", "y"), preferences=[[0.5, 0.5]],
                                  returns=[[1.0, 2.0]], episode_lengths=[5], terminated=[0])
    row = dict(env="Analytic-2", method="e2m2", seed=0, step=0, hypervolume=1.0, eum=1.0,
               cardinality=1, sparsity=0.0, wall_time_s=0.1)
    runs.append_evaluation(tmp_path, row, frame)
    run = RunDir(tmp_path)
    _set_cell(run.metrics, 2, "eum", "abc")
    before = run.metrics.read_bytes()
    with pytest.raises(ResultsFileError, match=r"metrics\.csv line 2: column 'eum' holds 'abc'"):
        runs.append_evaluation(tmp_path, {**row, "step": 10}, frame.assign(step=10))
    assert run.metrics.read_bytes() == before


def test_the_sweep_notebook_stops_on_a_damaged_stored_sweep(results):
    """02 on a run trained elsewhere (sweep, no policy) shows the stored sweep: read checked.
    (Shipped runs carry their policy.pt, so this copy drops it.)"""
    expected = DAMAGES["not_a_number_in_an_objective"](results)
    _run(results, "moma-td3", 1).policy.unlink()
    with pytest.raises(ConfigError) as info:
        notebook_support.sweep_policy(_run(results, "moma-td3", 1).path, 100, 1)
    assert expected in str(info.value) and "\n" not in str(info.value)


def test_the_plan_stops_on_a_damaged_partial_run(tmp_path, capsys):
    cfg = build_config("smoke", env="Analytic-2", method="e2m2", seed=0,
                       results_dir=str(tmp_path), reference_point=[0, 0])
    run = RunDir(cfg.run_dir())
    run.write_config(cfg.to_dict())
    frame = runs.evaluation_frame(env=cfg.env, method="e2m2", seed=0, step=0,
                                  objectives=("x", "y"), preferences=[[0.5, 0.5]],
                                  returns=[[1.0, 2.0]], episode_lengths=[5], terminated=[0])
    runs.append_evaluation(run.path, dict(env=cfg.env, method="e2m2", seed=0, step=0,
                                          hypervolume=1.0, eum=1.0, cardinality=1,
                                          sparsity=0.0, wall_time_s=0.1), frame)
    run.checkpoint_dir.mkdir()
    (run.checkpoint_dir / runs.checkpoint_name(0)).write_bytes(b"")
    _set_cell(run.metrics, 2, "seed", "3")
    with pytest.raises(ResultsFileError, match="line 2: seed=3, but this run is "
                                               "Analytic-2/e2m2/seed0"):
        plan.plan_runs("smoke", "Analytic-2", ["e2m2"], [0], str(tmp_path))
    code = main(["plan", "--profile", "smoke", "--env", "Analytic-2", "--methods", "e2m2",
                 "--seeds", "0", "--results-dir", str(tmp_path)])
    captured = capsys.readouterr()
    assert code == 2 and captured.out == ""
    assert len(captured.err.splitlines()) == 1 and str(run.metrics) in captured.err


def test_evaluate_run_dir_stops_on_damaged_metrics(tmp_path, capsys):
    from e2m2.learn.loop import train

    cfg = build_config("smoke", env="Analytic-2", method="moma-td3", seed=0,
                       results_dir=str(tmp_path), total_steps=120, start_steps=40,
                       eval_every=120, n_eval_preferences=2, checkpoint_every=1000,
                       log_every=40, batch_size=16, buffer_size=120, hidden_sizes=[8],
                       critic_hidden_sizes=[8], reference_point=[0, 0])
    run = RunDir(train(cfg, progress=False).run_dir)
    assert run.has_policy()
    expected = _cut_mid_row(run.metrics)
    code = main(["evaluate", "--run-dir", str(run.path), "--n-preferences", "3"])
    captured = capsys.readouterr()
    assert code == 2, captured.err
    assert captured.err.splitlines() == [captured.err.strip()] and expected in captured.err
    assert not run.has_sweep()


def test_a_run_of_an_earlier_version_reads_the_defaults_of_the_fields_it_lacks(tmp_path):
    # observations, episodes_per_preference and precision came after the first sets: one rule
    # (RunDir.config_field) gives every reader (summary, sets table, verify, zero-torque) the
    # default such a run trained with, and a field that is simply missing stays an error
    (tmp_path / "config.json").write_text(json.dumps(
        {"config": {"env": "Ant-2x4", "seed": 0, "algorithm": {"method": "e2m2"}}}))
    run = RunDir(tmp_path)
    assert [run.config_field(name) for name in runs.FIELDS_ADDED_LATER] == ["paper", 1, "fp32"]
    assert [build_config("paper").observations, build_config("paper").episodes_per_preference,
            build_config("paper").algorithm.precision] == ["paper", 1, "fp32"]
    (tmp_path / "config.json").write_text(json.dumps(
        {"config": {"env": "Ant-2x4", "observations": "mamujoco",
                    "algorithm": {"method": "e2m2", "precision": "bf16"}}}))
    assert run.config_field("observations") == "mamujoco"
    assert run.config_field("precision") == "bf16"
    with pytest.raises(ResultsFileError, match="has no 'eval_seed'"):
        run.config_field("eval_seed")
