"""Networks of MOMA-AC and E2M2: shared trunk, multi-head actor, expert actor, vector critics.

Conventions (MOMA-AC, arXiv 2511.18181; the E2M2 paper §2.3 and §4):

- every agent's observation is zero-padded to one length ``obs_dim``; every agent's action to
  ``action_dim`` and bounded in [-1, 1] by tanh;
- the preference ``w`` (one point on the simplex, ``n_objectives`` numbers) conditions the trunk,
  the router and the critics;
- agents are stacked into the batch **agent-major** inside the actors (row ``i * B + b`` is
  agent ``i`` of sample ``b``) so that the per-agent heads / experts are one ``bmm`` over a
  contiguous ``[A, B, H]`` tensor; the public ``forward`` returns ``[B, A, act]``.

Every layer, batched or not, is initialised like ``nn.Linear`` (weight and bias
``U(-1/sqrt(fan_in), 1/sqrt(fan_in))``, which is what kaiming-uniform with ``a=sqrt(5)``
gives), so the batched heads, experts and critics are distributed exactly like separate
``nn.Linear`` modules.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import torch
from torch import Tensor, nn

from e2m2.envs.dims import Dims  # noqa: F401 - re-exported: networks see the task's sizes

if TYPE_CHECKING:
    from e2m2.config import AlgorithmConfig


# --- initialisation and batched linear layers -------------------------------------------------
def linear_init_(weight: Tensor, bias: Tensor, fan_in: int) -> None:
    """``nn.Linear.reset_parameters`` for any weight layout (also ``[n, in, out]`` stacks).

    ``kaiming_uniform_(a=sqrt(5))`` has bound ``gain * sqrt(3 / fan_in)`` with
    ``gain = sqrt(2 / (1 + 5))``, i.e. ``1 / sqrt(fan_in)``; the bias uses the same bound.
    ``fan_in`` is passed explicitly because torch's fan computation on a 3-D or 4-D tensor
    would treat the stack dimensions as a convolution's receptive field.
    """
    bound = 1.0 / math.sqrt(fan_in) if fan_in > 0 else 0.0
    with torch.no_grad():
        weight.uniform_(-bound, bound)
        bias.uniform_(-bound, bound)


def _batched_linear(stack: tuple[int, ...], fan_in: int, fan_out: int
                    ) -> tuple[nn.Parameter, nn.Parameter]:
    """A stack of independent linear layers: weight ``[*stack, in, out]``, bias ``[*stack, out]``.

    The weight is stored input-major (``x @ W``) so that ``torch.baddbmm`` uses it directly.
    """
    weight = nn.Parameter(torch.empty(*stack, fan_in, fan_out))
    bias = nn.Parameter(torch.empty(*stack, fan_out))
    linear_init_(weight, bias, fan_in)
    return weight, bias


# --- shared trunk -------------------------------------------------------------------------
class Trunk(nn.Module):
    """Shared feature extractor ``h_i = trunk(o_i, w)``: an MLP with ReLU after every layer.

    All agents share it (MOMA-AC's "shared trunk"); they arrive stacked into the batch as
    ``[B * A, O + d]`` rows.
    """

    def __init__(self, in_dim: int, hidden_sizes: tuple[int, ...]):
        super().__init__()
        if len(hidden_sizes) < 1:
            raise ValueError("Trunk needs at least one hidden layer")
        layers: list[nn.Module] = []
        for width in hidden_sizes:
            # in place: Linear's backward does not need its output, ReLU's needs only its own
            layers += [nn.Linear(in_dim, width), nn.ReLU(inplace=True)]
            in_dim = width
        self.net = nn.Sequential(*layers)
        self.out_dim = in_dim

    def forward(self, x: Tensor) -> Tensor:
        return self.net(x)


class _TrunkActor(nn.Module):
    """Common part of both actors: preference-conditioned trunk features per agent."""

    def __init__(self, dims: Dims, hidden_sizes: tuple[int, ...]):
        super().__init__()
        self.dims = dims
        self.hidden_sizes = tuple(hidden_sizes)
        self.trunk = Trunk(dims.obs_dim + dims.n_objectives, self.hidden_sizes)

    def features(self, obs: Tensor, w: Tensor) -> Tensor:
        """``h [A, B, H]`` from ``obs [B, A, O]`` and ``w [B, d]``, all agents in one pass."""
        batch, n_agents, _ = obs.shape
        # agent-major rows: the heads then read one contiguous [B, H] block per agent
        x = torch.cat((obs.transpose(0, 1), w.unsqueeze(0).expand(n_agents, batch, -1)), dim=-1)
        h = self.trunk(x.reshape(n_agents * batch, -1))
        return h.view(n_agents, batch, -1)


# --- MOMA-AC actor ------------------------------------------------------------------------
class MultiHeadActor(_TrunkActor):
    """MOMA-AC's actor: ``a_i = tanh(head_i(trunk(o_i, w)))``, one linear head per agent.

    The A heads are one batched matmul over weights ``[A, H, act]``.
    """

    def __init__(self, dims: Dims, hidden_sizes: tuple[int, ...]):
        super().__init__(dims, hidden_sizes)
        self.head_weight, self.head_bias = _batched_linear(
            (dims.n_agents,), self.trunk.out_dim, dims.action_dim)

    def forward(self, obs: Tensor, w: Tensor) -> Tensor:
        """Actions ``[B, A, act]`` in [-1, 1] from ``obs [B, A, O]`` and ``w [B, d]``."""
        h = self.features(obs, w)
        out = torch.baddbmm(self.head_bias.unsqueeze(1), h, self.head_weight)  # [A, B, act]
        return torch.tanh(out).transpose(0, 1)


# --- E2M2 actor ---------------------------------------------------------------------------
class ExpertActor(_TrunkActor):
    """E2M2's actor (paper §4.1): per agent M experts blended by a preference-only router.

    - experts ``E_im(h_i) = tanh(MLP_im(h_i))`` (one linear layer by default, the paper's and
      the prototype's; ``expert_hidden_sizes`` adds ReLU layers inside each expert);
    - router ``alpha_i = softmax(W_i w + b_i)``, eq. 1: it sees only w, never the observation;
    - action ``a_i = sum_m alpha_im E_im(h_i)``, eq. 2.

    All agents' experts are one batched op: weights ``[A, M, in, out]`` per expert layer.
    """

    def __init__(self, dims: Dims, hidden_sizes: tuple[int, ...], num_experts: int,
                 expert_hidden_sizes: tuple[int, ...] = ()):
        super().__init__(dims, hidden_sizes)
        if num_experts < 1:
            raise ValueError(f"num_experts={num_experts!r} is not allowed: an integer >= 1")
        self.num_experts = num_experts
        self.expert_hidden_sizes = tuple(expert_hidden_sizes)
        widths = (self.trunk.out_dim, *self.expert_hidden_sizes, dims.action_dim)
        self.expert_weights = nn.ParameterList()
        self.expert_biases = nn.ParameterList()
        for fan_in, fan_out in zip(widths[:-1], widths[1:], strict=True):
            weight, bias = _batched_linear((dims.n_agents, num_experts), fan_in, fan_out)
            self.expert_weights.append(weight)
            self.expert_biases.append(bias)
        # router: one Linear(d, M) per agent, stored [A, d, M]
        self.router_weight, self.router_bias = _batched_linear(
            (dims.n_agents,), dims.n_objectives, num_experts)

    def route(self, w: Tensor) -> Tensor:
        """Router output ``alpha [B, A, M]`` (eq. 1), all agents in one matmul."""
        n_agents, d, m = self.router_weight.shape
        weight = self.router_weight.permute(1, 0, 2).reshape(d, n_agents * m)
        logits = torch.addmm(self.router_bias.reshape(-1), w, weight)
        return torch.softmax(logits.view(-1, n_agents, m), dim=-1)

    def experts(self, h: Tensor) -> Tensor:
        """Every expert's candidate action ``E [A, B, M, act]`` from features ``h [A, B, H]``."""
        n_agents, batch, _ = h.shape
        m = self.num_experts
        w0, b0 = self.expert_weights[0], self.expert_biases[0]
        # the first layer reads the same h for all M experts of an agent: one bmm with the
        # experts side by side ([A, H, M * out]) instead of M separate ones
        out0 = w0.shape[-1]
        x = torch.baddbmm(b0.reshape(n_agents, 1, m * out0), h,
                          w0.permute(0, 2, 1, 3).reshape(n_agents, -1, m * out0))
        if len(self.expert_weights) == 1:
            return torch.tanh(x).view(n_agents, batch, m, out0)
        # deeper experts: each (agent, expert) pair is its own matrix chain, [A * M, B, .]
        x = torch.relu(x).view(n_agents, batch, m, out0).transpose(1, 2).reshape(
            n_agents * m, batch, out0)
        last = len(self.expert_weights) - 1
        for k in range(1, last + 1):
            weight, bias = self.expert_weights[k], self.expert_biases[k]
            x = torch.baddbmm(bias.reshape(n_agents * m, 1, -1), x,
                              weight.reshape(n_agents * m, *weight.shape[-2:]))
            x = torch.tanh(x) if k == last else torch.relu(x)
        return x.view(n_agents, m, batch, -1).transpose(1, 2)

    def forward_with_routing(self, obs: Tensor, w: Tensor) -> tuple[Tensor, Tensor]:
        """``(actions [B, A, act], alpha [B, A, M])`` (eqs. 1 and 2)."""
        alpha = self.route(w)
        candidates = self.experts(self.features(obs, w))  # [A, B, M, act]
        mixed = (alpha.transpose(0, 1).unsqueeze(-1) * candidates).sum(dim=2)  # [A, B, act]
        return mixed.transpose(0, 1), alpha

    def forward(self, obs: Tensor, w: Tensor) -> Tensor:
        """Actions ``[B, A, act]``: the router-weighted sum of the experts' tanh outputs."""
        return self.forward_with_routing(obs, w)[0]


# --- critics ------------------------------------------------------------------------------
class VectorCritics(nn.Module):
    """``n_critics`` independent vector critics ``Q_j(s, a, w) in R^d`` evaluated together.

    Each critic is an MLP (ReLU) on ``[state, w, joint action]`` (the concatenation order is
    internal; putting the action last lets :meth:`first_critic` compute the (state, w) part
    once). Layer ``k`` of all critics is one ``torch.baddbmm`` over weights
    ``[n_critics, in, out]``; the critics share nothing but the input.
    """

    def __init__(self, dims: Dims, hidden_sizes: tuple[int, ...], n_critics: int):
        super().__init__()
        if n_critics < 1:
            raise ValueError(f"n_critics={n_critics!r} is not allowed: an integer >= 1")
        if len(hidden_sizes) < 1:
            raise ValueError("VectorCritics needs at least one hidden layer")
        self.dims = dims
        self.n_critics = n_critics
        self.hidden_sizes = tuple(hidden_sizes)
        self.context_dim = dims.state_dim + dims.n_objectives
        self.in_dim = self.context_dim + dims.joint_action_dim
        widths = (self.in_dim, *self.hidden_sizes, dims.n_objectives)
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(widths[:-1], widths[1:], strict=True):
            weight, bias = _batched_linear((n_critics,), fan_in, fan_out)
            self.weights.append(weight)
            self.biases.append(bias)

    def forward(self, state: Tensor, actions: Tensor, w: Tensor) -> Tensor:
        """``Q [n_critics, B, d]`` for ``state [B, S]``, ``actions [B, A*act]`` (or
        ``[B, A, act]``) and ``w [B, d]``."""
        batch = state.shape[0]
        x = torch.cat((state, w, actions.reshape(batch, -1)), dim=-1)
        x = x.unsqueeze(0).expand(self.n_critics, batch, self.in_dim)
        last = len(self.weights) - 1
        for k, (weight, bias) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = torch.baddbmm(bias.unsqueeze(1), x, weight)
            if k < last:
                x = x.relu_()
        return x

    def first_critic(self, state: Tensor, w: Tensor, actions: Tensor,
                     detach_weights: bool = True) -> Tensor:
        """``Q_1 [K, B, d]`` for K joint actions ``actions [K, B, A*act]`` sharing (s, w).

        Used by the actor update (K = A modified joint actions): the (state, w) part of the
        first layer is computed once for the B samples, not K times. With
        ``detach_weights`` the critic's parameters get no gradient (the actor step must not
        touch them) and autograd skips their weight-gradient matmuls.
        """
        weights = [wt[0] for wt in self.weights]
        biases = [b[0] for b in self.biases]
        if detach_weights:
            weights = [wt.detach() for wt in weights]
            biases = [b.detach() for b in biases]
        k_variants, batch, _ = actions.shape
        w0 = weights[0]
        context = torch.addmm(biases[0], torch.cat((state, w), dim=-1), w0[:self.context_dim])
        x = (actions.reshape(k_variants * batch, -1) @ w0[self.context_dim:]).view(
            k_variants, batch, -1) + context
        x = x.relu_().reshape(k_variants * batch, -1)
        last = len(weights) - 1
        for k in range(1, last + 1):
            x = torch.addmm(biases[k], x, weights[k])
            if k < last:
                x = x.relu_()
        return x.view(k_variants, batch, -1)


# --- parameter counting and matching ---------------------------------------------------------
def count_parameters(module: nn.Module) -> int:
    """Number of scalar parameters of ``module``."""
    return sum(p.numel() for p in module.parameters())


def _mlp_parameters(widths: tuple[int, ...]) -> int:
    return sum(i * o + o for i, o in zip(widths[:-1], widths[1:], strict=True))


def multi_head_actor_parameters(dims: Dims, hidden_sizes: tuple[int, ...]) -> int:
    """Closed-form parameter count of :class:`MultiHeadActor`."""
    trunk = _mlp_parameters((dims.obs_dim + dims.n_objectives, *hidden_sizes))
    return trunk + dims.n_agents * _mlp_parameters((hidden_sizes[-1], dims.action_dim))


def expert_actor_parameters(dims: Dims, hidden_sizes: tuple[int, ...], num_experts: int,
                            expert_hidden_sizes: tuple[int, ...] = ()) -> int:
    """Closed-form parameter count of :class:`ExpertActor`."""
    trunk = _mlp_parameters((dims.obs_dim + dims.n_objectives, *hidden_sizes))
    expert = _mlp_parameters((hidden_sizes[-1], *expert_hidden_sizes, dims.action_dim))
    router = _mlp_parameters((dims.n_objectives, num_experts))
    return trunk + dims.n_agents * (num_experts * expert + router)


def matched_trunk_width(dims: Dims, e2m2_hidden_sizes: tuple[int, ...], num_experts: int,
                        expert_hidden_sizes: tuple[int, ...] = ()) -> int:
    """Uniform trunk width W of the parameter-matched MOMA-AC actor (paper §5.1).

    The baseline keeps E2M2's number of trunk layers, all of width W; W is the width whose
    :class:`MultiHeadActor` parameter count is closest to the :class:`ExpertActor`'s (ties go
    to the smaller width). The count grows monotonically with W, so we walk up until it
    passes the target and compare the two neighbours.
    """
    target = expert_actor_parameters(dims, e2m2_hidden_sizes, num_experts, expert_hidden_sizes)
    depth = len(e2m2_hidden_sizes)

    def count(width: int) -> int:
        return multi_head_actor_parameters(dims, (width,) * depth)

    width = 1
    while count(width) < target:
        width += 1
    if width > 1 and target - count(width - 1) <= count(width) - target:
        return width - 1
    return width


def _expert_actor(cfg: AlgorithmConfig, dims: Dims) -> tuple[nn.Module, int | None]:
    """E2M2: :class:`ExpertActor` with ``cfg.hidden_sizes`` (never widened)."""
    return ExpertActor(dims, tuple(cfg.hidden_sizes), cfg.num_experts,
                       cfg.expert_hidden_sizes), None


def _multi_head_actor(cfg: AlgorithmConfig, dims: Dims) -> tuple[nn.Module, int | None]:
    """MOMA-AC: :class:`MultiHeadActor`, with ``param_match`` every trunk layer widened to
    :func:`matched_trunk_width` (the paper's parameter-matched baseline)."""
    if not cfg.param_match:
        return MultiHeadActor(dims, tuple(cfg.hidden_sizes)), None
    width = matched_trunk_width(dims, cfg.hidden_sizes, cfg.num_experts, cfg.expert_hidden_sizes)
    return MultiHeadActor(dims, (width,) * len(cfg.hidden_sizes)), width


ACTOR_BUILDERS = {"experts": _expert_actor, "multi_head": _multi_head_actor}
"""Actor kind (:attr:`e2m2.methods.MethodSpec.actor`) -> ``builder(cfg, dims)`` returning
``(actor, matched_width or None)``. A new actor kind is one entry here."""


def build_actor(cfg: AlgorithmConfig, dims: Dims) -> tuple[nn.Module, dict[str, Any]]:
    """The actor of ``cfg.method`` (by its registry entry's actor kind) and its size.

    Returns ``(actor, info)`` with ``info`` = ``actor_parameters``, ``e2m2_actor_parameters``
    (E2M2's count for the same config, the matching target), ``matched_width`` (the width
    used, or None when the actor was not widened) and ``actor_hidden_sizes``.
    """
    e2m2_count = expert_actor_parameters(dims, cfg.hidden_sizes, cfg.num_experts,
                                         cfg.expert_hidden_sizes)
    actor, matched = ACTOR_BUILDERS[cfg.spec.actor](cfg, dims)
    hidden = tuple(cfg.hidden_sizes) if matched is None else (matched,) * len(cfg.hidden_sizes)
    info = {"actor_parameters": count_parameters(actor), "e2m2_actor_parameters": e2m2_count,
            "matched_width": matched, "actor_hidden_sizes": hidden}
    return actor, info
