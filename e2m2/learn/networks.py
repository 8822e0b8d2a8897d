"""Networks of MOMA-AC and E2M2 for a fleet of runs: shared trunk, multi-head actor, expert
actor, vector critics, every parameter with a leading **run axis**.

Conventions (MOMA-AC, arXiv 2511.18181; the E2M2 paper §2.3 and §4):

- a fleet trains ``runs`` independent runs (seeds) of one method together: every parameter
  is ``[runs, ...]`` and every input ``[runs, B, ...]``, and run ``k``'s outputs depend only
  on run ``k``'s parameters and inputs (each layer is one batched matmul over the run axis,
  whose slices are independent matmuls). A single run is ``runs = 1``;
- every agent's observation is zero-padded to one length ``obs_dim``; every agent's action to
  ``action_dim`` and bounded in [-1, 1] by tanh;
- the preference ``w`` (one point on the simplex, ``n_objectives`` numbers) conditions the trunk,
  the router and the critics;
- agents are stacked agent-major inside the actors (``[runs, A, B, H]``) so that the
  per-agent heads / experts are one ``bmm`` over ``runs * A`` contiguous blocks; the public
  ``forward`` returns ``[runs, B, A, act]``.

Initialisation: :meth:`reset_run_` draws run ``k``'s parameters from the global torch RNG in
the order and layout of a single run's modules (trunk layers exactly like ``nn.Linear``, the
batched heads, experts and critics ``U(-1/sqrt(fan_in), 1/sqrt(fan_in))`` like separate
``nn.Linear`` modules), so run ``k`` of a fleet starts where the same seed alone starts.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import torch
from torch import Tensor, nn

from e2m2.envs.dims import Dims  # noqa: F401 - re-exported: networks see the task's sizes

if TYPE_CHECKING:
    from e2m2.config import AlgorithmConfig


# --- initialisation and stacked linear layers --------------------------------------------------
def linear_init_(weight: Tensor, bias: Tensor, fan_in: int) -> None:
    """``U(-1/sqrt(fan_in), 1/sqrt(fan_in))`` for weight and bias, any layout.

    That is ``nn.Linear``'s distribution (kaiming-uniform with ``a=sqrt(5)`` has bound
    ``sqrt(2 / 6) * sqrt(3 / fan_in) = 1 / sqrt(fan_in)``). ``fan_in`` is passed explicitly
    because torch's fan computation on a 3-D or 4-D tensor would treat the stack dimensions as
    a convolution's receptive field.
    """
    bound = 1.0 / math.sqrt(fan_in) if fan_in > 0 else 0.0
    with torch.no_grad():
        weight.uniform_(-bound, bound)
        bias.uniform_(-bound, bound)


class StackedLinear(nn.Module):
    """Independent linear layers ``y = x @ W + b``: bias ``[runs, *stack, out]``, weight
    ``[runs, *stack, in, out]`` (input-major, what ``torch.baddbmm`` takes), or with
    ``torch_linear`` ``[runs, *stack, out, in]`` like ``nn.Linear``, each run drawn exactly as
    ``nn.Linear(in, out)`` draws it. Other layers draw run ``k`` as :func:`linear_init_` on a
    fresh ``[*stack, in, out]`` tensor.
    """

    def __init__(self, runs: int, stack: tuple[int, ...], fan_in: int, fan_out: int,
                 torch_linear: bool = False):
        super().__init__()
        self.runs, self.stack = runs, tuple(stack)
        self.fan_in, self.fan_out, self.torch_linear = fan_in, fan_out, torch_linear
        shape = (fan_out, fan_in) if torch_linear else (fan_in, fan_out)
        self.weight = nn.Parameter(torch.zeros(runs, *stack, *shape))
        self.bias = nn.Parameter(torch.zeros(runs, *stack, fan_out))

    def reset_run_(self, run: int) -> None:
        """Draw run ``run``'s weight and bias from the global torch RNG."""
        with torch.no_grad():
            if self.torch_linear:
                reference = nn.Linear(self.fan_in, self.fan_out)  # draws weight, then bias
                self.weight[run].copy_(reference.weight)
                self.bias[run].copy_(reference.bias)
                return
            weight = torch.empty(*self.stack, self.fan_in, self.fan_out)
            bias = torch.empty(*self.stack, self.fan_out)
            linear_init_(weight, bias, self.fan_in)
            self.weight[run].copy_(weight)
            self.bias[run].copy_(bias)

    def input_major(self) -> Tensor:
        """The weight as ``[runs, *stack, in, out]`` (a view when stored ``[.., out, in]``)."""
        return self.weight.transpose(-1, -2) if self.torch_linear else self.weight

    def batched(self) -> tuple[Tensor, Tensor]:
        """``(W [runs * prod(stack), in, out], b [runs * prod(stack), 1, out])``: one matrix
        per (run, stack entry), the operands of ``torch.baddbmm``."""
        weight = self.weight.reshape(-1, self.fan_in, self.fan_out)
        return weight, self.bias.reshape(-1, 1, self.fan_out)


