"""Learner: TD target selection, per-agent actor loss, entropy term, soft update, seeding,
checkpoint round trip and the non-finite guard (MOMA-AC reference, paper eq. 3)."""

import copy
import io

import pytest
import torch
from torch import nn

from e2m2.config import AlgorithmConfig
from e2m2.learn.learner import (
    Learner,
    LogKey,
    NonFiniteError,
    pessimistic_target,
    router_negative_entropy,
)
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
    chosen = pessimistic_target(q, w)
    assert torch.equal(chosen, expected)
    elementwise = q.min(dim=0).values
    assert not torch.equal(chosen, elementwise)  # [[1, 2], [0, -1], [1, 1]]
    assert torch.equal(pessimistic_target(q[:1], w), q[0])  # DDPG: the only critic


class FixedCritics(nn.Module):
    """Stand-in target critics returning hand-set vectors and recording the actions."""

    def __init__(self, values):
        super().__init__()
        self.values = values
        self.seen_actions = None

    def forward(self, state, actions, w):
        self.seen_actions = actions.detach().clone()
        return self.values


class ConstantActor(nn.Module):
    def __init__(self, value, dims):
        super().__init__()
        self.value, self.dims = value, dims

    def forward(self, obs, w):
        return torch.full((obs.shape[0], self.dims.n_agents, self.dims.action_dim), self.value)


def test_td3_target_uses_per_sample_critic_choice_termination_and_clipped_noise():
    q, w, chosen = hand_built_target_values()
    learner = Learner(config("moma-td3", gamma=0.9), DIMS, seed=0)
    learner.critic_targets = FixedCritics(q)
    learner.actor_target = ConstantActor(0.9, DIMS)
    batch = make_batch(b=3)._replace(preferences=w,
                                     rewards=torch.tensor([[1.0, 0], [0, 1], [2, 2]]),
                                     terminated=torch.tensor([0.0, 1.0, 0.0]))
    y = learner.critic_target(batch)
    expected = batch.rewards + 0.9 * torch.tensor([[1.0], [0.0], [1.0]]) * chosen
    torch.testing.assert_close(y, expected)
    # a' = clip(0.9 + clip(noise, -0.5, 0.5), -1, 1): within [0.4, 1] and some hit the bound
    seen = learner.critic_targets.seen_actions
    assert seen.shape == (3, DIMS.n_agents, DIMS.action_dim)
    assert seen.min() >= 0.4 - 1e-6 and seen.max() <= 1.0
    assert (seen < 0.9).any() and (seen == 1.0).any()


def test_ddpg_target_has_no_noise_and_one_critic():
    learner = Learner(config("moma-ddpg"), DIMS, seed=0)
    assert learner.critics.n_critics == 1
    values = torch.tensor([[[1.0, 2.0], [3.0, 4.0]]])
    learner.critic_targets = FixedCritics(values)
    learner.actor_target = ConstantActor(0.3, DIMS)
    batch = make_batch(b=2)._replace(terminated=torch.zeros(2))
    y = learner.critic_target(batch)
    torch.testing.assert_close(y, batch.rewards + learner.cfg.gamma * values[0])
    assert torch.equal(learner.critic_targets.seen_actions, torch.full((2, 3, 2), 0.3))


def test_critic_loss_is_the_sum_over_critics_of_the_mean_squared_error():
    learner = Learner(config("moma-td3"), DIMS, seed=1)
    twin = Learner(config("moma-td3"), DIMS, seed=2)
    twin.load_state_dict(learner.state_dict())  # same nets and noise generator
    batch = make_batch()
    with torch.no_grad():
        y = twin.critic_target(batch)
        q = twin.critics(batch.state, batch.actions, batch.preferences)
    expected = sum(((q[j] - y) ** 2).mean() for j in range(2))
    logs = learner.update(batch)
    assert logs[LogKey("critic_loss")] == pytest.approx(expected.item(), rel=1e-5)
    q_scalarised = (q[0] * batch.preferences).sum(1).mean().item()
    assert logs[LogKey("q_scalarised")] == pytest.approx(q_scalarised, rel=1e-5)


# --- actor loss ---------------------------------------------------------------------------
def naive_actor_loss(learner: Learner, batch: Batch) -> torch.Tensor:
    """Agent by agent: replace only agent i's action, score it with w . Q_1, sum."""
    policy = learner.actor(batch.obs, batch.preferences)
    loss = 0
    for i in range(learner.dims.n_agents):
        joint = batch.actions.clone()
        joint[:, i] = policy[:, i]
        q1 = learner.critics(batch.state, joint, batch.preferences)[0]
        loss = loss - (q1 * batch.preferences).sum(1).mean()
    return loss


