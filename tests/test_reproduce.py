"""`make reproduce`: the whole smoke pipeline (two Ant-2x4 trainings, their sweeps, the figures)
through papermill into a temporary results folder, its files and their schemas; a second
`make reproduce` trains nothing; a failed notebook leaves no target; and the plan.

The pipeline takes about 1-2 minutes on two cores (``make -j2``)."""

from __future__ import annotations

import dataclasses
import os
import re
import subprocess
import time
from pathlib import Path

import pandas as pd
import pytest

from e2m2 import runs
from e2m2.config import (
    PROFILE_SEEDS,
    PROFILE_SWEEP_PREFERENCES,
    ConfigError,
    build_config,
    parse_seeds,
)
from e2m2.launch import plan

REPO = Path(__file__).resolve().parent.parent
METHODS = ("e2m2", "moma-td3")
FIGURE_FILES = [f"figures/{stem}.{fmt}" for stem in ("figure1_hypervolume",
                                                      "figure2_pareto_fronts")
                for fmt in ("png", "pdf")]
# the venv is what the tests already run in: never let make rebuild it from here
KEEP_VENV = ["-o", ".venv/.installed", "-o", ".venv/share/jupyter/kernels/e2m2/kernel.json"]


def _make(*args: str, timeout: int = 600) -> subprocess.CompletedProcess:
    # a parent make's jobserver (make test -j2) is not ours to use, nor its command line's
    # variables, which make puts in its recipes' environment (make test TEST_WORKERS=0)
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("MAKE", "MFLAGS")) and k != "TEST_WORKERS"}
    return subprocess.run(["make", "--no-print-directory", "-C", str(REPO), *KEEP_VENV, *args],
                          capture_output=True, text=True, timeout=timeout, check=False, env=env)


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory):
    """``make -j2 reproduce PROFILE=smoke RESULTS=<tmp>``, run once for the module."""
    results_dir = tmp_path_factory.mktemp("reproduce")
    started = time.perf_counter()
    done = _make("-j2", "reproduce", "PROFILE=smoke", f"RESULTS={results_dir}")
    seconds = time.perf_counter() - started
    assert done.returncode == 0, (done.stdout[-4000:], done.stderr[-4000:])
    print(f"make -j2 reproduce PROFILE=smoke: {seconds:.0f} s")
    return results_dir, done


def _run_dir(results_dir: Path, method: str, seed: int = 0) -> Path:
    return results_dir / "Ant-2x4" / method / f"seed{seed}"


def _targets(results_dir: Path) -> list[Path]:
    run_dirs = [_run_dir(results_dir, m) for m in METHODS]
    return ([r / "run.json" for r in run_dirs] + [r / "sweep.csv" for r in run_dirs]
            + [results_dir / f for f in (*FIGURE_FILES, "summary.csv", "summary.md")])


# the whole smoke reproduction (~3.5 min here; CI's first step runs it too): make test-slow
@pytest.mark.slow
def test_pipeline_writes_every_file_with_its_schema(pipeline):
    results_dir, done = pipeline
    assert PROFILE_SEEDS["smoke"] == (0,)
    for method in METHODS:
        run_dir = _run_dir(results_dir, method)
        assert runs.is_complete(run_dir)
        cfg = build_config("smoke")
        document, metrics, evaluations = runs.read_run(run_dir)
        assert document["config"]["algorithm"]["method"] == method
        assert list(metrics.columns[:len(runs.METRICS_COLUMNS)]) == list(
            runs.METRICS_COLUMNS)
        assert metrics["step"].tolist() == [0, cfg.eval_every, cfg.total_steps]
        assert list(evaluations.columns) == [
            "env", "method", "seed", "step", "pref_index", "w_speed", "w_efficiency",
            "return_speed", "return_efficiency", "episode_length", "terminated"]
        sweep = pd.read_csv(run_dir / "sweep.csv")
        assert list(sweep.columns) == list(evaluations.columns)
        assert len(sweep) == PROFILE_SWEEP_PREFERENCES["smoke"]
        assert set(sweep["method"]) == {method} and set(sweep["step"]) == {cfg.total_steps}
        executed = results_dir / "executed"
        assert (executed / f"01_train_{method}_seeds0.ipynb").is_file()  # a fleet of one
        assert (executed / f"02_preference_sweep_{method}_seed0.ipynb").is_file()
    for name in FIGURE_FILES:
        data = (results_dir / name).read_bytes()
        assert data.startswith(b"\x89PNG" if name.endswith("png") else b"%PDF")
        assert len(data) > 10_000
    # the analysis notebooks ran too: the router (04) and the preference shift (05)
    figures = results_dir / "figures"
    for stem in ("routing_Ant-2x4_weights", "routing_Ant-2x4_training",
                 "routing_Ant-2x4_ablations", "preference_shift_Ant-2x4"):
        assert (figures / f"{stem}.png").read_bytes().startswith(b"\x89PNG"), stem
        assert (figures / f"{stem}.pdf").read_bytes().startswith(b"%PDF"), stem
    ablations = pd.read_csv(results_dir / "routing_Ant-2x4_ablations.csv")
    assert len(ablations) == 1 + 2 * 2 * 4  # unablated + (only, without) x 2 agents x 4 experts
    for method in METHODS:
        assert (_run_dir(results_dir, method) / "shift.csv").is_file()
    summary = pd.read_csv(results_dir / "summary.csv")
    assert summary["method"].tolist() == ["e2m2", "moma-td3"]
    assert summary["final_step"].tolist() == [cfg.total_steps] * 2
    assert pd.notna(summary.loc[0, "hv_improvement"])
    text = (results_dir / "summary.md").read_text()
    assert "| e2m2 |" in text and "| moma-td3 |" in text

    # the plan came first, with its estimate, then the notebooks
    out = done.stdout
    assert "to do: train 3,000 steps" in out and "Estimated time" in out
    assert out.index("Estimated time") < out.index("notebooks/01_train.ipynb")