def stacked_addmm(bias: Tensor, x: Tensor, weight: Tensor) -> Tensor:
    """``x [runs, n, in] @ weight [runs, in, out] + bias [runs, out]`` -> ``[runs, n, out]``.

    One run is ``torch.addmm`` on its matrices, the kernel a single run has always used for
    these layers (the trunk, the router, the actor step's critic), so a fleet of one is that
    run bit for bit (a batched matmul rounds differently at small ``n`` and for transposed
    weights); several runs are one ``torch.baddbmm``, whose rounding may differ from each run
    alone in the last bit.
    """
    if x.shape[0] == 1:
        return torch.addmm(bias[0], x[0], weight[0]).unsqueeze(0)
    return torch.baddbmm(bias.unsqueeze(1), x, weight)


def stacked_mm(x: Tensor, weight: Tensor) -> Tensor:
    """``x [runs, n, in] @ weight [runs, in, out]``: ``torch.mm`` for one run, else ``bmm``."""
    if x.shape[0] == 1:
        return torch.mm(x[0], weight[0]).unsqueeze(0)
    return torch.bmm(x, weight)


def _reset_layers_(layers: list[StackedLinear], run: int) -> None:
    for layer in layers:
        layer.reset_run_(run)


# --- shared trunk -------------------------------------------------------------------------
class Trunk(nn.Module):
    """Shared feature extractor ``h_i = trunk(o_i, w)``: an MLP with ReLU after every layer.

    All agents of a run share it (MOMA-AC's "shared trunk"); they arrive stacked into the
    batch as ``[runs, A * B, O + d]`` rows.
    """

    def __init__(self, runs: int, in_dim: int, hidden_sizes: tuple[int, ...]):
        super().__init__()
        if len(hidden_sizes) < 1:
            raise ValueError("Trunk needs at least one hidden layer")
        widths = (in_dim, *hidden_sizes)
        self.layers = nn.ModuleList(StackedLinear(runs, (), i, o, torch_linear=True)
                                    for i, o in zip(widths[:-1], widths[1:], strict=True))
        self.out_dim = widths[-1]

    def reset_run_(self, run: int) -> None:
        _reset_layers_(list(self.layers), run)

    def forward(self, x: Tensor) -> Tensor:
        for layer in self.layers:
            # one run: nn.Linear's own addmm(b, x, W.t()); in-place ReLU: the matmul's
            # backward does not need its output, ReLU's only its own
            x = stacked_addmm(layer.bias, x, layer.input_major()).relu_()
        return x


