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

Speed: the update is most of the training time, so agents, critics and experts are batched
(no Python loop over them), the actor step runs all A modified joint actions through Q_1 in
one forward with the critic's weights detached (no critic gradients are computed at all), and
the logs are converted to floats in one go at the end.
"""

from __future__ import annotations

import copy
from collections.abc import Iterable
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import Tensor, nn

from e2m2.config import AlgorithmConfig
from e2m2.learn.networks import Dims, VectorCritics, build_actor
from e2m2.learn.replay import Batch


class LogKey(NamedTuple):
    """What one training-log value measures: a statistic, for the team or one agent / expert
    (the long-form columns ``name, agent, expert`` of ``train_log.csv``)."""

    name: str
    """``critic_loss``, ``q_scalarised``, ``critic_grad_norm``, ``actor_loss``,
    ``actor_grad_norm``, ``router_entropy`` or ``expert_utilisation``."""
    agent: int | None = None
    """The agent of a per-agent statistic, else None."""
    expert: int | None = None
    """The expert of a per-expert statistic, else None."""


class NonFiniteError(ValueError):
    """A loss, gradient norm or parameter is NaN / inf; the message names the tensor."""


def pessimistic_target(q_next: Tensor, w: Tensor) -> Tensor:
    """MOMA-TD3's clipped double-Q in vector form (MOMA-AC, critic update step 3).

    ``q_next [n_critics, B, d]``, ``w [B, d]`` -> ``[B, d]``: per sample, the whole vector of
    the critic with the lowest scalarised value ``w . Q_j`` (ties: the first critic). This is
    *not* the element-wise minimum over objectives, which could mix two critics' estimates
    into a vector neither of them predicts.
    """
    scalarised = (q_next * w).sum(dim=-1)  # [n, B]
    best = scalarised.argmin(dim=0)  # [B]
    index = best.view(1, -1, 1).expand(1, *q_next.shape[1:])
    return q_next.gather(0, index).squeeze(0)


def router_negative_entropy(alpha: Tensor, eps: float) -> Tensor:
    """Per-agent ``E_batch[sum_m alpha_im log(alpha_im + eps)]`` (paper §4.2), shape ``[A]``.

    ``alpha [B, A, M]`` is the router output. Minimising it maximises the routing entropy;
    ``eps`` (``cfg.router_log_eps``, the paper's 1e-8) keeps the log finite as alpha -> 0.
    """
    return (alpha * torch.log(alpha + eps)).sum(dim=-1).mean(dim=0)


def _adam(params: Iterable[nn.Parameter], lr: float) -> torch.optim.Optimizer:
    """Adam with the fused CPU kernel when this torch has it, else the foreach one."""
    params = list(params)
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError):
        return torch.optim.Adam(params, lr=lr, foreach=True)


class Learner:
    """Actor, critics, their targets and optimisers for ``cfg.method`` on a task of ``dims``.

    ``seed`` fixes the network initialisation (drawn under a forked global RNG, which is left
    untouched) and the target-policy-noise generator.
    """

    def __init__(self, cfg: AlgorithmConfig, dims: Dims, seed: int):
        self.cfg = cfg
        self.dims = dims
        init_seed, noise_seed = np.random.SeedSequence(int(seed)).generate_state(2)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(init_seed))
            self.actor, self.actor_info = build_actor(cfg, dims)
            # TD3 keeps twin critics, DDPG one (MOMA-AC "Networks")
            self.critics = VectorCritics(dims, cfg.critic_hidden_sizes,
                                         2 if cfg.spec.is_td3 else 1)
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic_targets = copy.deepcopy(self.critics).requires_grad_(False)
        self.actor_optim = _adam(self.actor.parameters(), cfg.actor_lr)
        self.critic_optim = _adam(self.critics.parameters(), cfg.critic_lr)
        self.generator = torch.Generator().manual_seed(int(noise_seed))
        self.updates = 0
        self._actor_params = list(self.actor.parameters())
        self._critic_params = list(self.critics.parameters())
        self._online = self._actor_params + self._critic_params
        self._targets = list(self.actor_target.parameters()) + list(
            self.critic_targets.parameters())
        # [A, 1, A, 1] selector: row i of the stacked joint actions takes agent i's action
        # from the current policy and every other agent's from the buffer
        n = dims.n_agents
        self._own_agent = torch.eye(n, dtype=torch.bool).view(n, 1, n, 1)

    # --- acting ---------------------------------------------------------------------------
    def act(self, obs: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Deterministic actions ``[N, A, act]`` for ``obs [N, A, O]``, ``w [N, d]``.

        No exploration noise: the caller adds it while collecting data.
        """
        obs_t = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        w_t = torch.as_tensor(np.asarray(w, dtype=np.float32))
        if obs_t.ndim != 3 or w_t.ndim != 2:
            raise ValueError(f"act expects obs [N, A, O] and w [N, d], got {tuple(obs_t.shape)}"
                             f" and {tuple(w_t.shape)}")
        with torch.inference_mode():  # cheaper than no_grad: no version counters
            return self.actor(obs_t, w_t).contiguous().numpy()

    # --- one update iteration -----------------------------------------------------------------
    def critic_target(self, batch: Batch) -> Tensor:
        """TD target ``y [B, d]`` (MOMA-AC critic update, steps 1-3)."""
        cfg = self.cfg
        with torch.no_grad():
            next_actions = self.actor_target(batch.next_obs, batch.preferences)
            if cfg.spec.is_td3:
                noise = torch.randn(next_actions.shape, generator=self.generator)
                noise = noise.mul_(cfg.policy_noise).clamp_(-cfg.noise_clip, cfg.noise_clip)
                next_actions = (next_actions + noise).clamp_(-1.0, 1.0)
            q_next = self.critic_targets(batch.next_state, next_actions, batch.preferences)
            q_next = pessimistic_target(q_next, batch.preferences)
            # terminated is 1 only for true terminations: truncated steps still bootstrap
            not_done = (1.0 - batch.terminated).unsqueeze(-1)
            return batch.rewards + cfg.gamma * not_done * q_next

    def actor_loss(self, batch: Batch) -> tuple[Tensor, Tensor | None]:
        """Actor loss (MOMA-AC actor update; E2M2 eq. 3) and E2M2's router output.

        ``loss = -sum_i mean_b w . Q_1(s, a~_i, w) [+ lambda sum_i mean_b sum_m alpha log(alpha
        + eps)]`` where ``a~_i`` is the buffer joint action with only agent i's part replaced by
        ``pi_i(o_i, w)``. The A joint actions go through Q_1 as one ``[A, B]`` batch with the
        critic's weights detached, so the critic gets no gradient.
        """
        cfg, n_agents = self.cfg, self.dims.n_agents
        alpha = None
        if cfg.spec.has_experts:
            policy, alpha = self.actor.forward_with_routing(batch.obs, batch.preferences)
        else:
            policy = self.actor(batch.obs, batch.preferences)
        batch_size = policy.shape[0]
        # [A, B, A, act]: variant i = buffer joint action with agent i's component from pi
        joint = torch.where(self._own_agent, policy.unsqueeze(0), batch.actions.unsqueeze(0))
        q1 = self.critics.first_critic(batch.state, batch.preferences,
                                       joint.reshape(n_agents, batch_size, -1))  # [A, B, d]
        loss = -(q1 * batch.preferences).sum(dim=-1).mean(dim=1).sum()
        if alpha is not None and cfg.router_entropy_coef > 0:
            neg_entropy = router_negative_entropy(alpha, cfg.router_log_eps)  # [A]
            loss = loss + cfg.router_entropy_coef * neg_entropy.sum()
        return loss, alpha

    def update(self, batch: Batch) -> dict[LogKey, float]:
        """One iteration: critic step, and every ``effective_policy_delay`` calls the actor
        step and the soft target update. Returns float logs keyed by :class:`LogKey`.

        Logs: ``critic_loss`` (sum over critics of each one's mean squared error over batch
        and objectives), ``q_scalarised`` (batch mean of ``w . Q_1(s, a, w)`` before the
        step), ``critic_grad_norm`` (before clipping); on actor steps also ``actor_loss``,
        ``actor_grad_norm`` and, for experts, ``router_entropy`` per agent (batch-mean entropy
        of alpha_i) and ``expert_utilisation`` per agent and expert (batch-mean alpha_im).
        """
        cfg = self.cfg
        names: list[LogKey] = []
        values: list[Tensor] = []

        # --- critic: critic_loss = sum_j mean_{b, k} (Q_j(s, a, w)[b, k] - y[b, k])^2, i.e.
        # each critic's F.mse_loss over batch and objectives, summed over the critics (as
        # CleanRL's TD3 qf1_loss + qf2_loss); the sum keeps each critic's gradient that of its
        # own MSE
        target = self.critic_target(batch)
        q = self.critics(batch.state, batch.actions, batch.preferences)  # [n, B, d]
        critic_loss = (q - target).square().mean(dim=(1, 2)).sum()
        self.critic_optim.zero_grad(set_to_none=True)
        critic_loss.backward()
        critic_norm = self._clip(self._critic_params)
        self._check_finite(critic_loss=critic_loss, critic_grad_norm=critic_norm)
        self.critic_optim.step()
        names += [LogKey("critic_loss"), LogKey("q_scalarised"), LogKey("critic_grad_norm")]
        values += [critic_loss.detach(), (q[0].detach() * batch.preferences).sum(-1).mean(),
                   critic_norm]
        self.updates += 1

        # --- delayed actor and targets (TD3: every 2nd call, as in Fujimoto et al.)
        if self.updates % cfg.effective_policy_delay == 0:
            actor_loss, alpha = self.actor_loss(batch)
            self.actor_optim.zero_grad(set_to_none=True)
            actor_loss.backward()
            actor_norm = self._clip(self._actor_params)
            self._check_finite(actor_loss=actor_loss, actor_grad_norm=actor_norm)
            self.actor_optim.step()
            self.soft_update()
            names += [LogKey("actor_loss"), LogKey("actor_grad_norm")]
            values += [actor_loss.detach(), actor_norm]
            if alpha is not None:
                alpha = alpha.detach()
                entropy = -router_negative_entropy(alpha, cfg.router_log_eps)  # [A]
                usage = alpha.mean(dim=0)  # [A, M]
                n_agents, n_experts = usage.shape
                names += [LogKey("router_entropy", i) for i in range(n_agents)]
                names += [LogKey("expert_utilisation", i, m) for i in range(n_agents)
                          for m in range(n_experts)]
                values += [entropy, usage.reshape(-1)]
        # one conversion for all logs instead of one .item() each
        floats = torch.cat([v.reshape(-1).float() for v in values]).tolist()
        return dict(zip(names, floats, strict=True))

    def soft_update(self) -> None:
        """``target <- (1 - tau) target + tau online`` for every target parameter (one foreach
        lerp over the actor's and the critics' targets)."""
        with torch.no_grad():
            torch._foreach_lerp_(self._targets, self._online, self.cfg.tau)

    def _clip(self, params: list[nn.Parameter]) -> Tensor:
        """Total gradient norm before clipping; clipped to ``cfg.grad_clip`` unless it is 0."""
        if self.cfg.grad_clip > 0:
            return torch.nn.utils.clip_grad_norm_(params, self.cfg.grad_clip, foreach=True)
        grads = [p.grad for p in params if p.grad is not None]
        return torch.nn.utils.get_total_norm(grads, foreach=True)

    def _check_finite(self, **tensors: Tensor) -> None:
        # one boolean check on the happy path; names the culprit before the optimiser steps
        if bool(torch.isfinite(torch.stack([t.detach() for t in tensors.values()])).all()):
            return
        for name, value in tensors.items():
            if not bool(torch.isfinite(value)):
                raise NonFiniteError(f"{name} is not finite ({value.item()}) at update "
                                     f"{self.updates}; the optimiser step was skipped")

    def check_finite_parameters(self) -> None:
        """Raise :class:`NonFiniteError` naming the first non-finite parameter of any network."""
        for prefix, module in self._modules().items():
            for name, param in module.named_parameters():
                if not bool(torch.isfinite(param).all()):
                    raise NonFiniteError(f"parameter {prefix}.{name} is not finite")

    # --- checkpointing -------------------------------------------------------------------------
    def _modules(self) -> dict[str, nn.Module]:
        return {"actor": self.actor, "actor_target": self.actor_target,
                "critics": self.critics, "critic_targets": self.critic_targets}

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue bit-for-bit; loadable with ``weights_only=True``."""
        state: dict[str, Any] = {name: m.state_dict() for name, m in self._modules().items()}
        state.update(method=self.cfg.method, dims=self.dims.as_list(), updates=self.updates,
                     actor_optim=self.actor_optim.state_dict(),
                     critic_optim=self.critic_optim.state_dict(),
                     generator=self.generator.get_state())
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict` (same method and dims required)."""
        if state["method"] != self.cfg.method or list(state["dims"]) != self.dims.as_list():
            raise ValueError(f"learner state is for {state['method']} with dims {state['dims']};"
                             f" this learner is {self.cfg.method} with {self.dims.as_list()}")
        for name, module in self._modules().items():
            module.load_state_dict(state[name])
        self.actor_optim.load_state_dict(state["actor_optim"])
        self.critic_optim.load_state_dict(state["critic_optim"])
        self.generator.set_state(state["generator"])
        self.updates = int(state["updates"])
