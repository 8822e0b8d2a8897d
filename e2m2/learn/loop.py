"""The training loop: one readable function in the CleanRL manner, resumable bit for bit.

``train(cfg)`` trains one (env, method, seed) run into ``cfg.run_dir()``:

1. a preference w is sampled uniformly on the simplex at every episode start and held fixed
   (:mod:`e2m2.learn.collector`);
2. the first ``start_steps`` steps take uniform random actions, later ones the actor's plus
   Gaussian noise; every transition (with w and terminated-vs-truncated) goes to the replay;
3. one update per environment step once the warm-up is done;
4. an evaluation sweep at step 0, every ``eval_every`` steps and at the end, appended to
   ``metrics.csv`` / ``evaluations.csv``;
5. a checkpoint every ``checkpoint_every`` steps and on Ctrl-C / SIGTERM (then exit 130)
   (:mod:`e2m2.learn.checkpoint`). Rerunning the same command resumes; a finished run
   (``run.json``) is left alone.

A resumed run gives the same parameters and metrics, bit for bit on CPU, as one that was never
interrupted (``tests/test_train.py``).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
import signal
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
import torch

from e2m2.config import RunConfig
from e2m2.envs import make_batched
from e2m2.envs.dims import Dims
from e2m2.eval.sweep import SweepEvaluator
from e2m2.io import atomic_torch_save, remove_stale_temporaries
from e2m2.learn.checkpoint import LoopState, load_checkpoint, save_checkpoint
from e2m2.learn.collector import Collector, Episode
from e2m2.learn.learner import Learner, NonFiniteError
from e2m2.learn.replay import ReplayBuffer
from e2m2.preferences import evaluation_sweep
from e2m2.runs import RunDir, objective_columns


class TrainingInterrupted(Exception):
    """Ctrl-C or SIGTERM arrived; a checkpoint was written (exit code 130)."""


class RunLockedError(RuntimeError):
    """Another live process is writing the same run folder."""


@dataclass
class TrainResult:
    """What :func:`train` did."""

    run_dir: str
    """The run's folder."""
    status: str
    """``trained``, ``resumed`` or ``already complete``."""
    metrics: pd.DataFrame
    """``metrics.csv`` as it stands at the end."""


@contextlib.contextmanager
def run_lock(run: RunDir, wait: bool = False):
    """An exclusive ``flock`` on the run folder, released by the kernel if the process dies.

    Another live holder is :class:`RunLockedError`, or with ``wait`` a line on stderr and a
    wait until it is done (two ``make reproduce`` at once then train each run once).
    """
    run.path.mkdir(parents=True, exist_ok=True)
    handle = open(run.lock, "a+")  # noqa: SIM115 - held for the whole run
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.seek(0)
        owner = handle.read().strip() or "unknown"
        if not wait:
            handle.close()
            raise RunLockedError(f"{run.path} is being written by another live process "
                                 f"(pid {owner}); wait for it or stop it first") from None
        print(f"waiting for pid {owner}, which is writing {run.path}", file=sys.stderr,
              flush=True)
        fcntl.flock(handle, fcntl.LOCK_EX)
    handle.seek(0)
    handle.truncate()
    handle.write(str(os.getpid()))
    handle.flush()
    try:
        yield
    finally:
        fcntl.flock(handle, fcntl.LOCK_UN)
        handle.close()


@contextlib.contextmanager
def interrupt_flag():
    """Turn SIGINT / SIGTERM into a flag checked once per step (main thread only)."""
    flag = {"signal": None}
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return

    def handler(signum, frame):
        flag["signal"] = signum

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield flag
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


class _Clock:
    """This session's time spent learning (act + step + store + update) and updating."""

    def __init__(self) -> None:
        self.eval_s = self.learning_s = self.update_s = 0.0
        self.learning_steps = 0
        self.mark = time.perf_counter()

    def restart(self) -> None:
        """Evaluation and checkpoints are not training time."""
        self.mark = time.perf_counter()

    def learned(self, update_s: float) -> None:
        now = time.perf_counter()
        self.update_s += update_s
        if self.learning_steps > 0:  # the first interval includes the warm-up
            self.learning_s += now - self.mark
        self.learning_steps += 1
        self.mark = now

    def report(self) -> dict[str, Any]:
        rate = ((self.learning_steps - 1) / self.learning_s if self.learning_s > 0 else None)
        return {"eval_s_this_session": self.eval_s, "learning_steps_per_s_this_session": rate,
                "ms_per_update_this_session": 1e3 * self.update_s / max(self.learning_steps, 1)}


