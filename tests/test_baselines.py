"""MOMA-AC's other baselines: IND MO-TD3 (independent learners)."""

from __future__ import annotations

import pytest
import torch

from e2m2.bench.updates import synthetic_batch
from e2m2.config import AlgorithmConfig, build_config
from e2m2.learn.learner import IndependentLearner, build_learner
from e2m2.learn.loop import train
from e2m2.learn.networks import Dims, build_actor, count_parameters
from e2m2.learn.policy import load_policy
from e2m2.learn.replay import Batch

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
