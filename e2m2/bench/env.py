"""Environment and sweep speed (``python -m e2m2 bench env|eval``) against raw MuJoCo.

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


def write_table(df: pd.DataFrame, name: str, out_dir: str) -> str:
    """Write a benchmark table to ``<out_dir>/<name>.csv`` atomically; returns the path."""
    from e2m2.io import atomic_write_text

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
    write_table(df, "env", out_dir)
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
    write_table(df, "eval", out_dir)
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


def threaded_mj_step_speedup(env_name: str = "Ant-2x4", threads: int = 2,
                             steps: int = 400) -> float:
    """Does ``mujoco.mj_step`` release the GIL? ``threads`` Python threads each step their own
    one-copy batched env ``steps`` times; returns (sequential time) / (threaded time).

    About ``threads`` (on that many free cores) means env stepping of a fleet can use threads
    over env copies; about 1 means the GIL serialises it (the physics is only part of a step:
    observations and rewards are NumPy work under the GIL either way).
    """
    import threading

    from e2m2.envs import make_batched

    envs = [make_batched(env_name, 1) for _ in range(threads)]
    acts = np.random.default_rng(0).uniform(
        -1, 1, (steps, 1, envs[0].n_agents, envs[0].action_dim))

    def work(env) -> None:
        env.reset(seed=0)
        for a in acts:
            env.step(a)

    start = time.perf_counter()
    for env in envs:
        work(env)
    sequential = time.perf_counter() - start
    workers = [threading.Thread(target=work, args=(env,)) for env in envs]
    start = time.perf_counter()
    for worker in workers:
        worker.start()
    for worker in workers:
        worker.join()
    return sequential / (time.perf_counter() - start)
