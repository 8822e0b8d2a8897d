"""MOMA-AC's two other baselines as adapters on the fleet :class:`Learner`: IND MO-TD3 /
MO-DDPG (:class:`IndependentLearner`, every agent its own learner) and outer-loop MA-TD3
(:class:`OuterLoopLearner`, one scalarised learner per fixed preference of a grid).

Each one trains its agents or sub-policies as the sub-runs of one inner
:class:`e2m2.learn.learner.Learner` and offers the :class:`Learner` interface the loop uses;
:func:`e2m2.learn.build.build_learner` picks them by :class:`e2m2.methods.MethodSpec`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from e2m2.config import AlgorithmConfig
from e2m2.learn.learner import Learner, check_state_header, fleet_seeds
from e2m2.learn.logs import LogKey, UpdateLogs
from e2m2.learn.networks import Dims, build_actor
from e2m2.learn.replay import Batch
from e2m2.methods import multi_head_method


# --- IND MO-TD3: independent learners ------------------------------------------------------------
def _per_agent(x: Tensor, n_agents: int) -> Tensor:
    """``[runs, B, A, ...]`` -> ``[runs * A, B, 1, ...]``: agent i of run k is sub-run k*A+i."""
    moved = x.transpose(1, 2)  # [runs, A, B, ...]
    return moved.reshape(moved.shape[0] * n_agents, moved.shape[2], 1, *moved.shape[3:])


def _repeat_agents(x: Tensor, n_agents: int) -> Tensor:
    """``[runs, B, ...]`` (team-wide) -> ``[runs * A, B, ...]``, one copy per agent."""
    return x.unsqueeze(1).expand(x.shape[0], n_agents, *x.shape[1:]).reshape(
        x.shape[0] * n_agents, *x.shape[1:])


class _SubRunLearner:
    """What :class:`IndependentLearner` and :class:`OuterLoopLearner` share: an ``inner``
    :class:`Learner` whose sub-runs are this learner's agents or sub-policies, checked and
    checkpointed under this learner's method, dims and seeds. A subclass names its sub-runs
    (:meth:`sub_run_names`)."""

    def sub_run_names(self, names: Sequence[str]) -> list[str]:
        raise NotImplementedError

    @property
    def run_names(self) -> list[str]:
        """How errors name each run; the inner sub-runs are named by :meth:`sub_run_names`."""
        return self._run_names

    @run_names.setter
    def run_names(self, names: Sequence[str]) -> None:
        self._run_names = list(names)
        self.inner.run_names = self.sub_run_names(self._run_names)

    @property
    def actor(self) -> nn.Module:
        """The inner actor (one sub-actor per sub-run); its state dict is ``policy.pt``'s."""
        return self.inner.actor

    @property
    def updates(self) -> int:
        return self.inner.updates

    def check_finite_parameters(self) -> None:
        self.inner.check_finite_parameters()

    # --- checkpointing -------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """The inner learner's state, tagged with this method, dims and seeds."""
        state = self.inner.state_dict()
        state.update(method=self.cfg.method, dims=self.dims.as_list(), seeds=list(self.seeds))
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        check_state_header(state, self.cfg.method, self.dims.as_list(), self.runs)
        inner = dict(state, method=self.inner.cfg.method, dims=self.inner.dims.as_list(),
                     seeds=list(self.inner.seeds))
        self.inner.load_state_dict(inner)