# the whole smoke reproduction (~3.5 min here; CI's first step runs it too): make test-slow
@pytest.mark.slow
def test_second_reproduce_trains_nothing(pipeline):
    results_dir, _ = pipeline
    dry = _make("-n", "reproduce", "PROFILE=smoke", f"RESULTS={results_dir}")
    assert dry.returncode == 0, dry.stderr
    assert "papermill" not in dry.stdout, dry.stdout  # only the plan would run
    before = {p: p.stat().st_mtime_ns for p in _targets(results_dir)}
    again = _make("reproduce", "PROFILE=smoke", f"RESULTS={results_dir}")
    assert again.returncode == 0, again.stderr
    assert "papermill" not in again.stdout
    assert again.stdout.count("done (run.json, sweep.csv)") == 2
    assert "Nothing to train or sweep" in again.stdout
    assert {p: p.stat().st_mtime_ns for p in _targets(results_dir)} == before


# the whole smoke reproduction (~3.5 min here; CI's first step runs it too): make test-slow
@pytest.mark.slow
def test_make_figures_redraws_from_results_in_seconds(pipeline):
    results_dir, _ = pipeline
    figure = results_dir / "figures" / "figure1_hypervolume.png"
    before = figure.stat().st_mtime_ns
    started = time.perf_counter()
    done = _make("figures", "PROFILE=smoke", f"RESULTS={results_dir}")
    seconds = time.perf_counter() - started
    assert done.returncode == 0, done.stderr[-3000:]
    assert figure.stat().st_mtime_ns > before
    assert seconds < 60, seconds  # a notebook start and two figures, no training


# the whole smoke reproduction (~3.5 min here; CI's first step runs it too): make test-slow
@pytest.mark.slow
def test_a_failed_notebook_leaves_no_target(pipeline):
    results_dir, _ = pipeline
    target = results_dir / "Ant-2x4" / "no-such-method" / "seed0" / "run.json"
    done = _make(str(target), "PROFILE=smoke", f"RESULTS={results_dir}")
    assert done.returncode != 0
    assert "method='no-such-method' is not allowed" in done.stderr + done.stdout
    assert not target.exists()
    # the executed notebook is only a log of the failure
    assert (results_dir / "executed" / "01_train_no-such-method_seed0.ipynb").is_file()


def test_seeds_default_to_the_profile_and_bad_input_stops_before_training(tmp_path):
    dry = _make("-n", "plan", "PROFILE=quick", f"RESULTS={tmp_path}")
    assert '--seeds "0 1"' in dry.stdout, dry.stdout
    dry = _make("-n", "plan", "PROFILE=paper", "SEEDS=5 6", f"RESULTS={tmp_path}")
    assert '--seeds "5 6"' in dry.stdout
    bad = _make("reproduce", "PROFILE=smoke", "METHODS=e2m2 nope", f"RESULTS={tmp_path}")
    assert bad.returncode != 0 and "method='nope' is not allowed" in bad.stderr
    assert not any(tmp_path.rglob("run.json"))


@pytest.mark.parametrize("workers, flag", [(None, "-n auto"), ("0", "-n 0"), ("3", "-n 3")])
def test_make_test_spreads_over_the_workers_asked_for(workers, flag):
    args = ["-n", "test"] + ([f"TEST_WORKERS={workers}"] if workers else [])
    dry = _make(*args)
    assert dry.returncode == 0 and f'pytest -q tests -m "not slow" {flag}' in dry.stdout, dry


@pytest.mark.parametrize("workers", ["two", "-1", "2 3", "", "auto 2", "2 auto", "auto auto"])
def test_make_test_refuses_a_worker_count_it_cannot_use_in_one_line(workers):
    bad = _make("-n", "test", f"TEST_WORKERS={workers}")
    lines = bad.stderr.strip().splitlines()
    assert bad.returncode == 2 and len(lines) == 1, bad
    assert (f"TEST_WORKERS={workers} is not allowed: auto (one worker per core) or a number of "
            "workers, 0 for one process") in lines[0]
    assert "pytest" not in bad.stdout


def test_plan_stops_in_one_line_before_training_into_a_set_of_another_protocol(tmp_path, capsys):
    """make runs the plan before any notebook: `make routing RESULTS=<a quick set>` without
    PROFILE=quick would train the paper profile's seeds into it."""
    held = build_config("quick", method="e2m2", seed=0, results_dir=str(tmp_path))
    runs.write_config(held.run_dir(), held.to_dict())
    runs.write_run_json(held.run_dir(), {"method": "e2m2"})
    (Path(held.run_dir()) / "sweep.csv").write_text("x\n")
    before = sorted(tmp_path.rglob("*"))
    with pytest.raises(ConfigError, match=r"^profile='paper' is not allowed in results_dir="):
        plan.print_plan("paper", "Ant-2x4", ["e2m2"], [0, 1], str(tmp_path))
    assert capsys.readouterr().out == "" and sorted(tmp_path.rglob("*")) == before
    plan.print_plan("quick", "Ant-2x4", ["e2m2"], [0], str(tmp_path))  # its own: all done
    assert "Nothing to train or sweep" in capsys.readouterr().out


def test_plan_lists_done_and_partial_runs(tmp_path, capsys):
    done_dir = Path(build_config("smoke", method="e2m2", seed=0,
                                 results_dir=str(tmp_path)).run_dir())
    runs.write_run_json(done_dir, {"method": "e2m2"})
    (done_dir / "sweep.csv").write_text("x\n")
    plan.print_plan("smoke", "Ant-2x4", ["e2m2"], [0], str(tmp_path))
    out = capsys.readouterr().out
    assert "e2m2  seed 0   done (run.json, sweep.csv)" in out
    assert "Nothing to train or sweep" in out
    assert parse_seeds("0, 1 2") == [0, 1, 2]
    assert plan.parse_words("e2m2,moma-td3") == ["e2m2", "moma-td3"]
    cfg = build_config("smoke")
    assert plan.evaluation_steps(cfg, 0) == 3  # 0, 1500, 3000
    assert plan.evaluation_steps(cfg, 1500) == 1


