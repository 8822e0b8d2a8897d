"""Fleets: S runs of one method trained together are S independent experiments.

A fleet of one is the single run bit for bit (``tests/test_golden.py`` holds the first
version's files); run k of a larger fleet matches run k alone up to the rounding of batched
matmuls; no run's NaN or huge gradient reaches another run; a fleet resumes bit for bit; each
run writes its own folder and remembers its fleet; bad fleet inputs stop before anything is
written.
"""

from __future__ import annotations

import json
import os

import numpy as np
import pandas as pd
import pytest
import torch

from e2m2.bench.updates import synthetic_batch
from e2m2.config import AlgorithmConfig, ConfigError, build_config
from e2m2.envs import analytic
from e2m2.launch.cli import main
from e2m2.learn.learner import Learner
from e2m2.learn.logs import NonFiniteError
from e2m2.learn.loop import TrainingInterrupted, check_fleet, fleet_configs, train, train_fleet
from e2m2.learn.networks import Dims
from e2m2.learn.replay import Batch
from e2m2.preferences import evaluation_sweep

torch.set_num_threads(1)

DIMS = Dims(n_agents=2, obs_dim=6, state_dim=9, action_dim=3, n_objectives=2)
SEEDS = [10, 11, 12]


def _config(method: str, **kw) -> AlgorithmConfig:
    return AlgorithmConfig(method=method, hidden_sizes=(16, 16), critic_hidden_sizes=(16, 16),
                           batch_size=16, **kw)


def _run_slice(batch: Batch, k: int) -> Batch:
    return Batch(*(t[k:k + 1] for t in batch))


def _relative_gap(fleet: Learner, solo: Learner, k: int) -> float:
    """Largest |fleet run k - solo| over all parameters, relative to that parameter's scale."""
    pairs = [*zip(fleet.actor.parameters(), solo.actor.parameters(), strict=True),
             *zip(fleet.critics.parameters(), solo.critics.parameters(), strict=True)]
    return max(((p[k] - q[0]).abs().max() / q[0].abs().max()).item() for p, q in pairs)


# Measured (this machine, torch 2.13): after 1,000 updates e2m2 and moma-ddpg stay within 6e-7
# of their solo runs. TD3's pessimistic target picks, per sample, the critic with the lower
# w.Q: a last-bit difference can flip that choice for a near-tied sample, after which the run
# follows a slightly different (equally valid) path; moma-td3 measured up to 3.5e-3.
TOLERANCE = {"e2m2": 1e-5, "moma-ddpg": 1e-5, "moma-td3": 2e-2}


@pytest.mark.parametrize("method", [m if m == "e2m2" else pytest.param(m, marks=pytest.mark.slow)
                                    for m in sorted(TOLERANCE)])  # slow: make test < 5 min
def test_fleet_run_matches_its_solo_run_after_1000_updates(method):
    cfg = _config(method)
    fleet = Learner(cfg, DIMS, SEEDS)
    solos = [Learner(cfg, DIMS, s) for s in SEEDS]
    for k, solo in enumerate(solos):  # the same start: exactly
        assert _relative_gap(fleet, solo, k) == 0.0
    for i in range(1000):
        batch = synthetic_batch(DIMS, 16, i, len(SEEDS))
        fleet.update(batch)
        for k, solo in enumerate(solos):
            solo.update(_run_slice(batch, k))
    gaps = [_relative_gap(fleet, solo, k) for k, solo in enumerate(solos)]
    assert max(gaps) <= TOLERANCE[method], gaps
    assert max(gaps) > 0 or method != "moma-td3"  # the comparison is not vacuous


