"""``make reproduce``'s plan: what is done, what is left, and about how long it will take.

``print_plan`` lists every (method, seed) run of a reproduction as complete (``run.json``),
partial (it resumes) or to do, and whether its preference sweep (``sweep.csv``) and the figures
exist; then it estimates the remaining time from a short calibration on this machine. Each
method's seeds train as fleets of ``fleet_size`` runs (``make reproduce``'s ``FLEET_SIZE``,
default all of them), so the calibration times fleets:

- per method and fleet size, at the profile's network sizes and precision: ~300 fleet steps
  (half random warm-up, half acting with the untrained actor, each stored in the replay) and
  ~60 fleet updates at the profile's batch size, one torch thread (as training runs), the
  fastest of 6 blocks of 10 counting (other load only ever slows a block down);
- one batched evaluation step over the profile's evaluation sweep, scaled to a full sweep on
  the assumption that every episode runs to the time limit (an upper bound: a policy that
  falls ends its episodes early);
- a fixed start-up cost per notebook (kernel start and imports).

The wall time of ``make -j<jobs>`` places the fleets in make's order, each on the first free
core (:func:`jobs_wall_s`). When that leaves cores idle as the fleets end at different times
and no fleet has started yet, the plan also calibrates smaller fleets and advises the
``FLEET_SIZE`` and order of ``METHODS`` that finish soonest (:func:`balanced_regrouping`):
e.g. MOMA-AC's outer-loop MA-TD3 stacks 5 sub-policies per seed, so its fleet of 3 seeds takes
more than twice as long as IND MO-TD3's (2 agents per seed) beside it.

Nothing is written. The calibration takes a few seconds and is skipped when nothing is left
to train or sweep.
"""

from __future__ import annotations

import dataclasses
import heapq
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from e2m2.analysis import published
from e2m2.config import (
    METHODS,
    PROFILE_SWEEP_PREFERENCES,
    ConfigError,
    RunConfig,
    build_config,
)
from e2m2.runs import (
    EUM_SWEEP_FILE,
    POLICY_FILE,
    RUN_FILE,
    SWEEP_FILE,
    RunDir,
    check_joins_set,
    check_profile,
    checkpoint_step,
    fleet_dir,
)

NOTEBOOK_START_S = 5.0
"""Assumed start-up cost of one papermill notebook: kernel start and package imports."""
CALIBRATION_ENV_STEPS = 300
"""Environment steps timed per method (half random actions, half the untrained actor)."""
CALIBRATION_UPDATES = 60
"""Learner updates timed per method (after 3 untimed ones)."""
CALIBRATION_UPDATE_BLOCKS = 6
"""The timed updates run in this many blocks (of an even number of updates, so that each holds
as many actor steps), and the fastest block's rate is the update's (:func:`fastest_block_s`):
what else runs on the machine only adds CPU time (shared caches and memory bandwidth). Measured
with two paper fleets of 5 training beside the calibration on a 2-core AMD EPYC (bf16): a paper
E2M2 fleet of 5 came out at 25-30 fleet steps/s from the mean of all 60 updates and 33-42 from
the fastest block (3 calibrations each, evaluations left out), against the ~34 per second
(evaluations included) that such a fleet trains at on a core of its own."""
CALIBRATION_EVAL_STEPS = 10
"""Batched evaluation steps timed per method (all sweep copies at once)."""


@dataclass(frozen=True)
class Calibration:
    """Seconds per unit of work for one method and fleet size on this machine, now."""

    random_step_s: float
    """One warm-up step of the fleet (random actions) and its replay insertion."""
    policy_step_s: float
    """One fleet step acting with the actor (plus exploration) and its insertion."""
    update_s: float
    """One fleet update (critic step; actor step every policy_delay)."""
    eval_copy_step_s: float
    """One evaluation step of one (preference, episode) copy in the batched sweep."""


@dataclass(frozen=True)
class RunPlan:
    """One (method, seed) of the reproduction and what is left of it."""

    method: str
    seed: int
    config: RunConfig
    complete: bool
    """``run.json`` exists: training is done (shipped results count)."""
    resume_step: int
    """Steps already trained: 0 unless a checkpoint exists, then the step of the newest
    checkpoint file (else the last evaluation)."""
    swept: bool
    """``sweep.csv`` exists."""
    fleet: tuple[int, ...] = ()
    """The seeds of the fleet this run trains in (itself alone when empty)."""
    eum_to_do: bool = False
    """The run is of MOMA-AC's profile and has no ``eum_sweep.csv`` yet: its final policy is
    still to be rolled out on MOMA-AC's EUM weights (``python -m e2m2 moma-ac-eum``)."""
    training_pid: int | None = None
    """The pid of a live process training the run now (:meth:`e2m2.runs.RunDir.training_pid`;
    None: none, or it cannot be told here); ``resume_step`` is then its last checkpoint's."""

    @property
    def run(self) -> RunDir:
        """The run's folder."""
        return RunDir(self.config.run_dir())


