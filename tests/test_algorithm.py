"""Learner: TD target selection, per-agent actor loss, entropy term, soft update, seeding,
checkpoint round trip and the non-finite guard (MOMA-AC reference, paper eq. 3), for one run
(a fleet of 1, leading run axis 1) and for fleets."""

import copy
import io

import numpy as np
import pytest
import torch
from torch import nn

from e2m2.config import AlgorithmConfig
from e2m2.learn.learner import Learner, pessimistic_target, router_negative_entropy
from e2m2.learn.logs import LogKey, NonFiniteError
from e2m2.learn.networks import Dims, ExpertActor
from e2m2.learn.replay import Batch

torch.set_num_threads(1)

DIMS = Dims(n_agents=3, obs_dim=4, state_dim=6, action_dim=2, n_objectives=2)
SMALL_NETS = dict(hidden_sizes=(16, 16), critic_hidden_sizes=(16, 16))


def config(method: str, **kw) -> AlgorithmConfig:
    return AlgorithmConfig(method=method, **{**SMALL_NETS, **kw})


def make_batch(dims: Dims = DIMS, b: int = 8, seed: int = 0) -> Batch:
    g = torch.Generator().manual_seed(seed)
    w = torch.rand(b, dims.n_objectives, generator=g)
    return Batch(obs=torch.randn(b, dims.n_agents, dims.obs_dim, generator=g),
                 state=torch.randn(b, dims.state_dim, generator=g),
                 actions=torch.rand(b, dims.n_agents, dims.action_dim, generator=g) * 2 - 1,
                 rewards=torch.randn(b, dims.n_objectives, generator=g),
                 next_obs=torch.randn(b, dims.n_agents, dims.obs_dim, generator=g),
                 next_state=torch.randn(b, dims.state_dim, generator=g),
                 terminated=(torch.arange(b) % 3 == 0).float(),
                 preferences=w / w.sum(1, keepdim=True))


def fleet(*batches: Batch) -> Batch:
    """The runs' batches stacked on a leading run axis (one batch: a run axis of 1)."""
    return Batch(*(torch.stack(fields) for fields in zip(*batches, strict=True)))


def one_run(**kw) -> Batch:
    """:func:`make_batch` with a run axis of 1."""
    return fleet(make_batch(**kw))


# --- critic target ------------------------------------------------------------------------
def hand_built_target_values():
    # per sample: Q1 vector, Q2 vector, w. The argmin of w.Q differs between samples, and the
    # element-wise minimum over objectives would give a vector neither critic predicts.
    q = torch.tensor([[[1.0, 5.0], [0.0, 0.0], [4.0, 1.0]],     # Q1
                      [[2.0, 2.0], [3.0, -1.0], [1.0, 3.0]]])   # Q2
    w = torch.tensor([[0.5, 0.5], [0.5, 0.5], [0.9, 0.1]])
    # w.Q1 = 3, 0, 3.7 ; w.Q2 = 2, 1, 1.2 -> critics 2, 1, 2
    expected = torch.tensor([[2.0, 2.0], [0.0, 0.0], [1.0, 3.0]])
    return q, w, expected


def test_pessimistic_target_takes_the_whole_vector_of_the_lower_scalarised_critic():
    q, w, expected = hand_built_target_values()
    chosen = pessimistic_target(q.unsqueeze(0), w.unsqueeze(0))
    assert chosen.shape == (1, 3, 2)
    assert torch.equal(chosen[0], expected)
    elementwise = q.min(dim=0).values
    assert not torch.equal(chosen[0], elementwise)  # [[1, 2], [0, -1], [1, 1]]
    # DDPG: the only critic
    assert torch.equal(pessimistic_target(q[:1].unsqueeze(0), w.unsqueeze(0))[0], q[0])
    # a fleet: each run chooses with its own critics and w. Run 1 has the critics swapped and
    # w flipped: w.Q1' = w.Q2 = 2, 1, 2.8 ; w.Q2' = w.Q1 = 3, 0, 1.3 -> critics 1, 2, 2
    runs = pessimistic_target(torch.stack([q, q.flip(0)]), torch.stack([w, w.flip(-1)]))
    assert torch.equal(runs[0], expected)
    assert torch.equal(runs[1], torch.tensor([[2.0, 2.0], [0.0, 0.0], [4.0, 1.0]]))


