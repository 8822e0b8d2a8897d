"""``python -m e2m2 launch``: a profile's reproduction on Ray, on Slurm (submitit) or here.

``make reproduce RUNNER=ray`` (or ``RUNNER=slurm``) runs this instead of the papermill chain.
It builds the same fleets as :mod:`e2m2.launch.plan` (:func:`~e2m2.launch.plan.plan_runs`,
:func:`~e2m2.launch.plan.fleets_of`: each method's seeds in fleets of ``fleet_size``) and runs
one *task* per (method, fleet): :func:`train_fleet_task`, which builds the fleet's configs
and calls :func:`e2m2.learn.loop.train_fleet`. Training checkpoints as usual, so a task run
again (a Ray retry after its worker died, a Slurm requeue after a pre-emption, the same launch
repeated) resumes from the fleet's checkpoint, bit for bit, and a complete run is left alone.
The runs land in the same run folders as local runs (``<results>/<env>/<method>/
seed<k>/``, ``<results>`` the set's folder).

Once every task is done, the launching process (never a worker) sweeps each complete run's
final policy (:func:`e2m2.learn.policy.sweep_trained_run`, the profile's
:data:`~e2m2.config.PROFILE_SWEEP_PREFERENCES` and evaluation episodes, as ``make`` does)
and draws the figures and summary (:func:`e2m2.analysis.report.make_figures`). Notebooks are
not run here: papermill inside Ray workers can hang on kernel clean-up, and the workers only
need the package.

Backends:

- ``local``: the tasks one after another in this process.
- ``ray``: one Ray task per fleet (``num_cpus`` = the config's ``torch_threads``, 1 by
  default; ``num_gpus=1`` when ``device`` is CUDA), retried up to :data:`RAY_MAX_RETRIES`
  times when its worker dies (``retry_exceptions=False``: a Python error is not retried).
  Without an address a local cluster is started on this machine (``num_cpus`` = its cores,
  no dashboard) and stopped at the end; with one (``--ray-address`` or ``$RAY_ADDRESS``) the
  workers must see the results folder at the same path (a shared file system; a relative
  ``--results-dir`` is made absolute for them) and have this package installed.
- ``slurm``: one array job per launch through submitit (``AutoExecutor``, ``map_array``),
  one array element per fleet; each element is a :class:`CheckpointableFleetTask` whose
  ``checkpoint()`` resubmits itself with the same arguments, so a pre-empted or timed-out
  element is requeued and resumes from the fleet's checkpoint files (at most
  ``checkpoint_every`` steps are redone).

Every input is checked before anything is submitted or written: the backend, the optional
package (``pip install "e2m2[cluster]"``), every config value (ConfigError), a reachable Ray
address, ``sbatch`` on the path; each problem is one line and exit code 2.
"""

from __future__ import annotations

import importlib
import math
import os
import re
import shutil
import socket
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from e2m2.analysis import published
from e2m2.config import (
    PROFILE_DEFAULTS,
    PROFILE_SEEDS,
    PROFILE_SWEEP_PREFERENCES,
    ConfigError,
    RunConfig,
    build_config,
    default_results_dir,
    parse_seeds,
)
from e2m2.launch.errors import BadInput
from e2m2.launch.plan import RunPlan, eum_sweep_to_do, plan_runs
from e2m2.methods import DEFAULT_METHODS
from e2m2.runs import POLICY_FILE, RUN_FILE, check_profile

try:  # the Slurm task is submitit's Checkpointable where submitit is installed
    from submitit.helpers import Checkpointable as _Checkpointable
except ImportError:  # pragma: no cover - the slurm backend then stops with one line first
    _Checkpointable = object

BACKENDS = ("local", "ray", "slurm")
"""The backends of ``python -m e2m2 launch --backend`` (and ``make reproduce RUNNER=``)."""
BACKEND_PACKAGES = {"ray": "ray", "slurm": "submitit"}
"""The optional package each cluster backend imports."""
CLUSTER_INSTALL = 'pip install "e2m2[cluster]"'
"""How to install the optional cluster packages."""
RAY_MAX_RETRIES = 3
"""Times a Ray task is run again after its worker died (then it fails)."""
SLURM_CLUSTERS = ("slurm", "local")
"""submitit executors for ``--slurm-cluster``: Slurm itself, or submitit's local executor
(the array's elements as subprocesses on this machine, with the same requeue protocol)."""
TASK_FIELDS = ("profile", "env", "method", "seed", "results_dir")
"""Config fields a task sets itself (not allowed in ``overrides``)."""
SOCKET_TIMEOUT_S = 5.0
"""How long the reachability check of a Ray address waits."""


