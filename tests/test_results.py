"""Run folders (RunDir): round trip, idempotent appends, atomic writes, completeness, loading;
and the statistics over runs (aggregation, summary)."""

import json
import math
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from e2m2 import runs
from e2m2.analysis.report import summary_markdown
from e2m2.analysis.stats import SUMMARY_COLUMNS, aggregate, summarize
from e2m2.config import ConfigError
from e2m2.io import atomic_write_json, atomic_write_text, provenance
from e2m2.runs import (
    IncompleteRunError,
    ResultsFileError,
    RunDir,
    append_evaluation,
    evaluation_frame,
    is_complete,
    load_results,
    read_run,
    set_provenance,
    shipped_sets,
    write_config,
    write_run_json,
)

OBJECTIVES = ("speed", "efficiency")


def metrics_row(env="Ant-2x4", method="e2m2", seed=0, step=1000, hv=10.0, **kw):
    row = dict(env=env, method=method, seed=seed, step=step, hypervolume=hv, eum=1.5,
               cardinality=3, sparsity=0.25, wall_time_s=12.5)
    row.update(kw)
    return row


def eval_rows(env="Ant-2x4", method="e2m2", seed=0, step=1000, n=3, offset=0.0):
    w0 = np.linspace(0.01, 0.99, n)
    prefs = np.stack([w0, 1 - w0], axis=1)
    returns = np.stack([100 * w0 + offset, -1000 * w0 + offset], axis=1)
    return evaluation_frame(env=env, method=method, seed=seed, step=step, objectives=OBJECTIVES,
                            preferences=prefs, returns=returns,
                            episode_lengths=np.full(n, 1000), terminated=np.zeros(n, bool))


def record(run_dir, step, hv, env="Ant-2x4", method="e2m2", seed=0, **kw):
    append_evaluation(run_dir, metrics_row(env, method, seed, step, hv, **kw),
                      eval_rows(env, method, seed, step))


# --- round trip ------------------------------------------------------------------------------
def test_round_trip_write_and_read(tmp_path):
    run = tmp_path / "quick" / "Ant-2x4" / "e2m2" / "seed0"
    config = {"env": "Ant-2x4", "method": "e2m2", "seed": 0, "reference_point": [0.0, -3000.0]}
    written = write_config(run, config, extra={"torch": {"threads": 1}})
    assert not is_complete(run)
    record(run, 1000, 10.0)
    record(run, 2000, 20.0)
    write_run_json(run, {"final_step": 2000, "hypervolume": np.float64(20.0)})
    assert is_complete(run)

    document, metrics, evaluations = read_run(run)
    assert document == written
    assert document["config"] == config and document["torch"] == {"threads": 1}
    assert set(document) == {"config", "provenance", "torch", "started_at"}
    assert list(metrics.columns) == list(runs.METRICS_COLUMNS)
    assert metrics["step"].tolist() == [1000, 2000]
    assert metrics["hypervolume"].tolist() == [10.0, 20.0]
    assert list(evaluations.columns) == [
        "env", "method", "seed", "step", "pref_index", "w_speed", "w_efficiency",
        "return_speed", "return_efficiency", "episode_length", "terminated"]
    assert len(evaluations) == 6 and evaluations["terminated"].dtype == bool
    assert evaluations.loc[evaluations.step == 1000, "pref_index"].tolist() == [0, 1, 2]
    # plain CSV: pandas reads it with no options
    assert pd.read_csv(run / "metrics.csv").equals(metrics)
    run_info = json.loads((run / "run.json").read_text())
    assert run_info["hypervolume"] == 20.0 and "completed_at" in run_info


def test_read_run_before_any_evaluation_and_outside_a_run(tmp_path):
    write_config(tmp_path, {"seed": 1})
    _, metrics, evaluations = read_run(tmp_path)
    assert metrics.empty and "hypervolume" in metrics.columns and evaluations.empty
    with pytest.raises(FileNotFoundError, match="not a run folder"):
        read_run(tmp_path / "nothing")


