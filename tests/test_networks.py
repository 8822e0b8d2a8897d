"""Networks: batched ops against naive loops (per run), routing, parameter counting and
matching, init, and a fleet's run k against the same seed alone."""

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


def drawn(module: nn.Module, *seeds: int) -> nn.Module:
    """``module`` with run k drawn under ``torch.manual_seed(seeds[k])``."""
    for run, seed in enumerate(seeds):
        torch.manual_seed(seed)
        module.reset_run_(run)
    return module


def inputs(dims: Dims, batch: int = 6, seed: int = 0, runs: int = 1):
    """``obs [runs, B, A, O]``, ``w [runs, B, d]`` (run k drawn from seed ``seed + k``)."""
    obs, w = [], []
    for run in range(runs):
        g = torch.Generator().manual_seed(seed + run)
        obs.append(torch.randn(batch, dims.n_agents, dims.obs_dim, generator=g))
        raw = torch.rand(batch, dims.n_objectives, generator=g)
        w.append(raw / raw.sum(1, keepdim=True))
    return torch.stack(obs), torch.stack(w)


def critic_inputs(dims: Dims, batch: int = 6, seed: int = 0, runs: int = 1):
    """``state [runs, B, S]``, ``actions [runs, B, A, act]``, ``w [runs, B, d]``."""
    g = torch.Generator().manual_seed(seed)
    state = torch.randn(runs, batch, dims.state_dim, generator=g)
    actions = torch.rand(runs, batch, dims.n_agents, dims.action_dim, generator=g) * 2 - 1
    _, w = inputs(dims, batch, seed, runs)
    return state, actions, w


def test_dims_validation_and_joint_action():
    assert DIMS.joint_action_dim == 6
    with pytest.raises(ValueError, match="obs_dim"):
        Dims(2, 0, 4, 2, 2)


def test_trunk_is_a_relu_mlp_of_nn_linear_layers():
    trunk = drawn(Trunk(1, 4, (8, 3)), 0)
    torch.manual_seed(0)
    lin = [nn.Linear(4, 8), nn.Linear(8, 3)]  # drawn exactly as the trunk's layers
    for layer, ref in zip(trunk.layers, lin, strict=True):
        assert layer.weight.shape == (1, *ref.weight.shape)
        assert torch.equal(layer.weight[0], ref.weight) and torch.equal(layer.bias[0], ref.bias)
    x = torch.randn(5, 4)
    expected = torch.relu(lin[1](torch.relu(lin[0](x))))
    torch.testing.assert_close(trunk(x.unsqueeze(0))[0], expected)
    assert trunk.out_dim == 3


def naive_trunk(trunk: Trunk, run: int, x):
    """Run ``run``'s trunk as plain ``F.linear`` + ReLU on ``x [n, in]``."""
    for layer in trunk.layers:
        x = torch.relu(nn.functional.linear(x, layer.weight[run], layer.bias[run]))
    return x


def naive_multi_head(actor: MultiHeadActor, obs, w):
    """Per run, per agent: ``tanh(head_i(trunk(o_i, w)))``."""
    runs = []
    for r in range(obs.shape[0]):
        outs = []
        for i in range(obs.shape[2]):
            h = naive_trunk(actor.trunk, r, torch.cat([obs[r, :, i], w[r]], dim=1))
            outs.append(torch.tanh(h @ actor.head.weight[r, i] + actor.head.bias[r, i]))
        runs.append(torch.stack(outs, dim=1))
    return torch.stack(runs)


def naive_experts(actor: ExpertActor, obs, w):
    """Per run, per agent, per expert, a plain loop of eqs. 1 and 2."""
    run_actions, run_alphas = [], []
    for r in range(obs.shape[0]):
        actions, alphas = [], []
        for i in range(obs.shape[2]):
            h = naive_trunk(actor.trunk, r, torch.cat([obs[r, :, i], w[r]], dim=1))
            alpha = torch.softmax(w[r] @ actor.router.weight[r, i] + actor.router.bias[r, i],
                                  dim=1)
            a = 0
            for m in range(actor.num_experts):
                x = h
                n_layers = len(actor.expert_layers)
                for k, layer in enumerate(actor.expert_layers):
                    x = x @ layer.weight[r, i, m] + layer.bias[r, i, m]
                    x = torch.tanh(x) if k == n_layers - 1 else torch.relu(x)
                a = a + alpha[:, m:m + 1] * x
            actions.append(a)
            alphas.append(alpha)
        run_actions.append(torch.stack(actions, dim=1))
        run_alphas.append(torch.stack(alphas, dim=1))
    return torch.stack(run_actions), torch.stack(run_alphas)


@pytest.mark.parametrize("runs", [1, 2])
def test_batched_multi_head_actor_equals_per_agent_loop(runs):
    actor = drawn(MultiHeadActor(DIMS, (16, 8), runs=runs), *range(1, runs + 1))
    obs, w = inputs(DIMS, runs=runs)
    out = actor(obs, w)
    assert out.shape == (runs, 6, 3, 2)
    torch.testing.assert_close(out, naive_multi_head(actor, obs, w))
    assert out.abs().max() <= 1


