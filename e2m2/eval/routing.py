"""What an E2M2 router learned: its weights over the simplex, and expert ablations.

E2M2's router ``alpha_i(w) = softmax(W_i w + b_i)`` (paper eq. 1) sees only the preference, so
:func:`router_weights` reads it straight off the final actor on a grid of the simplex: no
rollout. Whether an expert *matters* needs rollouts: :func:`expert_ablations` re-evaluates the
policy over a preference sweep with one agent's blend overridden,

- ``only``: agent i's alpha forced one-hot on expert m (agent i acts with that expert alone);
- ``without``: expert m's weight zeroed and the rest renormalised (the policy had m removed);

every other agent keeps its own router, and ``none`` is the policy itself. Each variant is
scored by the run's own metrics (:func:`e2m2.metrics.sweep_metrics`, the run's reference
point) against the unablated policy on the same evaluation starts.

The overridden policy (:func:`blended_policy`) is built from the actor's own
``route``, ``features`` and ``experts``, blended exactly as its ``forward`` blends, so the
``none`` variant acts as ``learner.act`` does, bit for bit.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numpy as np
import pandas as pd
import torch
from torch import Tensor
from tqdm.auto import tqdm

from e2m2.config import ConfigError, RunConfig
from e2m2.eval.rollout import rollout_threads
from e2m2.eval.sweep import Policy, SweepEvaluator
from e2m2.metrics import sweep_metrics
from e2m2.preferences import evaluation_sweep
from e2m2.runs import preference_column, return_column

ABLATIONS = ("none", "only", "without")
"""Ablation kinds: the policy itself, agent i with expert m alone, agent i without expert m."""
ROUTER_GRID_POINTS = 101
"""Default grid of :func:`router_weights`: w_0 = 0, 0.01, ..., 1 (the simplex's two ends
included; a softmax is cheap, so the grid can be fine)."""
ABLATION_PREFERENCES = 21
"""Default sweep of :func:`expert_ablations`: 21 preferences of the paper's linear sweep
([0.01, 0.99] to [0.99, 0.01]), one episode each. One Ant-2x4 variant is then 21 episodes,
and a run of 2 agents x 4 experts has 17 variants (a few minutes on a CPU)."""

AlphaOverride = Callable[[Tensor], Tensor]
"""``alpha [runs, B, A, M] -> alpha'`` of the same shape: the blend the experts are mixed by."""

class RoutedActor(Protocol):
    """What this module reads of an actor with experts (E2M2's
    :class:`e2m2.learn.networks.ExpertActor`): its router, trunk features and experts."""

    dims: Any
    runs: int
    num_experts: int

    def route(self, w: Tensor) -> Tensor: ...
    def features(self, obs: Tensor, w: Tensor) -> Tensor: ...
    def experts(self, features: Tensor) -> Tensor: ...
    def single_run(self, run: int) -> RoutedActor: ...
    def eval(self) -> RoutedActor: ...


Source = Any
"""An actor with experts (:class:`RoutedActor`, any number of runs) or a learner whose
``.actor`` is one. A run folder's policy is loaded downstream, by
:func:`e2m2.learn.policy.load_policy`."""


# --- resolving what to analyse ----------------------------------------------------------------
def _not_e2m2(where: str, method: str) -> ConfigError:
    return ConfigError(f"{where} is a {method} run: its actor has no experts and no router; "
                       "routing and expert ablations need a method with experts (e2m2, "
                       "e2m2-ddpg)")


def _has_router(actor: Any) -> bool:
    return all(hasattr(actor, name) for name in ("route", "features", "experts", "num_experts"))