def test_plan_takes_makes_sweep_preferences_and_episodes(tmp_path, capsys):
    """`make plan SWEEP_PREFERENCES=20 SWEEP_EPISODES=3` passes both on, and the plan lists
    the sweep the pipeline will run; a bad count is one line before anything is printed."""
    dry = _make("-n", "plan", "PROFILE=suite", "SWEEP_PREFERENCES=20", "SWEEP_EPISODES=3",
                f"RESULTS={tmp_path}")
    assert dry.returncode == 0, dry.stderr[-2000:]
    assert "--sweep-preferences 20 --sweep-episodes 3" in dry.stdout
    default = _make("-n", "plan", "PROFILE=suite", f"RESULTS={tmp_path}")
    assert "--sweep-preferences 100 --sweep-episodes 5" in default.stdout
    run_dir = Path(build_config("smoke", method="e2m2", seed=0,
                                results_dir=str(tmp_path)).run_dir())
    runs.write_run_json(run_dir, {"method": "e2m2"})
    (run_dir / "policy.pt").write_bytes(b"")
    plan.print_plan("smoke", "Ant-2x4", ["e2m2"], [0], str(tmp_path), sweep_preferences=20,
                    sweep_episodes=3)
    assert "e2m2  seed 0   to do: trained; sweep 20 preferences x 3 episodes" in \
        capsys.readouterr().out
    plan.print_plan("smoke", "Ant-2x4", ["e2m2"], [0], str(tmp_path))
    assert "to do: trained; sweep 10 preferences\n" in capsys.readouterr().out
    with pytest.raises(ConfigError, match=r"^sweep_episodes=0 is not allowed: an integer >= 1$"):
        plan.print_plan("smoke", "Ant-2x4", ["e2m2"], [0], str(tmp_path), sweep_episodes=0)
    assert capsys.readouterr().out == ""


def test_make_plan_estimates_the_jobs_of_its_own_make(tmp_path):
    """The plan's --jobs is make's -j (as the recipe sees it in MAKEFLAGS), 2 without one."""
    for args, jobs in ((("-j3",), 3), ((), 2), (("-j",), 2)):
        dry = _make("-n", *args, "plan", "PROFILE=quick", f"RESULTS={tmp_path}")
        assert dry.returncode == 0, dry.stderr[-2000:]
        assert re.search(rf"--jobs {jobs}( |$)", dry.stdout, re.MULTILINE), (args,
                                                                          dry.stdout[-500:])
    dry = _make("-n", "-j4", "reproduce", "PROFILE=quick", f"RESULTS={tmp_path}")
    assert re.search(r"--jobs 4( |$)", dry.stdout, re.MULTILINE), dry.stdout[-500:]


def test_plan_says_the_disk_the_checkpoints_need_and_warns_when_it_is_not_free(
        tmp_path, capsys, monkeypatch):
    """Near the end a fleet holds its kept checkpoints and writes one more, each with full
    replay rings: Analytic-2 rows are 84 bytes, so a fleet of 2 runs x 600 rows needs
    3 x 100,800 bytes, less what its checkpoint files take already."""
    tiny = dict(total_steps=600, start_steps=300, eval_every=300, n_eval_preferences=3,
                batch_size=32, buffer_size=600, checkpoint_every=200, log_every=100)
    plans = plan.plan_runs("smoke", "Analytic-2", ["e2m2"], [0, 1], str(tmp_path),
                           overrides=tiny)
    assert plan.checkpoint_disk_bytes(plans) == 3 * 2 * 600 * 84 == 302_400
    checkpoint = tmp_path / "Analytic-2" / "e2m2" / "fleet-seeds-0-1" / "checkpoint"
    checkpoint.mkdir(parents=True)
    (checkpoint / "step-200.pt").write_bytes(b"x" * 2_400)
    assert plan.checkpoint_disk_bytes(plans) == 300_000
    done = [dataclasses.replace(p, complete=True) for p in plans]
    assert plan.checkpoint_disk_bytes(done) == 0
    import shutil

    asked = []
    monkeypatch.setattr(shutil, "disk_usage", lambda path: asked.append(path) or
                        shutil._ntuple_diskusage(10**9, 0, 100_000))
    assert plan.free_disk_bytes(tmp_path / "not" / "made") == 100_000
    assert asked == [tmp_path]  # the nearest folder that exists
    plan.print_plan("smoke", "Analytic-2", ["e2m2"], [0, 1], str(tmp_path), sweep_episodes=1)
    out = capsys.readouterr().out
    # the smoke profile's own sizes: 2 runs x 3 x capacity x 84 bytes - 2,400 > 100 kB free
    need = plan.checkpoint_disk_bytes(plan.plan_runs("smoke", "Analytic-2", ["e2m2"], [0, 1],
                                                     str(tmp_path)))
    assert need > 100_000
    assert f"disk: the checkpoints still need up to ~{plan.format_bytes(need)} near" in out
    assert (f"warning: {tmp_path} has 100 kB free but the checkpoints need "
            f"~{plan.format_bytes(need)}: free space") in out
    monkeypatch.setattr(plan, "free_disk_bytes", lambda path: 10**12)
    plan.print_plan("smoke", "Analytic-2", ["e2m2"], [0, 1], str(tmp_path))
    assert "warning" not in capsys.readouterr().out
    assert [plan.format_bytes(x) for x in (35.9e9, 302_400, 999_999, 512)] == [
        "35.9 GB", "302 kB", "1000 kB", "512 B"]


