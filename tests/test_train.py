"""The training loop: it learns the analytic task's known front, it is deterministic, a resumed
run equals an uninterrupted one bit for bit, finished runs are left alone, and a run folder is
never written by two processes."""

from __future__ import annotations

import fcntl
import json

import numpy as np
import pandas as pd
import pytest
import torch

from e2m2.config import ConfigError, build_config
from e2m2.envs import analytic
from e2m2.launch.plan import plan_runs
from e2m2.learn.checkpoint import check_resume_settings
from e2m2.learn.loop import RunLockedError, TrainingInterrupted, train
from e2m2.learn.policy import load_policy
from e2m2.metrics import expected_utility
from e2m2.preferences import evaluation_sweep

# Learning-test budget: 3,000 env steps (500 random), one update per step, 2x64 networks,
# batch 64, evaluated on a 10-preference sweep; about 10 s per method on one core.
LEARNING_BUDGET = dict(env="Analytic-2", total_steps=3000, start_steps=500, eval_every=1500,
                       n_eval_preferences=10, batch_size=64, buffer_size=3000,
                       hidden_sizes=(64, 64), critic_hidden_sizes=(64, 64),
                       checkpoint_every=10_000, reference_point=(0.0, 0.0))


def _final_sweep(run_dir: str) -> pd.DataFrame:
    ev = pd.read_csv(f"{run_dir}/evaluations.csv")
    return ev[ev.step == ev.step.max()]


@pytest.mark.parametrize("method, precision", [
    ("moma-td3", "fp32"), ("e2m2", "fp32"), ("moma-ddpg", "fp32"), ("e2m2-ddpg", "fp32"),
    pytest.param("moma-td3", "bf16", marks=pytest.mark.slow),  # slow: make test stays < 5 min
    pytest.param("e2m2", "bf16", marks=pytest.mark.slow)])
def test_learns_the_analytic_front(tmp_path, method, precision):
    # bf16 learns on any CPU, if slowly where it is emulated (allowed explicitly here)
    cfg = build_config("smoke", method=method, seed=0, results_dir=str(tmp_path),
                       precision=precision, allow_slow_bf16=precision == "bf16",
                       **LEARNING_BUDGET)
    result = train(cfg, progress=False)
    prefs = evaluation_sweep(10)
    optimal_hv = analytic.optimal_sweep_hypervolume(prefs)
    optimal_eum = expected_utility(analytic.optimal_returns(prefs), prefs)
    final = result.metrics.iloc[-1]
    assert final.step == 3000
    assert final.hypervolume >= 0.95 * optimal_hv, (final.hypervolume, optimal_hv)
    # utility is the sharper test here: every agreed action lies on the front, but only the
    # right angle for each w scores the optimal utility
    assert final.eum >= 0.95 * optimal_eum, (final.eum, optimal_eum)
    assert result.metrics.iloc[0].eum < final.eum  # it learned something from its start
    sweep = _final_sweep(result.run_dir)
    ret = sweep[["return_x", "return_y"]].to_numpy()
    assert np.linalg.norm(ret, axis=1).min() >= 0.9 * 5.0  # the agents agree (g close to 1)


def _small_ant(tmp_path, **kw):
    base = dict(env="Ant-2x4", method="e2m2", seed=3, results_dir=str(tmp_path),
                total_steps=600, start_steps=200, eval_every=300, n_eval_preferences=2,
                checkpoint_every=250, log_every=100, batch_size=32, buffer_size=600,
                hidden_sizes=(32, 32), critic_hidden_sizes=(32, 32))
    base.update(kw)
    return build_config("smoke", **base)


def _policy_params(run_dir):
    return torch.load(f"{run_dir}/policy.pt", weights_only=True)["actor"]


def _metrics_no_wall(run_dir):
    return pd.read_csv(f"{run_dir}/metrics.csv").drop(columns="wall_time_s")


def test_same_seed_twice_is_identical_and_other_seed_differs(tmp_path):
    a = train(_small_ant(tmp_path / "a"), progress=False)
    b = train(_small_ant(tmp_path / "b"), progress=False)
    c = train(_small_ant(tmp_path / "c", seed=4), progress=False)
    pd.testing.assert_frame_equal(_metrics_no_wall(a.run_dir), _metrics_no_wall(b.run_dir))
    pa, pb, pc = (_policy_params(r.run_dir) for r in (a, b, c))
    assert all(torch.equal(pa[k], pb[k]) for k in pa)
    assert not all(torch.equal(pa[k], pc[k]) for k in pa)


@pytest.mark.parametrize("stop", [250, 431])  # at a checkpoint step, and between two
def test_resumed_run_equals_uninterrupted_bit_for_bit(tmp_path, stop):
    full = train(_small_ant(tmp_path / "full"), progress=False)
    cfg = _small_ant(tmp_path / "cut")
    with pytest.raises(TrainingInterrupted, match=f"step {stop}"):
        train(cfg, progress=False, stop_at_step=stop)
    resumed = train(cfg, progress=False)
    assert resumed.status == "resumed"
    pd.testing.assert_frame_equal(_metrics_no_wall(full.run_dir),
                                  _metrics_no_wall(resumed.run_dir))
    pd.testing.assert_frame_equal(pd.read_csv(f"{full.run_dir}/evaluations.csv"),
                                  pd.read_csv(f"{resumed.run_dir}/evaluations.csv"))
    pd.testing.assert_frame_equal(pd.read_csv(f"{full.run_dir}/train_log.csv"),
                                  pd.read_csv(f"{resumed.run_dir}/train_log.csv"))
    pf, pr = _policy_params(full.run_dir), _policy_params(resumed.run_dir)
    assert all(torch.equal(pf[k], pr[k]) for k in pf)


