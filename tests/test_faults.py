"""Fault injection: whatever breaks during training, nothing is lost.

Checkpoints survive damage (two kept, each verified, a damaged newest falls back to the one
before it, none usable is one clear error, never a silent restart); non-finite values stop
the run naming step and tensor; a full disk, or a SIGKILL at any moment, loses nothing.

Each fault is injected into a short Analytic-2 run and the run is then resumed; the resumed
run's files must equal those of a run that never broke (``_assert_same_outputs``).
"""

from __future__ import annotations

import errno
import io
import json
import multiprocessing
import os
import pickle
import signal
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from e2m2 import io as e2m2_io
from e2m2.config import build_config
from e2m2.envs.analytic import BatchedAnalytic
from e2m2.learn.checkpoint import KEPT_CHECKPOINTS, MANIFEST, CheckpointError
from e2m2.learn.learner import Learner
from e2m2.learn.logs import NonFiniteError
from e2m2.learn.loop import TrainingInterrupted, train
from e2m2.runs import RunDir


def fault_config(root: Path, **kw):
    """A short Analytic-2 run (700 steps, checkpoints every 100, evaluations every 200)."""
    base = dict(env="Analytic-2", method="e2m2", seed=5, results_dir=str(root),
                total_steps=700, start_steps=100, eval_every=200, n_eval_preferences=3,
                checkpoint_every=100, log_every=50, batch_size=32, buffer_size=700,
                hidden_sizes=(16,), critic_hidden_sizes=(16,), reference_point=(0.0, 0.0))
    base.update(kw)
    return build_config("smoke", **base)


def outputs(cfg) -> dict[str, pd.DataFrame]:
    """Every results file of a run that a resume must reproduce (wall times excluded)."""
    run = RunDir(cfg.run_dir())
    return {"metrics": run.read_metrics().drop(columns="wall_time_s"),
            "evaluations": pd.read_csv(run.evaluations), "episodes": run.read_episodes(),
            "train_log": run.read_train_log(),
            "policy": pd.DataFrame({k: v.flatten().numpy() for k, v in torch.load(
                run.policy, weights_only=True)["actor"].items()}.items())}


def assert_same_outputs(a, b) -> None:
    got, expected = outputs(a), outputs(b)
    for name, frame in expected.items():
        if name == "policy":
            for (_, x), (_, y) in zip(got[name].itertuples(index=False),
                                      frame.itertuples(index=False), strict=True):
                np.testing.assert_array_equal(x, y)
        else:
            pd.testing.assert_frame_equal(got[name], frame, obj=name)


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    cfg = fault_config(tmp_path_factory.mktemp("whole"))
    train(cfg, progress=False)
    return cfg


def full_disk(monkeypatch, matches, nth: int) -> None:
    """The disk fills up half-way through the ``nth`` atomic write of a file whose name
    ``matches`` (OSError ENOSPC from inside the one atomic writer)."""
    original = e2m2_io.atomic_write
    calls = {"n": 0}

    def writer(path, write):
        if matches(Path(path).name):
            calls["n"] += 1
            if calls["n"] == nth:
                def partial(handle):
                    handle.write(b"half a file")
                    raise OSError(errno.ENOSPC, "No space left on device")
                return original(path, partial)
        return original(path, write)

    monkeypatch.setattr(e2m2_io, "atomic_write", writer)


# --- damaged checkpoints ---------------------------------------------------------------------
def _slots(cfg) -> list[Path]:
    return sorted(RunDir(cfg.run_dir()).checkpoint_dir.glob("step-*.pt"))


def test_the_last_two_checkpoints_are_kept_with_a_manifest(tmp_path):
    cfg = fault_config(tmp_path)
    with pytest.raises(TrainingInterrupted):
        train(cfg, progress=False, stop_at_step=450)
    slots = _slots(cfg)
    assert [p.name for p in slots] == ["step-0000000400.pt", "step-0000000450.pt"]
    assert len(slots) == KEPT_CHECKPOINTS
    manifest = json.loads((slots[0].parent / MANIFEST).read_text())
    assert [e["step"] for e in manifest["checkpoints"]] == [450, 400]
    assert all(len(e["sha256"]) == 64 for e in manifest["checkpoints"])