class _TrunkActor(nn.Module):
    """Common part of both actors: preference-conditioned trunk features per agent."""

    def __init__(self, dims: Dims, hidden_sizes: tuple[int, ...], runs: int):
        super().__init__()
        self.dims = dims
        self.runs = runs
        self.hidden_sizes = tuple(hidden_sizes)
        self.trunk = Trunk(runs, dims.obs_dim + dims.n_objectives, self.hidden_sizes)

    def features(self, obs: Tensor, w: Tensor) -> Tensor:
        """``h [runs, A, B, H]`` from ``obs [runs, B, A, O]`` and ``w [runs, B, d]``."""
        runs, batch, n_agents, _ = obs.shape
        # agent-major rows: the heads then read one contiguous [B, H] block per agent
        x = torch.cat((obs.transpose(1, 2),
                       w.unsqueeze(1).expand(runs, n_agents, batch, w.shape[-1])), dim=-1)
        h = self.trunk(x.reshape(runs, n_agents * batch, -1))
        return h.view(runs, n_agents, batch, -1)


# --- MOMA-AC actor ------------------------------------------------------------------------
class MultiHeadActor(_TrunkActor):
    """MOMA-AC's actor: ``a_i = tanh(head_i(trunk(o_i, w)))``, one linear head per agent.

    The ``runs * A`` heads are one batched matmul over weights ``[runs, A, H, act]``.
    """

    def __init__(self, dims: Dims, hidden_sizes: tuple[int, ...], runs: int = 1):
        super().__init__(dims, hidden_sizes, runs)
        self.head = StackedLinear(runs, (dims.n_agents,), self.trunk.out_dim, dims.action_dim)

    def norm_order(self) -> list[nn.Parameter]:
        """The parameters in the order a gradient norm sums them (head weight, head bias, then
        the trunk): the order fixes the norm's rounding, so it is kept from the first
        version's modules."""
        return [self.head.weight, self.head.bias, *self.trunk.parameters()]

    def reset_run_(self, run: int) -> None:
        """Draw run ``run``'s parameters (trunk, then heads)."""
        self.trunk.reset_run_(run)
        self.head.reset_run_(run)

    def forward(self, obs: Tensor, w: Tensor) -> Tensor:
        """Actions ``[runs, B, A, act]`` in [-1, 1] from ``obs [runs, B, A, O]``, ``w [runs, B,
        d]``."""
        h = self.features(obs, w)
        runs, n_agents, batch, width = h.shape
        weight, bias = self.head.batched()
        out = torch.baddbmm(bias, h.reshape(runs * n_agents, batch, width), weight)
        return torch.tanh(out).view(runs, n_agents, batch, -1).transpose(1, 2)


