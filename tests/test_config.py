"""Configs: defaults are the reference's, every field validated, strings coerced, JSON round
trip, and the command line's exit codes and messages."""

from __future__ import annotations

import subprocess
import sys

import pytest

from e2m2.config import ConfigError, RunConfig, build_config, flat_fields


def test_defaults_are_the_moma_ac_reference_values():
    cfg = build_config("paper")
    a = cfg.algorithm
    assert (a.actor_lr, a.critic_lr, a.batch_size, cfg.buffer_size) == (3e-4, 3e-4, 256, 10**6)
    assert (a.gamma, a.tau, a.policy_noise, a.noise_clip, a.policy_delay) == (
        0.99, 0.005, 0.2, 0.5, 2)
    assert (cfg.exploration_noise, cfg.start_steps, a.grad_clip) == (0.1, 25_000, 1.0)
    assert (a.hidden_sizes, a.critic_hidden_sizes, a.num_experts, a.router_entropy_coef) == (
        (256, 256), (256, 256), 4, 0.01)
    assert (cfg.total_steps, cfg.eval_every, cfg.n_eval_preferences) == (2_000_000, 50_000, 100)
    assert cfg.reference_point == (0.0, -3000.0)
    assert build_config("paper", method="moma-ddpg").algorithm.effective_policy_delay == 1


def test_strings_from_papermill_and_the_cli_are_coerced():
    cfg = build_config("smoke", actor_lr="1e-3", total_steps="4000", param_match="false",
                       reference_point="[0, -2000]", hidden_sizes="32,32", seed=7.0)
    assert cfg.algorithm.actor_lr == 1e-3 and cfg.total_steps == 4000
    assert cfg.algorithm.param_match is False
    assert cfg.reference_point == (0.0, -2000.0) and cfg.algorithm.hidden_sizes == (32, 32)
    assert cfg.seed == 7


@pytest.mark.parametrize("field, value, message", [
    ("method", "sac", "method='sac' is not allowed: one of e2m2"),
    ("env", "Ant-9x9", "env='Ant-9x9' is not allowed"),
    ("critic_lr", float("nan"), "critic_lr=nan"),
    ("tau", -0.1, "tau=-0.1"),
    ("gamma", 1.0, "gamma=1.0"),
    ("batch_size", 5000, "batch_size=5000 is not allowed: at most start_steps=1000"),
    ("total_steps", 0, "total_steps=0 is not allowed: an integer >= 1"),
    ("total_steps", "12.5", "total_steps='12.5' is not allowed: an integer"),
    ("reference_point", "[0]", "reference_point=[0.0] is not allowed: 2 numbers"),
    ("reference_point", "[0, nan]", "reference_point"),
    ("param_match", "maybe", "param_match='maybe' is not allowed: true or false"),
    ("hidden_sizes", "[0, 3]", "hidden_sizes=(0, 3)"),
    ("n_eval_preferences", 1, "n_eval_preferences=1"),
    ("observations", "local", "observations='local' is not allowed: one of paper, mamujoco"),
])
def test_bad_values_are_rejected_naming_the_value(field, value, message):
    with pytest.raises(ConfigError) as err:
        build_config("smoke", **{field: value})
    assert message in str(err.value)


def test_unknown_fields_and_profiles_are_rejected():
    with pytest.raises(ConfigError, match="unknown config field.*learning_rate"):
        build_config("smoke", learning_rate=1e-3)
    with pytest.raises(ConfigError, match="profile='huge'"):
        build_config("huge")


def test_suite_profile_is_moma_acs_protocol():
    """MOMA-AC's protocol: MaMuJoCo's observations, 500k steps, every 50k 100 preferences x 5
    episodes, reference point (-1000, -1000); the paper profile keeps its own."""
    suite = build_config("suite", env="HalfCheetah-2x3")
    assert (suite.observations, suite.total_steps, suite.eval_every) == ("mamujoco", 500_000,
                                                                       50_000)
    assert (suite.n_eval_preferences, suite.episodes_per_preference) == (100, 5)
    assert suite.reference_point == (-1000.0, -1000.0)
    assert suite.run_dir() == "results/suite/HalfCheetah-2x3/e2m2/seed0"
    paper = build_config("paper")
    assert (paper.observations, paper.reference_point, paper.episodes_per_preference,
            paper.total_steps) == ("paper", (0.0, -3000.0), 1, 2_000_000)
    assert RunConfig.from_dict(suite.to_dict()) == suite