class LaunchError(RuntimeError):
    """A backend could not start (exit code 1, one line)."""


# --- tasks -----------------------------------------------------------------------------------
def check_overrides(overrides: dict[str, Any]) -> dict[str, Any]:
    """``overrides`` when it sets none of :data:`TASK_FIELDS`; ConfigError otherwise."""
    clash = sorted(set(overrides) & set(TASK_FIELDS))
    if clash:
        raise ConfigError(f"overrides may not set {', '.join(clash)}: the launch sets them "
                          "itself")
    return overrides


def task_configs(profile: str, env: str, method: str, seeds: Sequence[int], results_dir: str,
                 overrides: dict[str, Any] | None = None) -> list[RunConfig]:
    """The validated configs of one fleet task (ConfigError names a bad value)."""
    overrides = check_overrides(dict(overrides or {}))
    from e2m2.learn.loop import fleet_configs

    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ConfigError("seeds=[] is not allowed: at least one seed")
    cfg = build_config(profile, env=env, method=method, seed=seeds[0],
                       results_dir=results_dir, **overrides)
    return fleet_configs(cfg, seeds)


def train_fleet_task(profile: str, env: str, method: str, seeds: Sequence[int],
                     results_dir: str, overrides: dict[str, Any] | None = None
                     ) -> list[dict[str, Any]]:
    """Train (or resume, or leave alone) one fleet: what a Ray task or Slurm array element
    runs. Waits for the runs' locks if another process is writing them.

    Returns one ``{"run_dir", "status", "host", "pid"}`` per run (``status`` as
    :class:`e2m2.learn.loop.TrainResult`'s: ``trained``, ``resumed`` or ``already
    complete``).
    """
    from e2m2.learn.loop import train_fleet

    cfgs = task_configs(profile, env, method, seeds, results_dir, overrides)
    host, pid = socket.gethostname(), os.getpid()
    print(f"train_fleet_task: {method} seeds {' '.join(str(c.seed) for c in cfgs)} on {host} "
          f"(pid {pid})", flush=True)
    results = train_fleet(cfgs, progress=False, wait=True)
    return [{"run_dir": r.run_dir, "status": r.status, "host": host, "pid": pid}
            for r in results]


class CheckpointableFleetTask(_Checkpointable):
    """:func:`train_fleet_task` as a submitit ``Checkpointable``: on pre-emption or timeout
    submitit calls :meth:`checkpoint` and requeues what it returns, this task with the same
    arguments; training resumes from the fleet's own checkpoint files."""

    def __call__(self, profile: str, env: str, method: str, seeds: Sequence[int],
                 results_dir: str, overrides: dict[str, Any] | None = None
                 ) -> list[dict[str, Any]]:
        return train_fleet_task(profile, env, method, seeds, results_dir, overrides)

    def checkpoint(self, *args: Any, **kwargs: Any):
        """The requeued call: this task again, with the same arguments."""
        from submitit.helpers import DelayedSubmission

        return DelayedSubmission(self, *args, **kwargs)


@dataclass(frozen=True)
class FleetTask:
    """One (method, fleet) of a launch: the arguments of :func:`train_fleet_task`."""

    profile: str
    env: str
    method: str
    seeds: tuple[int, ...]
    results_dir: str
    overrides: dict[str, Any] = field(default_factory=dict)

    def arguments(self) -> tuple[Any, ...]:
        """``(profile, env, method, seeds, results_dir, overrides)``."""
        return (self.profile, self.env, self.method, list(self.seeds), self.results_dir,
                dict(self.overrides))

    def configs(self) -> list[RunConfig]:
        """The fleet's configs."""
        return task_configs(*self.arguments())

    @property
    def name(self) -> str:
        """``e2m2 seeds 0 1 2``."""
        return f"{self.method} seeds {' '.join(str(s) for s in self.seeds)}"


@dataclass
class TaskOutcome:
    """What became of one task."""

    task: FleetTask
    runs: list[dict[str, Any]] | None = None
    """:func:`train_fleet_task`'s return value; None when the task failed."""
    error: str | None = None
    """One line: why it failed."""


