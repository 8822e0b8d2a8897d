"""Benchmarks (``python -m e2m2 bench env|eval|train``), one core, written to results/bench/.

Throughput claims live here, never in timed tests. Every number is the median of
``repeats`` timings; ratios are to the floor of raw MuJoCo (``mj_step`` with the frame skip on
the same model), the fastest any Python stepper of this model could go.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable

import numpy as np
import pandas as pd

BENCH_DIR = os.path.join("results", "bench")


def _median_rate(fn: Callable[[], int], repeats: int) -> float:
    """Median of ``repeats`` rates (units done / second) of ``fn``, which returns its units."""
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        units = fn()
        rates.append(units / (time.perf_counter() - t0))
    return float(np.median(rates))


def _write(df: pd.DataFrame, name: str, out_dir: str) -> str:
    from e2m2.runs import atomic_write_text

    os.makedirs(out_dir, exist_ok=True)
    path = os.path.join(out_dir, f"{name}.csv")
    atomic_write_text(path, df.to_csv(index=False))
    return path


def raw_mujoco_rate(env_name: str = "Ant-2x4", steps: int = 3000, repeats: int = 3) -> float:
    """Env steps/s of bare ``mj_step(model, data, nstep=frame_skip)`` with random controls."""
    import mujoco

    from e2m2.envs import make_batched

    benv = make_batched(env_name, 1)
    model, skip = benv.model, benv.frame_skip
    data = mujoco.MjData(model)
    ctrls = np.random.default_rng(0).uniform(-1, 1, (steps, model.nu))

    def run() -> int:
        mujoco.mj_resetData(model, data)
        for t in range(steps):
            data.ctrl[:] = ctrls[t]
            mujoco.mj_step(model, data, nstep=skip)
        return steps

    return _median_rate(run, repeats)


def _parallel_env_rate(env, steps: int, repeats: int) -> float:
    rng = np.random.default_rng(0)
    agents = list(env.possible_agents)
    dims = [env.action_space(a).shape[0] for a in agents]
    actions = [{a: rng.uniform(-1, 1, d) for a, d in zip(agents, dims, strict=True)}
               for _ in range(steps)]

    def run() -> int:
        env.reset(seed=0)
        for t in range(steps):
            _, _, term, trunc, _ = env.step(actions[t])
            if term[agents[0]] or trunc[agents[0]]:
                env.reset()
        return steps

    return _median_rate(run, repeats)


def bench_env(env_name: str = "Ant-2x4", steps: int = 3000, repeats: int = 3,
              out_dir: str = BENCH_DIR) -> pd.DataFrame:
    """Env steps/s of raw MuJoCo, MaMuJoCo, our ParallelEnv and the batched stepper."""
    from e2m2.envs import make, make_batched
    from e2m2.envs.mamujoco import _import_mamujoco

    floor = raw_mujoco_rate(env_name, steps, repeats)
    rows = [("raw MuJoCo mj_step x frame_skip (floor)", 1, floor)]
    scenario_env = make(env_name)
    mamujoco = _import_mamujoco().parallel_env(scenario_env.scenario.robot,
                                               scenario_env.scenario.agent_conf,
                                               **scenario_env.options)
    rows.append(("MaMuJoCo parallel_env", 1, _parallel_env_rate(mamujoco, steps, repeats)))
    rows.append(("e2m2 ParallelEnv (vector rewards)", 1,
                 _parallel_env_rate(scenario_env, steps, repeats)))
    for n in (1, 8, 100):
        benv = make_batched(env_name, n)
        per_copy = max(steps // n, 30)
        acts = np.random.default_rng(0).uniform(-1, 1, (per_copy, n, benv.n_agents,
                                                        benv.action_dim))

        def run(benv=benv, acts=acts) -> int:
            benv.reset(seed=0)
            for a in acts:
                benv.step(a)
            return acts.shape[0] * acts.shape[1]

        rows.append((f"e2m2 batched stepper N={n}", n, _median_rate(run, repeats)))
    df = pd.DataFrame(rows, columns=["stepper", "copies", "env_steps_per_s"])
    df["ratio_to_raw"] = df["env_steps_per_s"] / floor
    df.insert(0, "env", env_name)
    _write(df, "env", out_dir)
    return df


def bench_eval(env_name: str = "Ant-2x4", n_preferences: int = 100, repeats: int = 1,
               out_dir: str = BENCH_DIR, floor_steps: int = 3000) -> pd.DataFrame:
    """Wall time of a sweep of the random and zero policies beside raw MuJoCo's time for
    the same number of env steps (the target: at most 1.2x)."""
    from e2m2.envs import get_scenario
    from e2m2.eval.sweep import SweepEvaluator, random_policy, zero_policy
    from e2m2.preferences import evaluation_sweep

    floor = raw_mujoco_rate(env_name, steps=floor_steps)
    prefs = evaluation_sweep(n_preferences, get_scenario(env_name).n_objectives)
    evaluator = SweepEvaluator(env_name, prefs)
    rows = []
    for name, make_policy in (("random", lambda: random_policy(evaluator.env.action_dim)),
                              ("zero", lambda: zero_policy(evaluator.env.action_dim))):
        times, steps = [], 0
        for _ in range(repeats):
            t0 = time.perf_counter()
            result = evaluator.run(make_policy())
            times.append(time.perf_counter() - t0)
            steps = result.env_steps
        wall = float(np.median(times))
        raw = steps / floor
        rows.append((name, n_preferences, steps, wall, raw, wall / raw))
    df = pd.DataFrame(rows, columns=["policy", "preferences", "env_steps", "sweep_s",
                                     "raw_mujoco_s", "ratio_to_raw"])
    df.insert(0, "env", env_name)
    _write(df, "eval", out_dir)
    return df


TRAIN_BENCH_METHODS = ("e2m2", "moma-td3", "moma-ddpg", "e2m2-ddpg")


def bench_train(env_name: str = "Ant-2x4", methods=TRAIN_BENCH_METHODS,
                learning_steps: int = 1500, update_iterations: int = 200,
                out_dir: str = BENCH_DIR) -> pd.DataFrame:
    """Per method, one thread: update-iteration time at batch 256 and its GFLOP/s against the
    single-core matmul peak measured in the same run; end-to-end training env steps/s with
    evaluation excluded against the bound 1 / (env step time + update time); and the
    estimated wall time of one paper-profile run."""
    import tempfile

    import torch

    from e2m2.bench.updates import matmul_peak_gflops, measure_update
    from e2m2.config import build_config
    from e2m2.learn.loop import train

    torch.set_num_threads(1)
    peak = matmul_peak_gflops()
    env_rate = raw_batched_rate(env_name, steps=max(learning_steps, 100))
    paper = build_config("paper", env=env_name)
    rows = []
    for method in methods:
        cfg = build_config("paper", env=env_name, method=method)
        upd = measure_update(cfg.algorithm, batch_size=cfg.algorithm.batch_size,
                             iterations=update_iterations)
        with tempfile.TemporaryDirectory() as tmp:
            short = build_config("paper", env=env_name, method=method, results_dir=tmp,
                                 start_steps=cfg.algorithm.batch_size,
                                 total_steps=cfg.algorithm.batch_size + learning_steps,
                                 eval_every=10**9, n_eval_preferences=2,
                                 checkpoint_every=10**9, buffer_size=10_000)
            run = train(short, progress=False)
            import json

            with open(f"{run.run_dir}/run.json") as handle:
                timing = json.load(handle)["timing"]
        e2e = timing["learning_steps_per_s_this_session"]
        ms = upd["ms_per_update"]
        # the bound uses the update time measured inside the same loop: separately timed
        # updates (on a fixed batch, another moment) differ by up to 10% on this machine
        loop_ms = timing["ms_per_update_this_session"]
        bound = 1.0 / (1.0 / env_rate + loop_ms / 1000.0)
        # paper run: warm-up steps at the env rate, the rest at the end-to-end rate, plus 41
        # sweeps of 100 episodes (upper bound: 1000 steps each at the env rate)
        sweeps = (paper.total_steps // paper.eval_every + 1) * paper.n_eval_preferences * 1000
        hours = (paper.start_steps / env_rate + (paper.total_steps - paper.start_steps) / e2e
                 + sweeps / env_rate) / 3600
        rows.append({"method": method, "actor_parameters": upd.get("actor_parameters"),
                     "ms_per_update_iteration": ms,
                     "gflop_per_iteration": upd["flops_per_update"] / 1e9,
                     "achieved_gflops": upd["gflops"], "matmul_peak_gflops": peak,
                     "fraction_of_peak": upd["gflops"] / peak,
                     "ms_per_update_in_training_loop": loop_ms,
                     "train_env_steps_per_s": e2e, "bound_env_steps_per_s": bound,
                     "fraction_of_bound": e2e / bound, "paper_run_hours_est": hours})
    df = pd.DataFrame(rows)
    df.insert(0, "env", env_name)
    _write(df, "train", out_dir)
    return df


def raw_batched_rate(env_name: str = "Ant-2x4", steps: int = 2000) -> float:
    """Env steps/s of the batched stepper with one copy (the training loop's environment)."""
    from e2m2.envs import make_batched

    benv = make_batched(env_name, 1)
    acts = np.random.default_rng(0).uniform(-1, 1, (steps, 1, benv.n_agents, benv.action_dim))

    def run() -> int:
        benv.reset(seed=0)
        for a in acts:
            benv.step(a)
        return steps

    return _median_rate(run, 3)
