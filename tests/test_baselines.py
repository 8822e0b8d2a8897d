"""MOMA-AC's other baselines: IND MO-TD3 (independent learners) and outer-loop MA-TD3 (one
scalarised learner per fixed preference of a grid)."""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
import torch

from e2m2.analysis.report import sweep_metrics_frame
from e2m2.bench.updates import synthetic_batch
from e2m2.config import AlgorithmConfig, ConfigError, build_config
from e2m2.learn.baselines import IndependentLearner, OuterLoopLearner
from e2m2.learn.build import build_learner
from e2m2.learn.loop import TrainingInterrupted, build_run, fleet_configs, train, train_fleet
from e2m2.learn.networks import Dims, build_actor, count_parameters
from e2m2.learn.policy import load_policy, sweep_trained_run
from e2m2.learn.replay import Batch
from e2m2.metrics import cardinality, coverage_set_utility, hypervolume, sparsity
from e2m2.preferences import evaluation_sweep
from e2m2.runs import RunDir, score_sweep

torch.set_num_threads(1)

DIMS = Dims(n_agents=3, obs_dim=5, state_dim=9, action_dim=2, n_objectives=2)


def _config(**kw) -> AlgorithmConfig:
    return AlgorithmConfig(method="ind-mo-td3", hidden_sizes=(16, 16),
                           critic_hidden_sizes=(16, 16), batch_size=8, policy_delay=1, **kw)


def _agent_params(learner: IndependentLearner, run: int, agent: int) -> list[torch.Tensor]:
    """Every parameter (actor, critics, targets) of one agent of one run, copied."""
    sub = run * learner.dims.n_agents + agent
    modules = learner.inner._modules().values()
    return [p[sub].detach().clone() for m in modules for p in m.parameters()]


def _changed(batch: Batch, agent: int) -> Batch:
    """``batch`` with another agent's observations and actions replaced by fresh numbers."""
    g = torch.Generator().manual_seed(99)
    obs, next_obs, actions = batch.obs.clone(), batch.next_obs.clone(), batch.actions.clone()
    obs[:, :, agent] = torch.randn(obs[:, :, agent].shape, generator=g)
    next_obs[:, :, agent] = torch.randn(next_obs[:, :, agent].shape, generator=g)
    actions[:, :, agent] = torch.rand(actions[:, :, agent].shape, generator=g) * 2 - 1
    return batch._replace(obs=obs, next_obs=next_obs, actions=actions,
                          state=torch.randn(batch.state.shape, generator=g))


@pytest.mark.parametrize("method", ["moma-td3", "ind-mo-td3", "ma-td3"])
def test_every_learner_takes_its_seeds_by_one_rule(method):
    cfg = dataclasses.replace(_config(), method=method)
    assert build_learner(cfg, DIMS, 7).seeds == [7]
    assert build_learner(cfg, DIMS, np.int64(3)).seeds == [3]
    assert build_learner(cfg, DIMS, [2, 0]).seeds == [2, 0]
    for bad in ([], [1, 1]):
        with pytest.raises(ValueError, match=r"seeds=\[.*\] is not allowed: one or more "
                                             "distinct seeds"):
            build_learner(cfg, DIMS, bad)


def test_ind_is_the_independent_learner_with_its_own_networks_per_agent():
    learner = build_learner(_config(), DIMS, [0, 1])
    assert isinstance(learner, IndependentLearner) and learner.inner.runs == 6
    # per agent: a 2x16 MLP on (o_i, w) and a head, nothing shared
    per_agent = (5 + 2) * 16 + 16 + 16 * 16 + 16 + 16 * 2 + 2
    assert learner.actor_info["actor_parameters"] == 3 * per_agent
    actor, _ = build_actor(_config(), DIMS)
    assert count_parameters(actor) == 3 * per_agent
    # critics see the agent's own observation and action only: in = O + d + act
    assert learner.inner.critics.in_dim == 5 + 2 + 2


