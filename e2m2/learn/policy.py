"""A trained run's final policy: loading ``policy.pt`` and sweeping it over preferences."""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterator
from typing import Any

import pandas as pd

from e2m2.config import ConfigError, RunConfig, build_config
from e2m2.envs.dims import Dims
from e2m2.eval.sweep import SweepEvaluator
from e2m2.io import torch_load
from e2m2.learn.build import AnyLearner, build_learner
from e2m2.preferences import evaluation_sweep
from e2m2.runs import RunDir, evaluation_frame, score_sweep


@contextlib.contextmanager
def rollout_threads(threads: int = 1) -> Iterator[None]:
    """Torch intra-op threads while a policy is rolled out (the previous count is restored).

    A rollout's policy batches are tiny (one row per env copy and agent): extra intra-op
    threads only synchronise, and next to other work on a 2-core machine a 21-preference Ant
    sweep measured 6x slower with torch's default 2 threads than with 1 (36.4 s against 6.2 s).
    Training already uses ``torch_threads`` (default 1); every rollout of a trained policy
    (sweeps, ablations, preference shifts, renders) goes through here.
    """
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def load_policy(run_dir: str | os.PathLike) -> tuple[AnyLearner, RunConfig]:
    """The final actor of a complete run (``policy.pt``) inside its method's learner
    (:func:`e2m2.learn.build.build_learner`), and its config; ``learner.act`` is the
    deterministic policy for :mod:`e2m2.eval.sweep`. An outer-loop run's ``act`` uses, for
    each row's ``w``, the sub-policy whose fixed ``w_p`` is nearest
    (:class:`e2m2.learn.baselines.OuterLoopLearner`)."""
    run = RunDir(run_dir)
    if not run.has_policy():
        raise FileNotFoundError(f"{run.policy} does not exist: {run_dir} is not a complete run "
                                "(trained here, or shipped with its policy.pt)")
    try:  # a file that would run code is refused like a damaged one
        saved = torch_load(run.policy)
        flat = json.loads(saved["config_json"])
        cfg = build_config(flat.pop("profile"), **flat)
        dims = Dims(*saved["dims"])
        learner = build_learner(cfg.algorithm, dims, seeds=0)
        learner.actor.load_state_dict(saved["actor"])
    except (ValueError, KeyError, TypeError, RuntimeError) as err:  # RuntimeError: shapes
        reason = " ".join(str(err).split())[:200]
        raise ConfigError(f"{run.policy} is not a policy this version can load ({reason}); "
                          "retrain the run, or restore the file from a copy") from None
    return learner, cfg


def sweep_trained_run(run_dir: str | os.PathLike, n_preferences: int = 100,
                      episodes_per_preference: int = 1, progress: bool = False,
                      out_dir: str | os.PathLike | None = None
                      ) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Sweep a complete run's final policy and write ``<out_dir>/sweep.csv`` atomically
    (``out_dir`` None: the run's own folder).

    The preferences are the paper's linear sweep (``n_preferences`` points from [0.01, 0.99]
    to [0.99, 0.01]); each is rolled out ``episodes_per_preference`` times deterministically
    from the run's own evaluation seeds, so with the run's ``n_eval_preferences`` the rows
    equal its final evaluation. Returns the written frame (env, method, seed, step, then
    :meth:`e2m2.eval.sweep.SweepResult.to_frame`'s columns) and the sweep's metrics.

    An outer-loop run (``ma-td3``) is swept as it is evaluated in training: its P sub-policies
    each at its own fixed preference ``w_p`` (the rows are the P points, with the
    ``utility_preferences`` column ``n_preferences``), and its EUM is over the
    ``n_preferences`` of the linear sweep. Every sweep is scored by
    :func:`e2m2.runs.score_sweep`, as training and the report score it.
    """
    learner, cfg = load_policy(run_dir)
    run = RunDir(run_dir)
    final_step = int(run.read_metrics()["step"].max())
    prefs = evaluation_sweep(n_preferences, learner.dims.n_objectives)
    if cfg.algorithm.spec.outer_loop:
        prefs = learner.preferences
    evaluator = SweepEvaluator(cfg.env, prefs, episodes_per_preference, cfg.eval_seed,
                               observations=cfg.observations)
    with rollout_threads(cfg.torch_threads):
        sweep = evaluator.run(learner.act, progress=progress)
    frame = evaluation_frame(
        env=cfg.env, method=cfg.method, seed=cfg.seed, step=final_step,
        objectives=sweep.objective_names, preferences=sweep.preferences, returns=sweep.returns,
        episode_lengths=sweep.episode_lengths.mean(axis=1),
        terminated=sweep.terminated.mean(axis=1), utility_preferences=n_preferences)
    RunDir(out_dir if out_dir is not None else run_dir).write_sweep(frame)
    return frame, score_sweep(frame, cfg.reference_point)