def train(cfg: RunConfig, progress: bool = True, stop_at_step: int | None = None,
          env_options: dict | None = None, wait: bool = False) -> TrainResult:
    """Train (or resume, or leave alone) the run of ``cfg``; see the module docstring.

    ``stop_at_step`` stops after that many env steps as if interrupted (checkpoint written,
    :class:`TrainingInterrupted` raised): the tests' way of killing a run at a known step.
    ``wait``: when another process is writing the run, wait for it (then usually find the run
    complete) instead of raising :class:`RunLockedError`.
    """
    run = RunDir(cfg.run_dir())
    if run.is_complete() and not run.checkpoint_dir.exists():
        return TrainResult(str(run.path), "already complete", run.read_metrics())
    # the lock first: Ctrl-C while waiting for it must stop the wait (the default handler)
    with run_lock(run, wait), interrupt_flag() as interrupt:
        if run.is_complete():  # finished meanwhile, or killed before removing its checkpoints
            shutil.rmtree(run.checkpoint_dir, ignore_errors=True)
            return TrainResult(str(run.path), "already complete", run.read_metrics())
        return _train_locked(cfg, run, progress, stop_at_step, env_options or {}, interrupt)


def episode_row(episode: Episode, step: int, objectives: tuple[str, ...]) -> dict[str, Any]:
    """The ``episodes.csv`` row of a finished training episode."""
    return {"step": step, "length": episode.length, "terminated": episode.terminated,
            **{k: float(v) for k, v in objective_columns(objectives, episode.preference,
                                                          episode.returns).items()}}


@dataclass
class RunParts:
    """Everything one training run is made of; :meth:`stateful` is what a checkpoint holds."""

    env: Any
    """The batched training env (one copy)."""
    learner: Learner
    """Actor, critics, targets, optimisers."""
    replay: ReplayBuffer
    """The replay buffer."""
    collector: Collector
    """Steps the env with the run's preferences, warm-up actions and exploration noise."""
    evaluator: SweepEvaluator
    """The evaluation sweep (its own env, its own seeds)."""
    loop: LoopState
    """Step, logs, episodes, wall time."""

    def stateful(self) -> dict[str, Any]:
        return {"learner": self.learner, "replay": self.replay, "collector": self.collector,
                "loop": self.loop}


def build_run(cfg: RunConfig, env_options: dict | None = None) -> RunParts:
    """The pieces of ``cfg``'s run at step 0, every consumer of randomness on its own stream
    derived from ``cfg.seed`` (the run is a function of its seed)."""
    learner_seed, replay_seed, env_seed, data_seed = (
        int(s) for s in np.random.SeedSequence(cfg.seed).generate_state(4))
    env = make_batched(cfg.env, 1, **(env_options or {}))
    dims = Dims.of(env)
    learner = Learner(cfg.algorithm, dims, learner_seed)
    replay = ReplayBuffer(min(cfg.buffer_size, cfg.total_steps), dims, replay_seed)
    collector = Collector(env, [np.random.default_rng(data_seed)],
                          exploration_noise=cfg.exploration_noise)
    collector.reset(seed=env_seed)
    evaluator = SweepEvaluator(cfg.env, evaluation_sweep(cfg.n_eval_preferences, dims.n_objectives),
                               cfg.episodes_per_preference, cfg.eval_seed, env_options)
    return RunParts(env, learner, replay, collector, evaluator, LoopState())