def test_no_gradient_or_information_flows_between_agents():
    """Agent 0's whole update (actor, twin critics, targets) is the same bit for bit when
    another agent's observations, actions and the global state are replaced: no centralised
    critic, no shared parameters, no shared clipping."""
    batches = [synthetic_batch(DIMS, 8, i, runs=2) for i in range(5)]
    a, b = build_learner(_config(), DIMS, [0, 1]), build_learner(_config(), DIMS, [0, 1])
    for batch in batches:
        a.update(batch)
        b.update(_changed(batch, agent=2))
    for agent in (0, 1):
        for x, y in zip(_agent_params(a, 1, agent), _agent_params(b, 1, agent), strict=True):
            assert torch.equal(x, y)
    moved = [not torch.equal(x, y) for x, y in zip(_agent_params(a, 1, 2),
                                                    _agent_params(b, 1, 2), strict=True)]
    assert any(moved)  # agent 2 itself did learn from its own (changed) data


def test_each_agent_acts_on_its_own_observation_only():
    learner = build_learner(_config(), DIMS, [0])
    batch = synthetic_batch(DIMS, 4, 0)
    obs, w = batch.obs[0].numpy(), batch.preferences[0].numpy()
    actions = learner.act(obs, w)
    other = obs.copy()
    other[:, 1] += 5.0
    moved = learner.act(other, w)
    assert (actions[:, [0, 2]] == moved[:, [0, 2]]).all()
    assert not (actions[:, 1] == moved[:, 1]).all()
    # run_policy (evaluation) is the same policy as the fleet's act
    assert (learner.run_policy(0)(obs, w) == actions).all()


def test_ind_logs_the_team_and_each_agent():
    learner = build_learner(_config(), DIMS, [0, 1])
    logs = learner.update(synthetic_batch(DIMS, 8, 0, runs=2))
    row = logs.floats(1)
    per_agent = [row[k] for k in row if k.name == "critic_loss" and k.agent is not None]
    assert len(per_agent) == 3
    team = next(v for k, v in row.items() if k.name == "critic_loss" and k.agent is None)
    assert team == pytest.approx(sum(per_agent), rel=1e-6)


def test_ind_trains_saves_and_reloads_its_policy(tmp_path):
    cfg = build_config("smoke", env="HalfCheetah-2x3", method="ind-mo-td3",
                       results_dir=str(tmp_path), total_steps=600, start_steps=300,
                       eval_every=300, n_eval_preferences=3, checkpoint_every=300,
                       log_every=100, batch_size=32, buffer_size=600, hidden_sizes=(16, 16),
                       critic_hidden_sizes=(16, 16))
    result = train(cfg, progress=False)
    assert list(result.metrics["step"]) == [0, 300, 600]
    learner, loaded = load_policy(result.run_dir)
    assert loaded == cfg and isinstance(learner, IndependentLearner)
    batch = synthetic_batch(Dims(2, learner.dims.obs_dim, 17, 3, 2), 4, 1)
    obs, w = batch.obs[0].numpy(), batch.preferences[0].numpy()
    assert learner.act(obs, w).shape == (4, 2, 3)


# --- outer-loop MA-TD3 ---------------------------------------------------------------------------
def _ma_td3(tmp_path, seed=0, **kw):
    base = dict(env="Analytic-2", method="ma-td3", seed=seed, results_dir=str(tmp_path),
                total_steps=300, start_steps=100, eval_every=150, n_eval_preferences=7,
                checkpoint_every=150, log_every=50, batch_size=16, buffer_size=300,
                hidden_sizes=(16, 16), critic_hidden_sizes=(16, 16), outer_loop_preferences=3,
                reference_point=(0.0, 0.0))
    base.update(kw)
    return build_config("smoke", **base)