@dataclass
class LaunchReport:
    """What :func:`launch` did."""

    backend: str
    plans: list[RunPlan]
    tasks: list[FleetTask]
    outcomes: list[TaskOutcome] = field(default_factory=list)
    swept: list[Path] = field(default_factory=list)
    """The files rolled out after training: each new sweep.csv (and eum_sweep.csv)."""
    figures: dict[str, Path] = field(default_factory=dict)

    @property
    def failed(self) -> list[TaskOutcome]:
        """The tasks that failed."""
        return [o for o in self.outcomes if o.error is not None]

    @property
    def ok(self) -> bool:
        """Every task done, every run swept and the figures drawn."""
        return not self.failed and bool(self.figures)


def plan_tasks(profile: str, env: str, methods: Sequence[str], seeds: Sequence[int],
               results_dir: str, fleet_size: int | None = None,
               overrides: dict[str, Any] | None = None
               ) -> tuple[list[RunPlan], list[FleetTask]]:
    """The plan of a launch and its tasks: every (method, seed) run as
    :func:`e2m2.launch.plan.plan_runs` sees it, its seeds in the fleets of ``make reproduce``
    (:func:`e2m2.launch.plan.fleets_of`), and one task per (method, fleet) with a run that is
    not complete (the task gets the whole fleet: its complete runs are left alone).

    ``overrides`` are config fields for every run (e.g. ``{"precision": "bf16",
    "total_steps": 1_000_000}``), checked like every other value.

    Raises:
        ConfigError: an unknown profile, env, method, field or value, a bad seed or fleet size.
    """
    check_profile(profile)
    overrides = dict(overrides or {})
    if fleet_size is not None and not (isinstance(fleet_size, int)
                                       and not isinstance(fleet_size, bool) and fleet_size >= 1):
        raise ConfigError(f"fleet_size={fleet_size!r} is not allowed: an integer >= 1")
    if not isinstance(results_dir, str | os.PathLike) or os.fspath(results_dir) == "":
        raise ConfigError(f"results_dir={results_dir!r} is not allowed: a non-empty path")
    results_dir = os.fspath(results_dir)
    seeds = parse_seeds(seeds if isinstance(seeds, str) else list(seeds), "seeds")
    check_overrides(overrides)
    plans = plan_runs(profile, env, list(methods), seeds, results_dir, fleet_size,
                      overrides=overrides)
    # one task per fleet with a run left (the task gets the whole fleet, as make's rule does)
    left = dict.fromkeys((p.method, p.fleet) for p in plans if not p.complete)
    tasks = [FleetTask(profile, env, method, fleet, results_dir, overrides)
             for method, fleet in left]
    return plans, tasks


# --- checks before anything is submitted -----------------------------------------------------
def require_package(backend: str):
    """The optional package of ``backend``, imported; BadInput (one line) when missing."""
    name = BACKEND_PACKAGES[backend]
    try:
        return importlib.import_module(name)
    except ImportError:
        raise BadInput(f"--backend {backend} needs the optional package {name}, which is not "
                       f"installed: {CLUSTER_INSTALL}") from None


def check_backend(backend: Any) -> str:
    """``backend`` when it is one of :data:`BACKENDS`; BadInput otherwise."""
    if backend not in BACKENDS:
        raise BadInput(f"backend={backend!r} is not allowed: one of {', '.join(BACKENDS)}")
    return backend


def check_ray_address(address: str) -> None:
    """BadInput (one line) unless ``address`` (``host:port``, ``ray://host:port`` or
    ``auto``) accepts a TCP connection within :data:`SOCKET_TIMEOUT_S` seconds."""
    if address == "auto":
        return
    hostport = address.removeprefix("ray://")
    host, _, port = hostport.rpartition(":")
    if not host or not port.isdigit():
        raise BadInput(f"--ray-address={address!r} is not allowed: host:port (the head's GCS "
                       "address, e.g. 10.0.0.1:6379), ray://host:port or auto")
    try:
        with socket.create_connection((host, int(port)), timeout=SOCKET_TIMEOUT_S):
            pass
    except OSError as err:
        reason = err.strerror or str(err) or type(err).__name__
        raise BadInput(f"--ray-address={address!r} is not reachable ({reason}): start the "
                       "cluster first (`ray start --head` on its head node) or leave "
                       "RAY_ADDRESS empty for a local cluster") from None


