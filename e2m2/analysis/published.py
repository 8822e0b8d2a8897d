"""MOMA-AC's published MOMA-TD3 results on its MaMuJoCo suite: the one place they are written.

Callaghan, Mason and Mannion, "MOMA-AC: A preference-driven actor-critic framework for
continuous multi-objective multi-agent reinforcement learning", arXiv 2511.18181 (2025);
Neurocomputing 664 (2026) 132032. Its results table gives, per task, the final expected
utility (EUM) and hypervolume (HV) of MOMA-TD3 as mean (std) over its 10 seeds, after 500k
steps, with the front of 100 preferences x 5 deterministic episodes and the hypervolume's
reference point (-1000, -1000). :data:`MOMA_TD3` copies those MOMA-TD3 cells as printed
(strings, so that their precision is kept: ``2.193e6`` is not ``2.19e6``), each under this
project's name of the scenario (:mod:`e2m2.envs.registry`; MOMA-AC names a task by its robot
and number of agents).

:func:`e2m2.analysis.sets.published_markdown` puts this project's suite sets beside them
(``results/README.md``). Imports nothing outside the standard library.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from e2m2.methods import BASELINE, CANDIDATE, METHOD_SPECS

PAPER = ("Callaghan, Mason and Mannion, MOMA-AC, arXiv 2511.18181 "
         "(Neurocomputing 664, 132032), results table, MOMA-TD3 rows")
"""The source of :data:`MOMA_TD3`, as the table's notes cite it."""
PAPER_URL = "https://arxiv.org/abs/2511.18181"
"""Where the paper is."""
SEEDS = 10
"""MOMA-AC's seeds per task."""
STEPS = 500_000
"""MOMA-AC's training steps per run."""
PROFILE = "suite"
"""This project's profile of MOMA-AC's protocol: its sets are the ones compared with the
published cells, and each of their runs is rolled out on :data:`EUM_WEIGHTS` too."""
EUM_WEIGHTS = 50
"""The weights of MOMA-AC's expected utility: 50 equally spaced ones (its front comes from
100 preferences x 5 episodes). Not confirmed against the paper's text here (the stored copy of
its arXiv HTML holds only the abstract and the start of the introduction); this project's grid
of that size is its linear sweep, w_speed from 0.01 to 0.99 (:func:`e2m2.preferences.
evaluation_sweep`), so the grid's ends are this project's too. ``python -m e2m2 moma-ac-eum``
rolls a run's final policy out on it (``eum_sweep.csv``)."""


@dataclass(frozen=True)
class Published:
    """One task's published MOMA-TD3 cells: mean and std over :data:`SEEDS` seeds, as printed."""

    env: str
    """This project's scenario (a key of :data:`e2m2.envs.registry.SCENARIOS`)."""
    task: str
    """MOMA-AC's name of the task (robot and number of agents)."""
    eum_mean: str
    eum_std: str
    hv_mean: str
    hv_std: str

    def value(self, cell: str) -> float:
        """A cell (``"eum_mean"``, ``"eum_std"``, ``"hv_mean"``, ``"hv_std"``) as a number."""
        return float(getattr(self, cell))


MOMA_TD3: tuple[Published, ...] = (
    Published("HalfCheetah-2x3", "HalfCheetah (x2)", "1966.52", "260.62", "3.45e6", "2.12e5"),
    Published("HalfCheetah-6x1", "HalfCheetah (x6)", "1638.05", "586.89", "2.94e6", "6.15e5"),
    Published("Hopper-3x1", "Hopper (x3)", "447.33", "224.99", "2.193e6", "6.239e5"),
    Published("Walker2d-2x3", "Walker (x2)", "446.50", "338.22", "1.867e6", "6.92e5"),
)
"""MOMA-AC's MOMA-TD3 per task, in its table's order."""

COMPARED_METHODS = (BASELINE, CANDIDATE,
                    *(spec.name for spec in METHOD_SPECS.values()
                      if spec.actor == "independent" or spec.outer_loop))
"""This project's methods in the table, in its row order (MOMA-AC's baselines IND MO-TD3 and
outer-loop MA-TD3 included)."""

RESULTS_FOLDERS = {"HalfCheetah-2x3": "results/suite",
                   "HalfCheetah-6x1": "results/suite-halfcheetah-6x1",
                   "Hopper-3x1": "results/suite-hopper", "Walker2d-2x3": "results/suite-walker2d"}
"""The set folder (``RESULTS=``) of each scenario's E2M2 and MOMA-TD3 runs: where the command
that trains a missing one writes."""
BASELINES_FOLDERS = {env: "results/baselines" if env == "HalfCheetah-2x3" else f"{folder}-baselines"
                     for env, folder in RESULTS_FOLDERS.items()}
"""The set folder of each scenario's IND MO-TD3 and MA-TD3 runs: a set of their own (a set is
trained from one commit, so a method is never added to a set trained earlier)."""

TRAIN_FIRST = tuple(spec.name for spec in METHOD_SPECS.values() if spec.outer_loop)
"""Methods that the command training a set folder names first in METHODS (make starts fleets
in that order): an outer-loop run stacks 5 sub-policies per seed, so its fleets take the
longest (on HalfCheetah-2x3 more than twice IND MO-TD3's, which stacks one sub-run per agent)
and go first, and the shorter ones fill the other core behind them."""
BASELINES_FLEET_SIZE = 1
"""FLEET_SIZE of the command that trains a scenario's IND MO-TD3 and MA-TD3: each of their
seeds is already a stack of sub-runs (one per agent; one per fixed preference of the grid).
``make plan`` on HalfCheetah-2x3 (``make -j2``, a 2-core AMD EPYC with AVX512-BF16 that trained
two other fleets meanwhile, so each estimate moves by 10-25% between calls) estimated one fleet
per method at ~9.9-10.7 h in bf16 (~20.4 h in fp32), MA-TD3's fleet alone on a core at the end;
runs of one seed, MA-TD3's first, at ~7.5-7.6 h in bf16 (~14.4 h in fp32), fleets of 2 at
~8.3-8.5 h in bf16 (~13.4 h in fp32): within the noise of each other."""


def results_folder(env: str, method: str) -> str:
    """Where the command that trains ``method`` on ``env`` writes (:data:`RESULTS_FOLDERS`,
    :data:`BASELINES_FOLDERS`)."""
    return (RESULTS_FOLDERS if method in (BASELINE, CANDIDATE) else BASELINES_FOLDERS)[env]


def train_command(env: str, methods: Sequence[str]) -> str:
    """The ``make`` command that trains ``methods`` (of one set folder, :func:`results_folder`)
    on ``env`` under this profile, both cores busy: one make for all of them, outer-loop
    methods first (:data:`TRAIN_FIRST`), the baselines in runs of one seed
    (:data:`BASELINES_FLEET_SIZE`)."""
    folders = {results_folder(env, method) for method in methods}
    if len(folders) != 1:
        raise ValueError(f"methods={list(methods)!r} are not allowed together: they train into "
                         f"{', '.join(sorted(folders)) or 'no folder'}, one set folder each")
    (folder,) = folders
    ordered = sorted(methods, key=lambda method: method not in TRAIN_FIRST)
    names = ordered[0] if len(ordered) == 1 else '"' + " ".join(ordered) + '"'
    fleet = (f" FLEET_SIZE={BASELINES_FLEET_SIZE}" if folder == BASELINES_FOLDERS[env] else "")
    return (f"make -j2 reproduce PROFILE={PROFILE} ENV_NAME={env} METHODS={names}{fleet} "
            f"RESULTS={folder}")