def test_outer_loop_sub_policy_trains_only_on_its_own_preference(tmp_path):
    cfgs = [_ma_td3(tmp_path, seed=s) for s in (0, 1)]
    parts = build_run(cfgs)
    learner, collector, replay = parts.learner, parts.collector, parts.replay
    grid = evaluation_sweep(3)
    assert isinstance(learner, OuterLoopLearner) and learner.inner.runs == 2 * 3
    np.testing.assert_array_equal(learner.preferences, grid)
    # each sub-policy is a parameter-matched MOMA-TD3 actor
    moma = build_learner(dataclasses.replace(cfgs[0].algorithm, method="moma-td3"),
                         learner.dims, 0)
    assert learner.actor_info["sub_policy_parameters"] == moma.actor_info["actor_parameters"]
    assert parts.env.num_envs == collector.num_copies == replay.runs == 6
    rngs = [rng.bit_generator.state for rng in collector.rngs]
    collector.reset(seed=list(range(6)))  # no preference is drawn from a generator
    assert [rng.bit_generator.state for rng in collector.rngs] == rngs
    ended = 0
    for step in range(40):
        transitions, finished = collector.step(None if step < 20 else learner.act)
        np.testing.assert_array_equal(transitions.preferences, np.tile(grid, (2, 1)))
        for episode in finished:  # copy k * P + p: sub-policy p of run k
            np.testing.assert_array_equal(episode.preference, grid[episode.copy % 3])
        ended += len(finished)
        replay.add(*transitions.replay_rows())
    assert ended == 6 * 40 // 5  # Analytic-2: episodes of 5 steps
    stored = replay.sample(64).preferences  # [runs * P, B, d]: sub-run k*P+p holds only w_p
    expected = torch.as_tensor(np.tile(grid, (2, 1)), dtype=torch.float32)
    assert torch.equal(stored, expected[:, None].expand_as(stored))
    # acting: each row by its run's sub-policy nearest to its w (rows of run 0, then run 1)
    obs = transitions.next_obs
    w = np.tile(np.array([[0.02, 0.98], [0.45, 0.55], [0.9, 0.1]]), (2, 1))
    per_sub = learner.act(obs, np.tile(grid, (2, 1)))
    np.testing.assert_array_equal(learner.act(obs, w), per_sub)
    np.testing.assert_allclose(learner.run_policy(1)(obs[3:], w[3:]), per_sub[3:], rtol=1e-6)
    other = learner.run_policy(0)(obs[:1], grid[2:])  # sub-policy 2 on copy 0's observation
    assert not np.allclose(per_sub[0], other[0])  # the sub-policies are different networks


def test_coverage_set_utility_on_a_hand_computed_set():
    points = [[1.0, 0.0], [0.0, 1.0], [0.6, 0.6]]
    prefs = [[1.0, 0.0], [0.5, 0.5], [0.0, 1.0], [0.8, 0.2]]
    # best of the set per w: 1 (point 0), 0.6 (point 2), 1 (point 1), max(0.8, 0.2, 0.6) = 0.8
    assert coverage_set_utility(points, prefs) == pytest.approx((1 + 0.6 + 1 + 0.8) / 4)
    # one policy: the plain mean utility; the set's EUM never falls below any member's
    assert coverage_set_utility([[2.0, 4.0]], prefs) == pytest.approx(
        np.mean(np.asarray(prefs) @ [2.0, 4.0]))
    assert coverage_set_utility(points, prefs) >= coverage_set_utility(points[:2], prefs)
    with pytest.raises(ValueError, match="empty set"):
        coverage_set_utility(np.zeros((0, 2)), prefs)
    with pytest.raises(ValueError, match="sum to"):
        coverage_set_utility(points, [[0.5, 0.6]])