class IndependentLearner(_SubRunLearner):
    """IND MO-TD3 / MO-DDPG (MOMA-AC's independent baseline) for a fleet of runs.

    Every agent is its own preference-conditioned MO-TD3 learner on its own observation and
    action: actor ``pi_i(o_i, w)`` (its own MLP and head), twin vector critics
    ``Q_ij(o_i, a_i, w)`` (its own observation and action only: no centralised critic), its
    own optimiser state and gradient clipping. Agents share nothing but the team's reward
    vector and the transitions they lived through together.

    Built by construction on the fleet machinery: agent i of run k is *sub-run* ``k * A + i``
    of one inner :class:`Learner` of a single-agent task (the agent's observation as its
    state), so everything the fleet guarantees between runs (own initialisation, target noise,
    losses, clipping, finite checks) holds between agents. Sub-run seeds are
    ``seed * A + i``. This class offers the :class:`Learner` interface the loop uses.
    """

    def __init__(self, cfg: AlgorithmConfig, dims: Dims, seeds: int | Sequence[int],
                 device: str | torch.device = "cpu"):
        import dataclasses

        self.cfg = cfg
        self.dims = dims
        self.seeds = fleet_seeds(seeds)
        self.runs = len(self.seeds)
        n = dims.n_agents
        inner_method = multi_head_method(cfg.spec.backbone)
        self.agent_dims = Dims(n_agents=1, obs_dim=dims.obs_dim, state_dim=dims.obs_dim,
                               action_dim=dims.action_dim, n_objectives=dims.n_objectives)
        self.inner = Learner(dataclasses.replace(cfg, method=inner_method, param_match=False),
                             self.agent_dims, [s * n + i for s in self.seeds for i in range(n)],
                             device)
        self.device = self.inner.device
        self.eager_checks = self.inner.eager_checks
        from e2m2.learn.networks import expert_actor_parameters

        per_agent = self.inner.actor_info["actor_parameters"]
        self.actor_info = {
            "actor_parameters": n * per_agent,
            "e2m2_actor_parameters": expert_actor_parameters(
                dims, cfg.hidden_sizes, cfg.num_experts, cfg.expert_hidden_sizes),
            "matched_width": None, "actor_hidden_sizes": tuple(cfg.hidden_sizes)}
        self.run_names = [f"seed {s}" for s in self.seeds]

    def sub_run_names(self, names: Sequence[str]) -> list[str]:
        """The sub-runs' names (``<run> agent <i>``, run-major) for runs ``names``; the inner
        actor is ``runs * A`` one-agent actors."""
        return [f"{name} agent {i}" for name in names for i in range(self.dims.n_agents)]

    # --- acting ---------------------------------------------------------------------------
    def act(self, obs: np.ndarray, w: np.ndarray) -> np.ndarray:
        """As :meth:`Learner.act`: ``[N, A, act]`` from ``obs [N, A, O]``, ``w [N, d]``."""
        obs = np.asarray(obs, dtype=np.float32)
        w = np.asarray(w, dtype=np.float32)
        if obs.ndim != 3 or w.ndim != 2 or len(obs) % self.runs or len(w) != len(obs):
            raise ValueError(f"act expects obs [N, A, O] and w [N, d] with N a multiple of "
                             f"{self.runs} runs, got {obs.shape} and {w.shape}")
        n, per_run = self.dims.n_agents, len(obs) // self.runs
        agent_obs = obs.reshape(self.runs, per_run, n, -1).transpose(0, 2, 1, 3).reshape(
            self.runs * n * per_run, 1, -1)
        agent_w = np.repeat(w.reshape(self.runs, 1, per_run, -1), n, axis=1).reshape(
            -1, w.shape[1])
        actions = self.inner.act(agent_obs, agent_w)  # [runs * A * per_run, 1, act]
        return np.ascontiguousarray(actions.reshape(self.runs, n, per_run, -1).transpose(
            0, 2, 1, 3).reshape(len(obs), n, -1))

    def actor_state(self, run: int) -> dict[str, Tensor]:
        """Run ``run``'s A agent actors as a one-run state dict (``policy.pt``'s)."""
        n = self.dims.n_agents
        return {name: value[run * n:(run + 1) * n].detach().cpu().clone()
                for name, value in self.inner.actor.state_dict().items()}

    def run_policy(self, run: int):
        """Run ``run``'s deterministic policy ``(obs [N, A, O], w [N, d]) -> [N, A, act]``:
        agent i's own actor on its own observation."""
        n = self.dims.n_agents
        policies = [self.inner.run_policy(run * n + i) for i in range(n)]

        def policy(obs: np.ndarray, w: np.ndarray) -> np.ndarray:
            obs = np.asarray(obs, dtype=np.float32)
            return np.concatenate([p(obs[:, i:i + 1], w) for i, p in enumerate(policies)],
                                  axis=1)
        return policy

    # --- one update iteration -----------------------------------------------------------------
    def agent_batch(self, batch: Batch) -> Batch:
        """The team's minibatch as each agent's own (``[runs * A, B, ...]``): its observation
        (also as the critic's state), its action, the team's reward, termination and w."""
        n = self.dims.n_agents
        obs, next_obs = _per_agent(batch.obs, n), _per_agent(batch.next_obs, n)
        return Batch(obs=obs, state=obs[:, :, 0], actions=_per_agent(batch.actions, n),
                     rewards=_repeat_agents(batch.rewards, n), next_obs=next_obs,
                     next_state=next_obs[:, :, 0],
                     terminated=_repeat_agents(batch.terminated, n),
                     preferences=_repeat_agents(batch.preferences, n))

    def update(self, batch: Batch) -> UpdateLogs:
        """Every agent's own update (:meth:`Learner.update` of its sub-run). Logs per run: the
        team's ``critic_loss`` / ``actor_loss`` (sums over agents), ``q_scalarised`` (mean),
        grad norms (root of the agents' squared norms), then each agent's own values."""
        logs = self.inner.update(self.agent_batch(batch))
        n, k = self.dims.n_agents, len(logs.keys)
        per_agent = logs.values.view(self.runs, n, k)
        team = []
        for j, key in enumerate(logs.keys):
            column = per_agent[:, :, j]
            if key.name.endswith("grad_norm"):
                team.append(column.square().sum(dim=1).sqrt())
            elif key.name == "q_scalarised":
                team.append(column.mean(dim=1))
            else:
                team.append(column.sum(dim=1))
        keys = tuple(logs.keys) + tuple(LogKey(key.name, i) for i in range(n)
                                        for key in logs.keys)
        values = torch.cat((torch.stack(team, dim=1), per_agent.reshape(self.runs, n * k)),
                           dim=1)
        return UpdateLogs(keys, values)


