"""The redesign changed no number: a short Ant-2x4 run gives the files recorded before it.

``tests/data/golden/<method>/`` holds ``metrics.csv``, ``evaluations.csv``, ``episodes.csv``
and ``train_log.csv`` of ``python -m e2m2 train --profile smoke --env Ant-2x4 --seed 0``
made by the wave-1 code (commit c0ae55c), before the package was reorganised. The training
log was then in wide form (one column per statistic); it is compared here after turning it
into today's long form (:func:`e2m2.runs.train_log_from_wide`, which also reads the shipped
``results/quick`` logs).
"""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from e2m2.config import build_config
from e2m2.learn.loop import train
from e2m2.runs import RunDir, train_log_from_wide

GOLDEN = Path(__file__).parent / "data" / "golden"


@pytest.mark.parametrize("method", [
    "e2m2", pytest.param("moma-td3", marks=pytest.mark.slow)])  # the second in make test-slow
def test_same_files_as_before_the_redesign(tmp_path, method):
    cfg = build_config("smoke", env="Ant-2x4", method=method, seed=0,
                       results_dir=str(tmp_path))
    train(cfg, progress=False)
    run = RunDir(cfg.run_dir())
    golden = GOLDEN / method
    pd.testing.assert_frame_equal(run.read_metrics().drop(columns="wall_time_s"),
                                  pd.read_csv(golden / "metrics.csv").drop(columns="wall_time_s"))
    pd.testing.assert_frame_equal(pd.read_csv(run.evaluations),
                                  pd.read_csv(golden / "evaluations.csv"))
    pd.testing.assert_frame_equal(run.read_episodes(), pd.read_csv(golden / "episodes.csv"))
    log = run.read_train_log()
    expected = train_log_from_wide(pd.read_csv(golden / "train_log.csv"))
    assert len(log) == len(expected) > 0
    for column in ("step", "name"):
        assert log[column].tolist() == expected[column].tolist()
    for column in ("agent", "expert"):
        np.testing.assert_array_equal(log[column].to_numpy(dtype=float),
                                      expected[column].to_numpy(dtype=float))
    np.testing.assert_array_equal(log["value"].to_numpy(), expected["value"].to_numpy())