def parse_words(text: str | Sequence[str]) -> list[str]:
    """``"a b"`` or ``"a,b"`` (or a list of such) -> ``["a", "b"]`` (method names)."""
    if isinstance(text, str):
        return text.replace(",", " ").split()
    return [word for item in text for word in parse_words(str(item))]


def check_analysis_parameters(env: str, seeds: Sequence[int],
                              render_steps: Any = None, routing_preferences: Any = None,
                              routing_episodes: Any = None, shift: Any = None,
                              shift_seed: Any = None) -> None:
    """The parameters of ``make reproduce``'s steps after training, checked before any
    training as the notebooks check them (None: not given): ``02``'s ``render_steps``
    (``RENDER_STEPS``), ``04``'s preferences and episodes (``ROUTING_PREFERENCES``,
    ``ROUTING_EPISODES``), ``05``'s schedule for ``env`` (``SHIFT``) and seed
    (``SHIFT_SEED``), which must be one of ``seeds``: 05 reads that seed's E2M2 and MOMA-TD3
    runs, and make would train a seed outside the set to give them. An unknown ``env`` is
    left to the plan's own check. Raises :class:`ConfigError` naming the value."""
    from e2m2.envs.registry import SCENARIOS
    from e2m2.launch.inputs import integer_parameter

    if render_steps is not None:
        integer_parameter("render_steps", render_steps, 0)
    if routing_preferences is not None:
        integer_parameter("routing_preferences", routing_preferences, 2)
    if routing_episodes is not None:
        integer_parameter("routing_episodes", routing_episodes, 1)
    if shift is not None and env in SCENARIOS:
        from e2m2.eval.shift import parse_shift
        from e2m2.preferences import PreferenceError

        try:
            parse_shift(shift, env, what="shift")
        except PreferenceError as err:
            raise ConfigError(str(err)) from None
    if shift_seed is not None:
        integer_parameter("shift_seed", shift_seed, 0)
        # as written: make names the run folder seed<SHIFT_SEED> from the word itself
        if str(shift_seed).strip() not in {str(s) for s in seeds}:
            raise ConfigError(f"shift_seed={shift_seed!r} is not allowed: one of the set's seeds "
                              f"{' '.join(str(s) for s in seeds)} (05_preference_shift reads "
                              "that seed's E2M2 and MOMA-TD3 runs)")


def plan_runs(profile: str, env: str, methods: Sequence[str], seeds: Sequence[int],
              results_dir: str, fleet_size: int | None = None,
              precision: str | None = None, total_steps: int | None = None,
              overrides: dict[str, Any] | None = None) -> list[RunPlan]:
    """The state of every (method, seed) run, the seeds grouped into fleets of
    ``fleet_size`` (None: one fleet per method), at ``precision`` and ``total_steps`` (None:
    the profile's) and with any other config fields of ``overrides``; validates the names and
    values, that the runs left to train share their set's protocol
    (:func:`e2m2.runs.check_joins_set`) and that a fleet that resumes does so with its
    checkpoint's settings (:func:`e2m2.learn.checkpoint.check_resume_settings`) (ConfigError)."""
    extra: dict[str, Any] = dict(overrides or {})
    if precision is not None:
        extra["precision"] = precision
    if total_steps is not None:
        extra["total_steps"] = total_steps
    if not methods:
        raise ConfigError(f"methods={list(methods)!r} is not allowed: at least one of "
                          f"{', '.join(METHODS)}")
    if not seeds:
        raise ConfigError(f"seeds={list(seeds)!r} is not allowed: at least one seed")
    for index, method in enumerate(methods):
        if method not in METHODS:
            raise ConfigError(f"method={method!r} is not allowed in methods="
                              f"{' '.join(methods)!r}: one of {', '.join(METHODS)}")
        if method in methods[:index]:
            raise ConfigError(f"methods={' '.join(methods)!r} is not allowed: {method} is "
                              "repeated; each method once")
    plans = []
    for method in methods:
        for group in fleets_of(list(seeds), fleet_size):
            cfgs = [build_config(profile, env=env, method=method, seed=seed,
                                 results_dir=results_dir, **extra) for seed in group]
            left = [c for c in cfgs if not RunDir(c.run_dir()).is_complete()]
            # make runs the plan before any notebook: a run that cannot join its set stops
            # here, before papermill writes an executed notebook into the set
            check_joins_set(left)
            # the incomplete runs train (and checkpoint) as one fleet, as train_fleet does; a
            # fleet killed while writing its runs' run.json files resumes whole
            whole = len(cfgs) > 1 and fleet_dir([c.run_dir() for c in cfgs],
                                                [c.seed for c in cfgs]).has_checkpoint()
            training = cfgs if whole else left
            fleet = fleet_dir([c.run_dir() for c in training],
                              [c.seed for c in training]) if training else None
            if fleet is not None and fleet.has_checkpoint():
                # a resume with other settings (PRECISION=, TOTAL_STEPS=) stops here, not after
                # the notebook has built the fleet and started reading its checkpoint
                from e2m2.learn.checkpoint import check_resume_settings
                from e2m2.learn.loop import fleet_settings

                check_resume_settings(fleet.checkpoint_dir, fleet_settings(training))
            for cfg in cfgs:
                run = RunDir(cfg.run_dir())
                complete = run.is_complete() and not whole
                resume = 0
                if not complete and fleet is not None and fleet.has_checkpoint():
                    resume = _resume_step(fleet, run)
                plans.append(RunPlan(method, int(cfg.seed), cfg, complete, resume,
                                     run.has_sweep(), tuple(c.seed for c in cfgs),
                                     eum_sweep_to_do(profile, run),
                                     None if complete else run.training_pid()))
    return plans