@pytest.mark.skipif(not Path("/proc/self/maps").is_file(), reason="no /proc/self/maps")
def test_a_resume_maps_its_checkpoint_while_loading_and_keeps_nothing_of_it(tmp_path):
    """The checkpoint is read as a mapping of the file (its replay rings are copied into the
    preallocated ones, never held twice in memory); once loaded, no part keeps a tensor of it,
    or the file's disk space would outlive the file when a later checkpoint replaces it."""
    from e2m2.learn.checkpoint import load_checkpoint
    from e2m2.learn.loop import build_run, fleet_settings

    cfg = fault_config(tmp_path)
    with pytest.raises(TrainingInterrupted):
        train(cfg, progress=False, stop_at_step=450)
    folder = RunDir(cfg.run_dir()).checkpoint_dir
    parts = build_run([cfg])
    assert load_checkpoint(folder, fleet_settings([cfg]), parts.stateful()) == 450
    assert len(parts.replay) == 450
    mapped = [line for line in Path("/proc/self/maps").read_text().splitlines()
              if str(folder) in line]
    assert mapped == []
    parts.learner.update(parts.replay.sample(cfg.algorithm.batch_size))  # and it learns on


def test_a_checkpoint_of_the_earlier_layout_resumes_and_an_unknown_one_is_refused(
        tmp_path, uninterrupted):
    """Layout 3 (every run's replay rows in one tensor, as the paper set's commit writes) still
    resumes to the same outputs; a layout this version does not know is one clear line."""
    cfg = fault_config(tmp_path)
    with pytest.raises(TrainingInterrupted):
        train(cfg, progress=False, stop_at_step=450)
    newest = _slots(cfg)[-1]
    manifest = newest.parent / MANIFEST
    saved = torch.load(newest, weights_only=True)
    assert saved["format"] == 4
    earlier = dict(saved, format=3, replay=dict(saved["replay"], data={
        name: torch.stack(rows) for name, rows in saved["replay"]["data"].items()}))
    entries = json.loads(manifest.read_text())
    torch.save(earlier, newest)
    entries["checkpoints"][0].pop("sha256")
    entries["checkpoints"][0].pop("bytes")
    manifest.write_text(json.dumps(entries))
    assert train(cfg, progress=False).status == "resumed"
    assert_same_outputs(cfg, uninterrupted)

    other = fault_config(tmp_path / "other")
    with pytest.raises(TrainingInterrupted):
        train(other, progress=False, stop_at_step=450)
    for slot in _slots(other):
        torch.save(dict(torch.load(slot, weights_only=True), format=99), slot)
    (_slots(other)[0].parent / MANIFEST).unlink()
    with pytest.raises(CheckpointError, match=r"format 99, this version reads 3 and 4"):
        train(other, progress=False)


