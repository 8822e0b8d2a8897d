"""``python -m e2m2 train|evaluate|figures|sets|verify|bench|info|plan|launch|render``.

Exit codes (:mod:`e2m2.launch.errors`): 0 done; 2 bad input (one line naming the value and
what is allowed); 130 interrupted (after a checkpoint was written); 1 anything else. Every
command's flags are parsed here; :mod:`e2m2.launch.plan` and :mod:`e2m2.launch.cluster` are
libraries that this module calls (they never import it).
"""

from __future__ import annotations

import argparse
import inspect
import os
import sys
from typing import Any

from e2m2.launch.errors import EXIT_BAD_INPUT, EXIT_ERROR, EXIT_INTERRUPTED, EXIT_OK, BadInput

__all__ = ["EXIT_BAD_INPUT", "EXIT_ERROR", "EXIT_INTERRUPTED", "EXIT_OK", "BadInput",
           "OneLineParser", "build_parser", "main"]


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose usage errors are one ``error: ...`` line naming the flag
    (argparse's own print the usage first), then exit 2 like argparse; its subcommands'
    parsers are of this class too."""

    def error(self, message: str):
        print(f"error: {' '.join(message.split())} (see `{self.prog} --help`)", file=sys.stderr)
        self.exit(EXIT_BAD_INPUT)


def _add_config_flags(parser: argparse.ArgumentParser) -> None:
    """One ``--field-name`` flag per config field; values are coerced and validated later."""
    from e2m2.config import METHODS, PROFILES, field_doc, flat_fields

    parser.add_argument("--profile", default="paper", choices=PROFILES,
                        help="profile whose defaults apply (default: paper)")
    for name, f in flat_fields().items():
        if name == "profile":
            continue
        flag = "--" + name.replace("_", "-")
        kw: dict[str, Any] = {"dest": name, "default": None, "metavar": name.upper()}
        if name == "method":
            kw["choices"] = METHODS
            kw.pop("metavar")
        if f.type in ("bool", bool):  # `--tensorboard` alone means true
            kw.update(nargs="?", const="true")
        doc = field_doc(name)
        default = f.default if f.default is not __import__("dataclasses").MISSING else None
        parser.add_argument(flag, help=f"{doc} (default: {default!r}, or the profile's)", **kw)


def _config_from_args(args: argparse.Namespace):
    from e2m2.config import build_config, flat_fields

    overrides = {k: getattr(args, k) for k in flat_fields() if k != "profile"}
    return build_config(args.profile, **overrides)


# --- commands --------------------------------------------------------------------------------
def cmd_train(args: argparse.Namespace) -> int:
    from e2m2.config import parse_seeds
    from e2m2.learn.loop import fleet_configs, train_fleet

    if args.seeds is not None and args.seed is not None:
        raise BadInput("give --seed K (one run) or --seeds K1 K2 ... (a fleet), not both")
    seeds = parse_seeds(args.seeds, "--seeds") if args.seeds is not None else None
    cfg = _config_from_args(args)
    from e2m2.config import check_folder_path

    check_folder_path("--results-dir", cfg.results_dir)
    cfgs = fleet_configs(cfg, seeds if seeds is not None else [cfg.seed])
    for result in train_fleet(cfgs, progress=not args.no_progress):
        final = result.metrics.iloc[-1]
        print(f"{result.status}: {result.run_dir} (step {int(final['step'])}, hypervolume "
              f"{final['hypervolume']:.6g}, eum {final['eum']:.6g})")
    return EXIT_OK


def cmd_evaluate(args: argparse.Namespace) -> int:
    import numpy as np

    from e2m2.eval.sweep import SweepEvaluator, random_policy, zero_policy
    from e2m2.preferences import evaluation_sweep
    from e2m2.runs import IncompleteRunError, RunDir

    if (args.policy is None) == (args.run_dir is None):
        raise BadInput("give exactly one of --policy {random,zero} or --run-dir RUN")
    if args.shift is not None and args.run_dir is None:
        raise BadInput(f"--shift={args.shift!r} needs --run-dir RUN (a trained run's policy), "
                       "not --policy")
    if args.shift is None and args.episodes is not None:
        raise BadInput(f"--episodes={args.episodes} goes with --shift (episodes of a "
                       "preference schedule); a sweep takes --episodes-per-preference")
    if args.n_preferences < 2:
        raise BadInput(f"--n-preferences={args.n_preferences} is not allowed: an integer >= 2")
    if args.episodes_per_preference < 1:
        raise BadInput(f"--episodes-per-preference={args.episodes_per_preference} is not "
                       "allowed: an integer >= 1")
    if args.eval_seed < 0:
        raise BadInput(f"--eval-seed={args.eval_seed} is not allowed: an integer >= 0")
    if not args.results_dir:
        raise BadInput(f"--results-dir={args.results_dir!r} is not allowed: a non-empty path")
    from e2m2.config import check_folder_path

    check_folder_path("--results-dir", args.results_dir)
    if args.run_dir is not None:
        trained = RunDir(args.run_dir)
        try:
            trained.require_complete(policy=True, what="--run-dir")
        except IncompleteRunError as err:
            raise BadInput(str(err)) from None
        if args.shift is not None:
            return _evaluate_shift(trained, args.shift, args.episodes)
        from e2m2.learn.policy import sweep_trained_run
        from e2m2.runs import reader_run

        # reading never writes over a stored result: a run's own sweep.csv stays as it is
        out = reader_run(trained.path) if trained.has_sweep() else trained.path
        _, row = sweep_trained_run(trained.path, args.n_preferences,
                                   args.episodes_per_preference, progress=True, out_dir=out)
        print(f"wrote {RunDir(out).sweep}: hypervolume {row['hypervolume']:.6g}, eum "
              f"{row['eum']:.6g}, cardinality {row['cardinality']}"
              + (f" (the run holds its own {trained.sweep.name}, left as it is)"
                 if out != trained.path else ""))
        return EXIT_OK

    scenario = _batched_scenario(args.env)
    ref = _reference_point(args.reference_point, scenario)
    prefs = evaluation_sweep(args.n_preferences, scenario.n_objectives)
    evaluator = SweepEvaluator(args.env, prefs, args.episodes_per_preference, args.eval_seed)
    action_dim = evaluator.env.action_dim
    policy = (random_policy(action_dim, seed=args.eval_seed) if args.policy == "random"
              else zero_policy(action_dim))
    import time

    t0 = time.time()
    sweep = evaluator.run(policy, progress=True)
    wall = time.time() - t0
    run = RunDir(os.path.join(args.results_dir, "reference", args.env, args.policy))
    method = f"{args.policy}-policy"
    run.write_config({"env": args.env, "policy": args.policy,
                      "n_preferences": args.n_preferences,
                      "episodes_per_preference": args.episodes_per_preference,
                      "eval_seed": args.eval_seed, "reference_point": list(ref)})
    run.clear_outputs()  # a re-run replaces the files of the previous one
    row = run.record_sweep(sweep, env=args.env, method=method, seed=args.eval_seed, step=0,
                           reference_point=ref, wall_time_s=wall)
    run.write_run_json({"env": args.env, "policy": args.policy,
                        "env_steps": sweep.env_steps, "wall_time_s": wall})
    mean = np.round(sweep.returns.mean(axis=0), 2)
    print(f"{args.policy} policy on {args.env}, {args.n_preferences} preferences x "
          f"{args.episodes_per_preference}: hypervolume {row['hypervolume']:.6g}, eum "
          f"{row['eum']:.6g}, mean return {dict(zip(sweep.objective_names, mean, strict=True))}"
          f", {sweep.env_steps} env steps in {wall:.1f} s -> {run.path}")
    return EXIT_OK


def _evaluate_shift(run, text: str, episodes: int | None) -> int:
    """``evaluate --run-dir RUN --shift TEXT [--episodes N]``: everything is checked before
    the policy is loaded (exit 2, nothing written); then ``<run>/shift.csv`` and a summary."""
    from e2m2.envs import SCENARIOS
    from e2m2.eval.shift import RETURN_WINDOW, parse_shift, shift_summary
    from e2m2.learn.policy import shift_trained_run

    episodes = 1 if episodes is None else episodes
    if episodes < 1:
        raise BadInput(f"--episodes={episodes} is not allowed: an integer >= 1")
    env = run.config_field("env")
    if env not in SCENARIOS:
        raise BadInput(f"--run-dir={str(run.path)!r} is not allowed: its {run.config.name} "
                       f"names env {env!r}, which this version does not know; one of "
                       f"{', '.join(SCENARIOS)}")
    schedule = parse_shift(text, env, what="--shift")
    from e2m2.runs import RunDir, reader_run

    # reading never writes over a stored result: a run's own shift.csv stays as it is
    out = RunDir(reader_run(run.path)) if run.has_shift() else run
    frame, result = shift_trained_run(run.path, schedule, episodes, progress=True,
                                      out_dir=out.path)
    table = shift_summary(frame).drop(columns=["env"], errors="ignore")
    print(f"{frame['method'].iloc[0]} seed {frame['seed'].iloc[0]} on {env}, schedule "
          f"{schedule}, {episodes} episode(s) + {schedule.n_segments} constant-w baseline(s) "
          f"each ({result.env_steps} env steps); utilities summed over {RETURN_WINDOW} steps "
          "before / after each switch:")
    print(table.to_string(index=False, float_format=lambda x: f"{x:.4g}"))
    print(f"wrote {out.shift}" + (f" (the run holds its own {run.shift.name}, left as it is)"
                                  if out is not run else ""))
    return EXIT_OK


def _batched_scenario(name: str):
    """The scenario ``name``, which must have a batched stepper (exit 2 otherwise)."""
    from e2m2.envs import SCENARIOS, get_scenario

    try:
        scenario = get_scenario(name)
    except ValueError as err:
        raise BadInput(f"--env={name!r} is not allowed: {err}") from None
    if not scenario.has_batched_stepper:
        done = ", ".join(n for n, s in SCENARIOS.items() if s.has_batched_stepper)
        raise BadInput(f"--env={name!r} is not allowed here: its batched stepper is not written"
                       f" yet; use one of {done}")
    return scenario


def _reference_point(text: str | None, scenario) -> tuple[float, ...]:
    from e2m2.config import RunConfig, build_config

    if text is None:
        return RunConfig.__dataclass_fields__["reference_point"].default
    return build_config("paper", env=scenario.name, reference_point=text).reference_point


def _add_old_profile_flag(p: argparse.ArgumentParser) -> None:
    """A reader's ``--profile`` of before every set was one folder: accepted only to be
    refused with one line (:func:`_refuse_old_profile`)."""
    p.add_argument("--profile", default=None, help=argparse.SUPPRESS)


def _refuse_old_profile(args: argparse.Namespace) -> None:
    if args.profile is not None:
        raise BadInput(f"--profile={args.profile!r} is not a flag of {args.command}: a set is "
                       "one folder, its profile recorded in its runs; give the set with "
                       "--results-dir (e.g. results/quick)")


def cmd_figures(args: argparse.Namespace) -> int:
    from e2m2.analysis.report import make_figures

    _refuse_old_profile(args)

    paths = make_figures(args.results_dir)
    for p in paths.values() if isinstance(paths, dict) else paths:
        print(p)
    return EXIT_OK


def cmd_routing(args: argparse.Namespace) -> int:
    """``routing``: :func:`e2m2.launch.routing.routing_analysis` (notebook 04's pipeline)."""
    import pandas as pd

    from e2m2.launch.routing import routing_analysis

    _refuse_old_profile(args)
    result = routing_analysis(args.results_dir, args.env, args.n_preferences,
                              args.episodes_per_preference, not args.no_ablations,
                              progress=not args.no_progress, recompute=args.recompute)
    pd.set_option("display.width", 160)
    print("router weights at the two ends of the simplex:")
    print(result.diagnostic.ends.to_string(index=False, float_format=lambda x: f"{x:.3g}"))
    if result.ablations is not None:
        print("expert ablations (hypervolume change against the policy itself):")
        shown = result.ablations[["seed", "agent", "expert", "ablation", "hypervolume",
                                  "hv_change_rel"]]
        print(shown.to_string(index=False, float_format=lambda x: f"{x:.4g}"))
    for path in result.written.values():
        print(path)
    return EXIT_OK


def cmd_preference_shift(args: argparse.Namespace) -> int:
    """``preference-shift``: :func:`e2m2.launch.shift.run_preference_shift` (notebook 05's
    pipeline)."""
    from e2m2.launch.shift import run_preference_shift

    _refuse_old_profile(args)
    outcome = run_preference_shift(args.results_dir, args.env, args.seed,
                                   args.shift, args.episodes, progress=not args.no_progress,
                                   recompute=args.recompute)
    print(outcome.summary.to_string(index=False, float_format=lambda x: f"{x:.4g}"))
    for path in outcome.written.values():
        print(path)
    return EXIT_OK


def cmd_bench(args: argparse.Namespace) -> int:
    import pandas as pd

    from e2m2.bench import benchmarks

    pd.set_option("display.width", 160)
    pd.set_option("display.max_columns", 20)
    registry = benchmarks()
    which = list(registry) if args.what == "all" else [args.what]
    for what in which:
        df = registry[what]()
        print(f"\n== bench {what} (one core) -> results/bench/{what}.csv")
        print(df.to_string(index=False, float_format=lambda x: f"{x:.4g}"))
    return EXIT_OK


def cmd_info(args: argparse.Namespace) -> int:
    from e2m2.config import METHODS, PROFILE_DEFAULTS, PROFILE_SEEDS, build_config
    from e2m2.envs import SCENARIOS, make_batched
    from e2m2.envs.dims import Dims
    from e2m2.learn.hardware import describe
    from e2m2.learn.networks import build_actor

    _batched_scenario(args.env)  # a bad --env stops before anything is printed
    print("this machine:")
    for line in describe():
        print(f"  {line}")
    print("\nscenarios:")
    for s in SCENARIOS.values():
        objectives = ", ".join(f"{o.name} ({o.description})" for o in s.objectives)
        note = ("" if s.has_batched_stepper
                else "  [ParallelEnv only; batched stepper not written yet]")
        print(f"  {s.name}: {objectives}{note}")
    dims = Dims.of(make_batched(args.env, 1))
    print(f"\nactors on {args.env} ({dims}):")
    for method in METHODS:
        cfg = build_config(args.profile, env=args.env, method=method)
        _, info = build_actor(cfg.algorithm, dims)
        print(f"  {method:10s} {info}")
    print("\nprofiles:")
    for name in PROFILE_DEFAULTS:
        cfg = build_config(name)
        print(f"  {name:6s} seeds {list(PROFILE_SEEDS[name])}, {cfg.total_steps:,} steps, "
              f"eval every {cfg.eval_every:,} on {cfg.n_eval_preferences} preferences")
    return EXIT_OK


def cmd_verify(args: argparse.Namespace) -> int:
    from e2m2.launch.verify import run_verify

    return run_verify(args)


def _write_once(results_dir: str, write) -> int:
    """Run a writer of stored-once files (``write(folder)`` -> ``[(path, written)]``) on an
    existing ``--results-dir`` and say what it did to each."""
    if not os.path.isdir(results_dir):
        raise BadInput(f"--results-dir={results_dir!r} is not allowed: no such folder")
    for path, written in write(results_dir):
        print(f"wrote {path}" if written else f"{path} is stored: left as it is")
    return EXIT_OK


def cmd_zero_torque(args: argparse.Namespace) -> int:
    from e2m2.launch.zero_torque import write_zero_torque

    return _write_once(args.results_dir,
                       lambda folder: write_zero_torque(folder, progress=not args.no_progress))


def cmd_moma_ac_eum(args: argparse.Namespace) -> int:
    from e2m2.launch.moma_ac_eum import write_eum_sweeps

    return _write_once(args.results_dir,
                       lambda folder: write_eum_sweeps(folder, progress=not args.no_progress))


def cmd_stop(args: argparse.Namespace) -> int:
    """Stop every process that trains below ``--results-dir`` after its checkpoint
    (:func:`e2m2.launch.stop.stop_training`); exit 1 when one could not be stopped."""
    from e2m2.launch.stop import stop_training

    # stop_training checks --timeout and --results-dir (ConfigError: exit 2, one line)
    stopped = stop_training(args.results_dir, one_at_a_time=args.one_at_a_time,
                            timeout=args.timeout)
    if not stopped:
        print(f"nothing trains below {args.results_dir} on this machine")
    return EXIT_ERROR if any(s.problem is not None for s in stopped) else EXIT_OK


def cmd_sets(args: argparse.Namespace) -> int:
    from e2m2.analysis.sets import write_sets_document

    print(f"wrote {write_sets_document(args.results_dir)}")
    return EXIT_OK


def add_selection_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """What to reproduce, as ``make reproduce``'s variables name it (``plan`` and ``launch``
    share these): profile, env, methods, seeds, the set's folder, fleet size, precision, steps."""
    from e2m2.config import PROFILES
    from e2m2.methods import DEFAULT_METHODS

    parser.add_argument("--profile", default="paper", choices=PROFILES,
                        help="profile of the reproduction (default: paper)")
    parser.add_argument("--env", default="Ant-2x4", help="scenario (default: Ant-2x4)")
    parser.add_argument("--methods", default=" ".join(DEFAULT_METHODS),
                        help="methods, space- or comma-separated (default: "
                             f'"{" ".join(DEFAULT_METHODS)}")')
    parser.add_argument("--seeds", default=None,
                        help="seeds, space- or comma-separated (default: the profile's)")
    parser.add_argument("--results-dir", default=None,
                        help="the set's folder (default: results/<profile>)")
    parser.add_argument("--fleet-size", type=int, default=None,
                        help="runs per fleet, as make's FLEET_SIZE (default: all of a "
                             "method's seeds in one fleet)")
    parser.add_argument("--precision", default=None,
                        help="fp32 or bf16, as make's PRECISION (default: the profile's)")
    parser.add_argument("--total-steps", type=int, default=None,
                        help="training steps per run, as make's TOTAL_STEPS (default: the "
                             "profile's)")
    parser.add_argument("--allow-slow-bf16", action="store_true",
                        help="bf16 even on a CPU without native bf16 matmuls, as make's "
                             "ALLOW_SLOW_BF16=1 (default: such a request stops, exit 2)")
    return parser


def _set_of(args: argparse.Namespace) -> str:
    """``--results-dir``, else the profile's own set folder (``results/<profile>``)."""
    from e2m2.config import default_results_dir

    if args.results_dir is None:
        return default_results_dir(args.profile)
    if not args.results_dir:
        raise BadInput(f"--results-dir={args.results_dir!r} is not allowed: a non-empty path")
    from e2m2.config import check_folder_path

    check_folder_path("--results-dir", args.results_dir)
    return args.results_dir


def add_plan_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The ``plan`` options (``python -m e2m2 plan``)."""
    add_selection_arguments(parser)
    parser.add_argument("--sweep-preferences", type=int, default=None,
                        help="preferences of each final sweep (default: the profile's)")
    parser.add_argument("--sweep-episodes", type=int, default=None,
                        help="episodes per preference of each final sweep (default: the "
                             "profile's)")
    parser.add_argument("--jobs", type=int, default=2,
                        help="also estimate make -jJOBS (default: 2)")
    add_analysis_arguments(parser)
    return parser


def add_analysis_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """What ``make reproduce``'s steps after training (02's GIFs, 04, 05) will be given, for
    ``plan`` and ``launch`` to check before any training
    (:func:`e2m2.launch.plan.check_analysis_parameters`)."""
    steps = parser.add_argument_group(
        "the steps after training", "checked before any training, as make reproduce passes "
        "them (default: not checked)")
    steps.add_argument("--render-steps", default=None,
                       help="02's rendered steps per GIF (make's RENDER_STEPS)")
    steps.add_argument("--routing-preferences", default=None,
                       help="04's preferences of the expert ablations (ROUTING_PREFERENCES)")
    steps.add_argument("--routing-episodes", default=None,
                       help="04's episodes per preference (ROUTING_EPISODES)")
    steps.add_argument("--shift", default=None, help="05's preference schedule (SHIFT)")
    steps.add_argument("--shift-seed", default=None,
                       help="05's seed, one of --seeds (SHIFT_SEED)")
    return parser


def cmd_plan(args: argparse.Namespace) -> int:
    """Print the plan (:func:`e2m2.launch.plan.print_plan`); bad input is exit 2 (main)."""
    from e2m2.config import PROFILE_SEEDS, parse_seeds
    from e2m2.launch.plan import check_analysis_parameters, parse_words, print_plan

    seeds = (list(PROFILE_SEEDS[args.profile]) if args.seeds in (None, "")
             else parse_seeds(args.seeds, "--seeds"))
    check_analysis_parameters(args.env, seeds, args.render_steps, args.routing_preferences,
                              args.routing_episodes, args.shift, args.shift_seed)
    print_plan(args.profile, args.env, parse_words(args.methods), seeds, _set_of(args),
               sweep_preferences=args.sweep_preferences, jobs=args.jobs,
               fleet_size=args.fleet_size, precision=args.precision or None,
               total_steps=args.total_steps, allow_slow_bf16=args.allow_slow_bf16,
               sweep_episodes=args.sweep_episodes)
    return EXIT_OK


def add_launch_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The ``launch`` options (``python -m e2m2 launch``)."""
    from e2m2.launch.cluster import BACKENDS, SLURM_CLUSTERS, SlurmOptions

    parser.add_argument("--backend", required=True, choices=BACKENDS,
                        help="where the fleets train: here, on Ray or on Slurm (submitit)")
    add_selection_arguments(parser)
    parser.add_argument("--device", default=None,
                        help="cpu or cuda: a cuda fleet asks Ray / Slurm for one GPU "
                             "(default: the profile's, cpu)")
    parser.add_argument("--sweep-preferences", type=int, default=None,
                        help="preferences of each final sweep (default: the profile's)")
    parser.add_argument("--sweep-episodes", type=int, default=None,
                        help="episodes per preference of each final sweep (default: the "
                             "profile's)")
    parser.add_argument("--ray-address", default=None,
                        help="an existing Ray cluster, host:port of its head (default: "
                             "$RAY_ADDRESS, else a new local cluster on this machine)")
    parser.add_argument("--ray-num-cpus", type=int, default=None,
                        help="CPUs of the local Ray cluster (default: this machine's cores)")
    parser.add_argument("--slurm-partition", default=None,
                        help="Slurm partition (default: the cluster's)")
    parser.add_argument("--slurm-time-min", type=int, default=SlurmOptions.time_min,
                        help="time limit per array element, minutes; a longer fleet is "
                             f"requeued (default: {SlurmOptions.time_min})")
    parser.add_argument("--slurm-mem-gb", type=float, default=None,
                        help="memory per array element (default: estimated from the replay "
                             "buffers)")
    parser.add_argument("--slurm-max-requeues", type=int, default=SlurmOptions.max_requeues,
                        help="timeouts after which an element is not requeued (default: "
                             f"{SlurmOptions.max_requeues})")
    parser.add_argument("--slurm-parallelism", type=int, default=None,
                        help="array elements running at once (default: all)")
    parser.add_argument("--slurm-folder", default=None,
                        help="submitit's folder for pickles and logs (default: "
                             "<results-dir>/executed/slurm)")
    parser.add_argument("--slurm-cluster", default="slurm", choices=SLURM_CLUSTERS,
                        help="slurm, or submitit's local executor to try the array job on "
                             "this machine (default: slurm)")
    add_analysis_arguments(parser)
    return parser


def cmd_launch(args: argparse.Namespace) -> int:
    """Launch (:func:`e2m2.launch.cluster.launch`) from the parsed :func:`add_launch_arguments`
    options: 0 when everything is done, 1 when a task failed, 2 on bad input (before anything
    was submitted)."""
    from e2m2.config import PROFILE_SEEDS, parse_seeds
    from e2m2.launch.cluster import LaunchError, SlurmOptions, launch
    from e2m2.launch.plan import check_analysis_parameters, parse_words

    seeds = None if args.seeds in (None, "") else parse_seeds(args.seeds, "--seeds")
    check_analysis_parameters(args.env, seeds if seeds is not None else list(
        PROFILE_SEEDS.get(args.profile, ())), args.render_steps, args.routing_preferences,
                              args.routing_episodes, args.shift, args.shift_seed)
    defaults = add_launch_arguments(argparse.ArgumentParser()).parse_args(
        ["--backend", args.backend])
    for backend, prefix in (("slurm", "slurm_"), ("ray", "ray_")):
        given = [name for name in vars(args) if name.startswith(prefix)
                 and getattr(args, name) != getattr(defaults, name)]
        if given and args.backend != backend:
            flag = "--" + given[0].replace("_", "-")
            raise BadInput(f"{flag}={getattr(args, given[0])!r} is not allowed with --backend "
                           f"{args.backend}: it is an option of --backend {backend}")
    overrides: dict[str, Any] = {}
    if args.precision:
        overrides["precision"] = args.precision
    if args.total_steps is not None:
        overrides["total_steps"] = args.total_steps
    if args.device:
        overrides["device"] = args.device
    if args.allow_slow_bf16:  # checked where each fleet trains: the nodes' CPUs decide
        overrides["allow_slow_bf16"] = True
    slurm = SlurmOptions(partition=args.slurm_partition, time_min=args.slurm_time_min,
                         mem_gb=args.slurm_mem_gb, folder=args.slurm_folder,
                         max_requeues=args.slurm_max_requeues,
                         parallelism=args.slurm_parallelism, cluster=args.slurm_cluster)
    try:
        report = launch(args.backend, args.profile, args.env, parse_words(args.methods), seeds,
                        _set_of(args), args.fleet_size, overrides,
                        ray_address=args.ray_address or None, ray_num_cpus=args.ray_num_cpus,
                        slurm=slurm, sweep_preferences=args.sweep_preferences,
                        sweep_episodes=args.sweep_episodes)
    except LaunchError as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_ERROR
    return EXIT_OK if report.ok else EXIT_ERROR


def cmd_render(args: argparse.Namespace) -> int:
    """``render --run-dir RUN``: GIFs of the final policy along the front. Every flag is
    checked before anything is loaded or written (exit 2); no OpenGL backend is exit 1 with
    the line that installs one."""
    from pathlib import Path

    from e2m2.envs import get_scenario
    from e2m2.eval.render import (
        FRONT_PREFERENCES,
        GIF_DIR,
        SHIFT_GIF,
        RenderBackendError,
        gif_stem,
        gl_backend,
        parse_preferences,
        shift_schedule,
    )
    from e2m2.learn.policy import render_trained_front, render_trained_shift
    from e2m2.runs import IncompleteRunError, RunDir, read_config, reader_copy

    run = RunDir(args.run_dir)
    try:
        run.require_complete(policy=True, what="--run-dir")
    except IncompleteRunError as err:
        raise BadInput(str(err)) from None
    env = read_config(run.path)["config"].get("env")
    try:
        scenario = get_scenario(env)
    except ValueError as err:
        raise BadInput(f"--run-dir={args.run_dir!r} is not allowed: {err}") from None
    if scenario.kind != "mamujoco":
        raise BadInput(f"--run-dir={args.run_dir!r} is not allowed: {env} is not a MuJoCo "
                       "robot, there is nothing to render")
    if args.shift is not None and args.preferences is not None:
        raise BadInput("--shift and --preferences are not allowed together: --shift renders "
                       "one episode whose w follows the schedule, --preferences one GIF per w")
    schedule = None
    if args.shift is not None:
        schedule = shift_schedule(env, args.shift, args.steps, what="--shift",
                                  steps_name="--steps")
    text = args.preferences
    if text is None:
        text = ";".join(",".join(f"{x:g}" for x in w) for w in FRONT_PREFERENCES)
    preferences = parse_preferences(text, scenario.n_objectives, "--preferences")
    for flag, value, low, high in (("--steps", args.steps, 1, None), ("--fps", args.fps, 1, 50),
                                   ("--every", args.every, 1, None)):
        if value < low or (high is not None and value > high):
            allowed = f"in [{low}, {high}]" if high is not None else f">= {low}"
            raise BadInput(f"{flag}={value} is not allowed: an integer {allowed}")
    if args.seed is not None and args.seed < 0:
        raise BadInput(f"--seed={args.seed} is not allowed: an integer >= 0")
    width, sep, height = args.size.lower().partition("x")
    if not (sep and width.isdigit() and height.isdigit()
            and 16 <= int(width) <= 1920 and 16 <= int(height) <= 1080):
        raise BadInput(f"--size={args.size!r} is not allowed: WIDTHxHEIGHT in pixels, each "
                       "from 16 (at most 1920x1080), e.g. 240x180")
    out = Path(args.out) if args.out else run.path / GIF_DIR
    stems = [SHIFT_GIF] if schedule is not None else [gif_stem(w) for w in preferences]
    if not args.out and any((out / f"{stem}.gif").exists() for stem in stems):
        # reading never writes over a stored result: the run's GIFs stay as they are
        out = reader_copy(out)
        print(f"{run.path / GIF_DIR} holds these GIFs already: rendering into {out}")
    if out.exists() and not out.is_dir():
        raise BadInput(f"--out={str(out)!r} is not allowed: it is a file; a folder for the GIFs")
    try:
        gl_backend()
    except RenderBackendError as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_ERROR
    if schedule is not None:
        written = [render_trained_shift(run.path, schedule, out, steps=args.steps,
                                        seed=args.seed, width=int(width), height=int(height),
                                        fps=args.fps, frame_every=args.every, progress=True)]
        for gif in written:
            gif["preference"] = gif["schedule"]
    else:
        written = render_trained_front(run.path, out, preferences, steps=args.steps,
                                       seed=args.seed, width=int(width), height=int(height),
                                       fps=args.fps, frame_every=args.every, progress=True)
    for gif in written:
        returns = ", ".join(f"{k} {v:.4g}" for k, v in gif["returns"].items())
        print(f"wrote {gif['path']} ({gif['bytes'] / 1024:.0f} kB, {gif['frames']} frames, "
              f"{gif['seconds']:g} s): w={gif['preference']}, returns over {gif['steps']} "
              f"steps: {returns}{' (fell)' if gif['terminated'] else ''}")
    return EXIT_OK


def _default_of(function: Any, name: str) -> Any:
    """A pipeline's default for ``name``: the command offers what the notebook's function
    does, from one place."""
    return inspect.signature(function).parameters[name].default


def _add_set_analysis_arguments(p: argparse.ArgumentParser) -> None:
    """The flags of an analysis over a set's runs (``routing``, ``preference-shift``)."""
    p.add_argument("--results-dir", default="results/quick",
                   help="the set's folder (default: %(default)s)")
    _add_old_profile_flag(p)
    p.add_argument("--env", default="Ant-2x4")
    p.add_argument("--recompute", action="store_true",
                   help="run a stored result again on this machine, into local/")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


# --- entry point -----------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    from e2m2.config import PROFILES
    from e2m2.launch.routing import routing_analysis
    from e2m2.launch.shift import run_preference_shift

    parser = OneLineParser(prog="python -m e2m2", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("train", help="train or resume one (env, method, seed) run, or a fleet "
                                     "of seeds in one process (--seeds)")
    _add_config_flags(p)
    p.add_argument("--seeds", nargs="+", metavar="SEED",
                   help="train these seeds together as one fleet (one stacked learner, each "
                        "run its own folder); instead of --seed")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("evaluate", help="sweep a reference policy or a trained run, or run "
                                        "a trained one under a preference shift (--shift)")
    p.add_argument("--env", default="Ant-2x4")
    p.add_argument("--policy", choices=("random", "zero"))
    p.add_argument("--run-dir", help="a trained run's folder: sweep its final policy")
    p.add_argument("--n-preferences", type=int, default=100)
    p.add_argument("--episodes-per-preference", type=int, default=1)
    p.add_argument("--eval-seed", type=int, default=1_000_000)
    p.add_argument("--reference-point", help="e.g. '[0, -3000]' (default: the paper's)")
    p.add_argument("--results-dir", default="results")
    p.add_argument("--shift", metavar="SCHEDULE",
                   help="with --run-dir: a preference that changes within the episode, e.g. "
                        "'0.9,0.1@0;0.1,0.9@500' (a step change at step 500) or "
                        "'0.9,0.1@0;0.1,0.9@500~700' (a ramp); writes <run-dir>/shift.csv")
    p.add_argument("--episodes", type=int, metavar="N",
                   help="with --shift: deterministic episodes (default: 1)")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("figures", help="Figures 1 and 2 and the summary of a set from its "
                                       "results alone")
    p.add_argument("--results-dir", default="results/quick",
                   help="the set's folder (default: %(default)s)")
    _add_old_profile_flag(p)
    p.set_defaults(func=cmd_figures)

    p = sub.add_parser("sets", help="one table of every shipped set under --results-dir "
                                    "-> <results-dir>/README.md")
    p.add_argument("--results-dir", default="results")
    p.set_defaults(func=cmd_sets)

    p = sub.add_parser("stop", help="stop every process that trains below --results-dir, each "
                                    "after writing its checkpoint, and say the step each "
                                    "fleet reached (the same command resumes it)")
    p.add_argument("--results-dir", required=True, help="a set's folder, or any folder above "
                                                        "its runs")
    p.add_argument("--one-at-a-time", action="store_true",
                   help="wait for each process's checkpoint before stopping the next (where "
                        "memory or disk cannot take them at once)")
    p.add_argument("--timeout", type=float, default=900.0, metavar="SECONDS",
                   help="give up waiting on a process after this long, sending it nothing more, "
                        "and exit 1 at the end (default: %(default)s)")
    p.set_defaults(func=cmd_stop)

    p = sub.add_parser("verify", help="sweep every shipped policy of a set again on this "
                                      "machine and compare with the stored sweeps (exit 1 "
                                      "beyond the 5%% hypervolume tolerance)")
    p.add_argument("--results-dir", default="results",
                   help="one set (e.g. results/quick) or a folder of sets (default: results, "
                        "every shipped set)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_verify)

    p = sub.add_parser("zero-torque", help="sweep the zero-torque policy with a set's protocol "
                                           "-> <set>/<env>/zero_torque.csv (what the summary "
                                           "compares the final fronts with)")
    p.add_argument("--results-dir", default="results",
                   help="one set or a folder of sets (default: results, every shipped set)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_zero_torque)

    p = sub.add_parser("moma-ac-eum", help="roll every complete run's final policy out on "
                                           "MOMA-AC's 50 EUM weights -> <run>/eum_sweep.csv "
                                           "(the EUM that results/README.md puts beside "
                                           "MOMA-AC's published one)")
    p.add_argument("--results-dir", required=True,
                   help="a run, a set or a folder of sets: every complete run with its "
                        "policy.pt below it")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_moma_ac_eum)

    p = sub.add_parser("routing", help="what the routers of a set's E2M2 seeds learned "
                                       "(notebook 04): router weights, collapse diagnostic, "
                                       "expert ablations -> <results-dir>/routing_*")
    _add_set_analysis_arguments(p)
    p.add_argument("--n-preferences", type=int, default=_default_of(routing_analysis,
                                                                      "n_preferences"),
                   help="preferences of each ablation sweep (default: %(default)s)")
    p.add_argument("--episodes-per-preference", type=int,
                   default=_default_of(routing_analysis, "episodes_per_preference"))
    p.add_argument("--no-ablations", action="store_true",
                   help="router weights and training logs only (no rollouts)")
    p.set_defaults(func=cmd_routing)

    p = sub.add_parser("preference-shift", help="E2M2 and MOMA-TD3 of one seed on a preference "
                                                "schedule, side by side (notebook 05) -> each "
                                                "run's shift.csv and one figure")
    _add_set_analysis_arguments(p)
    p.add_argument("--seed", type=int, default=_default_of(run_preference_shift, "seed"),
                   help="the training seed of the two runs (default: %(default)s)")
    p.add_argument("--shift", default=_default_of(run_preference_shift, "shift"),
                   metavar="W@STEP;...",
                   help="the schedule (default: '%(default)s'; '...@500~700' ramps)")
    p.add_argument("--episodes", type=int, default=_default_of(run_preference_shift, "episodes"),
                   help="deterministic episodes (default: %(default)s)")
    p.set_defaults(func=cmd_preference_shift)

    p = sub.add_parser("bench", help="throughput benchmarks (one core), and a checkpoint's "
                                     "time and memory")
    p.add_argument("what", choices=("env", "eval", "train", "fleet", "checkpoint", "all"))
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("info", help="scenarios, actor sizes (parameter matching), profiles")
    p.add_argument("--env", default="Ant-2x4")
    p.add_argument("--profile", default="paper", choices=PROFILES)
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("plan", help="what `make reproduce` will run, and how long")
    add_plan_arguments(p)
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("launch", help="`make reproduce` on Ray or Slurm (or here): one task "
                                      "per fleet, then the sweeps and figures")
    add_launch_arguments(p)
    p.set_defaults(func=cmd_launch)

    p = sub.add_parser("render", help="GIFs of a trained run's final policy at both ends of the "
                                      "front and its middle (headless OpenGL: EGL or OSMesa)")
    p.add_argument("--run-dir", required=True, help="a complete run with its policy.pt")
    p.add_argument("--out", help="folder for front_w<w0>.gif/.json (default: <run-dir>/gifs, or "
                                 "the reader's copy of it, local/<run-dir>/gifs, where the run "
                                 "holds these GIFs already)")
    p.add_argument("--preferences", metavar="W;W;...",
                   help="preferences separated by ';', weights by ',' (default: "
                        "'0.99,0.01;0.5,0.5;0.01,0.99')")
    p.add_argument("--steps", type=int, default=300, help="environment steps per GIF "
                                                         "(default: 300; fewer if it falls)")
    p.add_argument("--fps", type=int, default=20, help="GIF frames per second (default: 20)")
    p.add_argument("--every", type=int, default=2,
                   help="one frame every N environment steps (default: 2; with --fps 20 and "
                        "the robots' 0.05 s steps, 2x real time)")
    p.add_argument("--size", default="240x180", help="frame size WIDTHxHEIGHT (default: 240x180)")
    p.add_argument("--seed", type=int, help="episode reset seed (default: the run's eval_seed)")
    p.add_argument("--shift", metavar="W@STEP;...",
                   help='render one episode whose w follows this schedule instead (as evaluate '
                        '--shift, e.g. "0.9,0.1@0;0.1,0.9@150"): <out>/shift.gif and shift.json')
    p.set_defaults(func=cmd_render)
    return parser


def main(argv: list[str] | None = None) -> int:
    from e2m2.config import ConfigError
    from e2m2.preferences import PreferenceError

    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (BadInput, ConfigError, PreferenceError) as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as err:  # noqa: BLE001 - one line for the user, the type names it
        from e2m2.learn.logs import NonFiniteError
        from e2m2.learn.loop import RunLockedError, TrainingInterrupted

        if isinstance(err, TrainingInterrupted):
            print(str(err), file=sys.stderr)
            return EXIT_INTERRUPTED
        if isinstance(err, RunLockedError | NonFiniteError):
            print(f"error: {err}", file=sys.stderr)
            return EXIT_ERROR
        if isinstance(err, OSError):  # a full disk, a read-only or missing folder, ...
            where = f" ({err.filename})" if getattr(err, "filename", None) else ""
            print(f"error: {err.strerror or err}{where}", file=sys.stderr)
            return EXIT_ERROR
        raise
