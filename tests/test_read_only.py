"""Reading never writes: a notebook step run on a run or set that holds its result shows the
stored files, byte for byte as they were; recomputing is asked for (``recompute``) and lands
in the reader's folder (``$E2M2_LOCAL_DIR`` here), never over the stored file."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from e2m2.config import build_config
from e2m2.launch import notebook_support as support
from e2m2.launch import routing as routing_pipeline
from e2m2.launch import shift as shift_pipeline
from e2m2.learn.loop import train
from e2m2.runs import READER_DIR_VARIABLE, RunDir, reader_copy

TINY = dict(env="Analytic-2", seed=0, total_steps=300, start_steps=100, eval_every=150,
            n_eval_preferences=3, batch_size=32, buffer_size=300, hidden_sizes=(16, 16),
            critic_hidden_sizes=(16, 16), checkpoint_every=1000, log_every=50,
            reference_point=(0.0, 0.0))


@pytest.fixture(scope="module")
def shipped(tmp_path_factory) -> Path:
    """A results root with an E2M2 and a MOMA-TD3 run of the analytic task (trained here)."""
    root = tmp_path_factory.mktemp("shipped") / "results"
    for method in shift_pipeline.SHIFT_METHODS:
        train(build_config("smoke", method=method, results_dir=str(root), **TINY),
              progress=False)
    return root


@pytest.fixture
def reader(tmp_path, monkeypatch) -> Path:
    folder = tmp_path / "reader"
    monkeypatch.setenv(READER_DIR_VARIABLE, str(folder))
    return folder


def _snapshot(root: Path) -> dict[Path, bytes]:
    return {p: p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_reader_copy_keeps_the_path_below_the_readers_folder(tmp_path, monkeypatch):
    monkeypatch.delenv(READER_DIR_VARIABLE, raising=False)
    assert reader_copy(tmp_path / "results" / "a", tmp_path) == tmp_path / "local" / "results" / "a"
    monkeypatch.setenv(READER_DIR_VARIABLE, str(tmp_path / "mine"))
    assert reader_copy(tmp_path / "results" / "a", tmp_path) == tmp_path / "mine" / "results" / "a"
    outside = Path("/elsewhere/results/a")
    assert reader_copy(outside, tmp_path) == tmp_path / "mine" / "elsewhere" / "results" / "a"


def test_a_stored_sweep_is_shown_and_a_recomputed_one_goes_to_the_readers_folder(
        shipped, reader, capsys):
    run = RunDir(shipped / "Analytic-2" / "e2m2" / "seed0")
    first = support.sweep_policy(run.path, 3, 1, progress=False)  # no sweep yet: written
    assert run.has_sweep() and "wrote" in capsys.readouterr().out
    before = _snapshot(shipped)
    again = support.sweep_policy(run.path, 3, 1, progress=False)
    assert "showing the stored sweep" in capsys.readouterr().out
    assert again.equals(first) and _snapshot(shipped) == before
    fresh = support.sweep_policy(run.path, 3, 1, progress=False, recompute=True)
    assert _snapshot(shipped) == before  # the stored files stay as they were
    copy = RunDir(reader_copy(run.path, support.REPOSITORY_ROOT))
    assert copy.path.is_relative_to(reader) and copy.has_sweep() and copy.config.is_file()
    assert fresh.equals(copy.read_sweep()) and len(fresh) == 3
    # 02's last table: the same machine sweeps every episode again, to the last bit
    [row] = support.reproduction_table(run.path, fresh, True).to_dict("records")
    assert row["identical_episodes"] == 1.0 and row["hypervolume_rel_diff"] == 0.0
    assert support.reproduction_table(run.path, again, False) is None
    # the command line too: evaluate --run-dir on a run that holds its sweep
    from e2m2.launch.cli import main

    assert main(["evaluate", "--run-dir", str(run.path), "--n-preferences", "3"]) == 0
    assert "left as it is" in capsys.readouterr().out and _snapshot(shipped) == before


def test_a_stored_preference_shift_is_shown_and_not_run_again(shipped, reader, capsys):
    args = (str(shipped), "Analytic-2", 0, "1,0@0;0,1@2", 1)
    computed = shift_pipeline.run_preference_shift(*args, progress=False)
    assert computed.steps is not None
    before = _snapshot(shipped)
    capsys.readouterr()
    stored = shift_pipeline.run_preference_shift(*args, progress=False)
    assert "showing the stored preference-shift episodes" in capsys.readouterr().out
    assert stored.steps is None and _snapshot(shipped) == before
    pd.testing.assert_frame_equal(stored.rows, computed.rows, check_dtype=False)
    pd.testing.assert_frame_equal(stored.summary, computed.summary, check_dtype=False)
    assert stored.written["png"] == computed.written["png"]
    shift_pipeline.run_preference_shift(*args, progress=False, recompute=True)
    assert _snapshot(shipped) == before
    copies = sorted(p.relative_to(reader) for p in reader.rglob("shift.csv"))
    assert len(copies) == 2 and list(reader.rglob("preference_shift_Analytic-2.png"))
    # another schedule than the stored one runs too, into the reader's folder
    shift_pipeline.run_preference_shift(str(shipped), "Analytic-2", 0, "0,1@0;1,0@2",
                                        1, progress=False)
    assert _snapshot(shipped) == before


@pytest.mark.slow  # expert ablations: make test stays under 5 minutes
def test_a_stored_routing_analysis_is_read_not_rolled_out_again(shipped, reader, capsys):
    args = (str(shipped), "Analytic-2", 3, 1, True)
    computed = routing_pipeline.routing_analysis(*args, progress=False)
    before = _snapshot(shipped)
    capsys.readouterr()
    stored = routing_pipeline.routing_analysis(*args, progress=False)
    assert "showing the stored routing analysis" in capsys.readouterr().out
    assert _snapshot(shipped) == before
    assert set(stored.written) == set(computed.written)
    assert stored.ablations.shape == computed.ablations.shape
    assert stored.diagnostic.agents.equals(computed.diagnostic.agents)
    routing_pipeline.routing_analysis(*args, progress=False, recompute=True)
    assert _snapshot(shipped) == before and list(reader.rglob("routing_Analytic-2_weights.csv"))


def test_verify_reproduces_a_set_here_and_names_the_runs_beyond_the_tolerance(
        shipped, reader, tmp_path, capsys):
    import shutil

    from e2m2.launch.cli import main
    from e2m2.launch.verify import SET_HV_RTOL, VERIFY_FILE

    root = tmp_path / "results"
    shutil.copytree(shipped, root)
    for method in shift_pipeline.SHIFT_METHODS:  # every run ships its sweep
        run_dir = root / "Analytic-2" / method / "seed0"
        if not RunDir(run_dir).has_sweep():
            support.sweep_policy(run_dir, 3, 1, progress=False)
    before = _snapshot(root)
    assert main(["verify", "--results-dir", str(root), "--no-progress"]) == 0
    assert _snapshot(root) == before  # the stored sweeps stay as they were
    table = pd.read_csv(reader_copy(root) / VERIFY_FILE)
    assert sorted(table.method) == ["e2m2", "moma-td3"]
    # trained and verified on this machine: every episode again, to the last bit
    assert (table.identical_episodes == 1.0).all() and (table.hypervolume_rel_diff == 0).all()
    out = capsys.readouterr().out
    assert f"within {SET_HV_RTOL:.0%}" in out and "beyond" not in out
    # a stored sweep 20% better than its policy plays: beyond the tolerance, named
    sweep = RunDir(root / "Analytic-2" / "e2m2" / "seed0")
    frame = sweep.read_sweep()
    frame[[c for c in frame.columns if c.startswith("return_")]] *= 1.2
    sweep.write_sweep(frame)
    assert main(["verify", "--results-dir", str(root), "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert f"beyond the {SET_HV_RTOL:.0%} hypervolume tolerance" in err
    assert "e2m2: seed 0 (" in err


@pytest.mark.slow  # every shipped set's figures and summary drawn again (~30 s)
def test_redrawing_every_shipped_set_gives_the_committed_bytes(tmp_path):
    """``make figures`` and ``make sets`` on untouched shipped sets change nothing: the same
    inputs give the same PNG, PDF and Markdown bytes (no dates in the metadata).

    The copy holds the committed files alone: a set the reader made (CI's first step trains
    ``results/smoke``, which git ignores) is not shipped and is not in the committed table."""
    import shutil
    import subprocess

    from e2m2.analysis.report import REPORT_FILES, make_figures
    from e2m2.analysis.sets import write_sets_document
    from e2m2.runs import shipped_sets

    root = support.REPOSITORY_ROOT
    results = root / "results"
    copy = tmp_path / "results"
    committed = subprocess.run(["git", "ls-files", "-z", "results"], cwd=root, check=True,
                               capture_output=True).stdout.decode().split("\0")
    for name in filter(None, committed):
        if name.endswith(".pt") or "/gifs/" in name or "/executed/" in name:
            continue
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(root / name, tmp_path / name)
    sets = shipped_sets(copy)
    assert len(sets) >= 6
    for folder in sets:
        make_figures(folder)
        for name in REPORT_FILES:
            shipped = results / folder.relative_to(copy) / name
            assert (folder / name).read_bytes() == shipped.read_bytes(), shipped
    write_sets_document(copy)
    assert (copy / "README.md").read_bytes() == (results / "README.md").read_bytes()
    for fmt in ("png", "pdf"):
        name = f"figures/performance_profile.{fmt}"
        assert (copy / name).read_bytes() == (results / name).read_bytes(), name