@pytest.mark.parametrize("damage", ["truncate", "flip_byte", "manifest_gone"])
def test_a_damaged_newest_checkpoint_falls_back_to_the_previous(tmp_path, uninterrupted,
                                                                 capsys, damage):
    cfg = fault_config(tmp_path)
    with pytest.raises(TrainingInterrupted):
        train(cfg, progress=False, stop_at_step=450)
    newest = _slots(cfg)[-1]
    data = newest.read_bytes()
    if damage == "truncate":  # a copy cut short
        newest.write_bytes(data[: len(data) // 2])
    elif damage == "flip_byte":  # a bad block: torch may still read it, the checksum may not
        newest.write_bytes(data[:-100] + bytes([data[-100] ^ 0xFF]) + data[-99:])
    else:  # no manifest and a cut-off newest: the files alone are tried, newest first
        (newest.parent / MANIFEST).unlink()
        newest.write_bytes(data[:1000])
    capsys.readouterr()
    assert train(cfg, progress=False).status == "resumed"
    err = capsys.readouterr().err
    assert "step-0000000450.pt" in err and "resuming from the previous one" in err
    assert "(step 400)" in err
    assert_same_outputs(cfg, uninterrupted)


def test_no_usable_checkpoint_is_one_clear_error_and_nothing_is_touched(tmp_path):
    cfg = fault_config(tmp_path)
    with pytest.raises(TrainingInterrupted):
        train(cfg, progress=False, stop_at_step=450)
    run = RunDir(cfg.run_dir())
    for slot in _slots(cfg):
        slot.write_bytes(b"not a checkpoint")
    before = {p.name: p.read_bytes() for p in run.path.iterdir() if p.is_file()}
    with pytest.raises(CheckpointError) as err:
        train(cfg, progress=False)
    message = str(err.value)
    assert "step-0000000400.pt" in message and "step-0000000450.pt" in message
    assert "remove the run folder" in message and "\n" not in message
    after = {p.name: p.read_bytes() for p in run.path.iterdir() if p.is_file()}
    assert after.keys() == before.keys()
    assert all(after[k] == before[k] for k in before if k != "config.json")


def test_a_pickle_payload_is_refused(tmp_path):
    """Checkpoints load with weights_only=True: a file that would run code is unusable."""
    cfg = fault_config(tmp_path)
    with pytest.raises(TrainingInterrupted):
        train(cfg, progress=False, stop_at_step=150)
    marker = tmp_path / "pwned"

    class Payload:
        def __reduce__(self):
            return (Path.touch, (marker,))

    for slot in _slots(cfg):
        buffer = io.BytesIO()
        torch.save({"format": 2, "x": Payload()}, buffer, pickle_module=pickle)
        slot.write_bytes(buffer.getvalue())
    (slot.parent / MANIFEST).unlink()
    with pytest.raises(CheckpointError, match="torch cannot read it"):
        train(cfg, progress=False)
    assert not marker.exists()


def test_a_full_disk_during_a_checkpoint_keeps_the_previous_one(tmp_path, uninterrupted,
                                                                monkeypatch):
    cfg = fault_config(tmp_path)
    full_disk(monkeypatch, lambda name: name.startswith("step-"), nth=3)  # the step-300 one
    with pytest.raises(OSError, match="No space left"):
        train(cfg, progress=False)
    folder = RunDir(cfg.run_dir()).checkpoint_dir
    assert [p.name for p in sorted(folder.iterdir())] == [
        MANIFEST, "step-0000000100.pt", "step-0000000200.pt"]  # no partial or temporary file
    monkeypatch.undo()  # space freed: the rerun resumes at step 200 and completes
    assert train(cfg, progress=False).status == "resumed"
    assert_same_outputs(cfg, uninterrupted)


# --- non-finite values ------------------------------------------------------------------------
def _poison_env(monkeypatch, at_call: int, output: int) -> None:
    """NaN in env output ``output`` (0 observations, 1 rewards) of the ``at_call``-th step."""
    original = BatchedAnalytic.step
    calls = {"n": 0}

    def poisoned(self, actions, active=None):
        out = list(original(self, actions, active))
        if self.num_envs == 1:  # the training env, not the evaluation sweep's
            calls["n"] += 1
            if calls["n"] == at_call:
                out[output] = np.full_like(out[output], np.nan)
        return tuple(out)

    monkeypatch.setattr(BatchedAnalytic, "step", poisoned)


def _poison_gradient(monkeypatch, at_update: int) -> None:
    """A NaN gradient in the critics at update ``at_update``."""
    original = Learner.update

    def poisoned(self, batch):
        if self.updates + 1 == at_update:
            param = next(self.critics.parameters())
            param.register_hook(lambda grad: torch.full_like(grad, float("nan")))
        return original(self, batch)

    monkeypatch.setattr(Learner, "update", poisoned)


@pytest.mark.parametrize(("fault", "message"), [
    ("observation", r"step 345: observation from the environment is not finite"),
    ("reward", r"step 345: reward from the environment is not finite"),
    ("gradient", r"step 345: critic_grad_norm is not finite"),
])
def test_a_non_finite_value_stops_the_run_naming_step_and_tensor(tmp_path, monkeypatch,
                                                                 uninterrupted, fault, message):
    cfg = fault_config(tmp_path)
    if fault == "gradient":  # updates start at step 100 (the warm-up): update 246 is step 345
        _poison_gradient(monkeypatch, at_update=246)
    else:
        _poison_env(monkeypatch, at_call=345, output=0 if fault == "observation" else 1)
    with pytest.raises(NonFiniteError, match=message) as err:
        train(cfg, progress=False)
    assert "last good checkpoint" in str(err.value)
    folder = RunDir(cfg.run_dir()).checkpoint_dir
    assert sorted(p.name for p in folder.glob("step-*.pt")) == [
        "step-0000000200.pt", "step-0000000300.pt"]
    monkeypatch.undo()  # the fault is gone: the last good checkpoint resumes
    assert train(cfg, progress=False).status == "resumed"
    assert_same_outputs(cfg, uninterrupted)


# --- a full disk ------------------------------------------------------------------------------
def test_a_full_disk_during_a_results_write_loses_nothing(tmp_path, monkeypatch, uninterrupted):
    cfg = fault_config(tmp_path)
    run = RunDir(cfg.run_dir())
    full_disk(monkeypatch, lambda name: name == run.metrics.name, nth=4)  # evaluation at 600
    with pytest.raises(OSError, match="No space left"):
        train(cfg, progress=False)
    assert run.read_metrics()["step"].tolist() == [0, 200, 400]  # the previous file, whole
    assert not list(run.path.glob(".*.tmp"))  # no partial file left behind
    monkeypatch.undo()
    assert train(cfg, progress=False).status == "resumed"
    assert_same_outputs(cfg, uninterrupted)


# --- SIGKILL at seeded random moments ---------------------------------------------------------
KILL_MOMENTS = int(os.environ.get("E2M2_FAULT_KILLS", "1"))
"""How many kill-and-resume cases to run: one (mid-write) in ``make test``, twelve in CI's
``make test-slow`` (E2M2_FAULT_KILLS=12)."""


def kill_moments(k: int, seed: int = 2026) -> list[tuple[str, int]]:
    """``k`` seeded moments of a fresh 700-step run: ``("step", n)`` after the n-th env step,
    ``("write", n)`` half-way through the n-th atomic file write (a checkpoint, a results
    file, the manifest or a log), ``("evaluation", n)`` in the middle of the n-th sweep."""
    rng = np.random.default_rng(seed)
    kinds = ["write", "step", "evaluation"]
    # writes of a fresh run: config 1, 5 evaluations x 2 files, 6 checkpoints x (slot, manifest,
    # train log, episodes), the end (train log, episodes, policy, run.json): 39
    limits = {"step": 699, "write": 39, "evaluation": 5}
    moments = []
    for i in range(k):
        kind = kinds[i % 3] if i < 3 else kinds[int(rng.integers(3))]  # every kind at least once
        moments.append((kind, int(rng.integers(1, limits[kind] + 1))))
    return moments


def _train_and_die_at(cfg, kind: str, n: int) -> None:
    """Child process: train ``cfg`` and SIGKILL itself at the chosen moment."""
    from e2m2.eval.sweep import SweepEvaluator
    from e2m2.learn.collector import Collector

    def die() -> None:
        os.kill(os.getpid(), signal.SIGKILL)

    counts = {"step": 0, "write": 0, "evaluation": 0}
    if kind == "write":
        original_write = e2m2_io.atomic_write

        def dying_write(path, write):
            counts["write"] += 1
            if counts["write"] != n:
                return original_write(path, write)

            def half_then_die(handle):
                handle.write(b"partial")
                handle.flush()
                die()
            return original_write(path, half_then_die)

        e2m2_io.atomic_write = dying_write
    elif kind == "step":
        original_step = Collector.step

        def dying_step(self, policy):
            out = original_step(self, policy)
            counts["step"] += 1
            if counts["step"] == n:
                die()
            return out

        Collector.step = dying_step
    else:
        original_run = SweepEvaluator.run

        def dying_run(self, policy, progress=False):
            counts["evaluation"] += 1
            if counts["evaluation"] != n:
                return original_run(self, policy, progress)
            calls = {"n": 0}

            def dying_policy(obs, w):
                calls["n"] += 1
                if calls["n"] == 3:
                    die()
                return policy(obs, w)
            return original_run(self, dying_policy, progress)

        SweepEvaluator.run = dying_run
    train(cfg, progress=False)
    os._exit(0)  # not killed: the moment was never reached (the test fails on exit code 0)


@pytest.mark.parametrize(("kind", "n"), kill_moments(KILL_MOMENTS))
def test_sigkill_at_a_random_moment_then_resume_loses_nothing(tmp_path, uninterrupted, kind, n):
    cfg = fault_config(tmp_path)
    child = multiprocessing.get_context("fork").Process(target=_train_and_die_at,
                                                         args=(cfg, kind, n))
    child.start()
    child.join(timeout=120)
    assert child.exitcode == -signal.SIGKILL, f"the {kind} moment {n} was not reached"
    result = train(cfg, progress=False)
    assert result.status in ("trained", "resumed")  # trained: killed before the first checkpoint
    assert_same_outputs(cfg, uninterrupted)
    run = RunDir(cfg.run_dir())
    assert not list(run.path.glob(".*.tmp")) and not run.checkpoint_dir.exists()


# --- untrusted files --------------------------------------------------------------------------
def test_a_damaged_or_pickled_policy_is_one_clear_error(tmp_path, uninterrupted):
    """policy.pt loads with weights_only=True: a cut-off file or a pickle that would run code
    is a ConfigError (exit 2) naming the file, and the code never runs."""
    import shutil

    from e2m2.config import ConfigError
    from e2m2.learn.policy import load_policy

    run = RunDir(tmp_path / "run")
    shutil.copytree(uninterrupted.run_dir(), run.path)
    data = run.policy.read_bytes()
    run.policy.write_bytes(data[: len(data) // 3])
    with pytest.raises(ConfigError, match=r"policy\.pt is not a policy this version can load"):
        load_policy(run.path)
    marker = tmp_path / "pwned"

    class Payload:
        def __reduce__(self):
            return (Path.touch, (marker,))

    buffer = io.BytesIO()
    torch.save({"config_json": "{}", "actor": Payload()}, buffer, pickle_module=pickle)
    run.policy.write_bytes(buffer.getvalue())
    with pytest.raises(ConfigError, match="not a policy this version can load"):
        load_policy(run.path)
    assert not marker.exists()


# --- review cases: one checkpoint per step, retention after a fallback, leftovers --------------
class _State:
    """A stateful part holding one array."""

    def __init__(self, value: float):
        self.value = np.array([value])

    def state_dict(self):
        return {"value": self.value}

    def load_state_dict(self, state):
        self.value = state["value"]


def test_a_resave_of_the_same_step_killed_mid_way_leaves_a_usable_checkpoint(tmp_path,
                                                                              monkeypatch):
    from e2m2.learn import checkpoint

    cfg = fault_config(tmp_path)
    folder = RunDir(cfg.run_dir()).checkpoint_dir
    checkpoint.save_checkpoint(folder, cfg, {"part": _State(1.0)}, 100)
    checkpoint.save_checkpoint(folder, cfg, {"part": _State(2.0)}, 200)

    def killed(path):
        raise KeyboardInterrupt  # after the new step-200 bytes, before the manifest

    monkeypatch.setattr(checkpoint, "_sha256", killed)
    with pytest.raises(KeyboardInterrupt):
        checkpoint.save_checkpoint(folder, cfg, {"part": _State(3.0)}, 200)
    monkeypatch.undo()
    part = _State(0.0)
    assert checkpoint.load_checkpoint(folder, cfg, {"part": part}) == 100  # never "damaged"
    assert part.value.tolist() == [1.0]


def test_after_a_fallback_a_damaged_later_checkpoint_does_not_outlive_a_good_one(tmp_path):
    from e2m2.learn import checkpoint

    cfg = fault_config(tmp_path)
    folder = RunDir(cfg.run_dir()).checkpoint_dir
    for step in (100, 200):
        checkpoint.save_checkpoint(folder, cfg, {"part": _State(step)}, step)
    (folder / "step-0000000200.pt").write_bytes(b"damaged")
    assert checkpoint.load_checkpoint(folder, cfg, {"part": _State(0)}) == 100
    checkpoint.save_checkpoint(folder, cfg, {"part": _State(150)}, 150)
    assert sorted(p.name for p in folder.glob("step-*.pt")) == [
        "step-0000000100.pt", "step-0000000150.pt"]


def test_an_interrupt_at_a_checkpoint_step_writes_one_checkpoint(tmp_path, monkeypatch):
    from e2m2.learn import loop as loop_module

    cfg = fault_config(tmp_path)
    saves = []
    original = loop_module.save_checkpoint
    monkeypatch.setattr(loop_module, "save_checkpoint",
                        lambda folder, c, parts, step: saves.append(step) or original(
                            folder, c, parts, step))
    with pytest.raises(TrainingInterrupted):
        train(cfg, progress=False, stop_at_step=200)
    assert saves == [100, 200]


def test_a_complete_run_left_with_checkpoints_is_cleaned_not_retrained(tmp_path, uninterrupted):
    import shutil

    cfg = fault_config(tmp_path)
    shutil.copytree(uninterrupted.run_dir(), cfg.run_dir())  # killed after run.json, before
    run = RunDir(cfg.run_dir())                               # its checkpoints were removed
    run.checkpoint_dir.mkdir()
    (run.checkpoint_dir / "step-0000000600.pt").write_bytes(b"left over")
    assert train(cfg, progress=False).status == "already complete"
    assert not run.checkpoint_dir.exists()


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux's /proc")
def test_an_os_error_is_one_line_and_exit_1(tmp_path, capsys):
    """A folder the system will not create (under /proc): the input itself is a fine path,
    so this is the machine's error, exit 1 (a results folder that is a file is bad input,
    exit 2, before any work: tests/test_cli_inputs.py)."""
    from e2m2.launch.cli import main

    code = main(["train", "--profile", "smoke", "--env", "Analytic-2", "--reference-point",
                 "[0, 0]", "--results-dir", f"/proc/e2m2-{tmp_path.name}"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1 and err[0].startswith("error: No such file or directory")