def _resume_step(fleet: RunDir, run: RunDir) -> int:
    """The step a run resumes from: its fleet's newest checkpoint file (what training loads;
    an interrupted run checkpoints between evaluations), else its last evaluation. The run's
    metrics are read either way, so a damaged file stops the plan (as it would the run)."""
    last_evaluation = 0
    if run.metrics.is_file():
        steps = run.read_metrics()["step"]
        last_evaluation = int(steps.max()) if len(steps) else 0
    files = fleet.checkpoint_files()
    return int(checkpoint_step(files[0].name)) if files else last_evaluation


def calibrate(cfg: RunConfig, runs: int = 1) -> Calibration:
    """Time the units of :class:`Calibration` for a fleet of ``runs`` of ``cfg``'s method
    (its network sizes and precision), in this process's CPU seconds: a fleet is
    single-threaded, so that is its wall time on a core of its own, whatever else the machine
    is running while it calibrates (wall time would charge the calibration for that load)."""
    cpu_clock = time.process_time
    import numpy as np
    import torch

    from e2m2.learn.loop import build_run, fleet_configs

    torch.set_num_threads(cfg.torch_threads)
    algo = cfg.algorithm
    n_steps = max(CALIBRATION_ENV_STEPS, 2 * algo.batch_size)
    # the training loop's own pieces (an outer-loop run steps one copy per sub-policy), seeds
    # 0..runs-1, with a replay of the calibration's steps only
    parts = build_run(fleet_configs(dataclasses.replace(cfg, buffer_size=n_steps),
                                    list(range(runs))))
    learner, replay, collector = parts.learner, parts.replay, parts.collector
    durations = {"random": 0.0, "policy": 0.0}
    counts = {"random": 0, "policy": 0}
    for step in range(n_steps):  # the training loop's collect-and-store, timed per kind
        kind = "random" if step < n_steps // 2 else "policy"
        start = cpu_clock()
        transitions, _ = collector.step(None if kind == "random" else learner.act)
        replay.add(*transitions.replay_rows())
        durations[kind] += cpu_clock() - start
        counts[kind] += 1
    for _ in range(3):  # untimed: first calls allocate
        learner.update(replay.sample(algo.batch_size))
    update_s = fastest_block_s(lambda: learner.update(replay.sample(algo.batch_size)),
                               CALIBRATION_UPDATES, CALIBRATION_UPDATE_BLOCKS, cpu_clock)

    evaluator = parts.evaluator  # the sweep's env, each copy at its preference
    sweep_env, copies = evaluator.env, evaluator.env.num_envs
    sweep_obs, _ = sweep_env.reset(seed=list(range(copies)))
    weights = np.tile(evaluator.preferences, (evaluator.episodes, 1))
    policy = learner.run_policy(0)  # a sweep acts with one run's policy
    start = cpu_clock()
    for _ in range(CALIBRATION_EVAL_STEPS):
        sweep_obs, *_ = sweep_env.step(policy(sweep_obs, weights))
    eval_copy_step_s = (cpu_clock() - start) / (CALIBRATION_EVAL_STEPS * copies)
    return Calibration(durations["random"] / counts["random"],
                       durations["policy"] / counts["policy"], update_s, eval_copy_step_s)


def fastest_block_s(call: Callable[[], object], calls: int, blocks: int,
                    clock: Callable[[], float]) -> float:
    """Seconds per call of ``call``: ``calls`` calls timed by ``clock`` in ``blocks`` blocks of
    equal length, the fastest block's mean."""
    if blocks < 1 or calls < blocks or calls % blocks:
        raise ValueError(f"calls={calls} in blocks={blocks} is not allowed: at least one block, "
                         "and the calls a whole number of times the blocks")
    per_block = calls // blocks
    fastest = float("inf")
    for _ in range(blocks):
        start = clock()
        for _ in range(per_block):
            call()
        fastest = min(fastest, (clock() - start) / per_block)
    return fastest


def evaluation_steps(cfg: RunConfig, after_step: int) -> int:
    """How many evaluations a run still does after ``after_step`` (0, every eval_every, the
    end; a resumed run does not repeat the evaluation of its checkpoint step)."""
    grid = set(range(0, cfg.total_steps + 1, cfg.eval_every)) | {0, cfg.total_steps}
    return sum(1 for s in grid if s > after_step or (s == 0 and after_step == 0))


def eum_sweep_to_do(profile: str, run: RunDir) -> bool:
    """A run of MOMA-AC's profile without its ``eum_sweep.csv`` yet (``python -m e2m2
    moma-ac-eum``); no other profile has a MOMA-AC row to fill."""
    return profile == published.PROFILE and not run.has_eum_sweep()


