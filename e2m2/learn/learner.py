"""MOMA-TD3 / MOMA-DDPG updates (MOMA-AC) and E2M2's router-entropy term (paper eq. 3).

One :meth:`Learner.update` is one iteration of MOMA-AC's update (arXiv 2511.18181):

1. critic step (every call): target action from the target actor (TD3: clipped Gaussian
   smoothing noise), the target critic whose *scalarised* value ``w . Q_j'`` is lowest gives the
   *whole* target vector, ``y = r + gamma (1 - terminated) Q_{j*}'``; loss = sum over critics of
   their mean squared error;
2. actor step (every ``cfg.effective_policy_delay`` calls): MADDPG-style per-agent loss, agent
   i's component of the buffer joint action replaced by ``pi_i(o_i, w)``, scored by
   ``w . Q_1``; E2M2 adds ``lambda * sum_i E[sum_m alpha_im log(alpha_im + eps)]``;
3. soft update of every target network with ``tau``.

A :class:`Learner` trains a *fleet*: S runs (seeds) of one method as one stacked model whose
every parameter has a leading run axis. Run k of a fleet is the same experiment as run k
alone: its initialisation, noise, replay indices, losses, gradient clipping and finite checks
are its own, and S = 1 is the single run. MOMA-AC's other two baselines train inside one
(:mod:`e2m2.learn.baselines`); :func:`e2m2.learn.build.build_learner` picks a method's learner.

Speed: the update is most of the training time, so runs, agents, critics and experts are
batched (no Python loop over them), the actor step runs all A modified joint actions through
Q_1 in one forward with the critic's weights detached (no critic gradients are computed at
all), and the logs stay on the device as one ``[runs, K]`` tensor per update.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from e2m2.config import AlgorithmConfig
from e2m2.learn.logs import LogKey, NonFiniteError, UpdateLogs
from e2m2.learn.networks import Dims, VectorCritics, build_actor
from e2m2.learn.replay import Batch


def pessimistic_target(q_next: Tensor, w: Tensor) -> Tensor:
    """MOMA-TD3's clipped double-Q in vector form (MOMA-AC, critic update step 3).

    ``q_next [runs, n_critics, B, d]``, ``w [runs, B, d]`` -> ``[runs, B, d]``: per sample, the
    whole vector of the critic with the lowest scalarised value ``w . Q_j`` (ties: the first
    critic). This is *not* the element-wise minimum over objectives, which could mix two
    critics' estimates into a vector neither of them predicts.
    """
    scalarised = (q_next * w.unsqueeze(1)).sum(dim=-1)  # [runs, n, B]
    best = scalarised.argmin(dim=1)  # [runs, B]
    index = best.unsqueeze(1).unsqueeze(-1).expand(-1, 1, -1, q_next.shape[-1])
    return q_next.gather(1, index).squeeze(1)


def router_negative_entropy(alpha: Tensor, eps: float) -> Tensor:
    """Per-agent ``E_batch[sum_m alpha_im log(alpha_im + eps)]`` (paper §4.2), ``[runs, A]``.

    ``alpha [runs, B, A, M]`` is the router output. Minimising it maximises the routing
    entropy; ``eps`` (``cfg.router_log_eps``, the paper's 1e-8) keeps the log finite as
    alpha -> 0.
    """
    return (alpha * torch.log(alpha + eps)).sum(dim=-1).mean(dim=1)


def _adam(params: Iterable[nn.Parameter], lr: float) -> torch.optim.Optimizer:
    """Adam with the fused kernel when this torch has it for the device, else the foreach one.

    Adam is elementwise, so on stacked ``[runs, ...]`` parameters each run's moments and steps
    are exactly those of the run alone.
    """
    params = list(params)
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError):
        return torch.optim.Adam(params, lr=lr, foreach=True)


def _compiled(name: str, fn, table: dict):
    """``torch.compile(fn)`` whose first call falls back to ``fn`` itself, with one line on
    stderr, when this machine cannot compile (no C++ compiler, an unsupported op)."""
    import sys

    compiled = torch.compile(fn, dynamic=False)

    def first_call(*args):
        try:
            out = compiled(*args)
        except Exception as err:  # noqa: BLE001 - any compile failure: run eagerly instead
            print(f"warning: torch.compile of the {name} loss failed ({type(err).__name__}: "
                  f"{str(err).splitlines()[0][:120]}); running it eagerly", file=sys.stderr)
            table[name] = fn
            return fn(*args)
        table[name] = compiled
        return out
    return first_call


def fleet_seeds(seeds: int | Sequence[int]) -> list[int]:
    """A fleet learner's seeds: one int, or one distinct int per run.

    Raises:
        ValueError: no seed, or a seed given twice.
    """
    out = [int(seeds)] if isinstance(seeds, int | np.integer) else [int(s) for s in seeds]
    if not out or len(set(out)) != len(out):
        raise ValueError(f"seeds={out} is not allowed: one or more distinct seeds")
    return out


class Learner:
    """Actor, critics, their targets and optimisers for ``cfg.method``, for a fleet of runs.

    ``seeds`` (one int, or one per run) fixes each run's network initialisation (drawn under a
    forked global RNG, which is left untouched) and its target-policy-noise generator: run
    ``k`` of a fleet starts exactly where ``Learner(cfg, dims, seeds[k])`` starts, and every
    loss, gradient norm, clipping factor and finite-check is per run, so no run's numbers
    ever reach another's parameters. ``device``: where the networks and the update live.
    """

    def __init__(self, cfg: AlgorithmConfig, dims: Dims, seeds: int | Sequence[int],
                 device: str | torch.device = "cpu"):
        self.cfg = cfg
        self.dims = dims
        self.seeds = fleet_seeds(seeds)
        self.runs = runs = len(self.seeds)
        self.run_names = [f"seed {s}" for s in self.seeds]
        """How errors name each run (the loop sets the runs' own seeds here)."""
        self.device = torch.device(device)
        streams = [np.random.SeedSequence(s).generate_state(2) for s in self.seeds]
        self.actor, self.actor_info = build_actor(cfg, dims, runs)
        # TD3 keeps twin critics, DDPG one (MOMA-AC "Networks")
        self.critics = VectorCritics(dims, cfg.critic_hidden_sizes, 2 if cfg.spec.is_td3 else 1,
                                     runs)
        for run, (init_seed, _) in enumerate(streams):  # the draws of run k alone, in order
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(int(init_seed))
                self.actor.reset_run_(run)
                self.critics.reset_run_(run)
        self.actor.to(self.device)
        self.critics.to(self.device)
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic_targets = copy.deepcopy(self.critics).requires_grad_(False)
        self.actor_optim = _adam(self.actor.parameters(), cfg.actor_lr)
        self.critic_optim = _adam(self.critics.parameters(), cfg.critic_lr)
        self.generators = [torch.Generator(device=self.device).manual_seed(int(noise_seed))
                           for _, noise_seed in streams]
        self.updates = 0
        self.eager_checks = self.device.type == "cpu"
        """Check losses and gradient norms for NaN / inf at every update (a host sync; free on
        CPU). Off on accelerators: the loop reads the logs every ``log_every`` steps and
        stops the run there, naming the tensor, the run and the step window."""
        self._actor_params = self.actor.norm_order()
        self._critic_params = self.critics.norm_order()
        self._online = list(self.actor.parameters()) + list(self.critics.parameters())
        self._targets = list(self.actor_target.parameters()) + list(
            self.critic_targets.parameters())
        # [1, A, 1, A, 1] selector: variant i of the stacked joint actions takes agent i's
        # action from the current policy and every other agent's from the buffer
        n = dims.n_agents
        self._own_agent = torch.eye(n, dtype=torch.bool, device=self.device).view(1, n, 1, n, 1)
        self._losses = {"critic": self.critic_loss, "actor": self.actor_loss}
        if cfg.capture == "compile":  # each entry replaces itself after its first call
            for name, fn in list(self._losses.items()):
                self._losses[name] = _compiled(name, fn, self._losses)

    def _autocast(self):
        """bf16 matmuls under ``cfg.precision == "bf16"`` (AMX on CPUs that have it, tensor
        cores on GPUs); parameters, optimiser state, targets and losses stay fp32."""
        return torch.autocast(self.device.type, dtype=torch.bfloat16,
                              enabled=self.cfg.precision == "bf16")

    # --- acting ---------------------------------------------------------------------------
    def act(self, obs: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Deterministic actions ``[N, A, act]`` for ``obs [N, A, O]``, ``w [N, d]``, where the
        ``N`` rows are the runs' env copies, run-major (``N`` a multiple of ``runs``: copy
        ``i`` belongs to run ``i // (N // runs)``).

        No exploration noise: the caller adds it while collecting data. Always fp32.
        """
        obs_t = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        w_t = torch.as_tensor(np.asarray(w, dtype=np.float32))
        if obs_t.ndim != 3 or w_t.ndim != 2 or len(obs_t) % self.runs or len(w_t) != len(obs_t):
            raise ValueError(f"act expects obs [N, A, O] and w [N, d] with N a multiple of "
                             f"{self.runs} runs, got {tuple(obs_t.shape)} and "
                             f"{tuple(w_t.shape)}")
        per_run = len(obs_t) // self.runs
        obs_t = obs_t.to(self.device).view(self.runs, per_run, *obs_t.shape[1:])
        w_t = w_t.to(self.device).view(self.runs, per_run, -1)
        with torch.inference_mode():  # cheaper than no_grad: no version counters
            actions = self.actor(obs_t, w_t)
            return actions.reshape(-1, *actions.shape[2:]).float().cpu().numpy()

    def run_actor(self, run: int) -> nn.Module:
        """A one-run copy (CPU, fp32) of run ``run``'s actor, for its evaluation and policy."""
        single, _ = build_actor(self.cfg, self.dims, 1)
        single.load_state_dict(self.actor_state(run))
        return single.eval()

    def actor_state(self, run: int) -> dict[str, Tensor]:
        """Run ``run``'s actor parameters as a one-run state dict (``policy.pt``'s)."""
        return {name: value[run:run + 1].detach().cpu().clone()
                for name, value in self.actor.state_dict().items()}

    def run_policy(self, run: int):
        """Run ``run``'s deterministic policy ``(obs [N, A, O], w [N, d]) -> [N, A, act]``."""
        actor = self.run_actor(run)

        def policy(obs: np.ndarray, w: np.ndarray) -> np.ndarray:
            obs_t = torch.as_tensor(np.asarray(obs, dtype=np.float32)).unsqueeze(0)
            w_t = torch.as_tensor(np.asarray(w, dtype=np.float32)).unsqueeze(0)
            with torch.inference_mode():
                return actor(obs_t, w_t)[0].contiguous().numpy()
        return policy

    # --- one update iteration -----------------------------------------------------------------
    def target_noise(self, shape: torch.Size) -> Tensor:
        """TD3's clipped smoothing noise ``[runs, ...]``, run ``k``'s from its own generator."""
        cfg = self.cfg
        noise = torch.stack([torch.randn(shape[1:], generator=g, device=self.device)
                             for g in self.generators])
        return noise.mul_(cfg.policy_noise).clamp_(-cfg.noise_clip, cfg.noise_clip)

    def critic_target(self, batch: Batch, noise: Tensor | None = None) -> Tensor:
        """TD target ``y [runs, B, d]`` (MOMA-AC critic update, steps 1-3), fp32; TD3's
        smoothing ``noise`` is drawn here unless given."""
        cfg = self.cfg
        with torch.no_grad():
            with self._autocast():
                next_actions = self.actor_target(batch.next_obs, batch.preferences).float()
            if cfg.spec.is_td3:
                if noise is None:
                    noise = self.target_noise(next_actions.shape)
                next_actions = (next_actions + noise).clamp_(-1.0, 1.0)
            with self._autocast():
                q_next = self.critic_targets(batch.next_state, next_actions, batch.preferences)
            q_next = pessimistic_target(q_next.float(), batch.preferences)
            # terminated is 1 only for true terminations: truncated steps still bootstrap
            not_done = (1.0 - batch.terminated).unsqueeze(-1)
            return batch.rewards + cfg.gamma * not_done * q_next

    def critic_loss(self, batch: Batch, noise: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """Per-run critic loss ``[runs]`` (each critic's mean squared TD error over batch and
        objectives, summed over the critics) and ``Q [runs, n, B, d]`` before the step."""
        target = self.critic_target(batch, noise)
        with self._autocast():
            q = self.critics(batch.state, batch.actions, batch.preferences)
        q = q.float()
        return (q - target.unsqueeze(1)).square().mean(dim=(2, 3)).sum(dim=1), q

    def actor_loss(self, batch: Batch) -> tuple[Tensor, Tensor | None]:
        """Per-run actor loss ``[runs]`` (MOMA-AC actor update; E2M2 eq. 3) and E2M2's router
        output.

        ``loss = -sum_i mean_b w . Q_1(s, a~_i, w) [+ lambda sum_i mean_b sum_m alpha log(alpha
        + eps)]`` where ``a~_i`` is the buffer joint action with only agent i's part replaced by
        ``pi_i(o_i, w)``. The A joint actions go through Q_1 as one ``[A, B]`` batch with the
        critic's weights detached, so the critic gets no gradient.
        """
        cfg, n_agents = self.cfg, self.dims.n_agents
        alpha = None
        with self._autocast():
            if cfg.spec.has_experts:
                policy, alpha = self.actor.forward_with_routing(batch.obs, batch.preferences)
            else:
                policy = self.actor(batch.obs, batch.preferences)
            runs, batch_size = policy.shape[:2]
            # [runs, A, B, A, act]: variant i = buffer joint action with agent i's part from pi
            joint = torch.where(self._own_agent, policy.unsqueeze(1),
                                batch.actions.unsqueeze(1).to(policy.dtype))
            q1 = self.critics.first_critic(batch.state, batch.preferences,
                                           joint.reshape(runs, n_agents, batch_size, -1))
        q1 = q1.float()  # [runs, A, B, d]
        loss = -(q1 * batch.preferences.unsqueeze(1)).sum(dim=-1).mean(dim=2).sum(dim=1)
        if alpha is not None and cfg.router_entropy_coef > 0:
            neg_entropy = router_negative_entropy(alpha, cfg.router_log_eps)  # [runs, A]
            loss = loss + cfg.router_entropy_coef * neg_entropy.sum(dim=1)
        return loss, alpha

    def update(self, batch: Batch) -> UpdateLogs:
        """One iteration of every run: critic step, and every ``effective_policy_delay`` calls
        the actor step and the soft target update. ``batch`` holds ``[runs, B, ...]`` tensors.

        Logs (per run, left on the device): ``critic_loss`` (sum over critics of each one's
        mean squared error over batch and objectives), ``q_scalarised`` (batch mean of
        ``w . Q_1(s, a, w)`` before the step), ``critic_grad_norm`` (before clipping); on actor
        steps also ``actor_loss``, ``actor_grad_norm`` and, for experts, ``router_entropy`` per
        agent (batch-mean entropy of alpha_i) and ``expert_utilisation`` per agent and expert
        (batch-mean alpha_im).
        """
        cfg, runs = self.cfg, self.runs
        keys: list[LogKey] = []
        values: list[Tensor] = []

        # --- critic: critic_loss = sum_j mean_{b, k} (Q_j(s, a, w)[b, k] - y[b, k])^2 per run,
        # i.e. each critic's F.mse_loss over batch and objectives, summed over the critics (as
        # CleanRL's TD3 qf1_loss + qf2_loss); the sum keeps each critic's gradient that of its
        # own MSE, and the sum over runs each run's gradient that of its own loss
        noise = None
        if cfg.spec.is_td3:  # drawn outside the (possibly compiled) loss: generators stay eager
            shape = (runs, batch.obs.shape[1], self.dims.n_agents, self.dims.action_dim)
            noise = self.target_noise(torch.Size(shape))
        critic_loss, q = self._losses["critic"](batch, noise)  # [runs], [runs, n, B, d]
        self.critic_optim.zero_grad(set_to_none=True)
        critic_loss.sum().backward()
        critic_norm = self._clip(self._critic_params)
        if self.eager_checks:
            self._check_finite(critic_loss=critic_loss, critic_grad_norm=critic_norm)
        self.critic_optim.step()
        keys += [LogKey("critic_loss"), LogKey("q_scalarised"), LogKey("critic_grad_norm")]
        values += [critic_loss.detach(),
                   (q[:, 0].detach() * batch.preferences).sum(-1).mean(dim=1), critic_norm]
        self.updates += 1

        # --- delayed actor and targets (TD3: every 2nd call, as in Fujimoto et al.)
        if self.updates % cfg.effective_policy_delay == 0:
            actor_loss, alpha = self._losses["actor"](batch)
            self.actor_optim.zero_grad(set_to_none=True)
            actor_loss.sum().backward()
            actor_norm = self._clip(self._actor_params)
            if self.eager_checks:
                self._check_finite(actor_loss=actor_loss, actor_grad_norm=actor_norm)
            self.actor_optim.step()
            self.soft_update()
            keys += [LogKey("actor_loss"), LogKey("actor_grad_norm")]
            values += [actor_loss.detach(), actor_norm]
            if alpha is not None:
                alpha = alpha.detach()
                entropy = -router_negative_entropy(alpha, cfg.router_log_eps)  # [runs, A]
                usage = alpha.mean(dim=1)  # [runs, A, M]
                n_agents, n_experts = usage.shape[1:]
                keys += [LogKey("router_entropy", i) for i in range(n_agents)]
                keys += [LogKey("expert_utilisation", i, m) for i in range(n_agents)
                         for m in range(n_experts)]
                values += [entropy, usage]
        return UpdateLogs(tuple(keys), torch.cat([v.reshape(runs, -1).float() for v in values],
                                                 dim=1))

    def soft_update(self) -> None:
        """``target <- (1 - tau) target + tau online`` for every target parameter (one foreach
        lerp over the actor's and the critics' targets)."""
        with torch.no_grad():
            torch._foreach_lerp_(self._targets, self._online, self.cfg.tau)

    def _clip(self, params: list[nn.Parameter]) -> Tensor:
        """Each run's total gradient norm ``[runs]`` before clipping; each run's gradients are
        clipped to ``cfg.grad_clip`` by its own norm (unless it is 0).

        One run is torch's ``clip_grad_norm_``; a fleet repeats its arithmetic per run (the
        norms of run ``k``'s slices, the same clip factor), because one global norm over the
        stacked runs would couple them.
        """
        max_norm = self.cfg.grad_clip
        grads = [p.grad for p in params if p.grad is not None]
        if self.runs == 1:
            if max_norm > 0:
                return torch.nn.utils.clip_grad_norm_(params, max_norm, foreach=True).reshape(1)
            return torch.nn.utils.get_total_norm(grads, foreach=True).reshape(1)
        norms = torch.stack([
            torch.linalg.vector_norm(torch.stack(torch._foreach_norm([g[k] for g in grads])))
            for k in range(self.runs)])
        if max_norm > 0:
            factor = (max_norm / (norms + 1e-6)).clamp(max=1.0)
            torch._foreach_mul_(grads, [factor.view(-1, *[1] * (g.ndim - 1)) for g in grads])
        return norms

    def _check_finite(self, **tensors: Tensor) -> None:
        # one boolean check on the happy path; names the culprit before the optimiser steps
        if bool(torch.isfinite(torch.stack([t.detach() for t in tensors.values()])).all()):
            return
        for name, value in tensors.items():
            for run, v in enumerate(value.tolist()):
                if not math.isfinite(v):
                    raise NonFiniteError(f"{name} is not finite ({v}) for "
                                         f"{self.run_names[run]} at update {self.updates}; "
                                         "the optimiser step was skipped")

    def check_finite_parameters(self) -> None:
        """Raise :class:`NonFiniteError` naming the first non-finite parameter of any network
        and the seed of the run it belongs to."""
        for prefix, module in self._modules().items():
            for name, param in module.named_parameters():
                finite = torch.isfinite(param).reshape(self.runs, -1).all(dim=1)
                if not bool(finite.all()):
                    run = self.run_names[int((~finite).nonzero()[0, 0])]
                    raise NonFiniteError(f"parameter {prefix}.{name} is not finite ({run})")

    # --- checkpointing -------------------------------------------------------------------------
    def _modules(self) -> dict[str, nn.Module]:
        return {"actor": self.actor, "actor_target": self.actor_target,
                "critics": self.critics, "critic_targets": self.critic_targets}

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue bit-for-bit; loadable with ``weights_only=True``."""
        state: dict[str, Any] = {name: m.state_dict() for name, m in self._modules().items()}
        state.update(method=self.cfg.method, dims=self.dims.as_list(), updates=self.updates,
                     seeds=list(self.seeds), actor_optim=self.actor_optim.state_dict(),
                     critic_optim=self.critic_optim.state_dict(),
                     generators=[g.get_state() for g in self.generators])
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict` (same method, dims and number of runs required; which
        seeds a checkpoint belongs to is checked with its settings)."""
        check_state_header(state, self.cfg.method, self.dims.as_list(), self.runs)
        for name, module in self._modules().items():
            module.load_state_dict(state[name])
        self.actor_optim.load_state_dict(state["actor_optim"])
        self.critic_optim.load_state_dict(state["critic_optim"])
        for generator, saved in zip(self.generators, state["generators"], strict=True):
            generator.set_state(saved)
        self.updates = int(state["updates"])


def check_state_header(state: dict[str, Any], method: str, dims: list[int], runs: int) -> None:
    """A learner checkpoint's method, dims and number of runs must be this learner's (which
    seeds it belongs to is checked with its settings)."""
    if state["method"] != method or list(state["dims"]) != dims:
        raise ValueError(f"learner state is for {state['method']} with dims {state['dims']};"
                         f" this learner is {method} with {dims}")
    if len(state["seeds"]) != runs:
        raise ValueError(f"learner state is for {len(state['seeds'])} runs (seeds "
                         f"{list(state['seeds'])}); this learner trains {runs}")