def test_write_config_rejects_reserved_extra_keys(tmp_path):
    with pytest.raises(ValueError, match="started_at"):
        write_config(tmp_path, {}, extra={"started_at": "yesterday"})


# --- RunDir ----------------------------------------------------------------------------------
def test_run_dir_state_and_reading(tmp_path):
    run = RunDir(tmp_path / "run")
    assert not (run.is_run() or run.is_complete() or run.has_policy() or run.has_sweep()
                or run.has_checkpoint())
    document = run.write_config({"seed": 0})
    assert run.is_run() and run.read_config() == document
    assert run.read_evaluations().empty and "pref_index" in run.read_evaluations().columns
    assert run.read_train_log().empty
    assert list(run.read_train_log().columns) == list(runs.TRAIN_LOG_COLUMNS)
    record(run.path, 1000, 10.0)
    assert run.read_evaluations()["pref_index"].tolist() == [0, 1, 2]
    # resumable only when checkpoint/ holds a checkpoint file
    run.checkpoint_dir.mkdir()
    assert not run.has_checkpoint()
    (run.checkpoint_dir / runs.checkpoint_name(250)).write_bytes(b"")
    assert run.has_checkpoint()
    run.write_sweep(run.read_evaluations())
    assert run.has_sweep() and run.read_sweep().equals(run.read_evaluations())
    run.write_run_json({"final_step": 1000})
    assert run.is_complete() and run.read_run_json()["final_step"] == 1000


def test_require_complete_names_the_parameter_and_what_is_missing(tmp_path):
    def message(path, **kw):
        with pytest.raises(IncompleteRunError) as info:
            RunDir(path).require_complete(**kw)
        return str(info.value)

    missing = tmp_path / "missing"
    assert message(missing) == f"run_dir={str(missing)!r} is not a complete run: no such folder"
    assert "not a run folder (no config.json)" in message(tmp_path, what="--run-dir")
    assert message(tmp_path, what="--run-dir").startswith(f"--run-dir={str(tmp_path)!r} ")
    write_config(tmp_path, {})
    assert "no run.json" in message(tmp_path)
    write_run_json(tmp_path, {})
    RunDir(tmp_path).require_complete()
    text = message(tmp_path, policy=True)
    assert "is not a complete run with its policy" in text and "no policy.pt" in text
    (tmp_path / "policy.pt").write_bytes(b"")
    RunDir(tmp_path).require_complete(policy=True)
    assert issubclass(IncompleteRunError, FileNotFoundError)


def test_profile_checks(tmp_path):
    assert runs.check_profile("smoke") == "smoke"
    for bad in ("nope", None, ["quick"]):
        with pytest.raises(ConfigError, match=r"profile=.* is not allowed: one of smoke, quick"):
            runs.check_profile(bad)


def _config_only_run(path):
    path.mkdir(parents=True)
    (path / "config.json").write_text("{}")


def test_a_set_is_one_folder_and_an_old_path_says_where_its_set_went(tmp_path):
    for bad in ("", None, 5):
        with pytest.raises(ConfigError, match=r"results_dir=.* is not allowed: a non-empty path"):
            runs.set_folder(bad)
    with pytest.raises(ConfigError, match="does not exist"):
        runs.set_folder(tmp_path / "quick")
    one_set = tmp_path / "results" / "ant-1m"
    _config_only_run(one_set / "Ant-2x4" / "e2m2" / "seed0")
    assert runs.set_folder(one_set) == one_set
    # the old layout's profile folder inside the set: the line names the set
    old = one_set / "paper"
    with pytest.raises(ConfigError) as err:
        runs.set_folder(old)
    assert str(err.value) == (f"results_dir={str(old)!r} is not allowed: every set is now "
                              f"results/<set>/ with no profile folder inside, and this set is "
                              f"{one_set}")
    # a folder of sets is not a set: the line lists them
    _config_only_run(tmp_path / "results" / "quick" / "Ant-2x4" / "moma-td3" / "seed1")
    with pytest.raises(ConfigError) as err:
        runs.set_folder(tmp_path / "results")
    assert str(err.value).endswith(f"holds sets: pass one of {one_set}, "
                                   f"{tmp_path / 'results' / 'quick'}")
    # an empty folder is a set with no runs yet (the readers then say that it holds none)
    (tmp_path / "empty").mkdir()
    assert runs.set_folder(tmp_path / "empty") == tmp_path / "empty"


