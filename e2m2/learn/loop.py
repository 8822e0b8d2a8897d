"""The training loop: one readable function in the CleanRL manner, resumable bit for bit.

``train(cfg)`` trains one (env, method, seed) run into ``cfg.run_dir()``:

1. a preference w is sampled uniformly on the simplex at every episode start and held fixed;
2. the first ``start_steps`` steps take uniform random actions, later ones the actor's plus
   Gaussian noise; every transition (with w and terminated-vs-truncated) goes to the replay;
3. one update per environment step once the warm-up is done;
4. an evaluation sweep at step 0, every ``eval_every`` steps and at the end, appended to
   ``metrics.csv`` / ``evaluations.csv``;
5. a checkpoint every ``checkpoint_every`` steps and on Ctrl-C / SIGTERM (then exit 130):
   networks, targets, optimisers, replay, every RNG state, the environment's physics, counters.
   Rerunning the same command resumes; a finished run (``run.json``) is left alone.

A resumed run gives the same parameters and metrics, bit for bit on CPU, as one that was never
interrupted (``tests/test_train.py``).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch

from e2m2 import runs as results
from e2m2.config import ConfigError, RunConfig
from e2m2.envs import make_batched
from e2m2.eval.sweep import SweepEvaluator
from e2m2.learn.learner import Learner, NonFiniteError
from e2m2.learn.networks import Dims
from e2m2.learn.replay import ReplayBuffer
from e2m2.preferences import evaluation_sweep, sample_simplex

CHECKPOINT_DIR = "checkpoint"
CHECKPOINT_FILE = "latest.pt"
TRAIN_LOG_FILE = "train_log.csv"
POLICY_FILE = results.POLICY_FILE
EPISODES_FILE = "episodes.csv"
SWEEP_FILE = results.SWEEP_FILE
LOCK_FILE = ".lock"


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


# --- helpers ---------------------------------------------------------------------------------
@contextlib.contextmanager
def _run_lock(run_dir: Path):
    """An exclusive ``flock`` on the run folder, released by the kernel if the process dies."""
    run_dir.mkdir(parents=True, exist_ok=True)
    handle = open(run_dir / LOCK_FILE, "a+")  # noqa: SIM115 - held for the whole run
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.seek(0)
        owner = handle.read().strip() or "unknown"
        handle.close()
        raise RunLockedError(f"{run_dir} is being written by another live process "
                             f"(pid {owner}); wait for it or stop it first") from None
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
def _interrupt_flag():
    """Turn SIGINT / SIGTERM into a flag checked once per step (main thread only)."""
    flag = {"signal": None}
    if sys.platform == "win32" or not _is_main_thread():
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


def _is_main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def _to_tensors(tree: Any) -> Any:
    """numpy arrays -> tensors (``torch.load(weights_only=True)`` loads no numpy objects)."""
    if isinstance(tree, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(tree))
    if isinstance(tree, dict):
        return {k: _to_tensors(v) for k, v in tree.items()}
    if isinstance(tree, list | tuple):
        return [_to_tensors(v) for v in tree]
    if isinstance(tree, np.generic):
        return tree.item()
    return tree


def _to_numpy(tree: Any) -> Any:
    if isinstance(tree, torch.Tensor):
        return tree.numpy()
    if isinstance(tree, dict):
        return {k: _to_numpy(v) for k, v in tree.items()}
    if isinstance(tree, list):
        return [_to_numpy(v) for v in tree]
    return tree


def _atomic_torch_save(obj: Any, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as handle:
            torch.save(obj, handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def env_dims(env) -> Dims:
    """The networks' view of a batched environment's sizes."""
    return Dims(n_agents=env.n_agents, obs_dim=env.obs_dim, state_dim=env.state_dim,
                action_dim=env.action_dim, n_objectives=env.n_objectives)


def _comparable(cfg_dict: dict[str, Any]) -> dict[str, Any]:
    """Config fields that must not change between an interrupted run and its resumption."""
    out = dict(cfg_dict)
    # total_steps stays: it sizes the replay (min(buffer_size, total_steps))
    for volatile in ("results_dir", "checkpoint_every", "log_every"):
        out.pop(volatile, None)
    return out


# --- the loop --------------------------------------------------------------------------------
def train(cfg: RunConfig, progress: bool = True, stop_at_step: int | None = None,
          env_options: dict | None = None) -> TrainResult:
    """Train (or resume, or leave alone) the run of ``cfg``; see the module docstring.

    ``stop_at_step`` stops after that many env steps as if interrupted (checkpoint written,
    :class:`TrainingInterrupted` raised): the tests' way of killing a run at a known step.
    """
    run_dir = Path(cfg.run_dir())
    if results.is_complete(run_dir):
        return _already_complete(run_dir)
    with _interrupt_flag() as interrupt, _run_lock(run_dir):
        if results.is_complete(run_dir):  # another process finished it while we waited
            return _already_complete(run_dir)
        return _train_locked(cfg, run_dir, progress, stop_at_step, env_options or {},
                             interrupt)


def _already_complete(run_dir: Path) -> TrainResult:
    _, metrics, _ = results.read_run(run_dir)
    return TrainResult(str(run_dir), "already complete", metrics)


def _train_locked(cfg: RunConfig, run_dir: Path, progress: bool, stop_at_step: int | None,
                  env_options: dict, interrupt: dict) -> TrainResult:
    torch.set_num_threads(cfg.torch_threads)
    algo = cfg.algorithm
    ckpt_path = run_dir / CHECKPOINT_DIR / CHECKPOINT_FILE
    wall_start = time.time()

    # --- seeding: independent streams for every consumer of randomness ---
    seeds = np.random.SeedSequence(cfg.seed).generate_state(4)
    learner_seed, replay_seed, env_seed, data_seed = (int(s) for s in seeds)
    rng = np.random.default_rng(data_seed)  # preferences, random actions, exploration noise

    # --- environment, learner, replay, evaluator ---
    env = make_batched(cfg.env, 1, **env_options)
    dims = env_dims(env)
    learner = Learner(algo, dims, learner_seed)
    replay = ReplayBuffer(min(cfg.buffer_size, cfg.total_steps), dims, replay_seed)
    evaluator = SweepEvaluator(cfg.env, evaluation_sweep(cfg.n_eval_preferences, dims.n_objectives),
                               cfg.episodes_per_preference, cfg.eval_seed, env_options)
    obs, info = env.reset(seed=env_seed)
    state = info["state"]
    step = 0
    w = sample_simplex(rng, 1, dims.n_objectives)
    train_log: list[dict[str, float]] = []
    interval_logs: dict[str, list[float]] = {}  # update logs since the last train_log row
    episodes: list[dict[str, float]] = []
    episode_return = np.zeros(dims.n_objectives)
    episode_length = 0
    status = "trained"

    if ckpt_path.exists():  # --- resume ---
        ckpt = torch.load(ckpt_path, weights_only=True)
        saved = json.loads(ckpt["config_json"])
        if _comparable(saved) != _comparable(cfg.flat_json()):
            diff = sorted(k for k in _comparable(saved)
                          if _comparable(saved)[k] != _comparable(cfg.flat_json()).get(k))
            raise ConfigError(f"{run_dir} holds a checkpoint made with other settings "
                             f"({', '.join(diff)}); use another results_dir or delete it")
        learner.load_state_dict(ckpt["learner"])
        replay.load_state_dict(ckpt["replay"])
        env.set_state(_to_numpy(ckpt["env"]))
        rng.bit_generator.state = ckpt["rng"]
        torch.set_rng_state(ckpt["torch_rng"])
        loop = _to_numpy(ckpt["loop"])
        step, w, obs, state = int(loop["step"]), loop["w"], loop["obs"], loop["state"]
        episode_return, episode_length = loop["episode_return"], int(loop["episode_length"])
        train_log, episodes = list(ckpt["train_log"]), list(ckpt["episodes"])
        interval_logs = {k: list(v) for k, v in ckpt["interval_logs"].items()}
        wall_start -= float(loop["wall_time_s"])
        status = "resumed"
    else:  # a fresh start: rows of an earlier, abandoned attempt must not survive in this run
        for stale in (results.METRICS_FILE, results.EVALUATIONS_FILE, TRAIN_LOG_FILE,
                      EPISODES_FILE, SWEEP_FILE, POLICY_FILE):
            (run_dir / stale).unlink(missing_ok=True)
    results.write_config(run_dir, cfg.to_dict(), extra={
        "actor": learner.actor_info, "torch": {"version": torch.__version__,
                                               "threads": torch.get_num_threads()},
        "gpu": None, "resumed_from_step": step if status == "resumed" else None})

    timing = {"eval_s": 0.0, "learning_s": 0.0, "learning_steps": 0, "update_s": 0.0}

    def evaluate_and_record(at_step: int) -> dict[str, Any]:
        learner.check_finite_parameters()
        t_eval = time.perf_counter()
        sweep = evaluator.run(learner.act)
        timing["eval_s"] += time.perf_counter() - t_eval
        return results.record_sweep(run_dir, sweep, env=cfg.env, method=cfg.method,
                                    seed=cfg.seed, step=at_step,
                                    reference_point=cfg.reference_point,
                                    wall_time_s=time.time() - wall_start)

    def save_checkpoint() -> None:
        learner.check_finite_parameters()  # never overwrite a good checkpoint with a bad one
        ckpt_path.parent.mkdir(parents=True, exist_ok=True)
        _atomic_torch_save({
            "config_json": json.dumps(cfg.flat_json()),
            "learner": learner.state_dict(), "replay": replay.state_dict(),
            "env": _to_tensors(env.get_state()), "rng": rng.bit_generator.state,
            "torch_rng": torch.get_rng_state(),
            "loop": _to_tensors({"step": step, "w": w, "obs": obs, "state": state,
                                 "episode_return": episode_return,
                                 "episode_length": episode_length,
                                 "wall_time_s": time.time() - wall_start}),
            "train_log": train_log, "episodes": episodes, "interval_logs": interval_logs},
            ckpt_path)
        _write_logs(run_dir, train_log, episodes)

    if step == 0:
        last_eval = evaluate_and_record(0)
    else:
        last_eval = results.read_run(run_dir)[1].iloc[-1].to_dict()

    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=cfg.total_steps, initial=step, unit="step", dynamic_ncols=True,
                   desc=f"{cfg.method} seed{cfg.seed}", smoothing=0.05)
        bar.set_postfix(hv=f"{last_eval['hypervolume']:.4g}")
    t_last = time.perf_counter()
    random_low = -np.ones((1, dims.n_agents, dims.action_dim))

    try:
        while step < cfg.total_steps:
            # --- act: random warm-up, then the actor plus Gaussian exploration noise ---
            if step < cfg.start_steps:
                actions = rng.uniform(random_low, 1.0)
            else:
                actions = learner.act(obs, w).astype(np.float64)
                if not np.isfinite(actions).all():
                    raise NonFiniteError("actor output (action) is not finite")
                noise = rng.normal(0.0, cfg.exploration_noise, actions.shape)
                actions = np.clip(actions + noise, -1.0, 1.0)

            # --- environment step; store the transition with w ---
            next_obs, rewards, terminated, truncated, info = env.step(actions)
            done = bool(terminated[0] or truncated[0])
            real_next_obs = info["final_obs"] if done else next_obs
            real_next_state = info["final_state"] if done else info["state"]
            replay.add(obs, state, actions, rewards, real_next_obs, real_next_state,
                       terminated.astype(np.float32), w)
            step += 1
            episode_return = episode_return + rewards[0]
            episode_length += 1
            obs, state = next_obs, info["state"]
            if done:  # a new preference for every episode (MOMA-AC)
                episodes.append({"step": step, "length": episode_length,
                                 "terminated": bool(terminated[0]),
                                 **{f"w_{n}": float(x) for n, x in
                                    zip(env.objective_names, w[0], strict=True)},
                                 **{f"return_{n}": float(x) for n, x in
                                    zip(env.objective_names, episode_return, strict=True)}})
                episode_return = np.zeros(dims.n_objectives)
                episode_length = 0
                w = sample_simplex(rng, 1, dims.n_objectives)

            # --- learn: one update per environment step after the warm-up ---
            if step >= cfg.start_steps and len(replay) >= algo.batch_size:
                batch = replay.sample(algo.batch_size)
                t_update = time.perf_counter()
                try:
                    logs = learner.update(batch)
                except NonFiniteError as err:
                    raise NonFiniteError(f"step {step}: {err}") from None
                now = time.perf_counter()
                timing["update_s"] += now - t_update
                if timing["learning_steps"] > 0:  # time of act+step+store+update
                    timing["learning_s"] += now - t_last
                timing["learning_steps"] += 1
                t_last = now
                for k, v in logs.items():
                    interval_logs.setdefault(k, []).append(v)
            if step % cfg.log_every == 0 and interval_logs:
                train_log.append({"step": step, **{k: float(np.mean(v))
                                                   for k, v in interval_logs.items()}})
                interval_logs = {}

            # --- evaluate, checkpoint, report ---
            if step % cfg.eval_every == 0 or step == cfg.total_steps:
                last_eval = evaluate_and_record(step)
                t_last = time.perf_counter()  # evaluation is not training time
                if bar is not None:
                    bar.set_postfix(hv=f"{last_eval['hypervolume']:.4g}")
            if step % cfg.checkpoint_every == 0 and step < cfg.total_steps:
                save_checkpoint()
                t_last = time.perf_counter()
            if bar is not None and (step % 100 == 0 or step == cfg.total_steps):
                bar.update(step - bar.n)
            if interrupt["signal"] is not None or step == stop_at_step:
                save_checkpoint()
                raise TrainingInterrupted(
                    f"interrupted at step {step}; checkpoint written to {ckpt_path}; "
                    "rerun the same command to resume")
    except NonFiniteError as err:
        raise NonFiniteError(f"{err}. Training stopped; the last good checkpoint (if any) "
                             f"is kept at {ckpt_path}") from None
    finally:
        if bar is not None:
            bar.close()

    # --- done: logs, then run.json last (the Make target) ---
    _write_logs(run_dir, train_log, episodes)
    metrics = results.read_run(run_dir)[1]
    results.write_run_json(run_dir, {
        "env": cfg.env, "method": cfg.method, "seed": cfg.seed, "total_steps": step,
        "final": {k: last_eval[k] for k in ("hypervolume", "eum", "cardinality", "sparsity")},
        "wall_time_s": time.time() - wall_start, "updates": learner.updates,
        "timing": {"eval_s_this_session": timing["eval_s"],
                   "learning_steps_per_s_this_session":
                       (timing["learning_steps"] - 1) / timing["learning_s"]
                       if timing["learning_s"] > 0 else None,
                   "ms_per_update_this_session":
                       1e3 * timing["update_s"] / max(timing["learning_steps"], 1)},
        "actor_parameters": learner.actor_info.get("actor_parameters")})
    torch.save({"config_json": json.dumps(cfg.flat_json()), "dims": learner._dims_list(),
                "actor": learner.actor.state_dict()}, run_dir / POLICY_FILE)
    if ckpt_path.exists():  # the run is complete: resuming needs nothing more
        ckpt_path.unlink()
    with contextlib.suppress(OSError):  # only if empty
        ckpt_path.parent.rmdir()
    return TrainResult(str(run_dir), status, metrics)


def _write_logs(run_dir: Path, train_log: list[dict], episodes: list[dict]) -> None:
    if train_log:
        results.atomic_write_text(run_dir / TRAIN_LOG_FILE,
                                  pd.DataFrame(train_log).to_csv(index=False))
    if episodes:
        results.atomic_write_text(run_dir / EPISODES_FILE,
                                  pd.DataFrame(episodes).to_csv(index=False))


from e2m2.learn.policy import load_policy, sweep_trained_run  # noqa: E402,F401 - moved