@pytest.mark.parametrize("runs", [1, 2])
@pytest.mark.parametrize("expert_hidden", [(), (4,), (4, 3)])
def test_batched_expert_actor_equals_per_agent_per_expert_loop(expert_hidden, runs):
    actor = drawn(ExpertActor(DIMS, (16, 8), num_experts=3, expert_hidden_sizes=expert_hidden,
                              runs=runs), *range(2, runs + 2))
    obs, w = inputs(DIMS, runs=runs)
    actions, alpha = actor.forward_with_routing(obs, w)
    naive_actions, naive_alpha = naive_experts(actor, obs, w)
    assert actions.shape == (runs, 6, 3, 2) and alpha.shape == (runs, 6, 3, 3)
    torch.testing.assert_close(actions, naive_actions)
    torch.testing.assert_close(alpha, naive_alpha)
    torch.testing.assert_close(actor(obs, w), actions)
    # gradients flow identically too
    g1 = torch.autograd.grad(actions.square().sum(), list(actor.parameters()))
    g2 = torch.autograd.grad(naive_actions.square().sum(), list(actor.parameters()))
    for a, b in zip(g1, g2, strict=True):
        torch.testing.assert_close(a, b)


def test_router_sees_only_the_preference():
    actor = drawn(ExpertActor(DIMS, (16,), num_experts=4), 3)
    obs, w = inputs(DIMS, seed=0)
    other_obs, _ = inputs(DIMS, seed=1)
    _, alpha = actor.forward_with_routing(obs, w)
    _, alpha_other = actor.forward_with_routing(other_obs * 10, w)
    assert torch.equal(alpha, alpha_other)
    torch.testing.assert_close(alpha, actor.route(w))
    torch.testing.assert_close(alpha.sum(-1), torch.ones(1, 6, 3))
    obs.requires_grad_(True)
    _, alpha = actor.forward_with_routing(obs, w)
    (grad,) = torch.autograd.grad(alpha.sum(), obs, allow_unused=True)
    assert grad is None  # no path from the observation to the router
    # but the router does depend on w
    assert not torch.allclose(actor.route(w), actor.route(w.flip(-1)))


def test_one_expert_e2m2_equals_multi_head_actor_with_same_weights():
    multi = drawn(MultiHeadActor(DIMS, (16, 8)), 4)
    expert = ExpertActor(DIMS, (16, 8), num_experts=1)
    with torch.no_grad():
        expert.trunk.load_state_dict(multi.trunk.state_dict())
        expert.expert_layers[0].weight.copy_(multi.head.weight.unsqueeze(2))  # [1, A, 1, H, act]
        expert.expert_layers[0].bias.copy_(multi.head.bias.unsqueeze(2))
    obs, w = inputs(DIMS)
    torch.testing.assert_close(expert(obs, w), multi(obs, w), rtol=0, atol=1e-7)
    assert torch.equal(expert.route(w), torch.ones(1, 6, 3, 1))


def naive_critic_mlps(critics: VectorCritics, run: int) -> list[nn.Sequential]:
    """Separate nn.Linear MLPs holding copies of run ``run``'s batched critics' weights."""
    mlps = []
    for j in range(critics.n_critics):
        layers: list[nn.Module] = []
        for k, layer in enumerate(critics.layers):
            weight, bias = layer.weight[run, j], layer.bias[run, j]  # [in, out], [out]
            lin = nn.Linear(weight.shape[0], weight.shape[1])
            with torch.no_grad():
                lin.weight.copy_(weight.T)
                lin.bias.copy_(bias)
            layers.append(lin)
            if k < len(critics.layers) - 1:
                layers.append(nn.ReLU())
        mlps.append(nn.Sequential(*layers))
    return mlps


@pytest.mark.parametrize("runs", [1, 2])
def test_batched_critics_equal_separate_linear_mlps(runs):
    critics = drawn(VectorCritics(DIMS, (12, 10), n_critics=2, runs=runs), *range(5, runs + 5))
    state, actions, w = critic_inputs(DIMS, runs=runs)
    q = critics(state, actions, w)
    assert q.shape == (runs, 2, 6, 2)
    for r in range(runs):
        x = torch.cat([state[r], w[r], actions[r].reshape(6, -1)], dim=1)
        for j, mlp in enumerate(naive_critic_mlps(critics, r)):
            torch.testing.assert_close(q[r, j], mlp(x))
    # independently initialised, not copies of each other
    assert not torch.equal(critics.layers[0].weight[0, 0], critics.layers[0].weight[0, 1])