def test_per_run_clipping_and_isolation_of_a_huge_gradient_and_a_nan():
    cfg = _config("e2m2", grad_clip=1.0)
    clean = Learner(cfg, DIMS, SEEDS)
    poisoned = Learner(cfg, DIMS, SEEDS)
    poisoned.eager_checks = False  # let the bad run step: the others must not notice
    for learner in (clean, poisoned):
        for _ in range(3):
            learner.update(synthetic_batch(DIMS, 32, 0, 3))
    batch = synthetic_batch(DIMS, 32, 1, 3)
    rewards = batch.rewards.clone()
    rewards[1] = 1e30  # run 1: a huge TD error, so a huge gradient
    rewards[2, 0, 0] = float("nan")  # run 2: one NaN reward
    logs_clean = clean.update(batch)
    logs_bad = poisoned.update(batch._replace(rewards=rewards))
    norm = list(logs_bad.keys).index(next(k for k in logs_bad.keys
                                          if k.name == "critic_grad_norm"))
    assert logs_bad.values[1, norm] > 1e20  # run 1's own norm, clipped by its own factor
    assert torch.isnan(logs_bad.values[2, norm])
    assert torch.equal(logs_bad.values[0], logs_clean.values[0])
    for ours, theirs in [(poisoned.actor, clean.actor), (poisoned.critics, clean.critics)]:
        for p, q in zip(ours.parameters(), theirs.parameters(), strict=True):
            assert torch.equal(p[0], q[0])  # run 0 is untouched by runs 1 and 2
    critic = poisoned.critics.layers[0].weight
    assert torch.isfinite(critic[1]).all()  # clipped: a huge but finite step
    assert not torch.isfinite(critic[2]).all()
    with pytest.raises(NonFiniteError, match="seed 12"):
        poisoned.check_finite_parameters()


def test_eager_check_names_the_run_and_skips_the_step():
    learner = Learner(_config("moma-td3"), DIMS, SEEDS)
    before = [p.detach().clone() for p in learner.critics.parameters()]
    batch = synthetic_batch(DIMS, 32, 0, 3)
    rewards = batch.rewards.clone()
    rewards[1, 3, 1] = float("inf")
    with pytest.raises(NonFiniteError, match=r"critic_loss is not finite \(\w+\) for seed 11"):
        learner.update(batch._replace(rewards=rewards))
    assert all(torch.equal(a, b) for a, b in zip(before, learner.critics.parameters(),
                                                  strict=True))


# --- the loop ---------------------------------------------------------------------------------
ANALYTIC = dict(env="Analytic-2", total_steps=3000, start_steps=500, eval_every=1500,
                n_eval_preferences=10, batch_size=64, buffer_size=3000, hidden_sizes=(64, 64),
                critic_hidden_sizes=(64, 64), checkpoint_every=10_000, reference_point=(0.0, 0.0))


FLEET_HV_RTOL = 5e-3
"""A fleet's final hypervolume against each seed's solo run. Not bit-equal: batched matmuls
round differently from one run's, and 3,000 steps of training amplify that by a factor that
depends on the processor's kernels; measured up to 1.2e-4 (AMD EPYC, AVX2, torch 2.13) and
1.5e-3 (another AVX2-only AMD EPYC), below 1e-3 on Intel Xeons with AMX."""


@pytest.mark.slow  # four trainings of 3,000 steps: ~25 s (make test-slow, CI)
def test_analytic_fleet_of_three_gives_each_seed_its_solo_hypervolume(tmp_path):
    base = build_config("smoke", method="e2m2", seed=0, results_dir=str(tmp_path / "fleet"),
                        **ANALYTIC)
    fleet = train_fleet(fleet_configs(base, [0, 1, 2]), progress=False)
    optimal = analytic.optimal_sweep_hypervolume(evaluation_sweep(10))
    for seed, result in zip([0, 1, 2], fleet, strict=True):
        solo = train(build_config("smoke", method="e2m2", seed=seed,
                                  results_dir=str(tmp_path / "solo"), **ANALYTIC),
                     progress=False)
        ours, theirs = result.metrics.hypervolume.iloc[-1], solo.metrics.hypervolume.iloc[-1]
        assert ours == pytest.approx(theirs, rel=FLEET_HV_RTOL), seed
        assert ours >= 0.95 * optimal  # and it learned the front