MOVED_SETS = {"results/ant-1m/paper": "results/ant-1m", "results/fwdbwd/suite": "results/fwdbwd",
              "results/precision/bf16/quick": "results/precision/bf16",
              "results/precision/fp32/quick": "results/precision/fp32"}


def test_the_shipped_sets_that_moved_name_their_new_folders(monkeypatch):
    monkeypatch.chdir(REPOSITORY)
    for old, new in MOVED_SETS.items():
        assert not (REPOSITORY / old).exists(), old
        assert (REPOSITORY / new / "summary.md").is_file(), new
        with pytest.raises(ConfigError, match=f"this set is {new}$"):
            runs.set_folder(old)


def test_a_run_lands_in_its_set_folder_by_default_results_of_its_profile():
    from e2m2.config import build_config

    assert build_config("quick").run_dir() == "results/quick/Ant-2x4/e2m2/seed0"
    assert build_config("suite", env="HalfCheetah-2x3", method="moma-td3", seed=2,
                        results_dir="results/fwdbwd").run_dir() == (
        "results/fwdbwd/HalfCheetah-2x3/moma-td3/seed2")


def _trained_run(cfg) -> Path:
    """A run folder of ``cfg`` as training leaves it: its ``config.json``."""
    RunDir(cfg.run_dir()).write_config(cfg.to_dict())
    return Path(cfg.run_dir())


def _joins(cfg, seeds=None) -> str | None:
    """check_joins_set's refusal of ``cfg``'s fleet (None: it may join)."""
    from e2m2.learn.loop import fleet_configs

    try:
        runs.check_joins_set(fleet_configs(cfg, seeds or [cfg.seed]))
    except ConfigError as err:
        return str(err)
    return None


def test_a_new_run_joins_its_set_only_under_the_sets_protocol(tmp_path):
    from e2m2.config import build_config

    home = str(tmp_path / "set")
    quick = build_config("quick", results_dir=home)
    held = _trained_run(quick)  # results/<set>/Ant-2x4/e2m2/seed0, profile quick
    way_out = ("and a set is one protocol; train with the set's settings, or into another "
               "results_dir")
    # another profile: `make routing RESULTS=results/quick` with make's default PROFILE=paper
    assert _joins(build_config("paper", results_dir=home, seed=1)) == (
        f"profile='paper' is not allowed in results_dir={home!r}: its run {held} was trained "
        f"with profile='quick', {way_out}")
    # the profile's budget changed for the new run only
    assert _joins(build_config("quick", results_dir=home, method="moma-td3",
                               total_steps=50_000)) == (
        f"total_steps=50000 is not allowed in results_dir={home!r}: its run {held} was "
        f"trained with total_steps=100000, {way_out}")
    assert "reference_point=[0.0, -2000.0] is not allowed" in _joins(build_config(
        "quick", results_dir=home, seed=1, reference_point="[0, -2000]"))
    assert "precision='bf16' is not allowed" in _joins(build_config(
        "quick", results_dir=home, seed=1, precision="bf16", allow_slow_bf16=True))
    # the same protocol: more seeds, another method, the run itself (a resume), a fleet with it
    assert _joins(build_config("quick", results_dir=home, seed=5)) is None
    assert _joins(build_config("quick", results_dir=home, method="moma-td3")) is None
    assert _joins(build_config("quick", results_dir=home, total_steps=50_000)) is None
    assert _joins(build_config("quick", results_dir=home, total_steps=50_000), [0, 1]) is None
    # another env of the set keeps its own protocol but not another profile
    assert _joins(build_config("quick", results_dir=home, env="HalfCheetah-2x3",
                               reference_point="[-1000, -1000]")) is None
    assert "profile='suite' is not allowed" in _joins(build_config(
        "suite", results_dir=home, env="HalfCheetah-2x3"))
    # the sweep of a reference policy (`evaluate --policy zero --results-dir <set>`) is no
    # trained run: its config has no profile
    RunDir(tmp_path / "set" / "reference" / "Ant-2x4" / "zero").write_config(
        {"env": "Ant-2x4", "policy": "zero"})
    assert _joins(build_config("quick", results_dir=home, seed=5)) is None
    # a set that does not exist yet takes any protocol
    assert _joins(build_config("paper", results_dir=str(tmp_path / "new"))) is None