class FixedCritics(nn.Module):
    """Stand-in target critics returning hand-set vectors ``[runs, n, B, d]`` and recording
    the actions."""

    def __init__(self, values):
        super().__init__()
        self.values = values
        self.seen_actions = None

    def forward(self, state, actions, w):
        self.seen_actions = actions.detach().clone()
        return self.values


class ConstantActor(nn.Module):
    """Stand-in target actor: every action ``value``, ``[runs, B, A, act]``."""

    def __init__(self, value, dims):
        super().__init__()
        self.value, self.dims = value, dims

    def forward(self, obs, w):
        runs, batch = obs.shape[:2]
        return torch.full((runs, batch, self.dims.n_agents, self.dims.action_dim), self.value)


def test_td3_target_uses_per_sample_critic_choice_termination_and_clipped_noise():
    q, w, chosen = hand_built_target_values()
    learner = Learner(config("moma-td3", gamma=0.9), DIMS, seeds=0)
    learner.critic_targets = FixedCritics(q.unsqueeze(0))
    learner.actor_target = ConstantActor(0.9, DIMS)
    single = make_batch(b=3)._replace(preferences=w,
                                      rewards=torch.tensor([[1.0, 0], [0, 1], [2, 2]]),
                                      terminated=torch.tensor([0.0, 1.0, 0.0]))
    y = learner.critic_target(fleet(single))
    assert y.shape == (1, 3, 2)
    expected = single.rewards + 0.9 * torch.tensor([[1.0], [0.0], [1.0]]) * chosen
    torch.testing.assert_close(y[0], expected)
    # a' = clip(0.9 + clip(noise, -0.5, 0.5), -1, 1): within [0.4, 1] and some hit the bound
    seen = learner.critic_targets.seen_actions
    assert seen.shape == (1, 3, DIMS.n_agents, DIMS.action_dim)
    assert seen.min() >= 0.4 - 1e-6 and seen.max() <= 1.0
    assert (seen < 0.9).any() and (seen == 1.0).any()


def test_ddpg_target_has_no_noise_and_one_critic():
    learner = Learner(config("moma-ddpg"), DIMS, seeds=0)
    assert learner.critics.n_critics == 1
    values = torch.tensor([[[1.0, 2.0], [3.0, 4.0]]])  # [n = 1, B = 2, d = 2]
    learner.critic_targets = FixedCritics(values.unsqueeze(0))
    learner.actor_target = ConstantActor(0.3, DIMS)
    batch = one_run(b=2)._replace(terminated=torch.zeros(1, 2))
    y = learner.critic_target(batch)
    torch.testing.assert_close(y[0], batch.rewards[0] + learner.cfg.gamma * values[0])
    assert torch.equal(learner.critic_targets.seen_actions, torch.full((1, 2, 3, 2), 0.3))


def test_critic_loss_is_the_sum_over_critics_of_the_mean_squared_error():
    learner = Learner(config("moma-td3"), DIMS, seeds=1)
    twin = Learner(config("moma-td3"), DIMS, seeds=2)
    twin.load_state_dict(learner.state_dict())  # same nets and noise generator
    batch = one_run()
    with torch.no_grad():
        y = twin.critic_target(batch)[0]
        q = twin.critics(batch.state, batch.actions, batch.preferences)[0]
    expected = sum(((q[j] - y) ** 2).mean() for j in range(2))
    logs = learner.update(batch).floats()
    assert logs[LogKey("critic_loss")] == pytest.approx(expected.item(), rel=1e-5)
    q_scalarised = (q[0] * batch.preferences[0]).sum(1).mean().item()
    assert logs[LogKey("q_scalarised")] == pytest.approx(q_scalarised, rel=1e-5)


# --- actor loss ---------------------------------------------------------------------------
def naive_actor_loss(learner: Learner, batch: Batch) -> torch.Tensor:
    """Agent by agent: replace only agent i's action, score it with w . Q_1, sum (``[runs]``,
    every run at once through the stacked modules)."""
    policy = learner.actor(batch.obs, batch.preferences)
    loss = 0
    for i in range(learner.dims.n_agents):
        joint = batch.actions.clone()
        joint[:, :, i] = policy[:, :, i]
        q1 = learner.critics(batch.state, joint, batch.preferences)[:, 0]  # [runs, B, d]
        loss = loss - (q1 * batch.preferences).sum(-1).mean(-1)
    return loss