def _small_ant(tmp_path, seed=3, **kw):
    base = dict(env="Ant-2x4", method="moma-td3", seed=seed, results_dir=str(tmp_path),
                total_steps=500, start_steps=200, eval_every=250, n_eval_preferences=2,
                checkpoint_every=200, log_every=100, batch_size=32, buffer_size=500,
                hidden_sizes=(32, 32), critic_hidden_sizes=(32, 32))
    base.update(kw)
    return build_config("smoke", **base)


def _files(run_dir):
    out = {name: pd.read_csv(f"{run_dir}/{name}") for name in ("evaluations.csv",
                                                              "train_log.csv")}
    episodes = f"{run_dir}/episodes.csv"  # none when no episode ended yet
    out["episodes.csv"] = pd.read_csv(episodes) if os.path.exists(episodes) else None
    out["metrics.csv"] = pd.read_csv(f"{run_dir}/metrics.csv").drop(columns="wall_time_s")
    return out


@pytest.mark.parametrize("stop", [200, pytest.param(333, marks=pytest.mark.slow)])  # at a
# checkpoint step, and between two (slow: make test stays under 5 minutes)
def test_fleet_resumes_bit_for_bit_and_each_run_remembers_its_fleet(tmp_path, stop):
    full = train_fleet(fleet_configs(_small_ant(tmp_path / "full"), [3, 5]), progress=False)
    cut_cfgs = fleet_configs(_small_ant(tmp_path / "cut"), [3, 5])
    with pytest.raises(TrainingInterrupted, match=f"step {stop}"):
        train_fleet(cut_cfgs, progress=False, stop_at_step=stop)
    fleet_dir = tmp_path / "cut" / "Ant-2x4" / "moma-td3" / "fleet-seeds-3-5"
    assert (fleet_dir / "checkpoint" / "manifest.json").is_file()
    assert not (tmp_path / "cut" / "Ant-2x4" / "moma-td3" / "seed3"
                / "checkpoint").exists()
    resumed = train_fleet(cut_cfgs, progress=False)
    assert [r.status for r in resumed] == ["resumed", "resumed"]
    assert not fleet_dir.exists()  # complete: the fleet's checkpoints are gone
    for a, b in zip(full, resumed, strict=True):
        for name, frame in _files(a.run_dir).items():
            if frame is None:
                assert _files(b.run_dir)[name] is None
            else:
                pd.testing.assert_frame_equal(frame, _files(b.run_dir)[name], obj=name)
        pa = torch.load(f"{a.run_dir}/policy.pt", weights_only=True)["actor"]
        pb = torch.load(f"{b.run_dir}/policy.pt", weights_only=True)["actor"]
        assert all(torch.equal(pa[k], pb[k]) for k in pa)
        config = json.loads(open(f"{b.run_dir}/config.json").read())
        assert config["fleet"]["seeds"] == [3, 5]
        assert json.loads(open(f"{b.run_dir}/run.json").read())["fleet_seeds"] == [3, 5]
    # the two runs of the fleet are different experiments
    assert not _files(full[0].run_dir)["metrics.csv"].equals(_files(full[1].run_dir)[
        "metrics.csv"])


@pytest.mark.slow  # two short trainings (~5 s)
def test_a_fleet_leaves_its_complete_runs_alone(tmp_path):
    train(_small_ant(tmp_path, seed=5, total_steps=250, eval_every=250), progress=False)
    results = train_fleet(fleet_configs(_small_ant(tmp_path, total_steps=250, eval_every=250),
                                        [3, 5]), progress=False)
    assert [r.status for r in results] == ["trained", "already complete"]