def test_training_into_a_set_of_another_protocol_stops_before_writing(tmp_path):
    from e2m2.config import build_config
    from e2m2.learn.loop import train

    home = str(tmp_path / "set")
    _trained_run(build_config("quick", results_dir=home, env="Analytic-2"))
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    with pytest.raises(ConfigError, match="^profile='smoke' is not allowed in results_dir="):
        train(build_config("smoke", results_dir=home, env="Analytic-2", seed=1), progress=False)
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before


def test_provenance_records_versions_without_importing_torch():
    import sys

    had_torch = "torch" in sys.modules
    info = provenance()
    assert set(info["packages"]) >= {"torch", "numpy", "mujoco", "gymnasium",
                                     "gymnasium-robotics", "pettingzoo", "moocore", "pandas"}
    assert info["packages"]["numpy"] == np.__version__
    assert info["cpu_count"] >= 1 and info["hostname"] and info["python"]
    assert info["git_commit"] is None or len(info["git_commit"]) == 40
    assert info["git_dirty"] in (None, True, False)
    assert ("torch" in sys.modules) == had_torch
    json.dumps(info)


# --- appends ---------------------------------------------------------------------------------
def test_appending_the_same_step_twice_is_idempotent(tmp_path):
    record(tmp_path, 1000, 10.0)
    record(tmp_path, 2000, 20.0)
    before_m = (tmp_path / "metrics.csv").read_text()
    before_e = (tmp_path / "evaluations.csv").read_text()
    record(tmp_path, 2000, 20.0)  # a resumed run re-evaluates step 2000
    assert (tmp_path / "metrics.csv").read_text() == before_m
    assert (tmp_path / "evaluations.csv").read_text() == before_e
    # a different result at the same step replaces the old one, other steps are kept
    append_evaluation(tmp_path, metrics_row(step=1000, hv=11.0), eval_rows(step=1000, offset=5))
    metrics = pd.read_csv(tmp_path / "metrics.csv")
    evaluations = pd.read_csv(tmp_path / "evaluations.csv")
    assert metrics["step"].tolist() == [1000, 2000]
    assert metrics["hypervolume"].tolist() == [11.0, 20.0]
    assert len(evaluations) == 6
    assert evaluations.loc[evaluations.step == 1000, "return_speed"].iloc[0] == 6.0


def test_append_rejects_inconsistent_rows(tmp_path):
    with pytest.raises(ValueError, match="lacks"):
        append_evaluation(tmp_path, {"step": 1}, eval_rows())
    with pytest.raises(ValueError, match="step"):
        append_evaluation(tmp_path, metrics_row(step=2000), eval_rows(step=1000))
    with pytest.raises(ValueError, match="seed"):
        append_evaluation(tmp_path, metrics_row(seed=1), eval_rows(seed=0))
    with pytest.raises(ValueError, match="terminated"):
        append_evaluation(tmp_path, metrics_row(), eval_rows().drop(columns="terminated"))
    with pytest.raises(ValueError, match="pref_index"):
        append_evaluation(tmp_path, metrics_row(), pd.concat([eval_rows(), eval_rows()]))
    record(tmp_path, 1000, 10.0)
    with pytest.raises(ValueError, match="this run is Ant-2x4/e2m2/seed1"):
        record(tmp_path, 2000, 10.0, seed=1)  # the wrong run folder


