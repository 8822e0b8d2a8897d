"""``tensorboard=True``: event files beside the CSV files, with the same numbers; off by default
(no folder), and without the package one clear line before any work starts."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from e2m2.config import ConfigError, build_config
from e2m2.learn.loop import TrainingInterrupted, fleet_configs, train, train_fleet
from e2m2.runs import RunDir

pytest.importorskip("tensorboard")

TINY = dict(env="Analytic-2", method="e2m2", total_steps=600, start_steps=300, eval_every=300,
            n_eval_preferences=3, batch_size=32, buffer_size=600, hidden_sizes=(16, 16),
            critic_hidden_sizes=(16, 16), log_every=100, checkpoint_every=300,
            reference_point=(0.0, 0.0))


def scalars(run_dir: str) -> dict[str, list[tuple[int, float]]]:
    """Every scalar tag of the run's event files: ``[(step, value), ...]`` in step order."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(Path(run_dir) / "tensorboard"), size_guidance={"scalars": 0})
    events.Reload()
    return {tag: [(e.step, e.value) for e in events.Scalars(tag)]
            for tag in events.Tags()["scalars"]}


def assert_same_as_the_csv_files(run: RunDir, logged: dict[str, list[tuple[int, float]]]):
    metrics = run.read_metrics()
    for column in ("hypervolume", "eum", "cardinality", "sparsity"):
        assert [s for s, _ in logged[f"eval/{column}"]] == metrics.step.tolist()
        assert [v for _, v in logged[f"eval/{column}"]] == pytest.approx(
            metrics[column].tolist(), rel=1e-6)  # event files hold float32
    log = run.read_train_log()
    critic = log[log.name == "critic_loss"]
    assert [s for s, _ in logged["train/critic_loss"]] == critic.step.tolist()
    assert [v for _, v in logged["train/critic_loss"]] == pytest.approx(
        critic.value.tolist(), rel=1e-6)


def test_each_run_of_a_fleet_holds_the_numbers_of_its_csv_files(tmp_path):
    cfg = build_config("smoke", results_dir=str(tmp_path), tensorboard=True, **TINY)
    fleet = fleet_configs(cfg, [0, 1])
    train_fleet(fleet, progress=False)
    for run_cfg in fleet:
        assert_same_as_the_csv_files(RunDir(run_cfg.run_dir()), scalars(run_cfg.run_dir()))
    assert scalars(fleet[0].run_dir()) != scalars(fleet[1].run_dir())  # each run its own
    logged = scalars(fleet[1].run_dir())
    assert [s for s, _ in logged["eval/hypervolume"]] == [0, 300, 600]
    assert [s for s, _ in logged["train/critic_loss"]] == [300, 400, 500, 600]
    for tag in ("train/actor_loss", "train/q_scalarised", "train/critic_grad_norm",
                "train/actor_grad_norm", "train/router_entropy/agent0",
                "train/router_entropy/agent1", "train/expert_utilisation/agent0/expert0",
                "train/expert_utilisation/agent1/expert3"):
        assert tag in logged, tag


@pytest.mark.slow  # make test stays under 5 minutes; make test-slow runs it
def test_a_resumed_run_appends_and_hides_what_came_after_its_checkpoint(tmp_path):
    cfg = build_config("smoke", results_dir=str(tmp_path),
                       tensorboard=True, **{**TINY, "checkpoint_every": 200, "eval_every": 100})
    with pytest.raises(TrainingInterrupted):
        train(cfg, progress=False, stop_at_step=500)  # checkpoints at 200, 400 and 500
    run = RunDir(cfg.run_dir())
    # a kill after step 500 was logged but before its checkpoint: the resume starts at 400
    (run.checkpoint_dir / "step-0000000500.pt").write_bytes(b"damaged")
    assert train(cfg, progress=False).status == "resumed"
    assert len(list((run.path / "tensorboard").glob("events.out.tfevents.*"))) == 2
    logged = scalars(cfg.run_dir())
    assert_same_as_the_csv_files(run, logged)  # each step once
    assert [s for s, _ in logged["eval/hypervolume"]] == list(range(0, 601, 100))


@pytest.mark.slow  # make test stays under 5 minutes; make test-slow runs it
def test_a_resume_may_turn_tensorboard_on(tmp_path):
    cfg = build_config("smoke", results_dir=str(tmp_path), **TINY)
    with pytest.raises(TrainingInterrupted):
        train(cfg, progress=False, stop_at_step=300)
    on = build_config("smoke", results_dir=str(tmp_path), tensorboard=True, **TINY)
    assert train(on, progress=False).status == "resumed"
    assert [s for s, _ in scalars(on.run_dir())["eval/hypervolume"]] == [600]


def test_off_by_default_writes_no_event_files(tmp_path):
    cfg = build_config("smoke", results_dir=str(tmp_path), **{**TINY, "total_steps": 400})
    assert cfg.tensorboard is False
    train(cfg, progress=False)
    assert RunDir(cfg.run_dir()).is_complete()
    assert not (Path(cfg.run_dir()) / "tensorboard").exists()


def test_without_the_package_one_clear_line_before_any_work(tmp_path, monkeypatch, capsys):
    from e2m2.launch.cli import main

    # None in sys.modules makes the import fail, even where it was imported before
    monkeypatch.setitem(sys.modules, "tensorboard", None)
    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", None)
    cfg = build_config("smoke", results_dir=str(tmp_path), tensorboard=True, **TINY)
    with pytest.raises(ConfigError) as err:
        train(cfg, progress=False)
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith("tensorboard=True is not allowed: the tensorboard package is "
                              "not installed")
    assert 'pip install "e2m2[tensorboard]"' in message
    assert not Path(cfg.run_dir()).exists()  # nothing written
    code = main(["train", "--profile", "smoke", "--env", "Analytic-2", "--reference-point",
                 "[0, 0]", "--tensorboard", "true", "--results-dir", str(tmp_path),
                 "--no-progress"])
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "tensorboard package is not installed" in lines[0]
    assert not any(tmp_path.iterdir())


def test_a_true_false_flag_alone_means_true():
    from e2m2.launch.cli import _config_from_args, build_parser

    args = build_parser().parse_args(["train", "--profile", "smoke", "--tensorboard"])
    assert _config_from_args(args).tensorboard is True
    args = build_parser().parse_args(["train", "--profile", "smoke", "--tensorboard", "false"])
    assert _config_from_args(args).tensorboard is False
    args = build_parser().parse_args(["train", "--profile", "smoke", "--param-match"])
    assert _config_from_args(args).algorithm.param_match is True