# --- outer-loop MA-TD3: one scalarised learner per fixed preference -----------------------------
def outer_loop_seed(seed: int, preference: int) -> int:
    """The seed of sub-run ``preference`` of an outer-loop run whose stream seed is ``seed``
    (``SeedSequence((seed, preference))``): a function of the two alone, so run k of a fleet
    derives the sub-run seeds it derives alone."""
    return int(np.random.SeedSequence((int(seed), int(preference))).generate_state(1)[0])


def outer_loop_preferences(cfg: AlgorithmConfig, n_objectives: int) -> np.ndarray:
    """The fixed preferences ``[P, d]`` of an outer-loop run's sub-policies: the linear grid
    of the evaluation sweep, :func:`e2m2.preferences.evaluation_sweep` of
    ``cfg.outer_loop_preferences`` points."""
    from e2m2.preferences import evaluation_sweep

    return evaluation_sweep(cfg.outer_loop_preferences, n_objectives)


def _act_nearest(actor: nn.Module, runs: int, preferences: np.ndarray, obs: np.ndarray,
                 w: np.ndarray, device: torch.device) -> np.ndarray:
    """Deterministic actions of a stack of ``runs * P`` sub-actors (sub-run ``k * P + p``):
    row ``i`` (of run ``i // (N // runs)``) is acted by its run's sub-policy ``p`` whose
    ``preferences[p]`` is nearest to ``w[i]`` (Euclidean; a tie goes to the lower ``p``), as it
    was trained: its actor conditioned on its own ``w_p`` (``w[i]`` only chooses it).

    Rows are grouped by sub-run and padded to the largest group, so the actor runs once; a
    training step (one copy per sub-run, at its own ``w_p``) is ``[runs * P, 1]`` rows."""
    obs = np.asarray(obs, dtype=np.float32)
    w = np.asarray(w, dtype=np.float32)
    if obs.ndim != 3 or w.ndim != 2 or len(obs) % runs or len(w) != len(obs):
        raise ValueError(f"act expects obs [N, A, O] and w [N, d] with N a multiple of "
                         f"{runs} runs, got {obs.shape} and {w.shape}")
    n_pref = len(preferences)
    distance = np.linalg.norm(w[:, None, :].astype(np.float64) - preferences[None], axis=-1)
    nearest = distance.argmin(axis=1)
    sub = np.arange(len(obs)) // (len(obs) // runs) * n_pref + nearest
    order = np.argsort(sub, kind="stable")
    counts = np.bincount(sub, minlength=runs * n_pref)
    starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
    slot = np.empty(len(obs), dtype=np.int64)
    slot[order] = np.arange(len(obs)) - starts[sub[order]]
    width = int(counts.max())
    obs_t = torch.zeros((runs * n_pref, width, *obs.shape[1:]))
    w_t = torch.zeros((runs * n_pref, width, w.shape[1]))
    index = (torch.as_tensor(sub), torch.as_tensor(slot))
    obs_t[index] = torch.as_tensor(obs)
    w_t[index] = torch.as_tensor(preferences[nearest], dtype=torch.float32)
    with torch.inference_mode():
        actions = actor(obs_t.to(device), w_t.to(device)).float().cpu()
    return actions[index].contiguous().numpy()