# --- atomic writes ---------------------------------------------------------------------------
def test_atomic_write_leaves_the_old_file_when_killed_before_the_rename(tmp_path, monkeypatch):
    path = tmp_path / "config.json"
    atomic_write_json(path, {"version": 1})

    def crash(src, dst):
        raise KeyboardInterrupt("killed mid-write")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(KeyboardInterrupt):
        atomic_write_json(path, {"version": 2, "big": list(range(10_000))})
    with pytest.raises(KeyboardInterrupt):
        atomic_write_text(tmp_path / "new.txt", "never")
    assert json.loads(path.read_text()) == {"version": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["config.json"]  # no temp files left


def test_append_killed_mid_write_keeps_earlier_rows(tmp_path, monkeypatch):
    record(tmp_path, 1000, 10.0)
    before = {name: (tmp_path / name).read_text() for name in ("metrics.csv",
                                                               "evaluations.csv")}
    def disk_full(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", disk_full)
    with pytest.raises(OSError, match="disk"):
        record(tmp_path, 2000, 20.0)
    assert {name: (tmp_path / name).read_text() for name in before} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["evaluations.csv", "metrics.csv"]


def test_atomic_write_json_handles_numpy_values(tmp_path):
    atomic_write_json(tmp_path / "x.json", {"a": np.int64(3), "b": np.arange(2), "c": 0.5})
    assert json.loads((tmp_path / "x.json").read_text()) == {"a": 3, "b": [0, 1], "c": 0.5}


# --- loading and aggregation -----------------------------------------------------------------
def make_tree(root, hv, steps=(1000, 2000), complete=True):
    """``hv[(method, seed)] -> list of hypervolumes, one per step``."""
    for (method, seed), values in hv.items():
        run = root / "quick" / "Ant-2x4" / method / f"seed{seed}"
        write_config(run, {"method": method, "seed": seed})
        for step, value in zip(steps, values, strict=True):
            record(run, step, value, method=method, seed=seed, eum=value / 10,
                   cardinality=seed + 2, sparsity=float(seed))
        if complete:
            write_run_json(run, {})
    return root


HV = {("e2m2", 0): [10.0, 130.0], ("e2m2", 1): [14.0, 230.0],
      ("moma-td3", 0): [8.0, 100.0], ("moma-td3", 1): [12.0, 200.0]}


def test_load_results_over_two_methods_and_two_seeds(tmp_path):
    make_tree(tmp_path, HV)
    metrics, evaluations = load_results(tmp_path)
    assert len(metrics) == 8 and len(evaluations) == 8 * 3
    assert set(zip(metrics.method, metrics.seed, strict=True)) == set(HV)
    assert {"run_dir", *runs.METRICS_COLUMNS} <= set(metrics.columns)
    first = metrics.iloc[0]
    _, own, _ = read_run(first["run_dir"])  # run_dir points at the run folder
    assert own["hypervolume"].iloc[0] == first["hypervolume"]
    # incomplete runs can be left out
    write_config(tmp_path / "quick" / "Ant-2x4" / "e2m2" / "seed9", {})
    record(tmp_path / "quick" / "Ant-2x4" / "e2m2" / "seed9", 1000, 1.0, seed=9)
    assert len(load_results(tmp_path)[0]) == 9
    assert len(load_results(tmp_path, complete_only=True)[0]) == 8


def test_load_results_of_an_empty_folder(tmp_path):
    metrics, evaluations = load_results(tmp_path)
    assert metrics.empty and evaluations.empty and "hypervolume" in metrics.columns
    with pytest.raises(FileNotFoundError):
        load_results(tmp_path / "missing")


def test_aggregate_mean_and_sem_by_hand(tmp_path):
    metrics, _ = load_results(make_tree(tmp_path, HV))
    out = aggregate(metrics)
    assert list(out.columns) == ["env", "method", "step", "mean", "sem", "n_seeds"]
    e2m2 = out[out.method == "e2m2"].set_index("step")
    # step 2000: values 130, 230 -> mean 180, std (ddof=1) 70.71 -> SEM 50
    assert e2m2.loc[2000, "mean"] == pytest.approx(180.0)
    assert e2m2.loc[2000, "sem"] == pytest.approx(50.0)
    assert e2m2.loc[1000, "mean"] == pytest.approx(12.0)
    assert e2m2.loc[1000, "sem"] == pytest.approx(2.0)
    assert (out["n_seeds"] == 2).all()
    eum = aggregate(metrics, "eum")
    assert eum.loc[(eum.method == "moma-td3") & (eum.step == 2000), "mean"].item() == 15.0


def test_aggregate_single_seed_has_nan_sem(tmp_path):
    metrics, _ = load_results(make_tree(tmp_path, {("e2m2", 0): [1.0, 2.0]}))
    out = aggregate(metrics)
    assert out["mean"].tolist() == [1.0, 2.0] and out["sem"].isna().all()


def test_aggregate_names_the_run_that_misses_a_step(tmp_path):
    metrics, _ = load_results(make_tree(tmp_path, HV))
    gap = metrics[~((metrics.method == "moma-td3") & (metrics.seed == 1)
                    & (metrics.step == 1000))]
    with pytest.raises(ValueError, match=r"Ant-2x4/moma-td3/seed1 lacks step\(s\) 1000"):
        aggregate(gap)
    with pytest.raises(ValueError, match="mixed"):
        aggregate(pd.concat([metrics, metrics]))


# --- summary ---------------------------------------------------------------------------------
def test_summarize_hand_computed_improvement(tmp_path):
    metrics, _ = load_results(make_tree(tmp_path, HV))
    summary = summarize(metrics, n_bootstrap=10_000, seed=0)
    assert list(summary.columns) == list(SUMMARY_COLUMNS)
    rows = summary.set_index("method")
    base, cand = rows.loc["moma-td3"], rows.loc["e2m2"]
    assert base["final_step"] == cand["final_step"] == 2000
    assert base["hypervolume_mean"] == 150.0 and base["hypervolume_sem"] == pytest.approx(50.0)
    assert cand["hypervolume_mean"] == 180.0
    assert cand["cardinality_mean"] == 2.5 and cand["cardinality_sem"] == pytest.approx(0.5)
    # (180 - 150) / 150
    assert cand["hv_improvement"] == pytest.approx(0.2)
    # per seed: (130 - 100) / 100 = 0.3 and (230 - 200) / 200 = 0.15
    assert cand["hv_improvement_paired_mean"] == pytest.approx(0.225)
    assert cand["hv_improvement_paired_sem"] == pytest.approx(0.075)
    assert cand["n_paired_seeds"] == 2
    # 2 seeds each: the extreme resamples (prob 1/16 each, > 2.5%) are the percentile bounds
    assert cand["hv_improvement_ci_low"] == pytest.approx((130 - 200) / 200)
    assert cand["hv_improvement_ci_high"] == pytest.approx((230 - 100) / 100)
    assert math.isnan(base["hv_improvement"]) and pd.isna(base["baseline"])
    assert cand["baseline"] == "moma-td3"
    # reproducible
    assert summarize(metrics, seed=0).equals(summary)

    table = summary_markdown(summary)
    assert "| Ant-2x4 | e2m2 | 2 | 2,000 | 180.0 ± 50.0 |" in table
    assert ("+20.0% vs moma-td3 (paired +22.5% ± 7.5%, n=2; 95% CI [-35.0%, +130.0%])"
            in table)


def test_summarize_uses_the_last_step_and_survives_a_csv_round_trip(tmp_path):
    metrics, _ = load_results(make_tree(tmp_path, HV))
    summary = summarize(metrics, n_bootstrap=200)
    summary.to_csv(tmp_path / "summary.csv", index=False)
    back = pd.read_csv(tmp_path / "summary.csv")
    assert back["hv_improvement"].tolist()[0] == pytest.approx(0.2)
    assert "±" in summary_markdown(back)


def test_summarize_single_seed_has_no_interval(tmp_path):
    metrics, _ = load_results(make_tree(tmp_path, {("e2m2", 0): [1.0, 12.0],
                                                   ("moma-td3", 0): [1.0, 10.0]}))
    cand = summarize(metrics).set_index("method").loc["e2m2"]
    assert cand["hv_improvement"] == pytest.approx(0.2)
    assert cand["hv_improvement_paired_mean"] == pytest.approx(0.2)
    assert math.isnan(cand["hv_improvement_paired_sem"])
    assert math.isnan(cand["hv_improvement_ci_low"])


def test_summarize_rejects_unequal_budgets(tmp_path):
    metrics, _ = load_results(make_tree(tmp_path, HV))
    short = metrics[~((metrics.method == "e2m2") & (metrics.seed == 1)
                      & (metrics.step == 2000))]
    with pytest.raises(ValueError, match=r"Ant-2x4/e2m2/seed1 \(step 1000\)"):
        summarize(short)
    behind = metrics[~((metrics.method == "e2m2") & (metrics.step == 2000))]
    with pytest.raises(ValueError, match="equal budgets"):
        summarize(behind)


def test_outputs_never_make_the_tree_dirty_code_does(tmp_path):
    import subprocess

    from e2m2.io import git_state

    def git(*args):
        subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True)

    git("init", "-q")
    (tmp_path / "code.py").write_text("x = 1\n")
    git("add", "code.py")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "c")
    commit, dirty = git_state(tmp_path)
    assert len(commit) == 40 and dirty is False
    (tmp_path / "results" / "quick" / "seed0").mkdir(parents=True)
    (tmp_path / "results" / "quick" / "seed0" / "config.json").write_text("{}")
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "elsewhere" / "metrics.csv").write_text("a\n")
    assert git_state(tmp_path)[1] is True  # an output folder it was not told about
    assert git_state(tmp_path, [tmp_path / "elsewhere"])[1] is False
    (tmp_path / "new_module.py").write_text("y = 2\n")  # untracked code
    assert git_state(tmp_path, [tmp_path / "elsewhere"])[1] is True
    (tmp_path / "new_module.py").unlink()
    (tmp_path / "code.py").write_text("x = 2\n")  # a tracked file changed
    assert git_state(tmp_path, [tmp_path / "elsewhere"])[1] is True


