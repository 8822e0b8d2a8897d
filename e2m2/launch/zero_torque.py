"""``python -m e2m2 zero-torque``: the zero-torque policy under a set's own protocol.

A policy that applies no torque stands (or lies) still: on Ant-2x4 it survives the whole
episode at no control cost, so its point (about 1,000 speed return, 0 efficiency) dominates
every point of a front whose episode ends early at low speed preferences. To say how much of
a front that is, each env of a set gets the zero-torque policy's sweep with the set's
protocol (the final sweeps' number of preferences, the runs' episodes per preference,
evaluation seeds and observations), written once to ``<set>/<env>/zero_torque.csv``; the
summary (:func:`e2m2.analysis.reliability.zero_torque_markdown`, which reads
:data:`e2m2.analysis.report.ZERO_TORQUE_FILE`) compares every preference's
point with the zero-torque point of the same episodes.

An evaluation's seeds depend on its number of preferences (copy ``k * n + j`` is reset with
``eval_seed + k * n + j``), and an outer-loop MA-TD3 run's front has its P sub-policies'
points, not the sweep's 100. So the file holds one zero-torque sweep per number of preferences
that the env's runs use (column ``n_preferences``), each on exactly those runs' episodes. A
stored file is left as it is; a number of preferences it lacks (a method added to the set
later) is swept and added, the stored rows unchanged.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from e2m2.analysis.reliability import ZERO_TORQUE_SWEEP_COLUMN, zero_torque_sweeps
from e2m2.analysis.report import ZERO_TORQUE_FILE
from e2m2.config import ConfigError
from e2m2.envs import get_scenario
from e2m2.eval.sweep import SweepEvaluator, zero_policy
from e2m2.io import atomic_write_text
from e2m2.preferences import evaluation_sweep
from e2m2.runs import RUN_FILE, RunDir, shipped_sets


def run_front_size(run: RunDir) -> int:
    """The number of preferences of a complete run's final front: its stored sweep's, else its
    last training evaluation's (for an outer-loop MA-TD3 run, its P sub-policies' points, not
    ``n_eval_preferences``)."""
    if run.has_sweep():
        return int(run.read_sweep()["pref_index"].nunique())
    evaluations = run.read_evaluations()
    last = evaluations[evaluations["step"] == evaluations["step"].max()]
    return int(last["pref_index"].nunique())


def env_protocols(set_root: str | Path) -> dict[Path, dict]:
    """Per env folder of a set (``<set>/<env>``), the protocol of its final fronts: env,
    observations, episodes per preference and evaluation seed, read from its first complete
    run, and every number of preferences its complete runs' fronts have (sorted)."""
    protocols: dict[Path, dict] = {}
    for run_json in sorted(Path(set_root).rglob(RUN_FILE)):
        run = RunDir(run_json.parent)
        env_dir = run.path.parent.parent
        if env_dir not in protocols:
            protocols[env_dir] = {
                "env": run.config_field("env"),
                "observations": run.config_field("observations"),
                "n_preferences": set(),
                "episodes_per_preference": int(run.config_field("episodes_per_preference")),
                "eval_seed": int(run.config_field("eval_seed"))}
        protocols[env_dir]["n_preferences"].add(run_front_size(run))
    for protocol in protocols.values():
        protocol["n_preferences"] = sorted(protocol["n_preferences"])
    return protocols


def zero_torque_sweep(protocol: dict, n_preferences: int, progress: bool) -> pd.DataFrame:
    """The zero-torque policy's sweep of ``n_preferences`` preferences under ``protocol``
    (:func:`env_protocols`), with the columns ``env`` and ``n_preferences`` first."""
    evaluator = SweepEvaluator(
        protocol["env"], evaluation_sweep(n_preferences,
                                          get_scenario(protocol["env"]).n_objectives),
        protocol["episodes_per_preference"], protocol["eval_seed"],
        observations=protocol["observations"])
    frame = evaluator.run(zero_policy(evaluator.env.action_dim), progress=progress).to_frame()
    frame.insert(0, ZERO_TORQUE_SWEEP_COLUMN, n_preferences)
    frame.insert(0, "env", protocol["env"])
    return frame


def write_zero_torque(set_root: str | Path, progress: bool = True) -> list[tuple[Path, bool]]:
    """Sweep the zero-torque policy for every env of the set (or of every set below
    ``set_root``), once per number of preferences its runs' fronts have, into
    ``zero_torque.csv``; ``[(path, written)]``, ``written`` False where the stored file
    already held every sweep and was left as it is.

    Raises:
        ConfigError: no complete run below ``set_root``.
    """
    roots = shipped_sets(set_root) or [Path(set_root)]
    protocols = {env_dir: p for root in roots for env_dir, p in env_protocols(root).items()}
    if not protocols:
        raise ConfigError(f"--results-dir={str(set_root)!r} is not allowed: no complete run "
                          f"({RUN_FILE}) below it")
    done = []
    for env_dir, protocol in protocols.items():
        path = env_dir / ZERO_TORQUE_FILE
        stored = zero_torque_sweeps(pd.read_csv(path)) if path.is_file() else {}
        missing = [n for n in protocol["n_preferences"] if n not in stored]
        if not missing:
            done.append((path, False))
            continue
        sweeps = {**stored, **{n: zero_torque_sweep(protocol, n, progress) for n in missing}}
        # the sweeps by size, whatever order they were added in: the file's bytes are the set's
        table = pd.concat([sweeps[n] for n in sorted(sweeps)], ignore_index=True)
        columns = ["env", ZERO_TORQUE_SWEEP_COLUMN, *(
            c for c in table.columns if c not in ("env", ZERO_TORQUE_SWEEP_COLUMN))]
        atomic_write_text(path, table[columns].to_csv(index=False, lineterminator="\n"))
        done.append((path, True))
    return done