@dataclass(frozen=True)
class SlurmOptions:
    """How the Slurm array job is submitted (``--slurm-*``)."""

    partition: str | None = None
    """``--partition``; None: the cluster's default."""
    time_min: int = 24 * 60
    """Time limit of each array element, minutes; a longer fleet is requeued on timeout."""
    mem_gb: float | None = None
    """Memory per element; None: an estimate from the fleet's replay buffers."""
    folder: str | None = None
    """submitit's folder (pickles and logs, named by job id); None:
    ``<results>/executed/slurm``."""
    max_requeues: int = 20
    """Timeouts after which an element is not requeued any more (pre-emptions do not count)."""
    parallelism: int | None = None
    """Elements running at once; None: all of them."""
    cluster: str = "slurm"
    """One of :data:`SLURM_CLUSTERS`."""

    def check(self) -> None:
        """BadInput naming a value that is not allowed."""
        if self.cluster not in SLURM_CLUSTERS:
            raise BadInput(f"--slurm-cluster={self.cluster!r} is not allowed: one of "
                           f"{', '.join(SLURM_CLUSTERS)}")
        for name, value, minimum in (("--slurm-time-min", self.time_min, 1),
                                     ("--slurm-max-requeues", self.max_requeues, 0),
                                     ("--slurm-parallelism", self.parallelism, 1)):
            if value is not None and not (isinstance(value, int) and value >= minimum):
                raise BadInput(f"{name}={value!r} is not allowed: an integer >= {minimum}")
        if self.mem_gb is not None and not (isinstance(self.mem_gb, int | float)
                                            and math.isfinite(self.mem_gb) and self.mem_gb > 0):
            raise BadInput(f"--slurm-mem-gb={self.mem_gb!r} is not allowed: a finite number > 0")
        if self.partition is not None and not (
                self.partition.strip() and all(c.isalnum() or c in "_-.," for c in
                                               self.partition)):
            raise BadInput(f"--slurm-partition={self.partition!r} is not allowed: a partition "
                           "name (letters, digits, '_', '-', '.'; ',' between several)")
        if self.folder is not None and os.path.exists(self.folder) and not os.path.isdir(
                self.folder):
            raise BadInput(f"--slurm-folder={self.folder!r} is not allowed: it is a file; a "
                           "folder")
        if self.cluster == "slurm" and shutil.which("sbatch") is None:
            raise BadInput("--backend slurm needs Slurm's sbatch on the PATH: launch from a "
                           "login node of the cluster (--slurm-cluster local runs the same "
                           "array job here, for a try)")


def fleet_memory_gb(cfgs: Sequence[RunConfig]) -> float:
    """Memory to ask for one fleet: twice its replay buffers plus 2 GiB for the rest, in GiB.
    The process itself needs its rings once (a checkpoint is written from them in place and
    read back through a mapping of the file), but a Slurm job's memory limit also counts the
    page cache of the checkpoint it writes or reads, which holds the rings' bytes again."""
    from e2m2.learn.loop import fleet_replay_bytes, scenario_dims

    replay = fleet_replay_bytes(cfgs, scenario_dims(cfgs[0]))
    return float(math.ceil(2 * replay / 2**30 + 2))