REPOSITORY = Path(__file__).resolve().parents[1]


def test_every_shipped_set_comes_from_one_clean_commit():
    """The committed results: each set (a folder with a summary.md) trained from one commit,
    with no uncommitted changes."""
    sets = shipped_sets(REPOSITORY / "results")
    assert {s.relative_to(REPOSITORY / "results").as_posix() for s in sets} >= {
        "quick", "suite", "ant-1m", "fwdbwd", "precision/fp32", "precision/bf16"}
    for root in sets:
        commit = set_provenance(root)
        assert len(commit) == 40, root


def _fake_run(root: Path, name: str, commit: str | None, dirty: bool | None) -> None:
    folder = root / name
    folder.mkdir(parents=True)
    provenance = {} if commit is None else {"git_commit": commit, "git_dirty": dirty}
    (folder / "config.json").write_text(json.dumps({"config": {}, "provenance": provenance}))


def test_set_provenance_names_mixed_commits_dirty_and_unrecorded_runs(tmp_path):
    _fake_run(tmp_path / "clean", "a/seed0", "1" * 40, False)
    _fake_run(tmp_path / "clean", "a/seed1", "1" * 40, False)
    assert set_provenance(tmp_path / "clean") == "1" * 40
    _fake_run(tmp_path / "mixed", "a/seed0", "1" * 40, False)
    _fake_run(tmp_path / "mixed", "b/seed0", "2" * 40, False)
    with pytest.raises(ResultsFileError, match=r"from 2 commits: 1111111111 \(1 run\(s\)"):
        set_provenance(tmp_path / "mixed")
    _fake_run(tmp_path / "dirty", "a/seed0", "1" * 40, True)
    with pytest.raises(ResultsFileError, match=r"a/seed0 was trained from a tree with "
                                               r"uncommitted changes \(git_dirty=True\)"):
        set_provenance(tmp_path / "dirty")
    _fake_run(tmp_path / "unknown", "a/seed0", None, None)
    with pytest.raises(ResultsFileError, match="records no git commit"):
        set_provenance(tmp_path / "unknown")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ResultsFileError, match="holds no run"):
        set_provenance(tmp_path / "empty")