def workable(plan: RunPlan) -> bool:
    """Something of the run is left to do here: training, or a final rollout (its sweep, or
    MOMA-AC's EUM weights) of a complete run that holds its ``policy.pt``."""
    finished = plan.complete and plan.swept and not plan.eum_to_do
    return not finished and (not plan.complete or plan.run.has_policy())


def estimate_fleet_s(plans: Sequence[RunPlan], calibration: Calibration,
                     sweep_preferences: int, sweep_episodes: int | None = None) -> float:
    """Seconds left for one fleet (its runs that are not complete train together, from their
    common resume step, each evaluated in turn), then every run's sweep (of
    ``sweep_preferences`` x ``sweep_episodes``, None: the run's episodes per preference) and,
    where it is to do, its rollouts on MOMA-AC's EUM weights (the run's own episodes)."""
    training = [p for p in plans if not p.complete]
    seconds = 0.0
    if training:
        cfg = training[0].config
        horizon = _episode_limit(cfg.env)
        start = training[0].resume_step
        random_steps = max(0, min(cfg.start_steps, cfg.total_steps) - start)
        policy_steps = cfg.total_steps - start - random_steps
        updates = max(0, cfg.total_steps - max(start, cfg.start_steps - 1))
        sweep_copies = _evaluation_points(cfg, cfg.n_eval_preferences) * \
            cfg.episodes_per_preference
        seconds += (random_steps * calibration.random_step_s
                    + policy_steps * calibration.policy_step_s
                    + updates * calibration.update_s
                    + len(training) * evaluation_steps(cfg, start) * horizon * sweep_copies
                    * calibration.eval_copy_step_s
                    + NOTEBOOK_START_S)
    for plan in plans:
        own_episodes = plan.config.episodes_per_preference
        rollouts = [(n, episodes) for n, episodes, to_do in (
            (sweep_preferences, sweep_episodes or own_episodes, not plan.swept),
            (published.EUM_WEIGHTS, own_episodes, plan.eum_to_do)) if to_do]
        for n_preferences, episodes in rollouts:
            seconds += (_evaluation_points(plan.config, n_preferences) * episodes
                        * _episode_limit(plan.config.env) * calibration.eval_copy_step_s
                        + NOTEBOOK_START_S)
    return seconds


def _fleet_replays(plans: Sequence[RunPlan]) -> list[tuple[list[RunPlan], int]]:
    """Each fleet with runs left to train, with the bytes of its full replay rings
    (:func:`e2m2.learn.loop.fleet_replay_bytes`; each scenario's dims built once)."""
    from e2m2.learn.loop import fleet_replay_bytes, scenario_dims

    fleets: dict[tuple[str, tuple[int, ...]], list[RunPlan]] = {}
    for plan in plans:
        if not plan.complete:
            fleets.setdefault((plan.method, plan.fleet), []).append(plan)
    dims: dict[tuple[str, Any], Any] = {}
    replays = []
    for members in fleets.values():
        cfg = members[0].config
        key = (cfg.env, cfg.observations)
        if key not in dims:
            dims[key] = scenario_dims(cfg)
        replays.append((members, fleet_replay_bytes([p.config for p in members], dims[key])))
    return replays


def checkpoint_disk_bytes(plans: Sequence[RunPlan]) -> int:
    """Disk space the checkpoints of the runs left to train still need at their peak, near the
    end of training: per fleet, its full replay rings (:func:`_fleet_replays`, what a
    checkpoint mostly holds) in each of the kept checkpoints and the one being written
    (:data:`e2m2.learn.checkpoint.KEPT_CHECKPOINTS` + 1), less what its checkpoint files take
    already."""
    from e2m2.learn.checkpoint import KEPT_CHECKPOINTS

    needed = 0
    for members, replay in _fleet_replays(plans):
        cfgs = [p.config for p in members]
        held = fleet_dir([c.run_dir() for c in cfgs], [c.seed for c in cfgs]).checkpoint_files()
        needed += max(0, (KEPT_CHECKPOINTS + 1) * replay - sum(f.stat().st_size for f in held))
    return needed


def replay_memory_bytes(plans: Sequence[RunPlan], jobs: int) -> int:
    """Memory the replay rings of the fleets still to start take at once under ``make
    -j<jobs>``: the ``jobs`` largest, each allocated whole when its fleet starts (and written
    to and read from its checkpoints in place). A fleet that a live process trains now
    (:attr:`RunPlan.training_pid`) holds its memory already and is not counted."""
    waiting = sorted((replay for members, replay in _fleet_replays(plans)
                      if all(p.training_pid is None for p in members)), reverse=True)
    return sum(waiting[:jobs])


def free_disk_bytes(path: str | Path) -> int:
    """Free bytes on the file system that holds ``path`` (or its nearest existing parent)."""
    import shutil

    here = Path(path).absolute()
    while not here.exists():
        here = here.parent
    return shutil.disk_usage(here).free