# --- the launch ------------------------------------------------------------------------------
def launch(backend: str, profile: str, env: str = "Ant-2x4",
           methods: Sequence[str] = DEFAULT_METHODS, seeds: Sequence[int] | None = None,
           results_dir: str | None = None, fleet_size: int | None = None,
           overrides: dict[str, Any] | None = None, *, ray_address: str | None = None,
           ray_num_cpus: int | None = None, slurm: SlurmOptions | None = None,
           sweep_preferences: int | None = None, sweep_episodes: int | None = None,
           say: Callable[[str], None] | None = None) -> LaunchReport:
    """Train every fleet of a reproduction on ``backend``, then sweep and draw here.

    Args:
        backend: one of :data:`BACKENDS`.
        profile, env, methods, seeds, results_dir: the reproduction (``make``'s PROFILE,
            ENV_NAME, METHODS, SEEDS (None: the profile's), RESULTS: the set's folder, None:
            ``results/<profile>``).
        fleet_size: runs per fleet (``make``'s FLEET_SIZE); None = all of a method's seeds.
        overrides: config fields for every run (``precision``, ``total_steps``, ...).
        ray_address: an existing Ray cluster (``host:port``, ``ray://host:port``, ``auto``);
            None starts a local one with ``ray_num_cpus`` CPUs (None: this machine's cores).
        slurm: the array job's options (:class:`SlurmOptions`).
        sweep_preferences, sweep_episodes: each final sweep's preferences and episodes per
            preference (``make``'s SWEEP_PREFERENCES, SWEEP_EPISODES); None: the profile's.
        say: where progress lines go (default: stdout).

    Returns:
        A :class:`LaunchReport`; ``report.ok`` when every task, sweep and the figures are done.

    Raises:
        BadInput, ConfigError: a value that is not allowed, a missing optional package, an
            unreachable Ray address; raised before anything is submitted or written.
        LaunchError: a local Ray cluster that would not start.
    """
    say = say or (lambda line: print(line, flush=True))
    check_backend(backend)
    module = require_package(backend) if backend != "local" else None
    if seeds is None:
        seeds = list(PROFILE_SEEDS[check_profile(profile)])
    if results_dir is None:
        results_dir = default_results_dir(check_profile(profile))
    methods = list(methods)
    if ray_num_cpus is not None and not (isinstance(ray_num_cpus, int) and ray_num_cpus >= 1):
        raise BadInput(f"--ray-num-cpus={ray_num_cpus!r} is not allowed: an integer >= 1")
    for flag, value, least in (("--sweep-preferences", sweep_preferences, 2),
                               ("--sweep-episodes", sweep_episodes, 1)):
        if value is not None and not (isinstance(value, int) and value >= least):
            raise BadInput(f"{flag}={value!r} is not allowed: an integer >= {least}")
    if backend == "ray" and ray_address is None:
        ray_address = os.environ.get("RAY_ADDRESS") or None
    if backend != "local":  # workers may start elsewhere than this folder
        results_dir = os.path.abspath(os.fspath(results_dir)) if results_dir else results_dir
    plans, tasks = plan_tasks(profile, env, methods, seeds, results_dir, fleet_size, overrides)
    report = LaunchReport(backend, plans, tasks)
    slurm = slurm or SlurmOptions()
    if backend == "local":
        from e2m2.learn.loop import check_fleet

        for task in tasks:  # device, memory: as train would, before the first task starts
            check_fleet(task.configs())
    elif backend == "slurm":
        slurm.check()
    elif ray_address is not None:
        check_ray_address(ray_address)

    where = {"local": "this process, one task after another",
             "ray": f"Ray cluster {ray_address}" if ray_address else "a local Ray cluster",
             "slurm": f"Slurm ({slurm.cluster} executor)"}[backend]
    say(f"launch: profile {profile}, env {env}, methods {' '.join(methods)}, seeds "
        f"{' '.join(str(s) for s in seeds)} -> {results_dir}; {len(tasks)} "
        f"task(s) on {where}")
    done_runs = sum(p.complete for p in plans)
    if done_runs:
        say(f"  {done_runs} run(s) already complete, left alone")

    if tasks:
        if backend == "local":
            runner = _run_local
        elif backend == "ray":
            runner = _ray_runner(module, ray_address, ray_num_cpus)
        else:
            runner = _slurm_runner(module, slurm, profile, results_dir)
        report.outcomes = runner(tasks, say, lambda: _drop_stale_sweeps(plans))
        for outcome in report.outcomes:
            if outcome.error is None:
                states = ", ".join(f"{Path(r['run_dir']).name} {r['status']}"
                                   for r in outcome.runs or [])
                say(f"  done: {outcome.task.name} ({states})")
            else:
                say(f"  failed: {outcome.task.name}: {outcome.error}")
    _sweep_and_draw(report, profile, env, results_dir, say, sweep_preferences, sweep_episodes)
    return report


def _drop_stale_sweeps(plans: Sequence[RunPlan]) -> None:
    """A run that is (re)trained drops its old ``sweep.csv`` and ``eum_sweep.csv`` first, as
    ``make`` does."""
    for plan in plans:
        if not plan.complete:
            plan.run.sweep.unlink(missing_ok=True)
            plan.run.eum_sweep.unlink(missing_ok=True)