def test_every_shipped_run_ships_its_final_actor_and_nothing_else():
    """Each complete run of a committed set has ``policy.pt``: the final actor alone (no
    critics, replay or optimiser state: a few hundred kB), loadable with ``weights_only`` and
    recording the run's own config, so sweeps and notebooks run on a fresh clone."""
    import torch

    from e2m2.learn.policy import load_policy

    complete = [p.parent for root in shipped_sets(REPOSITORY / "results")
                for p in root.rglob("run.json")]
    assert len(complete) >= 10
    for run_dir in complete:
        policy = run_dir / "policy.pt"
        assert policy.is_file(), f"{policy} is not shipped"
        assert policy.stat().st_size < 2_000_000, policy
        saved = torch.load(policy, weights_only=True)
        assert set(saved) == {"config_json", "dims", "actor"}, policy
        nested = runs.read_config(run_dir)["config"]
        flat = {k: v for k, v in nested.items() if k != "algorithm"} | nested["algorithm"]
        assert json.loads(saved["config_json"]) == flat, policy
        learner, cfg = load_policy(run_dir)
        done = runs.RunDir(run_dir).read_run_json()
        assert (cfg.env, cfg.method, cfg.seed) == (done["env"], done["method"], done["seed"])
        assert learner.dims.n_objectives == len(cfg.reference_point), policy


