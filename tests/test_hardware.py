"""Precision by what the hardware does, and training segments that record their machine.

Whether this CPU has native bf16 is monkeypatched both ways, so every branch runs on any
processor; the real detection is checked against the CPU flags torch itself reports.
"""

from __future__ import annotations

import pandas as pd
import pytest
import torch

from e2m2.analysis.report import machines_markdown, make_figures
from e2m2.config import ConfigError, build_config
from e2m2.launch import plan
from e2m2.launch.cli import main
from e2m2.learn import hardware
from e2m2.learn.loop import TrainingInterrupted, train, train_fleet
from e2m2.runs import SEGMENTS_COLUMNS, RunDir

ANALYTIC = dict(env="Analytic-2", total_steps=900, start_steps=100, eval_every=300,
                checkpoint_every=200, n_eval_preferences=5, batch_size=32, buffer_size=900,
                hidden_sizes=(16, 16), critic_hidden_sizes=(16, 16),
                reference_point=(0.0, 0.0))


def _cfg(tmp_path, **kw):
    return build_config("smoke", **{**ANALYTIC, "method": "e2m2", "seed": 0,
                                    "results_dir": str(tmp_path), **kw})


@pytest.fixture
def emulated_bf16(monkeypatch):
    """This CPU as one without native bf16 (an AVX2-only machine)."""
    monkeypatch.setattr(hardware, "bf16_support", lambda device="cpu": None)


@pytest.fixture
def native_bf16(monkeypatch):
    """This CPU as one with AMX."""
    monkeypatch.setattr(hardware, "bf16_support", lambda device="cpu": "AMX")


def test_native_bf16_follows_the_cpu_flags_torch_reports():
    amx, avx512_bf16 = torch.cpu._is_amx_tile_supported(), torch.cpu._is_avx512_bf16_supported()
    found = hardware.bf16_support("cpu")
    if amx:
        assert found == "AMX"
    elif avx512_bf16:
        assert found == "AVX512-BF16"
    else:
        assert found in (None, "Arm BF16")
    assert hardware.cpu_capability() == torch.backends.cpu.get_cpu_capability()
    threads = torch.get_num_threads()
    hardware.bf16_slowdown.cache_clear()
    assert 0 < hardware.bf16_slowdown() < 1000
    assert torch.get_num_threads() == threads  # timed on one thread, then restored
    record = hardware.machine_record()
    assert record["native_bf16"] == (found or "no") and record["device"] == "cpu"


def test_bf16_on_a_cpu_without_it_is_one_line_naming_the_cpu_and_the_cost(emulated_bf16):
    hardware.check_precision("fp32")  # fp32 is always fine
    with pytest.raises(ConfigError) as err:
        hardware.check_precision("bf16")
    message = str(err.value)
    assert "\n" not in message
    assert f"torch capability {hardware.cpu_capability()}" in message
    assert f"about {hardware.bf16_slowdown():.0f}x slower than fp32" in message
    assert "allow_slow_bf16" in message
    hardware.check_precision("bf16", allow_slow_bf16=True)  # asked for explicitly


def test_bf16_passes_where_the_cpu_has_it(native_bf16):
    hardware.check_precision("bf16")


def test_train_refuses_emulated_bf16_before_writing_anything(tmp_path, emulated_bf16, capsys):
    code = main(["train", "--profile", "smoke", "--env", "Analytic-2", "--precision", "bf16",
                 "--results-dir", str(tmp_path / "out"), "--no-progress"])
    assert code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "bf16 runs about" in lines[0], lines
    assert not (tmp_path / "out").exists()
    with pytest.raises(ConfigError, match="precision='bf16' is not allowed on this CPU"):
        train_fleet([_cfg(tmp_path, precision="bf16")], progress=False)
    assert not any(tmp_path.rglob("*.csv"))


def test_allow_slow_bf16_trains_and_is_not_part_of_what_a_resume_must_match(tmp_path,
                                                                          monkeypatch):
    monkeypatch.setattr(hardware, "bf16_support", lambda device="cpu": None)
    cfg = _cfg(tmp_path, precision="bf16", allow_slow_bf16=True)
    with pytest.raises(TrainingInterrupted):
        train(cfg, progress=False, stop_at_step=400)
    # a resume may drop the override on a machine with bf16: the settings match otherwise
    monkeypatch.setattr(hardware, "bf16_support", lambda device="cpu": "AMX")
    result = train(_cfg(tmp_path, precision="bf16"), progress=False)
    assert result.status == "resumed"
    segments = RunDir(result.run_dir).read_segments()
    assert segments[["start_step", "end_step"]].values.tolist() == [[0, 400], [400, 900]]
    assert segments.precision.tolist() == ["bf16", "bf16"]
    assert segments.native_bf16.tolist() == ["no", "AMX"]