# --- E2M2 actor ---------------------------------------------------------------------------
class ExpertActor(_TrunkActor):
    """E2M2's actor (paper §4.1): per agent M experts blended by a preference-only router.

    - experts ``E_im(h_i) = tanh(MLP_im(h_i))`` (one linear layer by default, the paper's and
      the prototype's; ``expert_hidden_sizes`` adds ReLU layers inside each expert);
    - router ``alpha_i = softmax(W_i w + b_i)``, eq. 1: it sees only w, never the observation;
    - action ``a_i = sum_m alpha_im E_im(h_i)``, eq. 2.

    All runs' and agents' experts are one batched op: weights ``[runs, A, M, in, out]`` per
    expert layer.
    """

    def __init__(self, dims: Dims, hidden_sizes: tuple[int, ...], num_experts: int,
                 expert_hidden_sizes: tuple[int, ...] = (), runs: int = 1):
        super().__init__(dims, hidden_sizes, runs)
        if num_experts < 1:
            raise ValueError(f"num_experts={num_experts!r} is not allowed: an integer >= 1")
        self.num_experts = num_experts
        self.expert_hidden_sizes = tuple(expert_hidden_sizes)
        widths = (self.trunk.out_dim, *self.expert_hidden_sizes, dims.action_dim)
        self.expert_layers = nn.ModuleList(
            StackedLinear(runs, (dims.n_agents, num_experts), i, o)
            for i, o in zip(widths[:-1], widths[1:], strict=True))
        # router: one Linear(d, M) per agent, stored [runs, A, d, M]
        self.router = StackedLinear(runs, (dims.n_agents,), dims.n_objectives, num_experts)

    def single_run(self, run: int) -> ExpertActor:
        """A one-run copy (CPU, fp32 as stored, eval mode) of run ``run`` of this actor."""
        if not 0 <= run < self.runs:
            raise ValueError(f"run={run!r} is not allowed: 0 <= run < {self.runs}")
        single = ExpertActor(self.dims, self.hidden_sizes, self.num_experts,
                             self.expert_hidden_sizes, runs=1)
        single.load_state_dict({k: v[run:run + 1].detach().cpu()
                                for k, v in self.state_dict().items()})
        return single.eval()

    def norm_order(self) -> list[nn.Parameter]:
        """The parameters in the order a gradient norm sums them (router weight and bias, the
        trunk, every expert layer's weight, then their biases)."""
        layers = list(self.expert_layers)
        return [self.router.weight, self.router.bias, *self.trunk.parameters(),
                *(x.weight for x in layers), *(x.bias for x in layers)]

    def reset_run_(self, run: int) -> None:
        """Draw run ``run``'s parameters (trunk, expert layers, router)."""
        self.trunk.reset_run_(run)
        _reset_layers_(list(self.expert_layers), run)
        self.router.reset_run_(run)

    def route(self, w: Tensor) -> Tensor:
        """Router output ``alpha [runs, B, A, M]`` (eq. 1) from ``w [runs, B, d]``, all agents
        in one matmul per run."""
        runs, n_agents, d, m = self.router.weight.shape
        weight = self.router.weight.permute(0, 2, 1, 3).reshape(runs, d, n_agents * m)
        logits = stacked_addmm(self.router.bias.reshape(runs, -1), w, weight)
        # softmax in fp32 also under bf16 autocast: alpha feeds the entropy's log
        return torch.softmax(logits.float().view(runs, -1, n_agents, m), dim=-1)

    def experts(self, h: Tensor) -> Tensor:
        """Every expert's candidate action ``E [runs, A, B, M, act]`` from ``h [runs, A, B, H]``."""
        runs, n_agents, batch, width = h.shape
        m = self.num_experts
        first = self.expert_layers[0]
        # the first layer reads the same h for all M experts of an agent: one bmm with the
        # experts side by side ([runs * A, H, M * out]) instead of M separate ones
        out0 = first.fan_out
        weight0 = first.weight.permute(0, 1, 3, 2, 4).reshape(runs * n_agents, width, m * out0)
        x = torch.baddbmm(first.bias.reshape(runs * n_agents, 1, m * out0),
                          h.reshape(runs * n_agents, batch, width), weight0)
        if len(self.expert_layers) == 1:
            return torch.tanh(x).view(runs, n_agents, batch, m, out0)
        # deeper experts: each (run, agent, expert) is its own matrix chain, [runs * A * M, B, .]
        x = torch.relu(x).view(runs * n_agents, batch, m, out0).transpose(1, 2).reshape(
            runs * n_agents * m, batch, out0)
        last = len(self.expert_layers) - 1
        for k in range(1, last + 1):
            weight, bias = self.expert_layers[k].batched()
            x = torch.baddbmm(bias, x, weight)
            x = torch.tanh(x) if k == last else torch.relu(x)
        return x.view(runs, n_agents, m, batch, -1).transpose(2, 3)

    def forward_with_routing(self, obs: Tensor, w: Tensor) -> tuple[Tensor, Tensor]:
        """``(actions [runs, B, A, act], alpha [runs, B, A, M])`` (eqs. 1 and 2)."""
        alpha = self.route(w)
        candidates = self.experts(self.features(obs, w))  # [runs, A, B, M, act]
        blend = alpha.to(candidates.dtype).transpose(1, 2).unsqueeze(-1)
        mixed = (blend * candidates).sum(dim=3)  # [runs, A, B, act]
        return mixed.transpose(1, 2), alpha

    def forward(self, obs: Tensor, w: Tensor) -> Tensor:
        """Actions ``[runs, B, A, act]``: the router-weighted sum of the experts' outputs."""
        return self.forward_with_routing(obs, w)[0]


