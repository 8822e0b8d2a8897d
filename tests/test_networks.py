"""Networks: batched ops against naive loops, routing, parameter counting and matching, init."""

import math

import pytest
import torch
from torch import nn

from e2m2.config import AlgorithmConfig
from e2m2.learn.networks import (
    Dims,
    ExpertActor,
    MultiHeadActor,
    Trunk,
    VectorCritics,
    build_actor,
    count_parameters,
    expert_actor_parameters,
    matched_trunk_width,
    multi_head_actor_parameters,
)

torch.set_num_threads(1)

DIMS = Dims(n_agents=3, obs_dim=5, state_dim=7, action_dim=2, n_objectives=2)
SMALL = Dims(n_agents=2, obs_dim=3, state_dim=4, action_dim=2, n_objectives=2)


def inputs(dims: Dims, batch: int = 6, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(batch, dims.n_agents, dims.obs_dim, generator=g)
    w = torch.rand(batch, dims.n_objectives, generator=g)
    return obs, w / w.sum(1, keepdim=True)


def test_dims_validation_and_joint_action():
    assert DIMS.joint_action_dim == 6
    with pytest.raises(ValueError, match="obs_dim"):
        Dims(2, 0, 4, 2, 2)


def test_trunk_is_a_relu_mlp():
    torch.manual_seed(0)
    trunk = Trunk(4, (8, 3))
    x = torch.randn(5, 4)
    lin = [m for m in trunk.modules() if isinstance(m, nn.Linear)]
    expected = torch.relu(lin[1](torch.relu(lin[0](x))))
    torch.testing.assert_close(trunk(x), expected)
    assert trunk.out_dim == 3


def naive_multi_head(actor: MultiHeadActor, obs, w):
    outs = []
    for i in range(obs.shape[1]):
        h = actor.trunk(torch.cat([obs[:, i], w], dim=1))
        outs.append(torch.tanh(h @ actor.head_weight[i] + actor.head_bias[i]))
    return torch.stack(outs, dim=1)


def naive_experts(actor: ExpertActor, obs, w):
    """Per agent, per expert, a plain loop of eqs. 1 and 2."""
    actions, alphas = [], []
    for i in range(obs.shape[1]):
        h = actor.trunk(torch.cat([obs[:, i], w], dim=1))
        alpha = torch.softmax(w @ actor.router_weight[i] + actor.router_bias[i], dim=1)
        a = 0
        for m in range(actor.num_experts):
            x = h
            n_layers = len(actor.expert_weights)
            for k in range(n_layers):
                x = x @ actor.expert_weights[k][i, m] + actor.expert_biases[k][i, m]
                x = torch.tanh(x) if k == n_layers - 1 else torch.relu(x)
            a = a + alpha[:, m:m + 1] * x
        actions.append(a)
        alphas.append(alpha)
    return torch.stack(actions, dim=1), torch.stack(alphas, dim=1)


def test_batched_multi_head_actor_equals_per_agent_loop():
    torch.manual_seed(1)
    actor = MultiHeadActor(DIMS, (16, 8))
    obs, w = inputs(DIMS)
    out = actor(obs, w)
    assert out.shape == (6, 3, 2)
    torch.testing.assert_close(out, naive_multi_head(actor, obs, w))
    assert out.abs().max() <= 1


@pytest.mark.parametrize("expert_hidden", [(), (4,), (4, 3)])
def test_batched_expert_actor_equals_per_agent_per_expert_loop(expert_hidden):
    torch.manual_seed(2)
    actor = ExpertActor(DIMS, (16, 8), num_experts=3, expert_hidden_sizes=expert_hidden)
    obs, w = inputs(DIMS)
    actions, alpha = actor.forward_with_routing(obs, w)
    naive_actions, naive_alpha = naive_experts(actor, obs, w)
    assert actions.shape == (6, 3, 2) and alpha.shape == (6, 3, 3)
    torch.testing.assert_close(actions, naive_actions)
    torch.testing.assert_close(alpha, naive_alpha)
    torch.testing.assert_close(actor(obs, w), actions)
    # gradients flow identically too
    g1 = torch.autograd.grad(actions.square().sum(), list(actor.parameters()))
    g2 = torch.autograd.grad(naive_actions.square().sum(), list(actor.parameters()))
    for a, b in zip(g1, g2, strict=True):
        torch.testing.assert_close(a, b)


def test_router_sees_only_the_preference():
    torch.manual_seed(3)
    actor = ExpertActor(DIMS, (16,), num_experts=4)
    obs, w = inputs(DIMS, seed=0)
    other_obs, _ = inputs(DIMS, seed=1)
    _, alpha = actor.forward_with_routing(obs, w)
    _, alpha_other = actor.forward_with_routing(other_obs * 10, w)
    assert torch.equal(alpha, alpha_other)
    torch.testing.assert_close(alpha, actor.route(w))
    torch.testing.assert_close(alpha.sum(-1), torch.ones(6, 3))
    obs.requires_grad_(True)
    _, alpha = actor.forward_with_routing(obs, w)
    (grad,) = torch.autograd.grad(alpha.sum(), obs, allow_unused=True)
    assert grad is None  # no path from the observation to the router
    # but the router does depend on w
    assert not torch.allclose(actor.route(w), actor.route(w.flip(1)))


def test_one_expert_e2m2_equals_multi_head_actor_with_same_weights():
    torch.manual_seed(4)
    multi = MultiHeadActor(DIMS, (16, 8))
    expert = ExpertActor(DIMS, (16, 8), num_experts=1)
    with torch.no_grad():
        expert.trunk.load_state_dict(multi.trunk.state_dict())
        expert.expert_weights[0].copy_(multi.head_weight.unsqueeze(1))
        expert.expert_biases[0].copy_(multi.head_bias.unsqueeze(1))
    obs, w = inputs(DIMS)
    torch.testing.assert_close(expert(obs, w), multi(obs, w), rtol=0, atol=1e-7)
    assert torch.equal(expert.route(w), torch.ones(6, 3, 1))


def naive_critic_mlps(critics: VectorCritics) -> list[nn.Sequential]:
    """Separate nn.Linear MLPs holding copies of each batched critic's weights."""
    mlps = []
    for j in range(critics.n_critics):
        layers: list[nn.Module] = []
        for k, (weight, bias) in enumerate(zip(critics.weights, critics.biases, strict=True)):
            lin = nn.Linear(weight.shape[1], weight.shape[2])
            with torch.no_grad():
                lin.weight.copy_(weight[j].T)
                lin.bias.copy_(bias[j])
            layers.append(lin)
            if k < len(critics.weights) - 1:
                layers.append(nn.ReLU())
        mlps.append(nn.Sequential(*layers))
    return mlps


def test_batched_critics_equal_separate_linear_mlps():
    torch.manual_seed(5)
    critics = VectorCritics(DIMS, (12, 10), n_critics=2)
    g = torch.Generator().manual_seed(0)
    state = torch.randn(6, DIMS.state_dim, generator=g)
    actions = torch.rand(6, DIMS.n_agents, DIMS.action_dim, generator=g) * 2 - 1
    _, w = inputs(DIMS)
    q = critics(state, actions, w)
    assert q.shape == (2, 6, 2)
    x = torch.cat([state, w, actions.reshape(6, -1)], dim=1)
    for j, mlp in enumerate(naive_critic_mlps(critics)):
        torch.testing.assert_close(q[j], mlp(x))
    # independently initialised, not copies of each other
    assert not torch.equal(critics.weights[0][0], critics.weights[0][1])


def test_first_critic_scores_many_joint_actions_without_critic_gradients():
    torch.manual_seed(6)
    critics = VectorCritics(DIMS, (12, 10), n_critics=2)
    g = torch.Generator().manual_seed(1)
    state = torch.randn(6, DIMS.state_dim, generator=g)
    _, w = inputs(DIMS)
    variants = torch.rand(4, 6, DIMS.joint_action_dim, generator=g).requires_grad_(True)
    q1 = critics.first_critic(state, w, variants)
    assert q1.shape == (4, 6, 2)
    for k in range(4):
        torch.testing.assert_close(q1[k], critics(state, variants[k], w)[0])
    q1.sum().backward()
    assert variants.grad is not None
    assert all(p.grad is None for p in critics.parameters())


def test_parameter_counts_by_hand():
    # SMALL: obs 3 + w 2 = 5 trunk inputs, 2 agents, 2 actions, 2 objectives
    # trunk (5,): 5*5+5 = 30; heads 2 * (5*2+2) = 24
    assert count_parameters(MultiHeadActor(SMALL, (5,))) == 54 == multi_head_actor_parameters(
        SMALL, (5,))
    # E2M2, M = 3: trunk 30 + experts 2*3*(5*2+2) = 72 + routers 2*(2*3+3) = 18
    assert count_parameters(ExpertActor(SMALL, (5,), 3)) == 120 == expert_actor_parameters(
        SMALL, (5,), 3)
    # with a hidden layer of 4 inside each expert: 2*3*((5*4+4)+(4*2+2)) = 204
    assert count_parameters(ExpertActor(SMALL, (5,), 3, (4,))) == 30 + 204 + 18
    # critics: in = 4 + 2 + 2*2 = 10; (10*6+6)+(6*2+2) = 80 per critic
    assert count_parameters(VectorCritics(SMALL, (6,), 2)) == 160


def test_matched_width_by_hand_and_is_the_argmin():
    # one layer: MultiHead(W) = 6W + 4W + 4 = 10W + 4; target 120 -> W=11: 114, W=12: 124
    assert matched_trunk_width(SMALL, (5,), 3) == 12
    # two layers (4, 4), M=2: E2M2 = 44 + 40 + 12 = 96; MultiHead(W, W) = W^2 + 11W + 4:
    # W=5 -> 84 (off by 12), W=6 -> 106 (off by 10)
    assert expert_actor_parameters(SMALL, (4, 4), 2) == 96
    assert multi_head_actor_parameters(SMALL, (6, 6)) == 106
    assert matched_trunk_width(SMALL, (4, 4), 2) == 6
    for dims, hidden, m, eh in [(SMALL, (5,), 3, ()), (DIMS, (16, 8), 4, (3,)),
                                (Dims(2, 19, 105, 4, 2), (256, 256), 4, ())]:
        target = expert_actor_parameters(dims, hidden, m, eh)
        brute = min(range(1, 600), key=lambda width: abs(
            multi_head_actor_parameters(dims, (width,) * len(hidden)) - target))
        assert matched_trunk_width(dims, hidden, m, eh) == brute


def test_build_actor_widens_only_matched_baselines():
    ant = Dims(2, 19, 105, 4, 2)
    e2m2, info = build_actor(AlgorithmConfig(method="e2m2"), ant)
    assert isinstance(e2m2, ExpertActor)
    assert info["actor_parameters"] == info["e2m2_actor_parameters"] == 79_672
    assert info["matched_width"] is None
    moma, info = build_actor(AlgorithmConfig(method="moma-td3"), ant)
    assert isinstance(moma, MultiHeadActor)
    # W^2 + 31W + 8 closest to 79,672: W = 267 gives 79,574
    assert info["matched_width"] == 267 and info["actor_hidden_sizes"] == (267, 267)
    assert info["actor_parameters"] == count_parameters(moma) == 79_574
    plain, info = build_actor(AlgorithmConfig(method="moma-ddpg", param_match=False), ant)
    assert info["actor_hidden_sizes"] == (256, 256) and info["matched_width"] is None
    assert count_parameters(plain) == 73_480


def test_batched_layers_are_initialised_like_nn_linear():
    torch.manual_seed(7)
    critics = VectorCritics(Dims(2, 4, 250, 3, 2), (256, 256), n_critics=2)
    actor = ExpertActor(Dims(2, 4, 5, 3, 2), (256,), num_experts=64)
    cases = [(critics.weights[1], critics.biases[1], 256),  # [2, 256, 256]
             (critics.weights[0], critics.biases[0], 250 + 2 + 6),
             (actor.expert_weights[0], actor.expert_biases[0], 256)]  # [2, 64, 256, 3]
    for weight, bias, fan_in in cases:
        bound = 1 / math.sqrt(fan_in)
        assert weight.abs().max() <= bound and bias.abs().max() <= bound
        # U(-b, b) has std b / sqrt(3); tens of thousands of draws pin it to ~1%
        assert weight.std().item() == pytest.approx(bound / math.sqrt(3), rel=0.03)
        assert abs(weight.mean().item()) < 0.02 * bound
    reference = nn.Linear(256, 256).weight
    assert reference.std().item() == pytest.approx(critics.weights[1].std().item(), rel=0.03)