@pytest.mark.parametrize("method", ["moma-td3", "e2m2"])
def test_per_agent_actor_loss_matches_naive_loop(method):
    learner = Learner(config(method, router_entropy_coef=0.0), DIMS, seed=3)
    batch = make_batch()
    loss, _ = learner.actor_loss(batch)
    naive = naive_actor_loss(learner, batch)
    torch.testing.assert_close(loss, naive)
    params = list(learner.actor.parameters())
    fast_grads = torch.autograd.grad(loss, params)
    naive_grads = torch.autograd.grad(naive, params)
    for a, b in zip(fast_grads, naive_grads, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)


def test_actor_loss_leaves_critic_gradients_alone():
    learner = Learner(config("moma-td3"), DIMS, seed=4)
    batch = make_batch()
    loss, _ = learner.actor_loss(batch)
    loss.backward()
    assert all(p.grad is None for p in learner.critics.parameters())
    assert all(p.grad is not None for p in learner.actor.parameters())


def test_actor_loss_keeps_the_other_agents_buffer_actions():
    learner = Learner(config("moma-td3"), DIMS, seed=4)
    batch = make_batch()
    policy = learner.actor(batch.obs, batch.preferences).detach()
    # with the buffer joint action equal to pi, every variant is Q_1(s, pi, w)
    same, _ = learner.actor_loss(batch._replace(actions=policy))
    q1 = learner.critics(batch.state, policy, batch.preferences)[0]
    torch.testing.assert_close(same, -DIMS.n_agents * (q1 * batch.preferences).sum(1).mean())
    # and the other agents' buffer actions do enter: changing them changes the loss
    other, _ = learner.actor_loss(batch._replace(actions=-batch.actions))
    base, _ = learner.actor_loss(batch)
    assert not torch.allclose(other, base)


def test_e2m2_actor_loss_adds_lambda_times_router_negative_entropy():
    learner = Learner(config("e2m2", router_entropy_coef=0.3), DIMS, seed=5)
    plain = copy.deepcopy(learner)
    plain.cfg = config("e2m2", router_entropy_coef=0.0)
    batch = make_batch()
    loss, alpha = learner.actor_loss(batch)
    base, _ = plain.actor_loss(batch)
    by_hand = sum((alpha[:, i] * torch.log(alpha[:, i] + 1e-8)).sum(1).mean()
                  for i in range(DIMS.n_agents))
    torch.testing.assert_close(loss - base, 0.3 * by_hand)
    torch.testing.assert_close(router_negative_entropy(alpha, 1e-8).sum(), by_hand)


def test_entropy_term_gradient_raises_router_entropy():
    torch.manual_seed(6)
    actor = ExpertActor(DIMS, (8,), num_experts=4)
    with torch.no_grad():  # a peaked router, far from uniform
        actor.router_weight.mul_(8.0)
        actor.router_bias.mul_(8.0)
    w = make_batch(b=32).preferences
    before = -router_negative_entropy(actor.route(w), 1e-8).detach()
    optim = torch.optim.SGD([actor.router_weight, actor.router_bias], lr=0.5)
    loss = 0.1 * router_negative_entropy(actor.route(w), 1e-8).sum()
    loss.backward()
    optim.step()
    after = -router_negative_entropy(actor.route(w), 1e-8).detach()
    assert (after > before).all(), (before, after)


# --- update mechanics ------------------------------------------------------------------------
def test_soft_update_matches_naive_formula():
    learner = Learner(config("e2m2", tau=0.1), DIMS, seed=7)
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
    td3 = Learner(config("e2m2"), DIMS, seed=8)
    batch = make_batch()
    first, second = td3.update(batch), td3.update(batch)
    assert set(first) == {LogKey("critic_loss"), LogKey("q_scalarised"),
                          LogKey("critic_grad_norm")}
    assert {LogKey("actor_loss"), LogKey("actor_grad_norm"), LogKey("router_entropy", 2),
            LogKey("expert_utilisation", 2, 3)} <= set(second)
    util = sum(second[LogKey("expert_utilisation", 0, m)] for m in range(4))
    assert util == pytest.approx(1.0, abs=1e-5)
    assert all(isinstance(v, float) for v in second.values())
    ddpg = Learner(config("moma-ddpg"), DIMS, seed=8)
    assert LogKey("actor_loss") in ddpg.update(batch)
    assert not any(k.name.startswith("router") for k in ddpg.update(batch))