def _resolve(source: Source, cfg: RunConfig | None, run: int) -> RoutedActor:
    """The one-run actor with experts (CPU, eval mode) of ``source``: an actor itself (run
    ``run`` of a fleet actor) or a learner's (:meth:`run_actor`)."""
    if isinstance(source, str | os.PathLike):
        raise ConfigError(f"{os.fspath(source)!r} is a path: pass its learner, "
                          "e2m2.learn.policy.load_policy(run_dir) -> (learner, cfg)")
    if cfg is not None and not cfg.algorithm.spec.has_experts:
        raise _not_e2m2("the given learner", cfg.method)
    if _has_router(source):
        actor = source
        if actor.runs != 1:
            actor = actor.single_run(run)
        return actor.eval()
    inner = getattr(source, "actor", None)
    if not _has_router(inner):
        method = cfg.method if cfg is not None else type(inner if inner is not None
                                                         else source).__name__
        raise _not_e2m2("the given learner", method)
    if not 0 <= run < getattr(source, "runs", 1):
        raise ValueError(f"run={run!r} is not allowed: 0 <= run < {source.runs}")
    return source.run_actor(run)


# --- router weights ---------------------------------------------------------------------------
def router_weights(source: Source, n_preferences: int = ROUTER_GRID_POINTS,
                   objective_names: Sequence[str] | None = None, *,
                   cfg: RunConfig | None = None, run: int = 0) -> pd.DataFrame:
    """``alpha_i(w)`` of every agent and expert on ``n_preferences`` points of the 2-objective
    simplex, ``w_0`` from 0 to 1 (both ends included), computed from the router alone.

    Args:
        source: an actor with experts, or a learner (a run folder's: :func:`e2m2.learn.
            policy.load_policy`).
        n_preferences: grid points, ``>= 2``.
        objective_names: names of the 2 objectives (the ``w_<objective>`` columns); default
            the run's scenario's, else ``objective0``, ``objective1``.
        cfg: the run's config, when ``source`` is a learner (names its objectives and
            refuses a method without experts).
        run: which run of a fleet learner.

    Returns:
        Long form, one row per (preference, agent, expert), preference-major: ``pref_index``,
        ``w_<objective>`` (one column each), ``agent``, ``expert``, ``alpha`` (each
        (preference, agent)'s alphas sum to 1).

    Raises:
        ConfigError: a run of a method without experts (MOMA-TD3, ...).
    """
    if not (isinstance(n_preferences, int | np.integer) and n_preferences >= 2):
        raise ValueError(f"n_preferences={n_preferences!r} is not allowed: an integer >= 2")
    actor = _resolve(source, cfg, run)
    names = _objective_names(actor, cfg, objective_names)
    prefs = evaluation_sweep(int(n_preferences), actor.dims.n_objectives, low=0.0, high=1.0)
    with torch.inference_mode():
        alpha = actor.route(torch.as_tensor(prefs, dtype=torch.float32).unsqueeze(0))[0]
    alpha = alpha.double().numpy()  # [n, A, M]
    n, n_agents, n_experts = alpha.shape
    index = np.indices((n, n_agents, n_experts)).reshape(3, -1)
    columns: dict[str, Any] = {"pref_index": index[0]}
    columns.update({preference_column(o): prefs[index[0], k] for k, o in enumerate(names)})
    columns.update({"agent": index[1], "expert": index[2], "alpha": alpha.reshape(-1)})
    return pd.DataFrame(columns)


def _objective_names(actor: RoutedActor, cfg: RunConfig | None,
                     names: Sequence[str] | None) -> list[str]:
    d = actor.dims.n_objectives
    if names is None:
        if cfg is not None:
            from e2m2.envs import get_scenario

            names = get_scenario(cfg.env).objective_names
        else:
            names = [f"objective{k}" for k in range(d)]
    names = [str(x) for x in names]
    if len(names) != d:
        raise ValueError(f"objective_names={names!r} is not allowed: {d} names, one per "
                         "objective")
    return names


