"""Checkpoints that survive damage: two kept, each verified, a damaged newest falls back to
the one before it, and none usable is one clear error (never a silent restart)."""

from __future__ import annotations

import errno
import io
import json
import pickle
from pathlib import Path

import pandas as pd
import pytest
import torch

from e2m2 import io as e2m2_io
from e2m2.config import build_config
from e2m2.learn.checkpoint import KEPT_CHECKPOINTS, MANIFEST, CheckpointError
from e2m2.learn.loop import TrainingInterrupted, train
from e2m2.runs import RunDir


def _config(root: Path, **kw):
    base = dict(env="Analytic-2", method="e2m2", seed=5, results_dir=str(root),
                total_steps=700, start_steps=100, eval_every=200, n_eval_preferences=3,
                checkpoint_every=100, log_every=50, batch_size=32, buffer_size=700,
                hidden_sizes=(16,), critic_hidden_sizes=(16,), reference_point=(0.0, 0.0))
    base.update(kw)
    return build_config("smoke", **base)


def _outputs(cfg) -> dict[str, pd.DataFrame]:
    run = RunDir(cfg.run_dir())
    return {"metrics": run.read_metrics().drop(columns="wall_time_s"),
            "evaluations": pd.read_csv(run.evaluations), "episodes": run.read_episodes(),
            "train_log": run.read_train_log()}


def _assert_same_outputs(a, b) -> None:
    for name, frame in _outputs(a).items():
        pd.testing.assert_frame_equal(frame, _outputs(b)[name], obj=name)


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    cfg = _config(tmp_path_factory.mktemp("whole"))
    train(cfg, progress=False)
    return cfg


def _slots(cfg) -> list[Path]:
    return sorted(RunDir(cfg.run_dir()).checkpoint_dir.glob("step-*.pt"))


def test_the_last_two_checkpoints_are_kept_with_a_manifest(tmp_path):
    cfg = _config(tmp_path)
    with pytest.raises(TrainingInterrupted):
        train(cfg, progress=False, stop_at_step=450)
    slots = _slots(cfg)
    assert [p.name for p in slots] == ["step-0000000400.pt", "step-0000000450.pt"]
    assert len(slots) == KEPT_CHECKPOINTS
    manifest = json.loads((slots[0].parent / MANIFEST).read_text())
    assert [e["step"] for e in manifest["checkpoints"]] == [450, 400]
    assert all(len(e["sha256"]) == 64 for e in manifest["checkpoints"])


@pytest.mark.parametrize("damage", ["truncate", "flip_byte", "manifest_gone"])
def test_a_damaged_newest_checkpoint_falls_back_to_the_previous(tmp_path, uninterrupted,
                                                                 capsys, damage):
    cfg = _config(tmp_path)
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
    _assert_same_outputs(cfg, uninterrupted)


def test_no_usable_checkpoint_is_one_clear_error_and_nothing_is_touched(tmp_path):
    cfg = _config(tmp_path)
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
    cfg = _config(tmp_path)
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
    cfg = _config(tmp_path)
    original = e2m2_io.atomic_write
    calls = {"n": 0}

    def full_disk_on_the_third_checkpoint(path, write):
        if Path(path).name.startswith("step-"):
            calls["n"] += 1
            if calls["n"] == 3:
                def partial(handle):
                    handle.write(b"half a checkpoint")
                    raise OSError(errno.ENOSPC, "No space left on device")
                return original(path, partial)
        return original(path, write)

    monkeypatch.setattr(e2m2_io, "atomic_write", full_disk_on_the_third_checkpoint)
    with pytest.raises(OSError, match="No space left"):
        train(cfg, progress=False)
    folder = RunDir(cfg.run_dir()).checkpoint_dir
    assert [p.name for p in sorted(folder.iterdir())] == [
        MANIFEST, "step-0000000100.pt", "step-0000000200.pt"]  # no partial or temporary file
    monkeypatch.undo()  # space freed: the rerun resumes at step 200 and completes
    assert train(cfg, progress=False).status == "resumed"
    _assert_same_outputs(cfg, uninterrupted)