def test_actor_is_not_touched_on_critic_only_steps_and_targets_lag():
    learner = Learner(config("moma-td3"), DIMS, seed=9)
    actor_before = [p.detach().clone() for p in learner.actor.parameters()]
    target_before = [p.detach().clone() for p in learner.critic_targets.parameters()]
    learner.update(make_batch())
    assert all(torch.equal(a, p) for a, p in zip(actor_before, learner.actor.parameters(),
                                                  strict=True))
    assert all(torch.equal(a, p) for a, p in zip(target_before,
                                                  learner.critic_targets.parameters(),
                                                  strict=True))
    learner.update(make_batch())
    assert not all(torch.equal(a, p) for a, p in zip(actor_before, learner.actor.parameters(),
                                                      strict=True))


def test_grad_clip_zero_still_logs_the_norm():
    learner = Learner(config("moma-ddpg", grad_clip=0.0), DIMS, seed=10)
    logs = learner.update(make_batch())
    assert logs[LogKey("critic_grad_norm")] > 0 and logs[LogKey("actor_grad_norm")] > 0


def test_act_is_deterministic_numpy_in_bounds():
    learner = Learner(config("e2m2"), DIMS, seed=11)
    batch = make_batch()
    a1 = learner.act(batch.obs.numpy(), batch.preferences.numpy())
    a2 = learner.act(batch.obs.numpy(), batch.preferences.numpy())
    assert a1.shape == (8, 3, 2) and a1.dtype.name == "float32"
    assert (a1 == a2).all() and abs(a1).max() <= 1
    with pytest.raises(ValueError, match="obs"):
        learner.act(batch.obs[0].numpy(), batch.preferences.numpy())


def params_of(learner: Learner) -> list[torch.Tensor]:
    return [p.detach().clone() for m in (learner.actor, learner.actor_target, learner.critics,
                                         learner.critic_targets) for p in m.parameters()]


def test_same_seed_same_parameters_after_updates():
    def run(seed):
        learner = Learner(config("e2m2"), DIMS, seed=seed)
        for k in range(5):
            learner.update(make_batch(seed=k))
        return params_of(learner)

    a, b, c = run(0), run(0), run(1)
    assert all(torch.equal(x, y) for x, y in zip(a, b, strict=True))
    assert not all(torch.equal(x, y) for x, y in zip(a, c, strict=True))


def test_learner_does_not_consume_the_global_rng():
    torch.manual_seed(123)
    expected = torch.rand(3)
    torch.manual_seed(123)
    Learner(config("e2m2"), DIMS, seed=0)
    assert torch.equal(torch.rand(3), expected)


@pytest.mark.parametrize("method", ["e2m2", "moma-ddpg"])
def test_state_dict_round_trip_weights_only_gives_identical_next_update(method):
    learner = Learner(config(method), DIMS, seed=12)
    for k in range(3):  # odd: the restored learner must know it is due an actor step
        learner.update(make_batch(seed=k))
    raw = io.BytesIO()
    torch.save(learner.state_dict(), raw)
    raw.seek(0)
    restored = Learner(config(method), DIMS, seed=999)
    restored.load_state_dict(torch.load(raw, weights_only=True))
    assert all(torch.equal(a, b) for a, b in zip(params_of(learner), params_of(restored),
                                                 strict=True))
    batch = make_batch(seed=42)
    assert learner.update(batch) == restored.update(batch)
    assert all(torch.equal(a, b) for a, b in zip(params_of(learner), params_of(restored),
                                                 strict=True))
    with pytest.raises(ValueError, match="learner state is for"):
        Learner(config("moma-td3"), DIMS, seed=0).load_state_dict(learner.state_dict())


def test_non_finite_loss_raises_before_the_optimiser_steps():
    learner = Learner(config("moma-td3"), DIMS, seed=13)
    before = params_of(learner)
    batch = make_batch()
    bad = batch._replace(rewards=batch.rewards.clone().index_fill_(0, torch.tensor([2]), float(
        "nan")))
    with pytest.raises(NonFiniteError, match="critic_loss"):
        learner.update(bad)
    assert all(torch.equal(a, b) for a, b in zip(before, params_of(learner), strict=True))
    learner.check_finite_parameters()  # nothing to report
    learner.update(batch)  # and it recovers on good data


def test_check_finite_parameters_names_the_parameter():
    learner = Learner(config("e2m2"), DIMS, seed=14)
    with torch.no_grad():
        learner.critic_targets.weights[1][0, 0, 0] = float("inf")
    with pytest.raises(NonFiniteError, match=r"critic_targets\.weights\.1"):
        learner.check_finite_parameters()