# --- critics ------------------------------------------------------------------------------
class VectorCritics(nn.Module):
    """``n_critics`` independent vector critics ``Q_j(s, a, w) in R^d`` per run, evaluated
    together.

    Each critic is an MLP (ReLU) on ``[state, w, joint action]`` (the concatenation order is
    internal; putting the action last lets :meth:`first_critic` compute the (state, w) part
    once). Layer ``k`` of all runs' critics is one ``torch.baddbmm`` over weights
    ``[runs, n_critics, in, out]``; the critics share nothing but the input.
    """

    def __init__(self, dims: Dims, hidden_sizes: tuple[int, ...], n_critics: int,
                 runs: int = 1):
        super().__init__()
        if n_critics < 1:
            raise ValueError(f"n_critics={n_critics!r} is not allowed: an integer >= 1")
        if len(hidden_sizes) < 1:
            raise ValueError("VectorCritics needs at least one hidden layer")
        self.dims = dims
        self.runs = runs
        self.n_critics = n_critics
        self.hidden_sizes = tuple(hidden_sizes)
        self.context_dim = dims.state_dim + dims.n_objectives
        self.in_dim = self.context_dim + dims.joint_action_dim
        widths = (self.in_dim, *self.hidden_sizes, dims.n_objectives)
        self.layers = nn.ModuleList(StackedLinear(runs, (n_critics,), i, o)
                                    for i, o in zip(widths[:-1], widths[1:], strict=True))

    def norm_order(self) -> list[nn.Parameter]:
        """The parameters in the order a gradient norm sums them (every layer's weight, then
        every layer's bias)."""
        layers = list(self.layers)
        return [*(x.weight for x in layers), *(x.bias for x in layers)]

    def reset_run_(self, run: int) -> None:
        """Draw run ``run``'s parameters, layer by layer."""
        _reset_layers_(list(self.layers), run)

    def forward(self, state: Tensor, actions: Tensor, w: Tensor) -> Tensor:
        """``Q [runs, n_critics, B, d]`` for ``state [runs, B, S]``, ``actions [runs, B,
        A*act]`` (or ``[runs, B, A, act]``) and ``w [runs, B, d]``."""
        runs, batch = state.shape[:2]
        x = torch.cat((state, w.to(state.dtype), actions.reshape(runs, batch, -1).to(
            state.dtype)), dim=-1)
        if runs == 1:  # a stride-0 view, as one run has always done (no copy)
            x = x[0].unsqueeze(0).expand(self.n_critics, batch, self.in_dim)
        else:
            x = x.unsqueeze(1).expand(runs, self.n_critics, batch, self.in_dim).reshape(
                runs * self.n_critics, batch, self.in_dim)
        last = len(self.layers) - 1
        for k, layer in enumerate(self.layers):
            weight, bias = layer.batched()
            x = torch.baddbmm(bias, x, weight)
            if k < last:
                x = x.relu_()
        return x.view(runs, self.n_critics, batch, -1)

    def first_critic(self, state: Tensor, w: Tensor, actions: Tensor,
                     detach_weights: bool = True) -> Tensor:
        """``Q_1 [runs, K, B, d]`` for K joint actions ``actions [runs, K, B, A*act]`` sharing
        (s, w) (``state [runs, B, S]``, ``w [runs, B, d]``).

        Used by the actor update (K = A modified joint actions): the (state, w) part of the
        first layer is computed once for the B samples, not K times. With
        ``detach_weights`` the critic's parameters get no gradient (the actor step must not
        touch them) and autograd skips their weight-gradient matmuls.
        """
        weights = [layer.weight[:, 0] for layer in self.layers]  # [runs, in, out]
        biases = [layer.bias[:, 0] for layer in self.layers]  # [runs, out]
        if detach_weights:
            weights = [wt.detach() for wt in weights]
            biases = [b.detach() for b in biases]
        runs, k_variants, batch, _ = actions.shape
        w0 = weights[0]
        context = stacked_addmm(biases[0], torch.cat((state, w), dim=-1),
                                w0[:, :self.context_dim])  # [runs, B, H]
        x = stacked_mm(actions.reshape(runs, k_variants * batch, -1), w0[:, self.context_dim:])
        x = (x.view(runs, k_variants, batch, -1) + context.unsqueeze(1)).relu_()
        x = x.reshape(runs, k_variants * batch, -1)
        last = len(weights) - 1
        for k in range(1, last + 1):
            x = stacked_addmm(biases[k], x, weights[k])
            if k < last:
                x = x.relu_()
        return x.view(runs, k_variants, batch, -1)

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