def _train_locked(cfg: RunConfig, run: RunDir, progress: bool, stop_at_step: int | None,
                  env_options: dict, interrupt: dict) -> TrainResult:
    torch.set_num_threads(cfg.torch_threads)
    batch_size, checkpoint = cfg.algorithm.batch_size, run.checkpoint_dir
    for folder in (run.path, checkpoint):  # files of writers killed mid-write (we hold the lock)
        remove_stale_temporaries(folder)
    parts = build_run(cfg, env_options)
    learner, replay, collector, loop = parts.learner, parts.replay, parts.collector, parts.loop
    resumed = run.has_checkpoint()
    if resumed:
        load_checkpoint(checkpoint, cfg, parts.stateful())
    else:  # a fresh start: rows of an earlier, abandoned attempt must not survive in this run
        if run.metrics.exists():
            print(f"note: {run.path} has results but no checkpoint (stopped before its first "
                  "one): starting the run over", file=sys.stderr, flush=True)
        run.clear_outputs()
    run.write_config(cfg.to_dict(), extra={
        "actor": learner.actor_info, "torch": {"version": torch.__version__,
                                               "threads": torch.get_num_threads()},
        "gpu": None, "resumed_from_step": loop.step if resumed else None})
    clock = _Clock()

    def evaluate() -> dict[str, Any]:
        learner.check_finite_parameters()
        started = time.perf_counter()
        sweep = parts.evaluator.run(learner.act)
        clock.eval_s += time.perf_counter() - started
        clock.restart()
        return run.record_sweep(sweep, env=cfg.env, method=cfg.method, seed=cfg.seed,
                                step=loop.step, reference_point=cfg.reference_point,
                                wall_time_s=loop.wall_time_s)

    def save() -> None:
        learner.check_finite_parameters()  # never overwrite a good checkpoint with a bad one
        save_checkpoint(checkpoint, cfg, parts.stateful(), loop.step)
        run.write_train_log(loop.train_log)
        run.write_episodes(loop.episodes)
        clock.restart()

    last_eval = evaluate() if loop.step == 0 else run.read_metrics().iloc[-1].to_dict()
    bar = _progress_bar(cfg, loop.step, last_eval) if progress else None
    try:
        while loop.step < cfg.total_steps:
            # --- collect: random actions during the warm-up, then the actor plus noise ---
            policy = None if loop.step < cfg.start_steps else learner.act
            try:
                transitions, finished = collector.step(policy)
            except NonFiniteError as err:
                raise NonFiniteError(f"step {loop.step + 1}: {err}") from None
            replay.add(*transitions.replay_rows())
            loop.step += 1
            loop.episodes += [episode_row(e, loop.step, parts.env.objective_names)
                              for e in finished]

            # --- learn: one update per environment step after the warm-up ---
            if loop.step >= cfg.start_steps and len(replay) >= batch_size:
                started = time.perf_counter()
                try:
                    loop.log_update(learner.update(replay.sample(batch_size)))
                except NonFiniteError as err:
                    raise NonFiniteError(f"step {loop.step}: {err}") from None
                clock.learned(time.perf_counter() - started)

            # --- log, evaluate, checkpoint, report when due ---
            if loop.step % cfg.log_every == 0 and loop.interval_logs:
                loop.flush_logs()
            if loop.step % cfg.eval_every == 0 or loop.step == cfg.total_steps:
                last_eval = evaluate()
                if bar is not None:
                    bar.set_postfix(hv=f"{last_eval['hypervolume']:.4g}")
            saved_now = loop.step % cfg.checkpoint_every == 0 and loop.step < cfg.total_steps
            if saved_now:
                save()
            if bar is not None and (loop.step % 100 == 0 or loop.step == cfg.total_steps):
                bar.update(loop.step - bar.n)
            if interrupt["signal"] is not None or loop.step == stop_at_step:
                if not saved_now:  # one checkpoint per step (it is the same state)
                    save()
                raise TrainingInterrupted(
                    f"interrupted at step {loop.step}; checkpoint written to {checkpoint}/; "
                    "rerun the same command to resume")
    except NonFiniteError as err:
        raise NonFiniteError(f"{err}. Training stopped; the last good checkpoint (if any) "
                             f"is kept in {checkpoint}/") from None
    finally:
        if bar is not None:
            bar.close()
    _finish(cfg, run, parts, last_eval, clock)
    return TrainResult(str(run.path), "resumed" if resumed else "trained", run.read_metrics())


def _finish(cfg: RunConfig, run: RunDir, parts: RunParts, last_eval: dict[str, Any],
            clock: _Clock) -> None:
    """Logs, the final policy, then ``run.json`` last (the Make target); the checkpoints go."""
    run.write_train_log(parts.loop.train_log)
    run.write_episodes(parts.loop.episodes)
    learner = parts.learner
    atomic_torch_save({"config_json": json.dumps(cfg.flat_json()),
                       "dims": learner.dims.as_list(),
                       "actor": learner.actor.state_dict()}, run.policy)
    run.write_run_json({
        "env": cfg.env, "method": cfg.method, "seed": cfg.seed, "total_steps": parts.loop.step,
        "final": {k: last_eval[k] for k in ("hypervolume", "eum", "cardinality", "sparsity")},
        "wall_time_s": parts.loop.wall_time_s, "updates": learner.updates,
        "timing": clock.report(), "actor_parameters": learner.actor_info.get("actor_parameters")})
    shutil.rmtree(run.checkpoint_dir, ignore_errors=True)  # complete: resuming needs nothing


def _progress_bar(cfg: RunConfig, step: int, last_eval: dict[str, Any]):
    from tqdm.auto import tqdm

    bar = tqdm(total=cfg.total_steps, initial=step, unit="step", dynamic_ncols=True,
               desc=f"{cfg.method} seed{cfg.seed}", smoothing=0.05)
    bar.set_postfix(hv=f"{last_eval['hypervolume']:.4g}")
    return bar