def test_json_round_trip_and_flat_names():
    cfg = build_config("quick", method="moma-td3", seed=3, reference_point=(1, -5))
    assert RunConfig.from_dict(cfg.to_dict()) == cfg
    assert set(cfg.flat()) == set(flat_fields())
    assert cfg.run_dir() == "results/quick/Ant-2x4/moma-td3/seed3"


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "e2m2", *args], capture_output=True, text=True,
                          timeout=120)


def test_cli_bad_input_exits_2_with_one_clear_line(tmp_path):
    out = _cli("train", "--profile", "smoke", "--critic-lr", "-1", "--results-dir",
               str(tmp_path))
    assert out.returncode == 2
    lines = [x for x in out.stderr.splitlines() if x.startswith("error")]
    assert lines == ["error: critic_lr=-1.0 is not allowed: a finite number in (0.0, 1.0]"]
    assert not any(tmp_path.iterdir())  # nothing half-written
    out = _cli("evaluate", "--env", "Nope-1", "--policy", "zero")
    assert out.returncode == 2 and "unknown scenario 'Nope-1'" in out.stderr
    out = _cli("evaluate", "--policy", "zero", "--n-preferences", "1")
    assert out.returncode == 2 and "--n-preferences=1" in out.stderr
    for args, message in [
        (("info", "--env", "Hopper-9x9"), "unknown scenario 'Hopper-9x9'"),
        (("evaluate", "--policy", "zero", "--eval-seed", "-5"), "--eval-seed=-5"),
        (("evaluate", "--run-dir", str(tmp_path)), "not a complete run with its policy"),
        (("figures", "--results-dir", str(tmp_path / "quick")), "does not exist"),
        (("train", "--env", "Walker2d-9x9", "--results-dir", str(tmp_path)), "env='Walker2d"),
        (("train", "--reference-point", "[1" + "0" * 400 + ", 0]"), "reference_point"),
    ]:
        out = _cli(*args)
        assert out.returncode == 2, (args, out.stderr[-500:])
        assert message in out.stderr, (args, out.stderr[-500:])
    assert not any(tmp_path.iterdir())


def test_cli_evaluate_reference_policy_writes_the_result_files(tmp_path):
    out = _cli("evaluate", "--env", "Analytic-2", "--policy", "zero", "--n-preferences", "4",
               "--reference-point", "[0, 0]", "--results-dir", str(tmp_path))
    assert out.returncode == 0, out.stderr
    import pandas as pd

    run = tmp_path / "reference" / "Analytic-2" / "zero"
    metrics = pd.read_csv(run / "metrics.csv")
    ev = pd.read_csv(run / "evaluations.csv")
    assert (run / "run.json").exists() and len(metrics) == 1 and len(ev) == 4
    # zero torques: theta = pi/4 at every step, 5 steps -> return 5 (cos, sin)(pi/4) each
    assert ev.return_x.tolist() == pytest.approx([5 * 0.5**0.5] * 4)
    assert metrics.hypervolume[0] == pytest.approx(12.5)


def test_scenarios_without_batched_physics_are_refused(monkeypatch):
    import dataclasses

    from e2m2.envs import registry

    monkeypatch.setitem(registry.SCENARIOS, "Ant-9x9", dataclasses.replace(
        registry.SCENARIOS["Ant-2x4"], name="Ant-9x9", has_batched_stepper=False))
    with pytest.raises(ConfigError, match="env='Ant-9x9' is not allowed: a scenario whose "
                                          "batched stepper is written"):
        build_config("smoke", env="Ant-9x9")