# --- the policy with an alpha override --------------------------------------------------------
def ablated_alpha(alpha: Tensor, agent: int | None = None, expert: int | None = None,
                  ablation: str = "none") -> Tensor:
    """``alpha [runs, B, A, M]`` with agent ``agent``'s blend ablated (a new tensor).

    ``only``: one-hot on ``expert``; ``without``: ``expert`` zeroed and the others renormalised
    to sum 1 (where the router put all its weight on ``expert``, so that the others underflow
    to 0, they share it equally); ``none``: unchanged.
    """
    if ablation not in ABLATIONS:
        raise ValueError(f"ablation={ablation!r} is not allowed: one of {', '.join(ABLATIONS)}")
    if ablation == "none":
        return alpha
    n_agents, n_experts = alpha.shape[-2:]
    if not (isinstance(agent, int | np.integer) and 0 <= agent < n_agents):
        raise ValueError(f"agent={agent!r} is not allowed: an integer in [0, {n_agents})")
    if not (isinstance(expert, int | np.integer) and 0 <= expert < n_experts):
        raise ValueError(f"expert={expert!r} is not allowed: an integer in [0, {n_experts})")
    out = alpha.clone()
    if ablation == "only":
        out[..., agent, :] = 0.0
        out[..., agent, expert] = 1.0
        return out
    if n_experts < 2:
        raise ValueError("ablation='without' needs at least 2 experts (the rest take over)")
    rest = out[..., agent, :].clone()
    rest[..., expert] = 0.0
    total = rest.sum(dim=-1, keepdim=True)
    uniform = torch.full_like(rest, 1.0 / (n_experts - 1))
    uniform[..., expert] = 0.0
    out[..., agent, :] = torch.where(total > 0, rest / total.clamp_min(torch.finfo(
        rest.dtype).tiny), uniform)
    return out


def blended_policy(actor: RoutedActor, override: AlphaOverride | None = None) -> Policy:
    """The deterministic policy ``(obs [N, A, O], w [N, d]) -> [N, A, act]`` of a one-run
    actor with experts whose experts are blended by ``override(route(w))`` instead of ``route(w)``.

    The trunk features, the experts' candidate actions and the router come from the actor's
    own methods; the blend is :meth:`ExpertActor.forward_with_routing`'s, so without an
    override the actions are the actor's own.
    """
    if actor.runs != 1:
        raise ValueError(f"blended_policy needs a one-run actor, got runs={actor.runs}")

    def policy(obs: np.ndarray, w: np.ndarray) -> np.ndarray:
        obs_t = torch.as_tensor(np.asarray(obs, dtype=np.float32)).unsqueeze(0)
        w_t = torch.as_tensor(np.asarray(w, dtype=np.float32)).unsqueeze(0)
        with torch.inference_mode():
            alpha = actor.route(w_t)
            if override is not None:
                alpha = override(alpha)
            candidates = actor.experts(actor.features(obs_t, w_t))  # [1, A, B, M, act]
            blend = alpha.to(candidates.dtype).transpose(1, 2).unsqueeze(-1)
            actions = (blend * candidates).sum(dim=3).transpose(1, 2)
            return actions[0].float().contiguous().numpy()
    return policy


def ablation_policy(actor: RoutedActor, agent: int | None = None, expert: int | None = None,
                    ablation: str = "none") -> Policy:
    """:func:`blended_policy` with :func:`ablated_alpha`'s override (``none``: the policy)."""
    shape = (1, 1, actor.dims.n_agents, actor.num_experts)
    ablated_alpha(torch.full(shape, 1.0 / actor.num_experts), agent, expert,
                  ablation)  # checks the arguments now, not in the first rollout step
    if ablation == "none":
        return blended_policy(actor)
    return blended_policy(actor, lambda alpha: ablated_alpha(alpha, agent, expert, ablation))


def ablation_variants(n_agents: int, n_experts: int) -> list[tuple[str, int | None, int | None]]:
    """``(ablation, agent, expert)`` of every variant: ``none`` first, then per agent and
    expert ``only`` and ``without`` (``without`` only with 2 or more experts)."""
    kinds = ("only", "without") if n_experts > 1 else ("only",)
    return [("none", None, None)] + [(kind, i, m) for i in range(n_agents)
                                     for m in range(n_experts) for kind in kinds]