def test_plan_says_the_memory_the_replay_rings_of_make_j_take(tmp_path, capsys, monkeypatch):
    """Analytic-2 rows are 84 bytes: a fleet of 1 run x 600 rows holds 50,400 bytes of rings,
    make -j2 starts two such fleets at once, and a fleet trained now is not counted again."""
    from e2m2.learn import loop

    tiny = dict(total_steps=600, start_steps=300, eval_every=300, n_eval_preferences=3,
                batch_size=32, buffer_size=600, checkpoint_every=200, log_every=100)
    plans = plan.plan_runs("smoke", "Analytic-2", ["e2m2"], [0, 1], str(tmp_path),
                           fleet_size=1, overrides=tiny)
    assert plan.replay_memory_bytes(plans, 1) == 600 * 84 == 50_400
    assert plan.replay_memory_bytes(plans, 2) == plan.replay_memory_bytes(plans, 8) == 100_800
    live = [dataclasses.replace(plans[0], training_pid=123), plans[1]]
    assert plan.replay_memory_bytes(live, 2) == 50_400
    done = [dataclasses.replace(p, complete=True) for p in plans]
    assert plan.replay_memory_bytes(done, 2) == 0
    monkeypatch.setattr(loop, "available_memory_bytes", lambda: 10_000)
    plan.print_plan("smoke", "Analytic-2", ["e2m2"], [0, 1], str(tmp_path), jobs=2,
                    fleet_size=1, sweep_episodes=1)
    out = capsys.readouterr().out
    need = plan.replay_memory_bytes(plan.plan_runs("smoke", "Analytic-2", ["e2m2"], [0, 1],
                                                   str(tmp_path), fleet_size=1), 2)
    assert (f"memory: the replay rings of the fleets to start take ~{plan.format_bytes(need)} "
            "with make -j2") in out
    assert (f"warning: make -j2 would need ~{plan.format_bytes(need)} for its replay rings and "
            "10 kB is available") in out
    monkeypatch.setattr(loop, "available_memory_bytes", lambda: 10**12)
    plan.print_plan("smoke", "Analytic-2", ["e2m2"], [0, 1], str(tmp_path), jobs=2,
                    fleet_size=1, sweep_episodes=1)
    assert "warning: make -j2" not in capsys.readouterr().out


def test_plan_resumes_a_fleet_with_its_checkpoints_settings_and_refuses_others(tmp_path):
    """A fleet's checkpoint is made with the fleet's settings (seed: the list of seeds): the
    plan lets the same fleet resume (with or without ALLOW_SLOW_BF16, which changes no number)
    and stops another precision in one line naming both values, writing nothing."""
    from e2m2.learn.loop import TrainingInterrupted, train_fleet

    tiny = dict(total_steps=600, start_steps=300, eval_every=300, n_eval_preferences=3,
                batch_size=32, buffer_size=600, hidden_sizes=(16, 16),
                critic_hidden_sizes=(16, 16), checkpoint_every=200, log_every=100)
    cfgs = [build_config("smoke", env="Analytic-2", method="e2m2", seed=s,
                         results_dir=str(tmp_path), **tiny) for s in (0, 1)]
    with pytest.raises(TrainingInterrupted):
        train_fleet(cfgs, progress=False, stop_at_step=250)
    for extra in ({}, {"allow_slow_bf16": True}):
        plans = plan.plan_runs("smoke", "Analytic-2", ["e2m2"], [0, 1], str(tmp_path),
                               overrides={**tiny, **extra})
        assert [p.resume_step for p in plans] == [250, 250]  # the interrupted checkpoint
    before = sorted((p, p.stat().st_mtime_ns) for p in tmp_path.rglob("*"))
    with pytest.raises(ConfigError, match=r"other settings \(precision='fp32' there, 'bf16' "
                                          r"now\): resume with the checkpoint's settings"):
        plan.plan_runs("smoke", "Analytic-2", ["e2m2"], [0, 1], str(tmp_path),
                       precision="bf16", overrides={**tiny, "allow_slow_bf16": True})
    assert sorted((p, p.stat().st_mtime_ns) for p in tmp_path.rglob("*")) == before
    # a fleet killed while writing its runs' run.json files resumes whole, as training does
    runs.write_run_json(cfgs[0].run_dir(), {"method": "e2m2"})
    plans = plan.plan_runs("smoke", "Analytic-2", ["e2m2"], [0, 1], str(tmp_path),
                           overrides=tiny)
    assert [(p.complete, p.resume_step) for p in plans] == [(False, 250), (False, 250)]


def test_flock_holder_reads_the_holder_of_a_flock_from_proc_locks():
    """Only a held FLOCK on the same device and inode counts: not a waiter, a POSIX lock, or
    another device's file of that inode."""
    device = os.makedev(0xFE, 0x01)
    table = ("1: POSIX  ADVISORY  WRITE 11 fe:01:77 0 EOF\n"
             "2: FLOCK  ADVISORY  WRITE 22 fe:00:77 0 EOF\n"
             "3: FLOCK  ADVISORY  WRITE 33 fe:01:78 0 EOF\n"
             "3: -> FLOCK  ADVISORY  WRITE 44 fe:01:77 0 EOF\n")
    assert runs.flock_holder(table, device, 77) is None
    table += "4: FLOCK  ADVISORY  WRITE 55 fe:01:77 0 EOF\n"
    assert runs.flock_holder(table, device, 77) == 55
    assert runs.flock_holder("", device, 77) is None
    # btrfs: /proc/locks names another device than stat gives; the pid written in the file
    # then tells its holder among those of the same inode
    btrfs = os.makedev(0x00, 0x2D)
    assert runs.flock_holder(table, btrfs, 77) is None
    assert runs.flock_holder(table, btrfs, 77, written_pid=22) == 22
    assert runs.flock_holder(table, btrfs, 77, written_pid=55) == 55
    assert runs.flock_holder(table, btrfs, 77, written_pid=44) is None  # a waiter
    assert runs.flock_holder(table, btrfs, 77, written_pid=33) is None  # another inode
    assert runs.flock_holder(table, device, 77, written_pid=22) == 55  # the device decides