def test_ma_td3_trains_and_scores_the_front_of_its_sub_policies(tmp_path):
    cfg = _ma_td3(tmp_path)
    result = train(cfg, progress=False)
    metrics = result.metrics
    assert list(metrics["step"]) == [0, 150, 300]
    evaluations = pd.read_csv(f"{result.run_dir}/evaluations.csv")
    grid, utility_prefs = evaluation_sweep(3), evaluation_sweep(7)
    for _, row in metrics.iterrows():
        rows = evaluations[evaluations["step"] == row["step"]].sort_values("pref_index")
        assert list(rows["pref_index"]) == [0, 1, 2]  # one row per sub-policy, at its w_p
        np.testing.assert_array_equal(rows[["w_x", "w_y"]].to_numpy(), grid)
        points = rows[["return_x", "return_y"]].to_numpy()
        assert row["hypervolume"] == pytest.approx(hypervolume(points, (0.0, 0.0)), rel=1e-12)
        assert row["cardinality"] == cardinality(points)
        assert row["sparsity"] == pytest.approx(sparsity(points), rel=1e-12)
        by_hand = np.mean([max(w @ v for v in points) for w in utility_prefs])
        assert row["eum"] == pytest.approx(by_hand, rel=1e-12)
    assert metrics["hypervolume"].iloc[-1] > 0
    # the final policy: reloaded, swept at its own w_p, the rows are the final evaluation
    learner, loaded = load_policy(result.run_dir)
    assert loaded == cfg and isinstance(learner, OuterLoopLearner)
    frame, scores = sweep_trained_run(result.run_dir, n_preferences=7)
    final = evaluations[evaluations["step"] == 300].sort_values("pref_index")
    np.testing.assert_allclose(frame[["return_x", "return_y"]].to_numpy(),
                               final[["return_x", "return_y"]].to_numpy(), rtol=1e-6)
    for key in ("hypervolume", "eum", "cardinality", "sparsity"):
        assert scores[key] == pytest.approx(metrics[key].iloc[-1], rel=1e-6), key
    # the report scores the stored rows as training and the sweep did
    run = RunDir(result.run_dir)
    rescored = sweep_metrics_frame(run.read_evaluations(), (0.0, 0.0))
    from_sweep = sweep_metrics_frame(run.read_sweep(), (0.0, 0.0)).iloc[0]
    assert list(rescored["step"]) == [0, 150, 300]
    for key in ("hypervolume", "eum", "cardinality", "sparsity"):
        np.testing.assert_allclose(rescored[key], metrics[key], rtol=1e-12, err_msg=key)
        assert from_sweep[key] == pytest.approx(scores[key], rel=1e-12), key


def _hand_made_sweep() -> SimpleNamespace:
    """Three fixed-preference policies at the 3-point grid; the first and third learnt the
    wrong end (conditioned EUM != coverage-set EUM)."""
    returns = np.array([[1.0, 2.0], [3.0, 3.0], [4.0, 0.0]])
    return SimpleNamespace(preferences=evaluation_sweep(3), returns=returns,
                           episode_lengths=np.full((3, 1), 10.0), terminated=np.zeros((3, 1)),
                           objective_names=("x", "y"))


def test_a_coverage_set_sweep_scores_the_same_in_every_path(tmp_path):
    # by hand, utility u(w) = max(2 - w_x, 3, 4 w_x) over w_x = .01, .255, .5, .745, .99:
    # 3, 3, 3, 3, 3.96 -> EUM 15.96 / 5; front {(3, 3), (4, 0)} above (-1, -1): 4*4 + 1*1
    expected = {"hypervolume": 17.0, "eum": 15.96 / 5, "cardinality": 2, "sparsity": 10.0}
    ref = (-1.0, -1.0)
    runs = {}
    for method in ("ma-td3", "moma-td3"):
        run = RunDir(tmp_path / method)
        row = run.record_sweep(_hand_made_sweep(), env="Analytic-2", method=method, seed=0,
                               step=100, reference_point=ref, wall_time_s=1.0,
                               utility_preferences=5)  # the training path's call
        runs[method] = (run, row)
    run, row = runs["ma-td3"]
    recorded = run.read_metrics().iloc[0]
    rows = run.read_evaluations()
    assert list(rows["utility_preferences"]) == [5, 5, 5]
    report = sweep_metrics_frame(rows, ref).iloc[0]
    for key, value in expected.items():
        for where, got in (("record_sweep", row), ("metrics.csv", recorded),
                           ("report", report), ("score_sweep", score_sweep(rows, ref))):
            assert got[key] == pytest.approx(value, rel=1e-12), (key, where)
    # a policy-conditioned method scores the same rows under their own preferences:
    # (0.01 + 1.98 + 3 + 3.96) / 3; its rows carry no utility_preferences column
    run, row = runs["moma-td3"]
    assert "utility_preferences" not in run.read_evaluations().columns
    for got in (row, run.read_metrics().iloc[0],
                sweep_metrics_frame(run.read_evaluations(), ref).iloc[0]):
        assert got["eum"] == pytest.approx(8.95 / 3, rel=1e-12)
        assert got["hypervolume"] == pytest.approx(17.0, rel=1e-12)
    with pytest.raises(ValueError, match="utility_preferences"):
        score_sweep(rows.drop(columns="utility_preferences"), ref)
    with pytest.raises(ValueError, match="utility_preferences"):
        RunDir(tmp_path / "none").record_sweep(
            _hand_made_sweep(), env="Analytic-2", method="ma-td3", seed=0, step=0,
            reference_point=ref, wall_time_s=0.0)