def test_finished_run_is_left_alone(tmp_path):
    cfg = _small_ant(tmp_path, total_steps=300, eval_every=300)
    first = train(cfg, progress=False)
    before = open(f"{first.run_dir}/metrics.csv").read()
    again = train(cfg, progress=False)
    assert again.status == "already complete"
    assert open(f"{first.run_dir}/metrics.csv").read() == before
    learner, loaded = load_policy(first.run_dir)
    assert loaded == cfg
    obs = np.zeros((1, 2, 19))
    assert learner.act(obs, np.array([[0.5, 0.5]])).shape == (1, 2, 4)


def test_refuses_a_run_folder_held_by_another_process(tmp_path):
    cfg = _small_ant(tmp_path)
    run_dir = tmp_path / "Ant-2x4" / "e2m2" / "seed3"
    run_dir.mkdir(parents=True)
    with open(run_dir / ".lock", "w") as holder:
        holder.write("4242")
        holder.flush()
        fcntl.flock(holder, fcntl.LOCK_EX)
        with pytest.raises(RunLockedError, match="another live process"):
            train(cfg, progress=False)


def test_resuming_with_other_settings_is_refused_naming_them(tmp_path):
    cfg = _small_ant(tmp_path)
    with pytest.raises(TrainingInterrupted):
        train(cfg, progress=False, stop_at_step=250)
    other = _small_ant(tmp_path, actor_lr=1e-3, total_steps=900)
    with pytest.raises(ValueError, match=r"other settings \(actor_lr=0\.0003 there, 0\.001 now; "
                                         r"total_steps=600 there, 900 now\): resume with"):
        train(other, progress=False)
    # the manifest records the settings, so the refusal comes before the checkpoint is read
    # (a damaged newest file is not even looked at) and the plan gives it before any notebook
    folder = tmp_path / "Ant-2x4" / "e2m2" / "seed3" / "checkpoint"
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["checkpoints"][0]["settings"]["precision"] == "fp32"
    newest = folder / manifest["checkpoints"][0]["file"]
    intact = newest.read_bytes()
    newest.write_bytes(b"cut short")
    with pytest.raises(ConfigError, match=r"\(precision='fp32' there, 'bf16' now\)"):
        train(_small_ant(tmp_path, precision="bf16", allow_slow_bf16=True), progress=False)
    before = sorted((p, p.stat().st_mtime_ns) for p in tmp_path.rglob("*"))
    with pytest.raises(ConfigError, match=r"\(total_steps=600 there, 900 now\)"):
        plan_runs("smoke", "Ant-2x4", ["e2m2"], [3], str(tmp_path),
                  overrides={k: v for k, v in other.flat_json().items()
                             if k in ("start_steps", "eval_every", "n_eval_preferences",
                                      "checkpoint_every", "log_every", "batch_size",
                                      "buffer_size", "hidden_sizes", "critic_hidden_sizes",
                                      "total_steps")})
    assert sorted((p, p.stat().st_mtime_ns) for p in tmp_path.rglob("*")) == before
    newest.write_bytes(intact)
    # a manifest written before it recorded settings: the checkpoint's own copy still refuses
    for entry in manifest["checkpoints"]:
        del entry["settings"]
    (folder / "manifest.json").write_text(json.dumps(manifest))
    check_resume_settings(folder, other)  # nothing to check without the manifest's copy
    with pytest.raises(ConfigError, match=r"other settings \(actor_lr=0\.0003 there"):
        train(other, progress=False)
    # a different checkpoint cadence is fine: the run resumes and completes
    assert train(_small_ant(tmp_path, checkpoint_every=100), progress=False).status == "resumed"


def test_a_fresh_start_drops_the_rows_of_an_abandoned_attempt(tmp_path, capsys):
    cfg = _small_ant(tmp_path, eval_every=100, total_steps=300, checkpoint_every=10_000)
    with pytest.raises(TrainingInterrupted):
        train(cfg, progress=False, stop_at_step=250)
    import shutil

    shutil.rmtree(f"{cfg.run_dir()}/checkpoint")  # as the resume error suggests
    capsys.readouterr()
    fresh = train(_small_ant(tmp_path, eval_every=150, total_steps=300,
                             checkpoint_every=10_000), progress=False)
    assert "has results but no checkpoint" in capsys.readouterr().err  # never silently
    assert fresh.metrics.step.tolist() == [0, 150, 300]  # no step-100 row of the old attempt
    assert set(pd.read_csv(f"{fresh.run_dir}/evaluations.csv").step) == {0, 150, 300}
