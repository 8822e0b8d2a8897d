"""``python -m e2m2 verify``: how well do the shipped results reproduce on this machine?

Every complete run of a set that ships its final policy (``policy.pt``) is swept again here
with the set's own protocol (the stored sweep's number of preferences, the run's episodes per
preference and evaluation seeds; a run shipped without ``sweep.csv`` is compared with its last
training evaluation, which that protocol repeats), into the reader's folder
(:func:`e2m2.runs.reader_run`), never over the stored file. Both sweeps are scored by one scorer
(:func:`e2m2.analysis.report.sweep_metrics_frame`), and the table says, per run: hypervolume,
EUM and cardinality stored and here, their relative differences, the share of preferences
whose episode came out identical, and the processor of each side.

On another processor single episodes differ (the matmul kernels round differently, and a
rollout of up to 1,000 steps carries the difference through the dynamics), while the fronts
agree closely. The project stands behind :data:`SET_HV_RTOL`: per set and method, the mean
hypervolume re-evaluated here is within 5% of the stored one; beyond it the command exits 1
naming the runs.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

from e2m2.analysis.report import sweep_metrics_frame, training_segments
from e2m2.config import ConfigError
from e2m2.io import atomic_write_text, cpu_model
from e2m2.runs import (
    RUN_FILE,
    RunDir,
    objectives_of,
    reader_copy,
    reader_run,
    return_column,
    shipped_sets,
)

SET_HV_RTOL = 0.05
"""Per set and method: the re-evaluated mean hypervolume within this relative distance of the
stored one, on any x86-64 CPU. Measured with sets trained on Intel Xeons with AMX and verified
on an AVX2-only AMD EPYC: -1.1% and -0.9% (quick), -0.3% and +3.3% (ant-1m, where MOMA-TD3's
seed 2, a policy that barely stands, moved +13% alone), -0.1% and +0.4% (fwdbwd), +0.1% and
-1.2% (suite); 5% holds them with a margin."""
VERIFY_FILE = "verify.csv"
"""The table of one set, written to the reader's copy of the set's folder."""


def verifiable_runs(set_root: str | Path) -> list[RunDir]:
    """The complete runs under ``set_root`` that ship ``policy.pt``."""
    runs = [RunDir(p.parent) for p in sorted(Path(set_root).rglob(RUN_FILE))]
    return [r for r in runs if r.has_policy()]


def stored_sweep(run: RunDir) -> pd.DataFrame:
    """What a run stored of its final policy's sweep: ``sweep.csv``, or (a set shipped
    without final sweeps) its last training evaluation, which the same protocol repeats."""
    if run.has_sweep():
        return run.read_sweep()
    evaluations = run.read_evaluations()
    return evaluations[evaluations["step"] == evaluations["step"].max()].reset_index(drop=True)


def _identical_share(stored: pd.DataFrame, here: pd.DataFrame) -> float:
    """Share of preferences whose returns and episode length are equal to the last bit."""
    columns = [return_column(o) for o in objectives_of(stored)] + ["episode_length"]
    same = (stored[columns].to_numpy() == here[columns].to_numpy()).all(axis=1)
    return float(same.mean())


def compare_sweeps(run: RunDir, stored: pd.DataFrame, here: pd.DataFrame) -> dict:
    """One row of the table: ``run``'s stored sweep against ``here`` (the same protocol swept
    on this machine), both scored by the report's scorer so that they compare like with like."""
    config = run.read_config()
    reference_point = tuple(config["config"]["reference_point"])
    scored = {side: sweep_metrics_frame(frame, reference_point).iloc[0]
              for side, frame in (("stored", stored), ("here", here))}
    machines = training_segments(run)[0]["cpu_model"].dropna().unique().tolist()
    row = {"env": stored["env"].iloc[0], "method": stored["method"].iloc[0],
           "seed": int(stored["seed"].iloc[0]), "preferences": int(stored.pref_index.nunique()),
           "episodes": int(run.config_field("episodes_per_preference"))}
    for name in ("hypervolume", "eum", "cardinality"):
        a, b = float(scored["stored"][name]), float(scored["here"][name])
        row.update({f"{name}_stored": a, f"{name}_here": b,
                    f"{name}_rel_diff": (b - a) / abs(a) if a else float("nan")})
    row.update(identical_episodes=_identical_share(stored, here),
               trained_on="; ".join(str(m) for m in machines), verified_on=cpu_model(),
               run_dir=str(run.path))
    return row