def _run_files(run_dir) -> dict[str, pd.DataFrame]:
    out = {name: pd.read_csv(f"{run_dir}/{name}") for name in (
        "evaluations.csv", "train_log.csv", "episodes.csv")}
    out["metrics.csv"] = pd.read_csv(f"{run_dir}/metrics.csv").drop(columns="wall_time_s")
    return out


@pytest.mark.slow  # make test stays under 5 minutes; make test-slow runs it
def test_ma_td3_resumes_bit_for_bit(tmp_path):
    full = train(_ma_td3(tmp_path / "full"), progress=False)
    cut = _ma_td3(tmp_path / "cut")
    with pytest.raises(TrainingInterrupted, match="step 200"):
        train(cut, progress=False, stop_at_step=200)  # between two checkpoints, after updates
    resumed = train(cut, progress=False)
    assert resumed.status == "resumed"
    ours, theirs = _run_files(full.run_dir), _run_files(resumed.run_dir)
    for name, frame in ours.items():
        pd.testing.assert_frame_equal(frame, theirs[name], obj=name)
    pa = torch.load(f"{full.run_dir}/policy.pt", weights_only=True)["actor"]
    pb = torch.load(f"{resumed.run_dir}/policy.pt", weights_only=True)["actor"]
    assert all(torch.equal(pa[k], pb[k]) for k in pa)


@pytest.mark.slow  # make test stays under 5 minutes; make test-slow runs it
def test_ma_td3_fleet_gives_each_seed_its_solo_evaluations(tmp_path):
    kw = dict(total_steps=200, eval_every=200, checkpoint_every=200)
    fleet = train_fleet(fleet_configs(_ma_td3(tmp_path / "fleet", **kw), [0, 1]),
                        progress=False)
    for seed, result in zip([0, 1], fleet, strict=True):
        solo = train(_ma_td3(tmp_path / "solo", seed=seed, **kw), progress=False)
        ours = pd.read_csv(f"{result.run_dir}/evaluations.csv")
        theirs = pd.read_csv(f"{solo.run_dir}/evaluations.csv")
        assert list(ours["step"]) == list(theirs["step"]) == [0, 0, 0, 200, 200, 200]
        np.testing.assert_allclose(ours[["return_x", "return_y"]].to_numpy(),
                                   theirs[["return_x", "return_y"]].to_numpy(), rtol=1e-3)
        for key in ("hypervolume", "eum"):
            np.testing.assert_allclose(result.metrics[key], solo.metrics[key], rtol=1e-3)
    # the two seeds are different experiments
    assert not np.allclose(fleet[0].metrics["hypervolume"], fleet[1].metrics["hypervolume"])


def test_outer_loop_preferences_is_validated():
    assert build_config("smoke", method="ma-td3").algorithm.outer_loop_preferences == 5
    for wrong in (1, 0, 2.5, True, "abc"):
        with pytest.raises(ConfigError, match="outer_loop_preferences=.*an integer"):
            build_config("smoke", method="ma-td3", outer_loop_preferences=wrong)


def test_a_checkpoint_from_before_outer_loop_preferences_still_resumes(tmp_path):
    """``outer_loop_preferences`` is a new field: a checkpoint whose settings lack it took the
    default, so a run of the previous version resumes; another value is another run."""
    from e2m2.learn.checkpoint import _check_same_settings

    cfg = build_config("smoke", env="Analytic-2", results_dir=str(tmp_path))
    older = cfg.flat_json()
    del older["outer_loop_preferences"]
    _check_same_settings(older, cfg, tmp_path / "checkpoint")
    other = dataclasses.replace(cfg, algorithm=dataclasses.replace(
        cfg.algorithm, outer_loop_preferences=3))
    default = cfg.algorithm.outer_loop_preferences
    with pytest.raises(ConfigError, match=f"other settings \\(outer_loop_preferences={default} "
                                          "there, 3 now\\)"):
        _check_same_settings(older, other, tmp_path / "checkpoint")