def test_fleet_inputs_are_checked_before_anything_is_written(tmp_path):
    cfg = _small_ant(tmp_path / "r")
    with pytest.raises(ConfigError, match="each seed at most once"):
        check_fleet([cfg, cfg])
    with pytest.raises(ConfigError, match="differ only in their seed; these differ: batch_size"):
        check_fleet([cfg, _small_ant(tmp_path / "r", seed=4, batch_size=16)])
    with pytest.raises(ConfigError, match=r"device='cuda' is not allowed: this machine has"):
        train_fleet([_small_ant(tmp_path / "r", device="cuda")], progress=False)
    huge = _small_ant(tmp_path / "r", total_steps=10**12, buffer_size=10**12)
    with pytest.raises(ConfigError, match=r"a fleet of 2 runs with buffer_size=1000000000000 "
                                          r"needs [\d.]+ GiB of replay memory"):
        train_fleet(fleet_configs(huge, [0, 1]), progress=False)
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("argv, message", [
    (["--seeds", "0", "0"], "--seeds='0 0' is not allowed: 0 is repeated"),
    (["--seeds", "-1"], "--seeds='-1' is not allowed: -1 is out of range"),
    (["--seeds", "1", "x"], "--seeds='1 x' is not allowed: 'x' is not an integer"),
    (["--seeds", "1", "--seed", "2"], "give --seed K (one run) or --seeds"),
    (["--seeds", "1", "2", "--device", "cuda"], "device='cuda' is not allowed"),
    (["--seeds", "1", "--precision", "fp16"], "precision='fp16' is not allowed: one of fp32, bf16"),
])
def test_cli_fleet_inputs_exit_2_with_one_line_and_nothing_written(tmp_path, capsys, argv,
                                                                   message):
    code = main(["train", "--profile", "smoke", "--results-dir", str(tmp_path / "out"),
                 "--no-progress", *argv])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and message in err, err
    assert not (tmp_path / "out").exists()


def test_cli_trains_a_fleet_into_one_folder_per_run(tmp_path, capsys):
    code = main(["train", "--profile", "smoke", "--env", "Analytic-2", "--seeds", "4", "2",
                 "--total-steps", "300", "--start-steps", "100", "--eval-every", "300",
                 "--batch-size", "32", "--results-dir", str(tmp_path), "--no-progress"])
    out = capsys.readouterr().out.splitlines()
    assert code == 0
    assert [line.split(":")[0] for line in out] == ["trained", "trained"]
    for seed in (4, 2):
        run = tmp_path / "Analytic-2" / "e2m2" / f"seed{seed}"
        assert (run / "run.json").is_file() and (run / "policy.pt").is_file()
        assert json.loads((run / "config.json").read_text())["config"]["seed"] == seed
    assert np.isfinite(pd.read_csv(tmp_path / "Analytic-2/e2m2/seed2/metrics.csv")
                       .hypervolume).all()


def test_deferred_checks_name_the_statistic_the_run_and_the_step_window():
    from e2m2.learn.logs import LogKey, UpdateLogs
    from e2m2.learn.loop import FleetLoops, PendingLogs

    pending, loops = PendingLogs(["seed 4", "seed 9"]), FleetLoops(2)
    critic = (LogKey("critic_loss"), LogKey("critic_grad_norm"))
    actor = (*critic, LogKey("actor_loss"))
    pending.add(101, UpdateLogs(critic, torch.tensor([[1.0, 2.0], [3.0, 4.0]])))
    pending.add(102, UpdateLogs(actor, torch.tensor([[1.0, 2.0, 5.0], [3.0, 4.0, 6.0]])))
    pending.drain(loops)  # finite: moved into each run's interval logs, in order
    assert loops.runs[1].interval_logs[LogKey("critic_loss")] == [3.0, 3.0]
    assert loops.runs[0].interval_logs[LogKey("actor_loss")] == [5.0]
    assert pending.entries == []
    pending.add(103, UpdateLogs(critic, torch.tensor([[1.0, 2.0], [3.0, 4.0]])))
    pending.add(104, UpdateLogs(actor, torch.tensor([[1.0, 2.0, 5.0], [3.0, 4.0, float("nan")]])))
    with pytest.raises(NonFiniteError, match=r"actor_loss is not finite for seed 9 at step 104 "
                                             r"\(logs of steps 103-104 checked\)"):
        pending.drain(loops)