def _expert_actor(cfg: AlgorithmConfig, dims: Dims, runs: int) -> tuple[nn.Module, int | None]:
    """E2M2: :class:`ExpertActor` with ``cfg.hidden_sizes`` (never widened)."""
    return ExpertActor(dims, tuple(cfg.hidden_sizes), cfg.num_experts,
                       cfg.expert_hidden_sizes, runs=runs), None


def _multi_head_actor(cfg: AlgorithmConfig, dims: Dims, runs: int
                      ) -> tuple[nn.Module, int | None]:
    """MOMA-AC: :class:`MultiHeadActor`, with ``param_match`` every trunk layer widened to
    :func:`matched_trunk_width` (the paper's parameter-matched baseline)."""
    if not cfg.param_match:
        return MultiHeadActor(dims, tuple(cfg.hidden_sizes), runs), None
    width = matched_trunk_width(dims, cfg.hidden_sizes, cfg.num_experts, cfg.expert_hidden_sizes)
    return MultiHeadActor(dims, (width,) * len(cfg.hidden_sizes), runs), width


def _independent_actors(cfg: AlgorithmConfig, dims: Dims, runs: int
                        ) -> tuple[nn.Module, int | None]:
    """IND: one single-agent :class:`MultiHeadActor` (``cfg.hidden_sizes``, never widened) per
    agent of every run, stacked as ``runs * A`` sub-runs (as
    :class:`e2m2.learn.baselines.IndependentLearner` trains them)."""
    agent = Dims(n_agents=1, obs_dim=dims.obs_dim, state_dim=dims.obs_dim,
                 action_dim=dims.action_dim, n_objectives=dims.n_objectives)
    return MultiHeadActor(agent, tuple(cfg.hidden_sizes), runs * dims.n_agents), None


ACTOR_BUILDERS = {"experts": _expert_actor, "multi_head": _multi_head_actor,
                  "independent": _independent_actors}
"""Actor kind (:attr:`e2m2.methods.MethodSpec.actor`) -> ``builder(cfg, dims, runs)`` returning
``(actor, matched_width or None)``. A new actor kind is one entry here."""


def build_actor(cfg: AlgorithmConfig, dims: Dims, runs: int = 1
                ) -> tuple[nn.Module, dict[str, Any]]:
    """The actor of ``cfg.method`` (by its registry entry's actor kind) for ``runs`` runs and
    its size (per run). Its parameters are zeros until each run's ``reset_run_``.

    Returns ``(actor, info)`` with ``info`` = ``actor_parameters`` (of one run),
    ``e2m2_actor_parameters``
    (E2M2's count for the same config, the matching target), ``matched_width`` (the width
    used, or None when the actor was not widened) and ``actor_hidden_sizes``.
    """
    e2m2_count = expert_actor_parameters(dims, cfg.hidden_sizes, cfg.num_experts,
                                         cfg.expert_hidden_sizes)
    actor, matched = ACTOR_BUILDERS[cfg.spec.actor](cfg, dims, runs)
    hidden = tuple(cfg.hidden_sizes) if matched is None else (matched,) * len(cfg.hidden_sizes)
    info = {"actor_parameters": count_parameters(actor) // runs,
            "e2m2_actor_parameters": e2m2_count,
            "matched_width": matched, "actor_hidden_sizes": hidden}
    return actor, info