@pytest.mark.parametrize("seeds", [3, (3, 4)])
@pytest.mark.parametrize("method", ["moma-td3", "e2m2"])
def test_per_agent_actor_loss_matches_naive_loop(method, seeds):
    learner = Learner(config(method, router_entropy_coef=0.0), DIMS, seeds=seeds)
    batch = fleet(*(make_batch(seed=k) for k in range(learner.runs)))
    loss, _ = learner.actor_loss(batch)
    assert loss.shape == (learner.runs,)
    naive = naive_actor_loss(learner, batch)
    torch.testing.assert_close(loss, naive)
    params = list(learner.actor.parameters())
    fast_grads = torch.autograd.grad(loss.sum(), params)
    naive_grads = torch.autograd.grad(naive.sum(), params)
    for a, b in zip(fast_grads, naive_grads, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)


def test_actor_loss_leaves_critic_gradients_alone():
    learner = Learner(config("moma-td3"), DIMS, seeds=4)
    batch = one_run()
    loss, _ = learner.actor_loss(batch)
    loss.sum().backward()
    assert all(p.grad is None for p in learner.critics.parameters())
    assert all(p.grad is not None for p in learner.actor.parameters())


def test_actor_loss_keeps_the_other_agents_buffer_actions():
    learner = Learner(config("moma-td3"), DIMS, seeds=4)
    batch = one_run()
    policy = learner.actor(batch.obs, batch.preferences).detach()
    # with the buffer joint action equal to pi, every variant is Q_1(s, pi, w)
    same, _ = learner.actor_loss(batch._replace(actions=policy))
    q1 = learner.critics(batch.state, policy, batch.preferences)[0, 0]
    torch.testing.assert_close(same[0], -DIMS.n_agents * (q1 * batch.preferences[0]).sum(1).mean())
    # and the other agents' buffer actions do enter: changing them changes the loss
    other, _ = learner.actor_loss(batch._replace(actions=-batch.actions))
    base, _ = learner.actor_loss(batch)
    assert not torch.allclose(other, base)


def test_e2m2_actor_loss_adds_lambda_times_router_negative_entropy():
    learner = Learner(config("e2m2", router_entropy_coef=0.3), DIMS, seeds=5)
    plain = copy.deepcopy(learner)
    plain.cfg = config("e2m2", router_entropy_coef=0.0)
    batch = one_run()
    loss, alpha = learner.actor_loss(batch)
    base, _ = plain.actor_loss(batch)
    assert alpha.shape == (1, 8, DIMS.n_agents, 4)
    alpha = alpha[0]  # [B, A, M]
    by_hand = sum((alpha[:, i] * torch.log(alpha[:, i] + 1e-8)).sum(1).mean()
                  for i in range(DIMS.n_agents))
    torch.testing.assert_close(loss[0] - base[0], 0.3 * by_hand)
    torch.testing.assert_close(router_negative_entropy(alpha.unsqueeze(0), 1e-8).sum(1),
                               by_hand.reshape(1))


def test_entropy_term_gradient_raises_router_entropy():
    actor = ExpertActor(DIMS, (8,), num_experts=4)
    torch.manual_seed(6)
    actor.reset_run_(0)
    with torch.no_grad():  # a peaked router, far from uniform
        actor.router.weight.mul_(8.0)
        actor.router.bias.mul_(8.0)
    w = one_run(b=32).preferences
    before = -router_negative_entropy(actor.route(w), 1e-8).detach()
    assert before.shape == (1, DIMS.n_agents)
    optim = torch.optim.SGD([actor.router.weight, actor.router.bias], lr=0.5)
    loss = 0.1 * router_negative_entropy(actor.route(w), 1e-8).sum()
    loss.backward()
    optim.step()
    after = -router_negative_entropy(actor.route(w), 1e-8).detach()
    assert (after > before).all(), (before, after)


# --- update mechanics ------------------------------------------------------------------------
def test_soft_update_matches_naive_formula():
    learner = Learner(config("e2m2", tau=0.1), DIMS, seeds=7)
    with torch.no_grad():
        for p in list(learner.actor.parameters()) + list(learner.critics.parameters()):
            p.add_(torch.randn_like(p))
    nets = [(learner.actor, learner.actor_target), (learner.critics, learner.critic_targets)]
    expected = [[0.9 * t.detach().clone() + 0.1 * o.detach().clone()
                 for o, t in zip(on.parameters(), tg.parameters(), strict=True)]
                for on, tg in nets]
    learner.soft_update()
    for (_, target), exp in zip(nets, expected, strict=True):
        for t, e in zip(target.parameters(), exp, strict=True):
            torch.testing.assert_close(t, e)