def _sweep_and_draw(report: LaunchReport, profile: str, env: str, results_dir: str,
                    say: Callable[[str], None], sweep_preferences: int | None = None,
                    sweep_episodes: int | None = None) -> None:
    """Each complete run's final sweep (``sweep_preferences`` x ``sweep_episodes``, None: the
    profile's; unless it has one) and, under MOMA-AC's profile, its rollouts on MOMA-AC's EUM
    weights (unless it has them), then the figures when every run of the plan is complete and
    nothing failed."""
    from e2m2.launch.moma_ac_eum import write_eum_sweeps
    from e2m2.learn.policy import sweep_trained_run

    n_preferences = sweep_preferences or PROFILE_SWEEP_PREFERENCES[profile]
    episodes = sweep_episodes or int(PROFILE_DEFAULTS[profile].get("episodes_per_preference", 1))
    for plan in report.plans:
        run = plan.run
        eum_to_do = eum_sweep_to_do(profile, run)  # now: a retrained run dropped its file
        if not run.is_complete() or (run.has_sweep() and not eum_to_do):
            continue
        if not run.has_policy():
            say(f"  {run.path} was trained elsewhere ({RUN_FILE}, no {POLICY_FILE}): its sweep "
                "cannot run here")
            continue
        if not run.has_sweep():
            started = time.perf_counter()
            _, row = sweep_trained_run(run.path, n_preferences, episodes)
            report.swept.append(run.sweep)
            say(f"  swept {run.sweep} ({n_preferences} preferences x {episodes}): hypervolume "
                f"{row['hypervolume']:.6g}, eum {row['eum']:.6g} in "
                f"{time.perf_counter() - started:.0f} s")
        if eum_to_do:
            started = time.perf_counter()
            write_eum_sweeps(run.path, progress=False)
            report.swept.append(run.eum_sweep)
            say(f"  rolled {run.path} out on MOMA-AC's {published.EUM_WEIGHTS} EUM weights -> "
                f"{run.eum_sweep.name} in {time.perf_counter() - started:.0f} s")
    incomplete = [p for p in report.plans if not p.run.is_complete()]
    if report.failed or incomplete:
        say(f"launch: {len(report.failed)} task(s) failed, {len(incomplete)} run(s) not "
            "complete: no figures; run the same command again to resume")
        return
    from e2m2.analysis.report import make_figures

    report.figures = make_figures(results_dir, env=env)
    say(f"launch: done -> {Path(results_dir) / 'summary.md'} and "
        f"{Path(results_dir) / 'figures'}/")


# --- backends --------------------------------------------------------------------------------
Runner = Callable[[list[FleetTask], Callable[[str], None], Callable[[], None]],
                  list[TaskOutcome]]


def _one_line(err: BaseException) -> str:
    text = " ".join(str(err).split())
    return f"{type(err).__name__}: {text[:300]}" if text else type(err).__name__


def _job_error(err: BaseException) -> str:
    """One line of a failed submitit job: the last line of its traceback that names an
    exception, else the first line of the message."""
    lines = [line.strip() for line in str(err).splitlines() if line.strip()]
    named = [line for line in lines if re.match(r"^[\w.]+(Error|Exception|Interrupted)\b", line)]
    return (named[-1] if named else (lines[0] if lines else type(err).__name__))[:300]


def _run_local(tasks: list[FleetTask], say: Callable[[str], None],
               before: Callable[[], None]) -> list[TaskOutcome]:
    """The tasks in this process, in turn (Ctrl-C checkpoints and stops, exit 130)."""
    before()
    outcomes = []
    for task in tasks:
        say(f"  training {task.name}")
        outcomes.append(TaskOutcome(task, train_fleet_task(*task.arguments())))
    return outcomes


def _ray_runner(ray, address: str | None, num_cpus: int | None) -> Runner:
    def run(tasks: list[FleetTask], say: Callable[[str], None],
            before: Callable[[], None]) -> list[TaskOutcome]:
        import logging

        try:
            if address is None:
                ray.init(address="local", num_cpus=num_cpus or os.cpu_count() or 1,
                         include_dashboard=False, logging_level=logging.WARNING)
            else:
                ray.init(address=address, logging_level=logging.WARNING)
        except (ConnectionError, RuntimeError, ValueError, OSError, TimeoutError) as err:
            if address is not None:
                raise BadInput(f"--ray-address={address!r}: cannot connect "
                               f"({_one_line(err)})") from None
            raise LaunchError(f"a local Ray cluster did not start ({_one_line(err)})") from None
        try:
            return _run_on_ray(ray, tasks, say, before)
        finally:
            ray.shutdown()

    return run


