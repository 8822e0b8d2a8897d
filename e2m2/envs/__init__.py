"""Multi-objective multi-agent environments: MaMuJoCo scenarios and an analytic task.

Public API::

    env = e2m2.envs.make("Ant-2x4")                 # PettingZoo ParallelEnv, vector rewards
    benv = e2m2.envs.make_batched("Ant-2x4", 8)     # N copies behind one array API

Modules: ``registry`` (scenarios and objectives) and ``robots`` (per-robot physics terms) are
plain data; ``base`` (the batched API) and ``analytic`` (the closed-form task) are pure numpy;
``mamujoco`` (the reference ParallelEnv), ``batched`` (the fast stepper) and
``analytic_parallel`` import MuJoCo, Gymnasium or PettingZoo, so ``make`` and ``make_batched``
import them only when called: importing this package stays light. A new robot is a
``RobotSpec`` in ``robots`` plus a ``Scenario`` in ``registry``.
"""

from __future__ import annotations

from typing import Any

from e2m2.envs.registry import OBSERVATIONS, SCENARIOS, Objective, Scenario, get_scenario

__all__ = ["OBSERVATIONS", "SCENARIOS", "Objective", "Scenario", "get_scenario", "make",
           "make_batched"]


def make(name: str, observations: str = "paper", **options: Any):
    """The scenario ``name`` as a PettingZoo ParallelEnv with vector rewards.

    ``observations`` picks the observation set (:data:`~e2m2.envs.registry.OBSERVATIONS`):
    ``paper`` (the scenario's options) or ``mamujoco`` (MaMuJoCo's defaults, MOMA-AC's).
    ``options`` override the scenario's MaMuJoCo options (``agent_obsk``,
    ``local_categories``, ``global_categories``, ...) or are passed to Gymnasium's robot
    (``ctrl_cost_weight``, ...). For ``Analytic-2``: ``n_agents``, ``horizon``.
    """
    scenario = get_scenario(name)
    if scenario.kind == "analytic":
        from e2m2.envs.analytic_parallel import AnalyticParallelEnv

        scenario.observation_options(observations)  # validated; the analytic task has one
        return AnalyticParallelEnv(scenario, **options)
    from e2m2.envs.mamujoco import MultiObjectiveMaMuJoCo

    return MultiObjectiveMaMuJoCo(scenario, observations, **options)


def make_batched(name: str, num_envs: int, autoreset: bool = True, observations: str = "paper",
                 **options: Any):
    """``num_envs`` copies of scenario ``name`` stepped together (arrays in, arrays out);
    ``observations`` as in :func:`make`."""
    scenario = get_scenario(name)
    if scenario.kind == "analytic":
        from e2m2.envs.analytic import BatchedAnalytic

        scenario.observation_options(observations)  # validated; the analytic task has one
        return BatchedAnalytic(scenario, num_envs, autoreset=autoreset, **options)
    from e2m2.envs.batched import BatchedMaMuJoCo

    return BatchedMaMuJoCo(scenario, num_envs, autoreset=autoreset, observations=observations,
                           **options)