def verify_run(run: RunDir, progress: bool = False) -> dict:
    """``run`` swept again here (into :func:`e2m2.runs.reader_run`) with its set's protocol,
    compared with its stored sweep (:func:`compare_sweeps`)."""
    from e2m2.learn.policy import sweep_trained_run

    stored = stored_sweep(run)
    episodes = int(run.config_field("episodes_per_preference"))
    here, _ = sweep_trained_run(run.path, int(stored["pref_index"].nunique()), episodes,
                                progress=progress, out_dir=reader_run(run.path))
    return compare_sweeps(run, stored, here)


def set_gaps(table: pd.DataFrame) -> pd.DataFrame:
    """Per (env, method): the mean hypervolume stored and here, and their relative gap."""
    means = table.groupby(["env", "method"], as_index=False)[
        ["hypervolume_stored", "hypervolume_here"]].mean()
    means["rel_gap"] = (means.hypervolume_here - means.hypervolume_stored) / \
        means.hypervolume_stored.abs()
    return means


def verify_set(set_root: str | Path, progress: bool = False) -> pd.DataFrame:
    """The table of one set (one row per verifiable run), also written as
    ``<reader's copy of set_root>/verify.csv``."""
    runs = verifiable_runs(set_root)
    if not runs:
        raise ConfigError(f"results_dir={str(set_root)!r} is not allowed: no complete run "
                          "with its policy.pt below it")
    table = pd.DataFrame([verify_run(r, progress) for r in runs])
    out = reader_copy(set_root)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / VERIFY_FILE, table.to_csv(index=False, lineterminator="\n"))
    return table


def sets_to_verify(results_dir: str | Path) -> list[Path]:
    """``results_dir`` itself when it holds verifiable runs and is one set (or part of
    one), else every shipped set below it (:func:`e2m2.runs.shipped_sets`)."""
    root = Path(results_dir)
    if not root.is_dir():
        raise ConfigError(f"results_dir={str(results_dir)!r} is not allowed: no such folder")
    below = [s for s in shipped_sets(root) if s != root]
    return below or [root]


def run_verify(args: argparse.Namespace) -> int:
    """``python -m e2m2 verify``: print and write each set's table; 0 when every set and
    method is within :data:`SET_HV_RTOL`, 1 (naming the runs) when one is not."""
    pd.set_option("display.width", 200)
    pd.set_option("display.max_columns", 30)
    beyond = []
    for set_root in sets_to_verify(args.results_dir):
        table = verify_set(set_root, progress=not args.no_progress)
        shown = table[["method", "seed", "preferences", "hypervolume_stored",
                       "hypervolume_here", "hypervolume_rel_diff", "eum_rel_diff",
                       "cardinality_stored", "cardinality_here", "identical_episodes"]]
        print(f"\n== {set_root} (trained on {'; '.join(table.trained_on.unique())}; "
              f"verified on {table.verified_on.iloc[0]})")
        print(shown.to_string(index=False, float_format=lambda x: f"{x:.4g}"))
        for gap in set_gaps(table).itertuples():
            ok = abs(gap.rel_gap) <= SET_HV_RTOL
            print(f"  {gap.env} {gap.method}: mean hypervolume {gap.hypervolume_here:.6g} here "
                  f"against {gap.hypervolume_stored:.6g} stored ({gap.rel_gap:+.2%}; "
                  f"{'within' if ok else 'beyond'} {SET_HV_RTOL:.0%})")
            if not ok:
                rows = table[(table.env == gap.env) & (table.method == gap.method)]
                beyond.append(f"{set_root} {gap.method}: " + ", ".join(
                    f"seed {r.seed} ({r.hypervolume_rel_diff:+.2%})" for r in rows.itertuples()))
        print(f"  wrote {reader_copy(set_root) / VERIFY_FILE}")
    if beyond:
        print(f"error: beyond the {SET_HV_RTOL:.0%} hypervolume tolerance: " + "; ".join(beyond),
              file=sys.stderr)
        return 1
    return 0