def _groups(plans: Sequence[RunPlan]) -> dict[tuple[str, tuple[int, ...]], list[RunPlan]]:
    """The plans by (method, the seeds of their fleet), in the plans' order."""
    groups: dict[tuple[str, tuple[int, ...]], list[RunPlan]] = {}
    for plan in plans:
        groups.setdefault((plan.method, plan.fleet), []).append(plan)
    return groups


def jobs_wall_s(seconds: Sequence[float], jobs: int) -> float:
    """The wall time of fleets that take ``seconds`` each (in the plan's order, make's: method
    by method, each method's fleets in seed order) under ``make -j<jobs>``: each fleet, with
    its sweeps, starts in that order on the first free core (a fleet is single-threaded).

    An approximation: make runs each run's sweep and EUM rollouts as jobs of their own, once
    every fleet has started (minutes against a fleet's hours under the paper and suite
    profiles)."""
    if not seconds:
        return 0.0
    free_at = [0.0] * min(jobs, len(seconds))
    for fleet_s in seconds:
        heapq.heappush(free_at, heapq.heappop(free_at) + fleet_s)
    return max(free_at)


REGROUP_GAIN = 0.85
"""Another fleet size or order of the methods is advised only when its ``make -j`` wall time is
at most this share of the current one: the calibrations behind both estimates vary by 10-25%
on a loaded machine."""


REGROUP_TIE = 0.05
"""Ways to regroup whose ``make -j`` wall times are within this share of the fastest count as
equally fast: of those the plan advises the largest fleets (fewer notebooks and checkpoints,
and a larger stack costs no more per run), then the methods' order as given."""


def can_regroup(plans: Sequence[RunPlan], jobs: int, seconds: Sequence[float]) -> bool:
    """Other fleets could shorten ``make -j<jobs>`` (cores would idle, by more than the
    calibrations' noise, as the fleets end at different times) and the seeds can still be
    regrouped: nothing left to train has a checkpoint or a process training it (they would not
    join fleets of another size)."""
    training = [p for p in plans if not p.complete]
    return (jobs > 1 and bool(training) and bool(seconds)
            and sum(seconds) / jobs < REGROUP_GAIN * jobs_wall_s(seconds, jobs)
            and all(p.resume_step == 0 and p.training_pid is None for p in training))


@dataclass(frozen=True)
class Regrouping:
    """Another way for ``make -j`` to train the same runs: the seeds in fleets of
    ``fleet_size``, the methods started in ``methods``' order (make's: METHODS)."""

    fleet_size: int
    methods: tuple[str, ...]
    seconds: tuple[float, ...]
    """Each fleet's seconds (with its sweeps), in the order make starts them."""

    def wall_s(self, jobs: int) -> float:
        return jobs_wall_s(self.seconds, jobs)


def balanced_regrouping(current_size: int, current: Sequence[tuple[str, float]], jobs: int,
                        fleet_seconds: Callable[[int], Sequence[tuple[str, float]]]
                        ) -> Regrouping | None:
    """The fleet size (``current_size`` or smaller) and order of the methods under which
    ``make -j<jobs>`` finishes soonest, when that takes at most :data:`REGROUP_GAIN` of the
    current wall time; None when nothing is that much faster.

    ``current`` and ``fleet_seconds(size)`` give each fleet's ``(method, seconds)`` in make's
    order. Each size is tried in the methods' order and with the method whose fleets take
    longest in all first (the fleets that would end last alone start first); of ways within
    :data:`REGROUP_TIE` of the fastest the larger fleets, then the order given, are kept."""
    given = tuple(dict.fromkeys(method for method, _ in current))
    now = jobs_wall_s([s for _, s in current], jobs)
    candidates: list[Regrouping] = []  # larger fleets first, each size in the given order first
    for size in range(current_size, 0, -1):
        fleets = list(current if size == current_size else fleet_seconds(size))
        if not fleets:
            continue
        total = {m: sum(s for method, s in fleets if method == m) for m in given}
        for order in dict.fromkeys((given, tuple(sorted(given, key=lambda m: -total[m])))):
            if (size, order) != (current_size, given):
                candidates.append(Regrouping(size, order, tuple(
                    s for m in order for method, s in fleets if method == m)))
    if not candidates:
        return None
    fastest = min(candidate.wall_s(jobs) for candidate in candidates)
    if fastest > REGROUP_GAIN * now:
        return None
    # the first (largest fleets, the given order) of those as fast within the tolerance: the
    # calibrations cannot tell them apart
    return next(candidate for candidate in candidates
                if candidate.wall_s(jobs) <= (1 + REGROUP_TIE) * fastest)


def fleets_of(seeds: Sequence[int], fleet_size: int | None) -> list[list[int]]:
    """The seeds in fleets of ``fleet_size`` (None: one fleet), as ``make reproduce`` groups
    them."""
    size = len(seeds) if fleet_size is None else fleet_size
    return [list(seeds[i:i + size]) for i in range(0, len(seeds), size)]