def test_plan_says_what_the_cpu_can_do_and_refuses_emulated_bf16(tmp_path, emulated_bf16,
                                                                 capsys):
    with pytest.raises(ConfigError, match="bf16 runs about"):
        plan.print_plan("smoke", "Analytic-2", ["e2m2"], [0], str(tmp_path), precision="bf16")
    assert capsys.readouterr().out == ""  # nothing printed before the refusal
    assert main(["plan", "--profile", "smoke", "--env", "Analytic-2", "--precision", "bf16",
                 "--results-dir", str(tmp_path)]) == 2
    capsys.readouterr()
    plan.print_plan("smoke", "Analytic-2", ["e2m2"], [0], str(tmp_path), precision="bf16",
                    allow_slow_bf16=True)
    out = capsys.readouterr().out
    assert f"torch capability {hardware.cpu_capability()}, bf16 emulated" in out
    assert "training in bf16" in out and "With PRECISION=bf16" not in out


def test_plan_on_a_bf16_cpu_also_prices_bf16(tmp_path, native_bf16, capsys):
    plan.print_plan("smoke", "Analytic-2", ["e2m2"], [0], str(tmp_path))
    out = capsys.readouterr().out
    assert "bf16 native (AMX); training in fp32" in out
    assert "With PRECISION=bf16 (AMX on this CPU): ~" in out


def test_segments_record_each_start_and_resume_and_keep_only_the_steps_that_count(tmp_path):
    cfg = _cfg(tmp_path)
    with pytest.raises(TrainingInterrupted):
        train(cfg, progress=False, stop_at_step=500)
    run = RunDir(cfg.run_dir())
    first = run.read_segments()
    assert list(first.columns) == list(SEGMENTS_COLUMNS)
    assert first[["start_step", "end_step"]].values.tolist() == [[0, 500]]
    row = first.iloc[0]
    assert (row.cpu_capability, row.precision, row.device, int(row.threads)) == (
        hardware.cpu_capability(), "fp32", "cpu", 1)
    assert row.torch == torch.__version__
    # steps after the checkpoint a resume loads are trained again: the segment is cut back
    stale = first.copy()
    stale.loc[0, "end_step"] = 700
    run.write_segments(stale.to_dict("records"))
    train(cfg, progress=False)
    assert run.read_segments()[["start_step", "end_step"]].values.tolist() == [
        [0, 500], [500, 900]]


def test_a_resume_from_before_segments_were_recorded_says_so(tmp_path):
    cfg = _cfg(tmp_path)
    with pytest.raises(TrainingInterrupted):
        train(cfg, progress=False, stop_at_step=400)
    run = RunDir(cfg.run_dir())
    run.segments.unlink()  # a checkpoint of the code before segments existed
    train(cfg, progress=False)
    segments = run.read_segments()
    assert segments[["start_step", "end_step"]].values.tolist() == [[0, 400], [400, 900]]
    assert segments.cpu_model.isna().tolist() == [True, False]


def test_summary_lists_the_machines_of_a_set(tmp_path):
    for method in ("e2m2", "moma-td3"):
        with pytest.raises(TrainingInterrupted):
            train(_cfg(tmp_path, method=method), progress=False, stop_at_step=400)
        train(_cfg(tmp_path, method=method), progress=False)
    runs = [RunDir(p.parent) for p in sorted(tmp_path.rglob("run.json"))]
    # a machine of another kind ran moma-td3's first segment
    other = runs[1].read_segments()
    other.loc[0, ["cpu_model", "cpu_capability", "native_bf16"]] = ["Other CPU", "AVX512",
                                                                      "AMX"]
    runs[1].write_segments(other.to_dict("records"))
    text = machines_markdown(runs)
    here = hardware.machine_record()
    assert f"| Other CPU | AVX512 | AMX | fp32 | {torch.__version__} | moma-td3 seed 0: " \
           "steps 0-400 |" in text
    assert (f"| {here['cpu_model']} | {here['cpu_capability']} | {here['native_bf16']} | fp32 | "
            f"{torch.__version__} | e2m2 seed 0: steps 0-900; moma-td3 seed 0: steps 400-900 |"
            ) in text
    written = make_figures(tmp_path)
    assert "## Machines" in written["summary_md"].read_text()
    assert isinstance(pd.read_csv(runs[0].segments), pd.DataFrame)