@pytest.mark.skipif(not Path(runs.PROC_LOCKS).is_file(), reason="no /proc/locks (not Linux)")
def test_plan_says_which_runs_a_live_process_trains_now(tmp_path, capsys):
    """While a process holds a run's lock (as training does) the plan names its pid; the plan
    does not take the lock, so the holder keeps it."""
    from e2m2.learn.loop import run_lock

    cfg = build_config("smoke", method="e2m2", seed=0, results_dir=str(tmp_path))
    run = runs.RunDir(cfg.run_dir())
    [state] = plan.plan_runs("smoke", "Ant-2x4", ["e2m2"], [0], str(tmp_path))
    assert state.training_pid is None  # no .lock yet
    with run_lock(run):
        [state] = plan.plan_runs("smoke", "Ant-2x4", ["e2m2"], [0], str(tmp_path))
        assert state.training_pid == os.getpid()
        plan.print_plan("smoke", "Ant-2x4", ["e2m2"], [0], str(tmp_path))
        assert f"training now (pid {os.getpid()}): the steps and time here count from its " \
            "last checkpoint" in capsys.readouterr().out
        assert run.training_pid() == os.getpid()  # still held
    [state] = plan.plan_runs("smoke", "Ant-2x4", ["e2m2"], [0], str(tmp_path))
    assert state.training_pid is None  # released: a stale .lock is not a live run
    plan.print_plan("smoke", "Ant-2x4", ["e2m2"], [0], str(tmp_path))
    assert "training now" not in capsys.readouterr().out


def test_plan_flags_a_shipped_run_without_its_sweep(tmp_path, capsys):
    run_dir = Path(build_config("smoke", method="moma-td3", seed=0,
                                results_dir=str(tmp_path)).run_dir())
    runs.write_run_json(run_dir, {"method": "moma-td3"})  # no policy.pt, no sweep.csv
    plan.print_plan("smoke", "Ant-2x4", ["moma-td3"], [0], str(tmp_path))
    out = capsys.readouterr().out
    assert "trained elsewhere (run.json, no policy.pt): its sweep cannot run here" in out


def test_plan_resumes_a_run_whose_checkpoint_folder_holds_a_checkpoint(tmp_path):
    cfg = build_config("smoke", method="e2m2", seed=0, results_dir=str(tmp_path))
    run = runs.RunDir(cfg.run_dir())
    run.write_config(cfg.to_dict())
    for step in (0, 1500):
        runs.append_evaluation(run.path, dict(env=cfg.env, method="e2m2", seed=0, step=step,
                                              hypervolume=1.0, eum=0.0, cardinality=1,
                                              sparsity=0.0, wall_time_s=1.0),
                               runs.evaluation_frame(env=cfg.env, method="e2m2", seed=0,
                                                     step=step, objectives=("speed", "eff"),
                                                     preferences=[[0.5, 0.5]],
                                                     returns=[[1.0, -1.0]],
                                                     episode_lengths=[10], terminated=[0]))
    [state] = plan.plan_runs("smoke", "Ant-2x4", ["e2m2"], [0], str(tmp_path))
    assert (state.complete, state.resume_step, state.swept) == (False, 0, False)
    run.checkpoint_dir.mkdir()
    (run.checkpoint_dir / runs.CHECKPOINT_MANIFEST).write_text("{}")
    [state] = plan.plan_runs("smoke", "Ant-2x4", ["e2m2"], [0], str(tmp_path))
    assert (state.complete, state.resume_step) == (False, 1500)  # no step file: last evaluation
    # an interrupted run checkpoints between evaluations: it resumes from the newest file
    for step in (1500, 1873):
        (run.checkpoint_dir / runs.checkpoint_name(step)).write_bytes(b"")
    [state] = plan.plan_runs("smoke", "Ant-2x4", ["e2m2"], [0], str(tmp_path))
    assert (state.complete, state.resume_step) == (False, 1873)
    assert state.run.path == run.path


def test_plan_and_make_take_another_budget(tmp_path):
    """TOTAL_STEPS= (make) / --total-steps (plan) trains that many steps instead of the
    profile's: the plan's configs say so and make passes it to every training notebook."""
    [state] = plan.plan_runs("paper", "Ant-2x4", ["e2m2"], [0], str(tmp_path),
                             total_steps=1_000_000, precision="bf16")
    assert (state.config.total_steps, state.config.algorithm.precision) == (1_000_000, "bf16")
    done = _make("-n", "reproduce", "PROFILE=paper", f"RESULTS={tmp_path}", "SEEDS=0 1",
                 "TOTAL_STEPS=1000000", "PRECISION=bf16")
    assert done.returncode == 0, done.stderr[-2000:]
    train_lines = [x for x in done.stdout.splitlines() if "01_train.ipynb" in x]
    assert train_lines and all('overrides "precision=bf16;total_steps=1000000;"' in x
                               for x in train_lines)
    assert "--total-steps 1000000" in done.stdout


@pytest.mark.parametrize("profile", ["smoke", "quick", "paper"])
def test_make_variables_need_no_packages_before_the_venv_exists(tmp_path, profile):
    """A fresh clone has no .venv: make reads the profile's seeds and sweep size with a stock
    python3 (``-S``: no site-packages, so no numpy or pandas), and they must not come out empty."""
    import sys

    done = _make("-n", "reproduce", f"PROFILE={profile}", f"RESULTS={tmp_path}",
                 "PY=/no/venv/python", f"PYTHON_BASE={sys.executable} -S")
    assert done.returncode == 0, done.stderr[-2000:]
    seeds = " ".join(str(s) for s in PROFILE_SEEDS[profile])
    assert f"--seeds \"{seeds}\"" in done.stdout
    assert f"-p n_preferences {PROFILE_SWEEP_PREFERENCES[profile]} " in done.stdout


def test_a_completed_training_is_never_deleted_by_make(tmp_path):
    """.DELETE_ON_ERROR spares run.json (it is .PRECIOUS): a notebook cell that fails after the
    training completed, or a Ctrl-C there, must not make the next make retrain the run."""
    done = _make("-pn", "plan", "PROFILE=smoke", f"RESULTS={tmp_path}")
    precious = [line for line in done.stdout.splitlines() if line.startswith(".PRECIOUS:")]
    assert precious
    for method in ("e2m2", "moma-td3"):  # the fleets' targets and the one-run rule's
        assert f"{tmp_path}/Ant-2x4/{method}/seed0/run.json" in precious[0].split()
    assert f"{tmp_path}/Ant-2x4/%/run.json" in precious[0].split()
    for rule in (f"{tmp_path}/Ant-2x4/e2m2/seed0/run.json:",
                 f"{tmp_path}/Ant-2x4/%/run.json:"):
        recipe = done.stdout[done.stdout.index(rule):]
        assert "rm -f $@" not in recipe.split("\n\n")[0]