def _evaluation_points(cfg: RunConfig, n_preferences: int) -> int:
    """Policies rolled out per evaluation of a sweep of ``n_preferences``: an outer-loop run
    rolls out its ``outer_loop_preferences`` sub-policies, the others every preference."""
    return cfg.algorithm.outer_loop_preferences if cfg.algorithm.spec.outer_loop else n_preferences


def _episode_limit(env: str) -> int:
    from e2m2.envs import get_scenario

    return get_scenario(env).max_episode_steps


def format_bytes(size: float) -> str:
    """``35.9 GB``, ``302 kB``, ``512 B`` (decimal units; tenths of a GB)."""
    if size >= 1e9:
        return f"{size / 1e9:.1f} GB"
    for unit, scale in (("MB", 1e6), ("kB", 1e3)):
        if size >= scale:
            return f"{size / scale:.0f} {unit}"
    return f"{size:.0f} B"


def format_duration(seconds: float) -> str:
    """``45 s``, ``12 min``, ``3.4 h``."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def _figures_state(results_dir: str, profile: str, plans: Sequence[RunPlan]) -> str:
    from e2m2.analysis.report import REPORT_FILES  # matplotlib: only when a plan is printed

    root = Path(results_dir)
    files = [root / name for name in REPORT_FILES]
    if not all(f.is_file() for f in files):
        return "to do"
    inputs = [path for p in plans for path in (p.run.run_json, p.run.sweep)]
    if all(p.complete and p.swept for p in plans) and max(
            f.stat().st_mtime for f in inputs) <= min(f.stat().st_mtime for f in files):
        return "done"
    return "to redraw (a run or sweep is newer)"


def print_plan(profile: str, env: str, methods: list[str], seeds: list[int], results_dir: str,
               sweep_preferences: int | None = None, jobs: int = 2,
               fleet_size: int | None = None, precision: str | None = None,
               total_steps: int | None = None, allow_slow_bf16: bool = False,
               sweep_episodes: int | None = None) -> None:
    """Print what ``make reproduce`` will run and an estimate of how long it will take.

    Args:
        profile, env, methods, seeds, results_dir: the reproduction (``make``'s PROFILE,
            ENV_NAME, METHODS, SEEDS, RESULTS).
        sweep_preferences: preferences of each final sweep; None = the profile's
            :data:`e2m2.config.PROFILE_SWEEP_PREFERENCES`.
        jobs: also estimate the wall time of ``make -j<jobs>`` (fleets are single-threaded).
        fleet_size: runs per fleet (``make``'s FLEET_SIZE); None = all of a method's seeds.
        precision: ``fp32`` or ``bf16`` (``make``'s PRECISION); None = the profile's.
        total_steps: training steps per run (``make``'s TOTAL_STEPS); None = the profile's.
        allow_slow_bf16: plan bf16 on a CPU without native bf16 (``make``'s ALLOW_SLOW_BF16).
        sweep_episodes: episodes per preference of each final sweep (``make``'s
            SWEEP_EPISODES); None = the profile's (each run's own).

    Raises:
        ConfigError: an unknown profile, env, method, a bad seed or count, runs to train
            into a set of another protocol, or bf16 on a CPU without native bf16 unless
            ``allow_slow_bf16`` (nothing is printed).
    """
    check_profile(profile)
    if sweep_preferences is not None and not (
            isinstance(sweep_preferences, int) and sweep_preferences >= 2):
        raise ConfigError(f"sweep_preferences={sweep_preferences!r} is not allowed: an integer "
                          ">= 2")
    if sweep_episodes is not None and not (
            isinstance(sweep_episodes, int) and sweep_episodes >= 1):
        raise ConfigError(f"sweep_episodes={sweep_episodes!r} is not allowed: an integer >= 1")
    if not (isinstance(jobs, int) and jobs >= 1):
        raise ConfigError(f"jobs={jobs!r} is not allowed: an integer >= 1")
    if fleet_size is not None and not (isinstance(fleet_size, int) and fleet_size >= 1):
        raise ConfigError(f"fleet_size={fleet_size!r} is not allowed: an integer >= 1")
    sweep_n = PROFILE_SWEEP_PREFERENCES[profile] if sweep_preferences is None else sweep_preferences
    plans = plan_runs(profile, env, methods, seeds, results_dir, fleet_size, precision,
                      total_steps, {"allow_slow_bf16": True} if allow_slow_bf16 else None)
    from e2m2.io import cpu_model
    from e2m2.learn.hardware import bf16_support, check_precision, cpu_capability

    first = plans[0].config
    check_precision(first.algorithm.precision, first.device, first.allow_slow_bf16)
    print(f"make reproduce: profile {profile}, env {env}, methods {' '.join(methods)}, "
          f"seeds {' '.join(str(s) for s in seeds)} -> {results_dir}")

    groups = _groups(plans)

    native = bf16_support(first.device)
    print(f"  machine: {cpu_model() or 'unknown CPU'}, torch capability {cpu_capability()}, "
          f"bf16 {'native (' + native + ')' if native else 'emulated'}; training in "
          f"{first.algorithm.precision}")

    def calibration_key(method: str, members: list[RunPlan]) -> tuple[str, int]:
        """A fleet's calibration: its method and how many of its runs train together."""
        return method, max(1, sum(not p.complete for p in members))

    def calibrate_all(fleets: dict[tuple[str, tuple[int, ...]], list[RunPlan]], precision: str,
                      calibrations: dict[tuple[str, int], Calibration] | None = None,
                      ) -> dict[tuple[str, int], Calibration]:
        """``calibrations`` with each method and fleet size of ``fleets`` that still has work
        calibrated once, in ``precision``."""
        calibrations = {} if calibrations is None else calibrations
        for (method, _), members in fleets.items():
            key = calibration_key(method, members)
            if any(workable(p) for p in members) and key not in calibrations:
                cfg = members[0].config
                calibrations[key] = calibrate(dataclasses.replace(
                    cfg, algorithm=dataclasses.replace(cfg.algorithm, precision=precision)),
                    key[1])
        return calibrations

    def fleet_seconds(calibrations: dict[tuple[str, int], Calibration], method: str,
                      members: list[RunPlan]) -> float | None:
        """What is left of one fleet at ``calibrations``' rates (None: nothing doable)."""
        doable = [p for p in members if workable(p)]
        if not doable:
            return None
        return estimate_fleet_s(doable, calibrations[calibration_key(method, members)],
                                sweep_n, sweep_episodes)

    started = time.perf_counter()
    calibrations = calibrate_all(groups, first.algorithm.precision)
    calibration_s = time.perf_counter() - started

    fleets_left: list[tuple[str, float]] = []  # (method, seconds), in make's order
    width = max(len(p.method) for p in plans)
    for (method, fleet), members in groups.items():
        training = [p for p in members if not p.complete]
        if len(fleet) > 1:
            state = (f"{len(training)} to train together" if training else "all trained")
            print(f"  {method} fleet of seeds {' '.join(str(s) for s in fleet)} ({state}):")
        for plan in members:
            name = f"  {plan.method:<{width}}  seed {plan.seed:<3}"
            eum = (f", then MOMA-AC's {published.EUM_WEIGHTS} EUM weights" if plan.eum_to_do
                   else "")
            if plan.complete and plan.swept and not plan.eum_to_do:
                print(f"{name} done ({RUN_FILE}, {SWEEP_FILE}"
                      + (f", {EUM_SWEEP_FILE})" if profile == published.PROFILE else ")"))
                continue
            if plan.complete and not plan.run.has_policy():
                missing = [(what, f) for what, f, to_do in (
                    ("sweep", SWEEP_FILE, not plan.swept),
                    (f"rollouts on MOMA-AC's {published.EUM_WEIGHTS} EUM weights",
                     EUM_SWEEP_FILE, plan.eum_to_do)) if to_do]
                print(f"{name} trained elsewhere ({RUN_FILE}, no {POLICY_FILE}): its "
                      f"{' and '.join(w for w, _ in missing)} cannot run here; ship "
                      f"{' and '.join(f for _, f in missing)} with the run, or retrain it in "
                      "another RESULTS folder")
                continue
            episodes = sweep_episodes or plan.config.episodes_per_preference
            sweep = f"sweep {sweep_n} preferences" + (f" x {episodes} episodes" if episodes > 1
                                                       else "")
            if plan.complete:
                work = (f"trained; {sweep}{eum}" if not plan.swept else
                        f"trained and swept; roll out on MOMA-AC's {published.EUM_WEIGHTS} EUM "
                        "weights")
            else:
                cfg = plan.config
                origin = (f"resume from step {plan.resume_step:,}" if plan.resume_step else
                          "from scratch")
                work = (f"train {cfg.total_steps:,} steps ({origin}, {cfg.n_eval_preferences} "
                        f"preferences every {cfg.eval_every:,}), then {sweep}{eum}")
            print(f"{name} to do: {work}")
        pids = sorted({p.training_pid for p in training if p.training_pid is not None})
        if pids:
            print(f"  {'':<{width}}  training now (pid {', '.join(str(p) for p in pids)}): the "
                  "steps and time here count from its last checkpoint; a make reproduce "
                  "started now waits for it")
        seconds = fleet_seconds(calibrations, method, members)
        if seconds is not None:
            fleets_left.append((method, seconds))
            what = f"fleet of {len(training)}" if len(training) > 1 else "run"
            print(f"  {'':<{width}}  ~{format_duration(seconds)} for this {what}")
    from e2m2.analysis.report import FIGURES_DIR, SUMMARY_CSV, SUMMARY_MD

    print(f"  figures + summary        {_figures_state(results_dir, profile, plans)} "
          f"({Path(results_dir) / FIGURES_DIR}, {SUMMARY_CSV}, {SUMMARY_MD})")

    from e2m2.learn.loop import available_memory_bytes

    memory, available = replay_memory_bytes(plans, jobs), available_memory_bytes()
    if memory and available is not None:
        print(f"  memory: the replay rings of the fleets to start take ~{format_bytes(memory)} "
              f"with make -j{jobs} (each fleet's allocated whole when it starts); "
              f"{format_bytes(available)} available now")
        if memory > available:
            print(f"warning: make -j{jobs} would need ~{format_bytes(memory)} for its replay "
                  f"rings and {format_bytes(available)} is available: use a smaller make -j "
                  "or FLEET_SIZE= (fleets that start together each check only their own rings "
                  "against the memory available)")
    disk, free = checkpoint_disk_bytes(plans), free_disk_bytes(results_dir)
    if disk:
        print(f"  disk: the checkpoints still need up to ~{format_bytes(disk)} near the end of "
              "training (full replay rings in each fleet's kept checkpoints and the one being "
              f"written); {format_bytes(free)} free under {results_dir}")
        if disk > free:
            print(f"warning: {results_dir} has {format_bytes(free)} free but the checkpoints "
                  f"need ~{format_bytes(disk)}: free space or train into another RESULTS=; a "
                  "full disk stops a run at a checkpoint (the previous one stays usable)")

    figures_s = NOTEBOOK_START_S + 5.0
    estimates = [seconds for _, seconds in fleets_left]
    if not estimates:
        print(f"Nothing to train or sweep; figures take ~{format_duration(figures_s)}.")
        return
    def wall(seconds: list[float]) -> tuple[float, float]:
        """One at a time, and with ``make -j<jobs>`` (fleets are single-threaded)."""
        return sum(seconds) + figures_s, jobs_wall_s(seconds, jobs) + figures_s

    serial, parallel = wall(estimates)
    print(f"Estimated time: ~{format_duration(serial)} one at a time; "
          f"~{format_duration(parallel)} with make -j{jobs} ({len(estimates)} fleet(s) or "
          f"run(s) left) in {first.algorithm.precision}.")
    if can_regroup(plans, jobs, estimates):
        def regrouped_fleet_seconds(size: int) -> list[tuple[str, float]]:
            """Every fleet's (method, seconds) with the seeds in fleets of ``size``, in make's
            order, calibrated as the estimate above (each new method and fleet size once)."""
            try:
                regrouped = plan_runs(profile, env, methods, seeds, results_dir, size,
                                      precision, total_steps,
                                      {"allow_slow_bf16": True} if allow_slow_bf16 else None)
            except Exception:  # advice only: e.g. an old checkpoint of that grouping
                return []
            regrouped_fleets = _groups(regrouped)
            calibrate_all(regrouped_fleets, first.algorithm.precision, calibrations)
            return [(method, seconds) for (method, _), members in regrouped_fleets.items()
                    if (seconds := fleet_seconds(calibrations, method, members)) is not None]

        current_size = max(len(fleet) for _, fleet in groups)
        started = time.perf_counter()
        better = balanced_regrouping(current_size, fleets_left, jobs, regrouped_fleet_seconds)
        calibration_s += time.perf_counter() - started
        if better is not None:
            # the methods with nothing left keep their places after the reordered ones
            reordered = better.methods != tuple(dict.fromkeys(m for m, _ in fleets_left))
            order = [*better.methods, *(m for m in dict.fromkeys(methods)
                                        if m not in better.methods)]
            settings = " ".join(
                ([f"FLEET_SIZE={better.fleet_size}"] if better.fleet_size != current_size
                 else []) + ([f'METHODS="{" ".join(order)}"'] if reordered else []))
            idle = jobs * jobs_wall_s(estimates, jobs) - sum(estimates)
            print(f"Balance: make -j{jobs} would keep cores idle for ~{format_duration(idle)} "
                  f"in all as its fleets end at different times; with {settings} "
                  f"({len(better.seconds)} fleet(s) or run(s)"
                  + (", make starting them in METHODS' order" if reordered else "")
                  + f") it would take ~{format_duration(better.wall_s(jobs) + figures_s)}, "
                  f"calibrated the same way: give make {settings} (a fleet keeps its seeds "
                  "once it has started).")
    if native and first.algorithm.precision == "fp32":  # what this machine's bf16 would buy
        bf16 = calibrate_all(groups, "bf16")
        serial_bf16, parallel_bf16 = wall([
            seconds for (method, _), members in groups.items()
            if (seconds := fleet_seconds(bf16, method, members)) is not None])
        print(f"With PRECISION=bf16 ({native} on this CPU): ~{format_duration(serial_bf16)} "
              f"one at a time; ~{format_duration(parallel_bf16)} with make -j{jobs}.")
    print(f"Assumptions: calibrated just now on this machine in {calibration_s:.1f} s "
          f"({CALIBRATION_ENV_STEPS} fleet steps and {CALIBRATION_UPDATES} fleet updates, the "
          f"fastest of {CALIBRATION_UPDATE_BLOCKS} blocks counting, per "
          f"method and fleet size at the profile's network sizes and precision, one torch "
          f"thread per fleet, timed in CPU seconds: a core of its own per fleet, so other "
          f"load on the machine does not enter the estimate but makes the run slower); "
          f"every evaluation episode "
          f"lasts the full {_episode_limit(env)} steps (an upper bound); "
          f"{NOTEBOOK_START_S:.0f} s per notebook start.")
