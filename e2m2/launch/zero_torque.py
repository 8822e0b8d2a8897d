"""``python -m e2m2 zero-torque``: the zero-torque policy under a set's own protocol.

A policy that applies no torque stands (or lies) still: on Ant-2x4 it survives the whole
episode at no control cost, so its point (about 1,000 speed return, 0 efficiency) dominates
every point of a front whose episode ends early at low speed preferences. To say how much of
a front that is, each env of a set gets the zero-torque policy's sweep with the set's
protocol (the final sweeps' number of preferences, the runs' episodes per preference,
evaluation seeds and observations), written once to ``<set>/<env>/zero_torque.csv``; the
summary (:func:`e2m2.analysis.reliability.zero_torque_markdown`, which reads
:data:`e2m2.analysis.report.ZERO_TORQUE_FILE`) compares every preference's
point with the zero-torque point of the same episodes. A stored file is left as it is.
"""

from __future__ import annotations

from pathlib import Path

from e2m2.analysis.report import ZERO_TORQUE_FILE
from e2m2.config import ConfigError
from e2m2.envs import get_scenario
from e2m2.eval.sweep import SweepEvaluator, zero_policy
from e2m2.io import atomic_write_text
from e2m2.preferences import evaluation_sweep
from e2m2.runs import RUN_FILE, RunDir, shipped_sets


def env_protocols(set_root: str | Path) -> dict[Path, dict]:
    """Per env folder of a set (``<set>/<env>``), the protocol of its final fronts: env,
    observations, preferences (the stored sweeps', else the training evaluations'), episodes
    per preference and evaluation seed, read from its first complete run."""
    protocols: dict[Path, dict] = {}
    for run_json in sorted(Path(set_root).rglob(RUN_FILE)):
        run = RunDir(run_json.parent)
        env_dir = run.path.parent.parent
        if env_dir in protocols:
            continue
        n_preferences = (int(run.read_sweep()["pref_index"].nunique()) if run.has_sweep()
                         else int(run.config_field("n_eval_preferences")))
        protocols[env_dir] = {
            "env": run.config_field("env"),
            "observations": run.config_field("observations"),
            "n_preferences": n_preferences,
            "episodes_per_preference": int(run.config_field("episodes_per_preference")),
            "eval_seed": int(run.config_field("eval_seed"))}
    return protocols


def write_zero_torque(set_root: str | Path, progress: bool = True) -> list[tuple[Path, bool]]:
    """Sweep the zero-torque policy for every env of the set (or of every set below
    ``set_root``) that has no ``zero_torque.csv`` yet; ``[(path, written)]``, ``written``
    False where a stored file was left as it is.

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
        if path.is_file():
            done.append((path, False))
            continue
        evaluator = SweepEvaluator(
            protocol["env"], evaluation_sweep(protocol["n_preferences"],
                                              get_scenario(protocol["env"]).n_objectives),
            protocol["episodes_per_preference"], protocol["eval_seed"],
            observations=protocol["observations"])
        sweep = evaluator.run(zero_policy(evaluator.env.action_dim), progress=progress)
        frame = sweep.to_frame()
        frame.insert(0, "env", protocol["env"])
        atomic_write_text(path, frame.to_csv(index=False, lineterminator="\n"))
        done.append((path, True))
    return done