# --- ablations over a preference sweep --------------------------------------------------------
ABLATION_COLUMNS = ("agent", "expert", "ablation", "hypervolume", "hv_change", "hv_change_rel",
                    "eum", "eum_change", "cardinality", "sparsity")
"""Leading columns of :func:`expert_ablations`' frame; one ``return_<objective>`` per objective
follows."""


def expert_ablations(source: Source, cfg: RunConfig | None = None,
                     n_preferences: int = ABLATION_PREFERENCES,
                     episodes_per_preference: int = 1, progress: bool = True,
                     run: int = 0) -> pd.DataFrame:
    """Every expert ablation of one E2M2 run, evaluated over a preference sweep.

    The preferences are the paper's linear sweep (:func:`e2m2.preferences.evaluation_sweep`,
    default 21 points), each rolled out ``episodes_per_preference`` times from the run's
    evaluation seeds (the same starts for every variant); each variant is scored by
    :func:`e2m2.metrics.sweep_metrics` with the run's reference point. A tqdm bar counts the
    variants (:func:`ablation_variants`).

    Args:
        source: an actor with experts, or a learner (a run folder's: :func:`e2m2.learn.
            policy.load_policy`).
        cfg: the run's config (env, eval seed, observations, reference point).
        run: which run of a fleet learner.

    Returns:
        One row per variant (:data:`ABLATION_COLUMNS`, then ``return_<objective>``): agent
        and expert (empty for ``none``), ablation, the sweep's hypervolume, its change from
        ``none`` (absolute, and relative to ``none``'s; NaN when that is 0), EUM and its
        change, cardinality, sparsity, and each objective's return averaged over the sweep.

    Raises:
        ConfigError: a run of a method without experts, or a learner without ``cfg``.
    """
    if not (isinstance(n_preferences, int | np.integer) and n_preferences >= 1):
        raise ValueError(f"n_preferences={n_preferences!r} is not allowed: an integer >= 1")
    if cfg is None:
        raise ConfigError("expert_ablations needs the run's config: pass cfg=... with the "
                          "learner or the actor")
    actor = _resolve(source, cfg, run)
    prefs = evaluation_sweep(int(n_preferences), actor.dims.n_objectives)
    evaluator = SweepEvaluator(cfg.env, prefs, episodes_per_preference, cfg.eval_seed,
                               observations=cfg.observations)
    variants = ablation_variants(actor.dims.n_agents, actor.num_experts)
    rows = []
    with tqdm(total=len(variants), desc=f"ablations ({cfg.env} seed {cfg.seed})",
              unit="variant", disable=not progress) as bar, \
            rollout_threads(cfg.torch_threads):
        for ablation, agent, expert in variants:
            sweep = evaluator.run(ablation_policy(actor, agent, expert, ablation))
            metrics = sweep_metrics(sweep.returns, sweep.preferences, cfg.reference_point)
            row: dict[str, Any] = {"agent": agent, "expert": expert, "ablation": ablation,
                                   **metrics}
            row.update({return_column(o): float(v) for o, v in
                        zip(sweep.objective_names, sweep.returns.mean(axis=0), strict=True)})
            rows.append(row)
            bar.update(1)
    frame = pd.DataFrame(rows)
    base = frame.iloc[0]
    frame["hv_change"] = frame["hypervolume"] - base["hypervolume"]
    frame["hv_change_rel"] = (frame["hv_change"] / base["hypervolume"]
                              if base["hypervolume"] != 0 else np.nan)
    frame["eum_change"] = frame["eum"] - base["eum"]
    frame = frame.astype({"agent": "Int64", "expert": "Int64"})
    returns = [c for c in frame.columns if c.startswith("return_")]
    return frame[[*ABLATION_COLUMNS, *returns]]