def test_every_shipped_set_carries_its_executed_analysis_notebooks():
    """Each set ships 03 (and 04 where it stores routing tables, 05 where it stores both
    methods' shift episodes) executed, with their outputs inline and no error."""
    sets = shipped_sets(REPOSITORY / "results")
    assert len(sets) >= 6
    for folder in sets:
        expected = ["03_figures.ipynb"]
        expected += [f"04_routing_{p.name[len('routing_'):-len('_weights.csv')]}.ipynb"
                     for p in folder.glob("routing_*_weights.csv")]
        for env_dir in (p for p in folder.iterdir() if p.is_dir() and (p / "e2m2").is_dir()):
            if list((env_dir / "e2m2").glob("seed*/shift.csv")) and list(
                    (env_dir / "moma-td3").glob("seed*/shift.csv")):
                expected.append(f"05_preference_shift_{env_dir.name}.ipynb")
        for name in expected:
            path = folder / "executed" / name
            assert path.is_file(), f"{path} missing: make analysis-notebooks"
            cells = json.loads(path.read_text(encoding="utf-8"))["cells"]
            outputs = [o for c in cells if c["cell_type"] == "code" for o in c["outputs"]]
            assert outputs, f"{path} has no outputs"
            assert not [o for o in outputs if o["output_type"] == "error"], path
            assert any("image/png" in o.get("data", {}) for o in outputs), path