def test_the_calibration_times_the_training_loops_own_pieces(monkeypatch):
    import dataclasses

    from e2m2.learn import loop

    built, real = [], loop.build_run
    monkeypatch.setattr(loop, "build_run",
                        lambda cfgs, *args, **kw: built.append(cfgs) or real(cfgs, *args, **kw))
    cfg = build_config("smoke", env="Analytic-2", method="ma-td3", outer_loop_preferences=3)
    calibration = plan.calibrate(cfg, runs=2)
    assert len(built) == 1 and [c.seed for c in built[0]] == [0, 1]
    # the replay holds the calibration's max(300, 2 x batch 64) steps, not buffer_size rows
    assert {c.buffer_size for c in built[0]} == {300} and cfg.buffer_size == 10_000
    assert {dataclasses.replace(c, buffer_size=cfg.buffer_size, seed=0) for c in built[0]} == {
        dataclasses.replace(cfg, seed=0)}
    assert all(0 < value < 1 for value in dataclasses.astuple(calibration))


def test_a_suite_reproduction_rolls_each_run_out_on_moma_acs_eum_weights(tmp_path):
    """PROFILE=suite (MOMA-AC's protocol) adds one eum_sweep.csv per run, made after the
    run is complete; the other profiles have no MOMA-AC row to fill and make none."""
    suite = _make("-n", "reproduce", "PROFILE=suite", "ENV_NAME=HalfCheetah-2x3",
                  f"RESULTS={tmp_path}")
    assert suite.returncode == 0, suite.stderr[-2000:]
    lines = [x for x in suite.stdout.splitlines() if "-m e2m2 moma-ac-eum" in x]
    assert [x.split("--results-dir ")[1].split(" ")[0] for x in lines] == [
        f"{tmp_path}/HalfCheetah-2x3/{m}/seed{s}" for m in ("e2m2", "moma-td3") for s in (0, 1, 2)]
    # a run trained elsewhere without its policy.pt is said, not an error
    assert all(f"test -f {x.split('--results-dir ')[1].split(' ')[0]}/policy.pt" in x
               for x in lines)
    for profile in ("paper", "quick"):
        other = _make("-n", "reproduce", f"PROFILE={profile}", f"RESULTS={tmp_path}")
        assert other.returncode == 0, other.stderr[-2000:]
        assert "moma-ac-eum" not in other.stdout


def test_the_plan_prices_each_final_rollout_by_its_preferences_and_episodes(tmp_path):
    """A finished run's work left is its sweep (preferences x the run's episodes x the
    episode limit, at the calibrated cost of one copy-step) and, under MOMA-AC's profile, its
    rollouts on the 50 EUM weights; each is one process start."""
    import dataclasses

    [state] = plan.plan_runs("suite", "HalfCheetah-2x3", ["moma-td3"], [0], str(tmp_path))
    assert state.eum_to_do and not state.swept
    assert state.config.episodes_per_preference == 5
    copy_step = plan.Calibration(random_step_s=9.0, policy_step_s=9.0, update_s=9.0,
                                 eval_copy_step_s=1e-3)
    finished = dataclasses.replace(state, complete=True)
    start = plan.NOTEBOOK_START_S
    # sweep 100 x 5 x 1,000 steps = 500 s; EUM weights 50 x 5 x 1,000 = 250 s
    assert plan.estimate_fleet_s([finished], copy_step, 100) == pytest.approx(750 + 2 * start)
    swept = dataclasses.replace(finished, swept=True)
    assert plan.estimate_fleet_s([swept], copy_step, 100) == pytest.approx(250 + start)
    assert plan.estimate_fleet_s([dataclasses.replace(swept, eum_to_do=False)], copy_step,
                                 100) == 0.0
    # SWEEP_EPISODES=2 prices the sweep at 100 x 2 x 1,000 = 200 s; MOMA-AC's EUM weights
    # keep the run's own 5 episodes
    assert plan.estimate_fleet_s([finished], copy_step, 100, 2) == pytest.approx(450 + 2 * start)
    assert plan.estimate_fleet_s([finished], copy_step, 20, 1) == pytest.approx(270 + 2 * start)
    [paper] = plan.plan_runs("paper", "Ant-2x4", ["e2m2"], [0], str(tmp_path))
    assert not paper.eum_to_do  # no MOMA-AC row for the paper's protocol
    # what is left to do here: a swept suite run still has its EUM rollouts, but only with
    # its policy.pt
    swept.run.path.mkdir(parents=True)
    swept.run.policy.write_bytes(b"")
    assert plan.workable(swept) and not plan.workable(dataclasses.replace(swept, eum_to_do=False))
    swept.run.policy.unlink()
    assert not plan.workable(swept)


def test_make_j_places_the_fleets_in_makes_order_each_on_the_first_free_core():
    assert plan.jobs_wall_s([3, 1, 1, 1], 2) == 3  # the short ones share the second core
    assert plan.jobs_wall_s([1, 1, 1, 3], 2) == 4  # the long one starts last, alone
    assert plan.jobs_wall_s([5], 2) == 5
    assert plan.jobs_wall_s([2, 2], 4) == 2
    assert plan.jobs_wall_s([1, 2, 3], 1) == 6
    assert plan.jobs_wall_s([], 2) == 0