def test_policy_delay_and_logs():
    td3 = Learner(config("e2m2"), DIMS, seeds=8)
    batch = one_run()
    first_logs = td3.update(batch)
    assert first_logs.values.shape == (1, len(first_logs.keys))
    first, second = first_logs.floats(), td3.update(batch).floats()
    assert set(first) == {LogKey("critic_loss"), LogKey("q_scalarised"),
                          LogKey("critic_grad_norm")}
    assert {LogKey("actor_loss"), LogKey("actor_grad_norm"), LogKey("router_entropy", 2),
            LogKey("expert_utilisation", 2, 3)} <= set(second)
    util = sum(second[LogKey("expert_utilisation", 0, m)] for m in range(4))
    assert util == pytest.approx(1.0, abs=1e-5)
    assert all(isinstance(v, float) for v in second.values())
    ddpg = Learner(config("moma-ddpg"), DIMS, seeds=8)
    assert LogKey("actor_loss") in ddpg.update(batch).floats()
    assert not any(k.name.startswith("router") for k in ddpg.update(batch).floats())


def test_actor_is_not_touched_on_critic_only_steps_and_targets_lag():
    learner = Learner(config("moma-td3"), DIMS, seeds=9)
    actor_before = [p.detach().clone() for p in learner.actor.parameters()]
    target_before = [p.detach().clone() for p in learner.critic_targets.parameters()]
    learner.update(one_run())
    assert all(torch.equal(a, p) for a, p in zip(actor_before, learner.actor.parameters(),
                                                  strict=True))
    assert all(torch.equal(a, p) for a, p in zip(target_before,
                                                  learner.critic_targets.parameters(),
                                                  strict=True))
    learner.update(one_run())
    assert not all(torch.equal(a, p) for a, p in zip(actor_before, learner.actor.parameters(),
                                                      strict=True))


def test_grad_clip_zero_still_logs_the_norm():
    learner = Learner(config("moma-ddpg", grad_clip=0.0), DIMS, seeds=10)
    logs = learner.update(one_run()).floats()
    assert logs[LogKey("critic_grad_norm")] > 0 and logs[LogKey("actor_grad_norm")] > 0


def test_act_is_deterministic_numpy_in_bounds():
    learner = Learner(config("e2m2"), DIMS, seeds=11)
    batch = make_batch()  # act takes rows without a run axis
    a1 = learner.act(batch.obs.numpy(), batch.preferences.numpy())
    a2 = learner.act(batch.obs.numpy(), batch.preferences.numpy())
    assert a1.shape == (8, 3, 2) and a1.dtype.name == "float32"
    assert (a1 == a2).all() and abs(a1).max() <= 1
    with pytest.raises(ValueError, match="obs"):
        learner.act(batch.obs[0].numpy(), batch.preferences.numpy())
    # a fleet of 2: rows 0-3 are run 0's env copies, rows 4-7 run 1's
    pair = Learner(config("e2m2"), DIMS, seeds=[11, 12])
    both = pair.act(batch.obs.numpy(), batch.preferences.numpy())
    assert both.shape == (8, 3, 2)
    np.testing.assert_allclose(both[:4], a1[:4], rtol=0, atol=1e-6)  # run 0 is seed 11 alone
    np.testing.assert_allclose(both[4:], pair.run_policy(1)(
        batch.obs[4:].numpy(), batch.preferences[4:].numpy()), rtol=0, atol=1e-6)
    with pytest.raises(ValueError, match="multiple of 2 runs"):
        pair.act(batch.obs[:7].numpy(), batch.preferences[:7].numpy())


def params_of(learner: Learner) -> list[torch.Tensor]:
    return [p.detach().clone() for m in (learner.actor, learner.actor_target, learner.critics,
                                         learner.critic_targets) for p in m.parameters()]


def test_same_seed_same_parameters_after_updates():
    def run(seed):
        learner = Learner(config("e2m2"), DIMS, seeds=seed)
        for k in range(5):
            learner.update(one_run(seed=k))
        return params_of(learner)

    a, b, c = run(0), run(0), run(1)
    assert all(torch.equal(x, y) for x, y in zip(a, b, strict=True))
    assert not all(torch.equal(x, y) for x, y in zip(a, c, strict=True))


