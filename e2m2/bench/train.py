"""Training speed (``python -m e2m2 bench train``): update iteration against the matmul peak,
and end-to-end training steps/s against the bound of env step + update."""

from __future__ import annotations

import pandas as pd

from e2m2.bench.env import BENCH_DIR, raw_batched_rate, write_table
from e2m2.methods import METHODS

TRAIN_BENCH_METHODS = METHODS
"""Every registered method (:mod:`e2m2.methods`)."""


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
    from e2m2.runs import RunDir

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
            timing = RunDir(run.run_dir).read_run_json()["timing"]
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
    write_table(df, "train", out_dir)
    return df