def test_the_balanced_regrouping_is_the_fastest_fleet_size_and_order_and_only_if_it_gains():
    """Three seeds of a method "a" of 1 unit per run and of a method "b" of 3 units per run
    (IND MO-TD3 and MA-TD3 alike) on two cores. One fleet per method takes 9 in either order.
    In the order a, b: fleets of 2 ([2, 1, 6, 3]: the 6 starts at 1) and fleets of 1 end at
    7. With b first: fleets of 2 ([6, 3, 2, 1]) and of 1 end at 6, and the larger fleets are
    kept."""
    asked = []

    def fleets(size: int) -> list[tuple[str, float]]:
        asked.append(size)
        return [(method, float(sum(group))) for method, per_run in (("a", 1), ("b", 3))
                for group in plan.fleets_of([per_run] * 3, size)]

    assert [s for _, s in fleets(2)] == [2, 1, 6, 3]
    assert plan.jobs_wall_s([2, 1, 6, 3], 2) == plan.jobs_wall_s([1, 1, 1, 3, 3, 3], 2) == 7
    assert plan.jobs_wall_s([3, 3, 3, 1, 1, 1], 2) == plan.jobs_wall_s([6, 3, 2, 1], 2) == 6
    asked.clear()
    best = plan.balanced_regrouping(3, [("a", 3.0), ("b", 9.0)], 2, fleets)
    assert best == plan.Regrouping(2, ("b", "a"), (6.0, 3.0, 2.0, 1.0)) and best.wall_s(2) == 6
    assert asked == [2, 1]
    # METHODS already "b a": the same fleets of 2, in the order given
    assert plan.balanced_regrouping(3, [("b", 9.0), ("a", 3.0)], 2, fleets) == best
    # fleets of 1, "a" first ([1, 1, 1, 3, 3, 3] end at 7): "b" first ends at 6, which is not
    # at most 85% of 7, so no advice
    assert plan.balanced_regrouping(1, [(m, s) for m, s in fleets(1)], 2, fleets) is None
    # four seeds of one method: fleets of 3 end at 9, of 2 at 5, of 1 at 4.86, 3% sooner,
    # which the calibrations cannot tell: the fleets of 2 are advised
    by_size = {3: [9.0, 3.0], 2: [5.0, 5.0], 1: [2.43] * 4}
    assert plan.balanced_regrouping(
        4, [("a", 12.0)], 2, lambda size: [("a", s) for s in by_size[size]]) == \
        plan.Regrouping(2, ("a",), (5.0, 5.0))
    by_size[1] = [2.0] * 4  # 4, 20% sooner than 5: the runs of one seed
    assert plan.balanced_regrouping(
        4, [("a", 12.0)], 2, lambda size: [("a", s) for s in by_size[size]]).fleet_size == 1
    # smaller fleets that are slower per run (bf16 on small stacks) gain nothing
    assert plan.balanced_regrouping(2, [("a", 2.0), ("b", 2.0)], 2,
                                    lambda size: [("a", 3.0)] * 2 + [("b", 3.0)] * 2) is None


def test_the_update_calibration_takes_the_fastest_block():
    """6 calls in 3 blocks of 2, taking 4, 2 and 3 clock units: 1 per call."""
    ticks, calls = iter([0, 4, 10, 12, 20, 23]), []
    assert plan.fastest_block_s(lambda: calls.append(1), 6, 3, lambda: next(ticks)) == 1.0
    assert len(calls) == 6
    for calls, blocks in ((5, 3), (2, 3), (6, 0)):
        with pytest.raises(ValueError, match=f"calls={calls} in blocks={blocks} is not allowed"):
            plan.fastest_block_s(lambda: None, calls, blocks, lambda: 0.0)


def test_plan_advises_smaller_fleets_when_make_j_would_leave_a_core_idle(
        tmp_path, capsys, monkeypatch):
    """A fleet of two seeds on make -j2 keeps one core idle; at the same cost per run, fleets
    of 1 take about half as long: the plan calibrates them and says FLEET_SIZE=1. Two methods
    of one fleet each fill both cores, and nothing more is calibrated; a fleet that has
    started keeps its size."""
    calibrated = []

    def fake_calibrate(cfg, runs=1):
        calibrated.append((cfg.method, runs))
        return plan.Calibration(1e-3 * runs, 1e-3 * runs, 1e-2 * runs, 1e-5)

    monkeypatch.setattr(plan, "calibrate", fake_calibrate)
    plan.print_plan("smoke", "Analytic-2", ["e2m2"], [0, 1], str(tmp_path), jobs=2)
    out = capsys.readouterr().out
    # (then, on a CPU with native bf16, the fleet of 2 again in bf16 for the line beside it)
    assert calibrated[:2] == [("e2m2", 2), ("e2m2", 1)]
    assert set(calibrated[2:]) <= {("e2m2", 2)}
    advice = [line for line in out.splitlines() if line.startswith("Balance:")]
    assert len(advice) == 1, out
    assert ("in all as its fleets end at different times; with FLEET_SIZE=1 (2 fleet(s) or "
            "run(s)) it would take") in advice[0]
    plans = plan.plan_runs("smoke", "Analytic-2", ["e2m2"], [0, 1], str(tmp_path))
    one = [plan.estimate_fleet_s([p], fake_calibrate(p.config),
                                   PROFILE_SWEEP_PREFERENCES["smoke"]) for p in plan.plan_runs(
        "smoke", "Analytic-2", ["e2m2"], [0, 1], str(tmp_path), fleet_size=1)]
    assert f"would take ~{plan.format_duration(max(one) + plan.NOTEBOOK_START_S + 5)}," \
        in advice[0]

    calibrated.clear()
    plan.print_plan("smoke", "Analytic-2", ["e2m2", "moma-td3"], [0, 1], str(tmp_path), jobs=2)
    assert "Balance:" not in capsys.readouterr().out
    assert calibrated[:2] == [("e2m2", 2), ("moma-td3", 2)]
    assert set(calibrated[2:]) <= {("e2m2", 2), ("moma-td3", 2)}
    plan.print_plan("smoke", "Analytic-2", ["e2m2"], [0, 1], str(tmp_path), jobs=1)
    assert "Balance:" not in capsys.readouterr().out
    plan.print_plan("smoke", "Analytic-2", ["e2m2"], [0, 1], str(tmp_path), jobs=2,
                    fleet_size=1)
    assert "Balance:" not in capsys.readouterr().out

    # moma-td3 5 x e2m2's cost per run, three seeds: one fleet each ends at ~15 units; fleets
    # of 2 with moma-td3's first ([10, 5, 2, 1]) at ~10, and runs of 1 in that order within 5%
    # of it (one more notebook start), so the larger fleets are advised
    def uneven_calibrate(cfg, runs=1):
        per_run = 5 if cfg.method == "moma-td3" else 1
        return plan.Calibration(0.0, 0.0, 0.1 * per_run * runs, 1e-7)

    monkeypatch.setattr(plan, "calibrate", uneven_calibrate)
    plan.print_plan("smoke", "Analytic-2", ["e2m2", "moma-td3"], [0, 1, 2], str(tmp_path),
                    jobs=2)
    assert ('with FLEET_SIZE=2 METHODS="moma-td3 e2m2" (4 fleet(s) or run(s), make starting '
            "them in METHODS' order) it would take") in capsys.readouterr().out

    seconds = [plan.estimate_fleet_s(plans, fake_calibrate(plans[0].config, 2),
                                       PROFILE_SWEEP_PREFERENCES["smoke"])]
    assert plan.can_regroup(plans, 2, seconds)
    assert not plan.can_regroup([dataclasses.replace(p, resume_step=300) for p in plans], 2,
                                seconds)
    assert not plan.can_regroup([dataclasses.replace(p, training_pid=123) for p in plans], 2,
                                seconds)
    assert not plan.can_regroup([dataclasses.replace(p, complete=True) for p in plans], 2,
                                seconds)