def test_learner_does_not_consume_the_global_rng():
    torch.manual_seed(123)
    expected = torch.rand(3)
    torch.manual_seed(123)
    Learner(config("e2m2"), DIMS, seeds=0)
    Learner(config("e2m2"), DIMS, seeds=[0, 1])
    assert torch.equal(torch.rand(3), expected)


@pytest.mark.parametrize("method", ["e2m2", "moma-ddpg"])
def test_state_dict_round_trip_weights_only_gives_identical_next_update(method):
    learner = Learner(config(method), DIMS, seeds=12)
    for k in range(3):  # odd: the restored learner must know it is due an actor step
        learner.update(one_run(seed=k))
    raw = io.BytesIO()
    state = learner.state_dict()
    assert state["seeds"] == [12] and len(state["generators"]) == 1
    torch.save(state, raw)
    raw.seek(0)
    restored = Learner(config(method), DIMS, seeds=999)
    restored.load_state_dict(torch.load(raw, weights_only=True))
    assert all(torch.equal(a, b) for a, b in zip(params_of(learner), params_of(restored),
                                                 strict=True))
    batch = one_run(seed=42)
    assert learner.update(batch).floats() == restored.update(batch).floats()
    assert all(torch.equal(a, b) for a, b in zip(params_of(learner), params_of(restored),
                                                 strict=True))
    with pytest.raises(ValueError, match="learner state is for"):
        Learner(config("moma-td3"), DIMS, seeds=0).load_state_dict(learner.state_dict())
    with pytest.raises(ValueError, match="learner state is for 1 runs"):
        Learner(config(method), DIMS, seeds=[0, 1]).load_state_dict(learner.state_dict())


@pytest.mark.parametrize("seeds", [[13], [13, 14]])
def test_non_finite_loss_raises_before_the_optimiser_steps(seeds):
    learner = Learner(config("moma-td3"), DIMS, seeds=seeds)
    before = params_of(learner)
    batch = fleet(*(make_batch(seed=k) for k in range(len(seeds))))
    # a NaN reward in sample 2 of the last run only
    rewards = batch.rewards.clone()
    rewards[-1, 2] = float("nan")
    bad = batch._replace(rewards=rewards)
    message = (rf"critic_loss is not finite \(nan\) for seed {seeds[-1]} at update \d+; "
               "the optimiser step was skipped")
    with pytest.raises(NonFiniteError, match=message):
        learner.update(bad)
    # no run stepped, the healthy one included
    assert all(torch.equal(a, b) for a, b in zip(before, params_of(learner), strict=True))
    learner.check_finite_parameters()  # nothing to report
    learner.update(batch)  # and it recovers on good data


@pytest.mark.parametrize("seeds", [[14], [14, 15]])
def test_check_finite_parameters_names_the_parameter_and_the_seed(seeds):
    learner = Learner(config("e2m2"), DIMS, seeds=seeds)
    with torch.no_grad():
        learner.critic_targets.layers[1].weight[-1, 0, 0, 0] = float("inf")
    message = rf"parameter critic_targets\.layers\.1\.weight is not finite \(seed {seeds[-1]}\)"
    with pytest.raises(NonFiniteError, match=message):
        learner.check_finite_parameters()


@pytest.mark.parametrize("method", ["e2m2", "moma-ddpg"])
def test_fleet_run_k_trains_like_its_seed_alone(method):
    seeds = [3, 8]
    pair = Learner(config(method), DIMS, seeds=seeds)
    alone = [Learner(config(method), DIMS, seeds=seed) for seed in seeds]
    assert all(torch.equal(p[k], q[0]) for k, lone in enumerate(alone)  # the same start
               for p, q in zip(params_of(pair), params_of(lone), strict=True))
    for step in range(3):  # critic steps, actor steps, soft updates and TD3 noise
        batches = [make_batch(seed=10 * step + k) for k in range(len(seeds))]
        logs = pair.update(fleet(*batches))
        for k, (lone, batch) in enumerate(zip(alone, batches, strict=True)):
            lone_logs = lone.update(fleet(batch)).floats()
            assert logs.floats(k).keys() == lone_logs.keys()
            for key, value in logs.floats(k).items():
                assert value == pytest.approx(lone_logs[key], rel=1e-4, abs=1e-6), (k, key)
    for k, lone in enumerate(alone):
        for p, q in zip(params_of(pair), params_of(lone), strict=True):
            torch.testing.assert_close(p[k], q[0], rtol=1e-4, atol=1e-5)