@pytest.mark.slow  # a fleet run to step 320 (~8 s)
def test_a_deferred_nan_stops_the_loop_at_the_next_log_and_keeps_the_checkpoint(tmp_path,
                                                                              monkeypatch):
    import e2m2.learn.learner as learner_module

    original = learner_module.Learner.__init__

    def deferred(self, *args, **kw):  # the accelerator path, on the CPU
        original(self, *args, **kw)
        self.eager_checks = False
        self.critics.layers[0].bias.register_hook(lambda g: g * float("nan")
                                                  if self.updates >= 120 else g)

    monkeypatch.setattr(learner_module.Learner, "__init__", deferred)
    cfgs = fleet_configs(_small_ant(tmp_path, checkpoint_every=250, log_every=4), [3, 5])
    with pytest.raises(NonFiniteError, match=r"critic_grad_norm is not finite for seed 3 at step "
                                             r"320 \(logs of steps 317-320 checked\)"):
        train_fleet(cfgs, progress=False)
    manifest = json.loads((tmp_path / "Ant-2x4/moma-td3/fleet-seeds-3-5/checkpoint/"
                           "manifest.json").read_text())
    assert [e["step"] for e in manifest["checkpoints"]] == [250]


# --- optional capture of the update -----------------------------------------------------------
def _params(learner):
    return [p.detach().clone() for p in [*learner.actor.parameters(),
                                         *learner.critics.parameters()]]


@pytest.mark.slow  # compiling the two losses takes ~15-30 s on this CPU
@pytest.mark.parametrize("method", ["e2m2", "moma-td3"])
def test_compiled_update_equals_the_eager_one(method):
    eager, compiled = (Learner(_config(method, capture=c), DIMS, SEEDS[:2])
                       for c in ("none", "compile"))
    for i in range(6):
        batch = synthetic_batch(DIMS, 16, i, 2)
        logs_e, logs_c = eager.update(batch), compiled.update(batch)
        torch.testing.assert_close(logs_c.values, logs_e.values, rtol=1e-4, atol=1e-5)
    for a, b in zip(_params(compiled), _params(eager), strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)


def test_capture_falls_back_to_eager_with_one_warning(monkeypatch, capsys):
    def broken_compile(fn, **kw):
        def call(*args):
            raise RuntimeError("no C++ compiler found\nmore detail")
        return call

    monkeypatch.setattr(torch, "compile", broken_compile)
    eager = Learner(_config("e2m2"), DIMS, SEEDS[:2])
    fallback = Learner(_config("e2m2", capture="compile"), DIMS, SEEDS[:2])
    for i in range(3):
        batch = synthetic_batch(DIMS, 16, i, 2)
        assert torch.equal(fallback.update(batch).values, eager.update(batch).values)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all("running it eagerly" in line for line in err)  # critic, actor
    assert "RuntimeError: no C++ compiler found" in err[0]


@pytest.mark.slow  # two fleets and a resume (~15 s)
def test_a_fleet_killed_between_its_runs_completions_resumes_whole(tmp_path):
    import shutil

    full = train_fleet(fleet_configs(_small_ant(tmp_path / "full"), [3, 5]), progress=False)
    cut = fleet_configs(_small_ant(tmp_path / "cut"), [3, 5])
    with pytest.raises(TrainingInterrupted):
        train_fleet(cut, progress=False, stop_at_step=200)
    # as if killed in _finish after run 0's run.json: run 0 complete, run 1 not, checkpoint kept
    shutil.rmtree(cut[0].run_dir())
    shutil.copytree(full[0].run_dir, cut[0].run_dir())
    resumed = train_fleet(cut, progress=False)
    assert [r.status for r in resumed] == ["resumed", "resumed"]
    for a, b in zip(full, resumed, strict=True):
        for name, frame in _files(a.run_dir).items():
            if frame is not None:
                pd.testing.assert_frame_equal(frame, _files(b.run_dir)[name], obj=name)