def _run_on_ray(ray, tasks: list[FleetTask], say: Callable[[str], None],
                before: Callable[[], None]) -> list[TaskOutcome]:
    resources = ray.cluster_resources()
    needs = []
    for task in tasks:
        cfg = task.configs()[0]
        needs.append({"num_cpus": cfg.torch_threads,
                      "num_gpus": 1 if cfg.device.startswith("cuda") else 0})
    for need, task in zip(needs, tasks, strict=True):  # a task that can never be placed
        for key, name in (("num_cpus", "CPU"), ("num_gpus", "GPU")):
            if need[key] > resources.get(name, 0):
                raise BadInput(f"{task.name} needs {need[key]} {name}(s) and the Ray cluster "
                               f"has {resources.get(name, 0):g}: use device=cpu, fewer "
                               "torch_threads, or a cluster with them")
    say(f"  Ray cluster: {resources.get('CPU', 0):g} CPU(s), {resources.get('GPU', 0):g} "
        f"GPU(s); each task retried up to {RAY_MAX_RETRIES} times if its worker dies")
    before()
    refs = {}
    for need, task in zip(needs, tasks, strict=True):
        remote = ray.remote(max_retries=RAY_MAX_RETRIES, retry_exceptions=False,
                            **need)(train_fleet_task)
        refs[remote.remote(*task.arguments())] = len(refs)
    outcomes: dict[int, TaskOutcome] = {}
    pending = list(refs)
    try:
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                index = refs[ref]
                task = tasks[index]
                try:
                    outcome = TaskOutcome(task, ray.get(ref))
                except ray.exceptions.RayTaskError as err:  # the task raised
                    cause = getattr(err, "cause", None)
                    outcome = TaskOutcome(task, error=_one_line(cause or err))
                except ray.exceptions.RayError as err:  # its worker died too often, ...
                    outcome = TaskOutcome(task, error=_one_line(err))
                outcomes[index] = outcome
                say(f"  {'finished' if outcome.error is None else 'failed'}: {task.name} "
                    f"({len(outcomes)} of {len(tasks)})")
    except KeyboardInterrupt:
        for ref in pending:  # a cancelled task checkpoints (SIGINT) and stops
            ray.cancel(ref)
        raise
    return [outcomes[i] for i in range(len(tasks))]


def _slurm_runner(submitit, options: SlurmOptions, profile: str, results_dir: str) -> Runner:
    def run(tasks: list[FleetTask], say: Callable[[str], None],
            before: Callable[[], None]) -> list[TaskOutcome]:
        folder = options.folder or os.path.join(results_dir, "executed", "slurm")
        executor = submitit.AutoExecutor(folder=folder, cluster=options.cluster,
                                         slurm_max_num_timeout=options.max_requeues,
                                         local_max_num_timeout=options.max_requeues)
        cfgs = [task.configs() for task in tasks]
        threads = max(c[0].torch_threads for c in cfgs)
        gpus = 1 if any(c[0].device.startswith("cuda") for c in cfgs) else 0
        mem_gb = options.mem_gb or max(fleet_memory_gb(c) for c in cfgs)
        parameters: dict[str, Any] = dict(
            name=f"e2m2-{profile}", timeout_min=options.time_min, cpus_per_task=threads,
            mem_gb=mem_gb, slurm_array_parallelism=options.parallelism or len(tasks))
        if gpus:
            parameters["gpus_per_node"] = gpus
        if options.partition:
            parameters["slurm_partition"] = options.partition
        executor.update_parameters(**parameters)
        before()
        jobs = executor.map_array(CheckpointableFleetTask(), *zip(*(t.arguments()
                                                                   for t in tasks),
                                                                 strict=True))
        say(f"  submitted array job {jobs[0].job_id.split('_')[0]} ({len(jobs)} element(s), "
            f"{threads} CPU(s), {mem_gb:g} GB, {options.time_min} min each, requeued on "
            f"pre-emption and up to {options.max_requeues} timeouts); logs in "
            f"{executor.folder}")
        outcomes = []
        try:
            for job, task in zip(jobs, tasks, strict=True):
                try:
                    outcomes.append(TaskOutcome(task, job.result()))
                except Exception as err:  # noqa: BLE001 - one line per failed element
                    outcomes.append(TaskOutcome(task, error=_job_error(err)))
        except KeyboardInterrupt:
            for job in jobs:
                job.cancel(check=False)
            raise
        return outcomes

    return run