class OuterLoopLearner(_SubRunLearner):
    """MOMA-AC's outer-loop MA-TD3 for a fleet of runs: per run, P separate scalarised MA-TD3
    learners, sub-policy ``p`` trained only on the fixed preference ``w_p`` of
    :func:`outer_loop_preferences`; the union of their P policies is the run's front.

    Sub-policy ``p`` is a MOMA-TD3 learner (the multi-head actor, parameter-matched as
    ``moma-td3`` is, twin vector critics, the same update) fed only transitions collected
    under ``w_p``. Because ``w_p`` is fixed, the scalarised TD target ``w_p . y`` is exactly
    scalar TD3's target on the scalar reward ``w_p . r``: the clipped double-Q takes the critic
    of lower ``w_p . Q_j'`` (:func:`e2m2.learn.learner.pessimistic_target`), the one scalar
    TD3's ``min_j`` takes, so ``w_p . y = w_p . r + gamma (1 - terminated) min_j w_p . Q_j'``;
    and the actor maximises ``w_p . Q_1`` as scalar TD3's maximises ``Q_1``. This is
    scalarised MA-TD3 with a vector-valued critic (regressed per objective; its
    ``w_p``-projection is the scalar critic).

    Built on the fleet machinery as :class:`IndependentLearner` is: sub-policy ``p`` of run
    ``k`` is sub-run ``k * P + p`` of one inner :class:`Learner`, so everything the fleet
    guarantees between runs (own initialisation, target noise, replay, losses, clipping,
    finite checks) holds between sub-policies. Sub-run seeds are
    :func:`outer_loop_seed` ``(seed, p)``. This class offers the :class:`Learner` interface the
    loop uses; batches and env copies are ``runs * P`` sub-runs, copy ``k * P + p`` at ``w_p``.
    """

    def __init__(self, cfg: AlgorithmConfig, dims: Dims, seeds: int | Sequence[int],
                 device: str | torch.device = "cpu"):
        import dataclasses

        self.cfg = cfg
        self.dims = dims
        self.seeds = fleet_seeds(seeds)
        self.runs = len(self.seeds)
        self.preferences = outer_loop_preferences(cfg, dims.n_objectives)
        """``[P, d]``: sub-policy ``p``'s fixed preference ``w_p``."""
        self.sub_policies = n_pref = len(self.preferences)
        inner_method = multi_head_method(cfg.spec.backbone)
        self.inner = Learner(dataclasses.replace(cfg, method=inner_method), dims,
                             [outer_loop_seed(s, p) for s in self.seeds for p in range(n_pref)],
                             device)
        self.device = self.inner.device
        self.eager_checks = self.inner.eager_checks
        info = self.inner.actor_info
        self.actor_info = {**info, "actor_parameters": n_pref * info["actor_parameters"],
                           "sub_policies": n_pref,
                           "sub_policy_parameters": info["actor_parameters"]}
        self.run_names = [f"seed {s}" for s in self.seeds]

    def sub_run_names(self, names: Sequence[str]) -> list[str]:
        """The sub-runs' names (``<run> preference <p>``, run-major) for runs ``names``; the
        inner actor is ``runs * P`` sub-actors."""
        return [f"{name} preference {p}" for name in names for p in range(self.sub_policies)]

    # --- acting ---------------------------------------------------------------------------
    def act(self, obs: np.ndarray, w: np.ndarray) -> np.ndarray:
        """As :meth:`Learner.act` (``[N, A, act]`` from ``obs [N, A, O]``, ``w [N, d]``, rows
        run-major): each row is acted by its run's sub-policy whose fixed ``w_p`` is nearest to
        the row's ``w`` (exactly ``w_p`` for the training copies; a tie goes to the lower
        ``p``), conditioned on that ``w_p``, the only preference it was trained on."""
        return _act_nearest(self.inner.actor, self.runs, self.preferences, obs, w, self.device)

    def actor_state(self, run: int) -> dict[str, Tensor]:
        """Run ``run``'s P sub-actors as a one-run state dict (``policy.pt``'s)."""
        n = self.sub_policies
        return {name: value[run * n:(run + 1) * n].detach().cpu().clone()
                for name, value in self.inner.actor.state_dict().items()}

    def run_policy(self, run: int):
        """Run ``run``'s deterministic policy ``(obs [N, A, O], w [N, d]) -> [N, A, act]``
        (CPU, fp32): the sub-policy nearest to each row's ``w``, as :meth:`act`."""
        actor, _ = build_actor(self.inner.cfg, self.dims, self.sub_policies)
        actor.load_state_dict(self.actor_state(run))
        actor.eval()
        cpu = torch.device("cpu")

        def policy(obs: np.ndarray, w: np.ndarray) -> np.ndarray:
            return _act_nearest(actor, 1, self.preferences, obs, w, cpu)
        return policy

    # --- one update iteration -----------------------------------------------------------------
    def update(self, batch: Batch) -> UpdateLogs:
        """Every sub-policy's own update (:meth:`Learner.update` of its sub-run) on a batch of
        ``[runs * P, B, ...]`` (sub-run ``k * P + p`` from sub-policy ``p``'s own replay). Logs
        per run: each statistic's mean over the run's P sub-policies."""
        logs = self.inner.update(batch)
        n = self.sub_policies
        values = logs.values.view(self.runs, n, len(logs.keys)).mean(dim=1)
        return UpdateLogs(logs.keys, values)