@pytest.mark.parametrize("runs", [1, 2])
def test_first_critic_scores_many_joint_actions_without_critic_gradients(runs):
    critics = drawn(VectorCritics(DIMS, (12, 10), n_critics=2, runs=runs), *range(6, runs + 6))
    g = torch.Generator().manual_seed(1)
    state = torch.randn(runs, 6, DIMS.state_dim, generator=g)
    _, w = inputs(DIMS, runs=runs)
    variants = torch.rand(runs, 4, 6, DIMS.joint_action_dim, generator=g).requires_grad_(True)
    q1 = critics.first_critic(state, w, variants)
    assert q1.shape == (runs, 4, 6, 2)
    for k in range(4):
        torch.testing.assert_close(q1[:, k], critics(state, variants[:, k], w)[:, 0])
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
    # a fleet holds one copy per run
    assert count_parameters(ExpertActor(SMALL, (5,), 3, runs=3)) == 3 * 120
    assert count_parameters(VectorCritics(SMALL, (6,), 2, runs=3)) == 3 * 160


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
    # a fleet's info is per run
    fleet, info = build_actor(AlgorithmConfig(method="moma-td3"), ant, runs=2)
    assert fleet.runs == 2 and info["actor_parameters"] == 79_574
    assert count_parameters(fleet) == 2 * 79_574


def test_batched_layers_are_initialised_like_nn_linear():
    critics = VectorCritics(Dims(2, 4, 250, 3, 2), (256, 256), n_critics=2)
    actor = ExpertActor(Dims(2, 4, 5, 3, 2), (256,), num_experts=64)
    # built with zero parameters; reset_run_ draws them
    assert all(not p.any() for p in [*critics.parameters(), *actor.parameters()])
    torch.manual_seed(7)
    critics.reset_run_(0)
    actor.reset_run_(0)
    cases = [(critics.layers[1].weight[0], critics.layers[1].bias[0], 256),  # [2, 256, 256]
             (critics.layers[0].weight[0], critics.layers[0].bias[0], 250 + 2 + 6),
             (actor.expert_layers[0].weight[0], actor.expert_layers[0].bias[0], 256)]
    for weight, bias, fan_in in cases:  # the last weight is [2, 64, 256, 3]
        bound = 1 / math.sqrt(fan_in)
        assert weight.abs().max() <= bound and bias.abs().max() <= bound
        # U(-b, b) has std b / sqrt(3); tens of thousands of draws pin it to ~1%
        assert weight.std().item() == pytest.approx(bound / math.sqrt(3), rel=0.03)
        assert abs(weight.mean().item()) < 0.02 * bound
    reference = nn.Linear(256, 256).weight
    assert reference.std().item() == pytest.approx(critics.layers[1].weight[0].std().item(),
                                                   rel=0.03)


FLEET_MODULES = {
    "multi_head": lambda runs: MultiHeadActor(DIMS, (16, 8), runs=runs),
    "experts": lambda runs: ExpertActor(DIMS, (16, 8), num_experts=3, runs=runs),
    "deep_experts": lambda runs: ExpertActor(DIMS, (16,), num_experts=3,
                                             expert_hidden_sizes=(4,), runs=runs),
    "critics": lambda runs: VectorCritics(DIMS, (12, 10), n_critics=2, runs=runs),
}


def module_outputs(module: nn.Module, seed: int, runs: int) -> list[torch.Tensor]:
    """Every output of ``module`` on inputs whose run k is drawn from ``seed + k``."""
    if isinstance(module, VectorCritics):
        # per-run inputs: run k's rows are the same however many runs surround it
        rows = [critic_inputs(DIMS, seed=seed + k) for k in range(runs)]
        state, actions, w = (torch.cat(parts) for parts in zip(*rows, strict=True))
        variants = torch.cat([torch.rand(1, 4, 6, DIMS.joint_action_dim,
                                         generator=torch.Generator().manual_seed(seed + k))
                              for k in range(runs)])
        return [module(state, actions, w), module.first_critic(state, w, variants)]
    obs, w = inputs(DIMS, seed=seed, runs=runs)
    if isinstance(module, ExpertActor):
        return list(module.forward_with_routing(obs, w))
    return [module(obs, w)]


@pytest.mark.parametrize("kind", sorted(FLEET_MODULES))
def test_fleet_run_k_is_the_same_seed_alone(kind):
    seeds = (21, 5, 13)
    fleet = drawn(FLEET_MODULES[kind](3), *seeds)
    fleet_out = module_outputs(fleet, 100, 3)
    for k, seed in enumerate(seeds):
        alone = drawn(FLEET_MODULES[kind](1), seed)
        fleet_params, alone_params = dict(fleet.named_parameters()), dict(alone.named_parameters())
        assert fleet_params.keys() == alone_params.keys()
        for name, value in alone_params.items():
            assert value.shape[0] == 1 and fleet_params[name].shape[0] == 3
            assert torch.equal(fleet_params[name][k], value[0]), (kind, k, name)
        # run k's inputs alone are inputs(seed=100 + k) with one run
        alone_out = module_outputs(alone, 100 + k, 1)
        for got, expected in zip(fleet_out, alone_out, strict=True):
            torch.testing.assert_close(got[k], expected[0], rtol=0, atol=1e-6)
    # and the runs really differ from each other
    first = dict(fleet.named_parameters())
    assert all(not torch.equal(p[0], p[1]) for p in first.values())