def test_a_make_without_grouped_targets_runs_each_fleet_once_after_its_first_run():
    """GNU make < 4.3 has no grouped targets (GROUPED_TARGETS= takes its path here): a fleet's
    other run.json files wait for its first (order-only) and train only if still missing, so
    `make -j2` does not start a fleet twice while the other method's fleet waits."""
    import re

    version = re.search(r"GNU Make (\d+)\.(\d+)", _make("--version").stdout)
    native = version is not None and tuple(map(int, version.groups())) >= (4, 3)
    for grouped in (() if native else ("GROUPED_TARGETS=",), ("GROUPED_TARGETS=",)):
        dry = _make("-n", "-j2", "reproduce", "PROFILE=smoke", "SEEDS=0 1",
                    "RESULTS=/nonexistent-e2m2-results", *grouped)
        assert dry.returncode == 0, dry.stderr[-2000:]
        starts = [line for line in dry.stdout.splitlines() if "notebooks/01_train.ipynb" in line]
        assert len(starts) == (4 if grouped else 2), starts
        if grouped:  # the second run of each fleet: only if the first did not write it
            assert all(line.startswith(f"test -f /nonexistent-e2m2-results/Ant-2x4/{m}/seed1/"
                                       "run.json || { trap : TERM;")
                       for m, line in zip(METHODS, starts[1::2], strict=True)), starts
        # make's database: seed1's run.json waits for seed0's only without grouped targets
        database = _make("-n", "-p", "reproduce", "PROFILE=smoke", "SEEDS=0 1",
                         "RESULTS=/nonexistent-e2m2-results", *grouped).stdout
        for method in METHODS:
            rule = next(line for line in database.splitlines() if line.startswith(
                f"/nonexistent-e2m2-results/Ant-2x4/{method}/seed1/run.json:"))
            waits = rule.endswith(f" /nonexistent-e2m2-results/Ant-2x4/{method}/seed0/run.json")
            assert waits == bool(grouped), rule


@pytest.mark.slow
def test_a_make_without_grouped_targets_trains_two_fleets_at_once_each_once(tmp_path):
    """The whole smoke pipeline of two seeds as a make without grouped targets runs it: each
    fleet's notebook starts once, the two fleets train at the same time, every file is made."""
    import json
    import re

    done = _make("-j2", "reproduce", "PROFILE=smoke", "SEEDS=0 1", f"RESULTS={tmp_path}",
                 "GROUPED_TARGETS=")
    assert done.returncode == 0, (done.stdout[-3000:], done.stderr[-3000:])
    inputs = len(re.findall(r"Input Notebook:\s+notebooks/01_train\.ipynb",
                            done.stdout + done.stderr))
    assert inputs == 2, (done.stdout[-3000:], done.stderr[-3000:])
    spans = []
    for method in METHODS:
        notebook = json.loads((tmp_path / "executed" /
                               f"01_train_{method}_seeds0-1.ipynb").read_text())
        meta = notebook["metadata"]["papermill"]
        spans.append((meta["start_time"], meta["end_time"]))
    (start_a, end_a), (start_b, end_b) = spans
    assert start_a < end_b and start_b < end_a, spans  # they overlap
    for method in METHODS:
        for seed in (0, 1):
            assert (_run_dir(tmp_path, method, seed) / "sweep.csv").is_file()
    assert (tmp_path / "summary.md").is_file()


@pytest.mark.parametrize("variable, goal", [
    ("PROFILE=bogus", "plan"), ("PROFILE=", "plan"), ("PROFILE=quick paper", "plan"),
    ("RESULTS=", "plan"), ("RESULTS=a b", "plan"), ("ENV_NAME=", "plan"),
    ("ENV_NAME=Ant-2x4 x", "plan"), ("METHODS=e2m2 e2m2", "plan"), ("SEEDS=", "plan"),
    ("SEEDS=0,1", "reproduce"), ("METHODS=e2m2,moma-td3", "reproduce"),
    ("ALLOW_SLOW_BF16=0", "reproduce"), ("SHIFT_SEED=9", "shift"),
    ("SEEDS=7", "routing")])
def test_make_refuses_a_bad_variable_before_running_anything(tmp_path, variable, goal):
    """make splits SEEDS and METHODS at spaces only, reads ALLOW_SLOW_BF16 as set when it is
    not empty, and would train runs that `make routing` / `make shift` only read: such values
    stop make as it reads the Makefile, with one line naming the variable (exit 2)."""
    results = [] if variable.startswith("RESULTS=") else [f"RESULTS={tmp_path / 'set'}"]
    done = _make("-n", goal, "PROFILE=smoke", *results, variable)
    assert done.returncode == 2, (done.stdout, done.stderr)
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and ("is not allowed" in lines[0] or "is missing" in lines[0]), lines
    assert variable.split("=")[0] in lines[0] or "make " + goal in lines[0], lines
    assert not (tmp_path / "set").exists()
