"""What the notebooks call: parameter checks, the preference sweep of a trained run, logs.

The notebooks (``notebooks/0*.ipynb``) stay thin: a ``parameters`` cell of scalars, then one
cell that validates those parameters and calls into the package, then plots. Everything they
need beyond :mod:`e2m2.learn`, :mod:`e2m2.analysis.plots` and :mod:`e2m2.analysis.report`
lives here, so that it is tested and reusable outside Jupyter.

Parameters arrive from papermill as Python values or as strings (``-p x 1e-3``, ``-y``, or a
list written as ``"[64, 64]"``); every check here accepts both and raises
:class:`e2m2.config.ConfigError` (a ``ValueError``) naming the value and what is allowed.

Importing this module does not import torch (it only silences tqdm's "IProgress not found"
warning: progress bars are text in these kernels); only :func:`sweep_policy` (which loads a policy)
does, when it is called. ``03_figures`` therefore runs without the training stack.
"""

from __future__ import annotations

import dataclasses
import numbers
import os
import warnings
from pathlib import Path
from typing import Any

import pandas as pd

from e2m2.config import ConfigError, RunConfig, build_config, flat_fields, parse_seeds
from e2m2.runs import IncompleteRunError, RunDir, profile_dir

# ipywidgets is not in the lock, so tqdm's notebook bar falls back to text (which papermill logs
# well); its warning about that would only clutter every executed notebook.
warnings.filterwarnings("ignore", message="IProgress not found")

REPOSITORY_ROOT = Path(__file__).resolve().parents[2]
"""The checkout that holds this package (``make`` and papermill run from here)."""
NOTEBOOKS_DIR = REPOSITORY_ROOT / "notebooks"
"""Where the notebooks live; JupyterLab starts their kernels in this folder."""

TRAIN_COMMON_PARAMETERS = ("total_steps", "eval_every", "n_eval_preferences")
"""The knobs ``01_train`` names on its own (None = the profile's default)."""
TRAIN_PARAMETERS = ("env", "method", "seed", "seeds", "profile", "results_dir",
                    *TRAIN_COMMON_PARAMETERS, "overrides")
"""Parameters of ``01_train.ipynb``: the run (or with ``seeds`` a fleet of runs), a few common
knobs, and ``overrides`` for the rest of the config fields (:func:`parse_overrides`)."""
SWEEP_PARAMETERS = ("run_dir", "n_preferences", "episodes_per_preference")
"""Parameters of ``02_preference_sweep.ipynb``."""
FIGURES_PARAMETERS = ("results_dir", "profile")
"""Parameters of ``03_figures.ipynb``."""


def project_path(path: str | os.PathLike, name: str = "path") -> Path:
    """``path`` as the notebooks mean it: relative paths are relative to the repository root.

    papermill (``make reproduce``) runs kernels in the caller's folder, the repository root,
    while JupyterLab runs them in ``notebooks/``; resolving against the root there too means
    ``results_dir="results"`` is the same folder either way. Elsewhere a relative path is
    relative to the working directory; absolute paths are returned unchanged. A ConfigError
    names the parameter ``name`` when ``path`` is not a non-empty path.
    """
    if not isinstance(path, str | os.PathLike) or os.fspath(path) == "":
        raise ConfigError(f"{name}={path!r} is not allowed: a non-empty path")
    candidate = Path(path).expanduser()
    if candidate.is_absolute():
        return candidate
    if Path.cwd().resolve() == NOTEBOOKS_DIR:
        return REPOSITORY_ROOT / candidate
    return candidate


def integer_parameter(name: str, value: Any, minimum: int) -> int:
    """An integer parameter ``>= minimum``; papermill's strings (``"100"``, ``"1e2"``) too."""
    number = value
    if isinstance(value, str):
        try:
            number = float(value.strip())
        except ValueError:
            number = None
    if isinstance(number, float) and number.is_integer():
        number = int(number)
    ok = isinstance(number, numbers.Integral) and not isinstance(number, bool)
    if not ok or number < minimum:
        raise ConfigError(f"{name}={value!r} is not allowed: an integer >= {minimum}")
    return int(number)


# --- 01_train --------------------------------------------------------------------------------
def parse_overrides(text: Any) -> dict[str, str]:
    """``"batch_size=128; hidden_sizes=[64, 64]"`` -> ``{"batch_size": "128", ...}``.

    Pairs ``field=value`` separated by ``;`` (values may hold commas and spaces); an empty
    string or None is no override. The values stay strings: :func:`e2m2.config.build_config`
    coerces and checks them.

    Raises:
        ConfigError: not a string, a pair without ``=``, an unknown field or one given twice.
    """
    if text is None:
        return {}
    if not isinstance(text, str):
        raise ConfigError(f"overrides={text!r} is not allowed: a string such as "
                          '"batch_size=128; hidden_sizes=[64, 64]"')
    known = flat_fields()
    out: dict[str, str] = {}
    for pair in (p.strip() for p in text.split(";")):
        if not pair:
            continue
        name, sep, value = (part.strip() for part in pair.partition("="))
        if not sep or not name or not value:
            raise ConfigError(f"overrides={text!r} is not allowed: {pair!r} is not "
                              "field=value")
        if name not in known:
            raise ConfigError(f"overrides={text!r} is not allowed: unknown field {name!r}; "
                              f"known: {', '.join(known)}")
        if name in out:
            raise ConfigError(f"overrides={text!r} is not allowed: {name} is given twice")
        out[name] = value
    return out


def train_configs(**parameters: Any) -> list[RunConfig]:
    """The validated configs of ``01_train``'s runs: one run (``seed``), or with ``seeds``
    (``"0 1 2"``, ``"0,1,2"`` or a list; ``""`` / None = just ``seed``) a fleet trained
    together, the other parameters as in :func:`train_config`.

    Raises:
        ConfigError: as :func:`train_config`, or seeds that are not distinct integers in
            [0, 2**31).
    """
    values = dict(parameters)
    seeds = values.pop("seeds", None)
    cfg = train_config(**values)
    if seeds is None or (isinstance(seeds, str) and not seeds.strip()):
        return [cfg]
    return [dataclasses.replace(cfg, seed=s) for s in parse_seeds(seeds, "seeds")]


def train_config(**parameters: Any) -> RunConfig:
    """The validated :class:`RunConfig` of ``01_train``'s parameters.

    ``parameters`` are :data:`TRAIN_PARAMETERS` (``None`` = the profile's default); strings are
    coerced as on the command line; ``overrides`` sets any other config field
    (:func:`parse_overrides`). ``results_dir`` is resolved by :func:`project_path`.

    Raises:
        ConfigError: an unknown parameter, a field set twice, or a value that is not allowed.
    """
    unknown = sorted(set(parameters) - (set(TRAIN_PARAMETERS) - {"seeds"}))
    if unknown:
        raise ConfigError(f"unknown parameter(s) {unknown}; known: {', '.join(TRAIN_PARAMETERS)}")
    values = dict(parameters)
    profile = values.pop("profile", "paper")
    extra = parse_overrides(values.pop("overrides", None))
    twice = sorted(k for k in extra if values.get(k) is not None or k in ("profile",))
    if twice:
        raise ConfigError(f"overrides sets {', '.join(twice)}, which is a parameter of its own: "
                          "give it once")
    values.update(extra)
    if values.get("results_dir") is not None:
        values["results_dir"] = os.fspath(project_path(values["results_dir"], "results_dir"))
    return build_config(profile, **values)


def router_figure(cfg: RunConfig, run_dir: str | os.PathLike, n_preferences: int = 101):
    """``(figure, note)``: each agent's router weights alpha(w) along the preference sweep for
    a run with experts (E2M2), else ``(None, why there is nothing to draw)``.

    The router sees only w (paper eq. 1), so alpha is read straight from the final policy's
    router, no rollout needed. Imports torch (it loads ``policy.pt``).
    """
    if not cfg.algorithm.spec.has_experts:
        return None, f"{cfg.method} has no router (one multi-head actor): nothing to show."
    run = RunDir(project_path(run_dir))
    if not run.has_policy():
        return None, (f"{run.policy.name} is not in {run.path} (policies are not shipped with "
                      "results): retrain the run locally to see its router weights.")
    import torch

    from e2m2.analysis.plots import plot_router_weights
    from e2m2.envs import get_scenario
    from e2m2.learn.policy import load_policy
    from e2m2.preferences import evaluation_sweep

    learner, _ = load_policy(run.path)
    preferences = evaluation_sweep(n_preferences, learner.dims.n_objectives)
    with torch.no_grad():
        w = torch.as_tensor(preferences, dtype=torch.float32).unsqueeze(0)  # one run
        alpha = learner.actor.route(w)[0].numpy()
    figure, _ = plot_router_weights(preferences, alpha, get_scenario(cfg.env).objective_names)
    return figure, f"router weights of {cfg.method} seed {cfg.seed} ({run.path})"


def read_training_logs(run_dir: str | os.PathLike) -> tuple[pd.DataFrame, pd.DataFrame]:
    """A run's ``metrics.csv`` and its ``train_log.csv`` in long form (step, name, agent,
    expert, value), as :func:`e2m2.analysis.plots.plot_training_curves` takes them; empty
    frames where not written yet.

    Raises:
        FileNotFoundError: ``run_dir`` is not a run folder (no ``config.json``).
    """
    run = RunDir(run_dir)
    if not run.is_run():
        raise FileNotFoundError(f"{run.config} not found: {run_dir} is not a run folder")
    return run.read_metrics(), run.read_train_log()


# --- 02_preference_sweep ---------------------------------------------------------------------
def check_sweep_parameters(run_dir: Any, n_preferences: Any,
                           episodes_per_preference: Any) -> tuple[Path, int, int]:
    """Validate ``02``'s parameters: a complete run with its policy.pt and two counts.

    Returns:
        ``(run_dir, n_preferences, episodes_per_preference)`` as a path and two integers.

    Raises:
        ConfigError: naming the parameter (a missing folder, an unfinished run, a run without
            its final policy, or a count below its minimum).
    """
    n = integer_parameter("n_preferences", n_preferences, 2)
    episodes = integer_parameter("episodes_per_preference", episodes_per_preference, 1)
    run = RunDir(project_path(run_dir, "run_dir"))
    try:
        run.require_complete(policy=True, what="run_dir")
    except IncompleteRunError as err:
        raise ConfigError(str(err)) from None
    return run.path, n, episodes


def sweep_policy(run_dir: Any, n_preferences: Any = 100, episodes_per_preference: Any = 1,
                 progress: bool = True) -> pd.DataFrame:
    """Sweep a complete run's final policy over preferences and write its ``sweep.csv``.

    The preferences are the paper's linear sweep (:func:`e2m2.preferences.evaluation_sweep`,
    ``n_preferences`` points from ``[0.01, 0.99]`` to ``[0.99, 0.01]``); each is rolled out
    ``episodes_per_preference`` times deterministically from the run's evaluation seeds, so
    with the run's own ``n_eval_preferences`` the rows equal its final evaluation. A run
    shipped with the repository carries its sweep but not its policy: with the same number of
    preferences (one episode each) its stored sweep is returned instead.

    Returns:
        The written frame: env, method, seed, step (the policy's training steps), then
        :meth:`e2m2.eval.sweep.SweepResult.to_frame`'s columns (pref_index, ``w_*``,
        ``return_*``, episode_length, terminated).

    Raises:
        ConfigError: see :func:`check_sweep_parameters` (raised before anything is loaded).
    """
    n = integer_parameter("n_preferences", n_preferences, 2)
    episodes = integer_parameter("episodes_per_preference", episodes_per_preference, 1)
    run = RunDir(project_path(run_dir, "run_dir"))
    if run.is_complete() and not run.has_policy() and run.has_sweep() and episodes == 1:
        frame = run.read_sweep()
        if frame["pref_index"].nunique() == n:
            print(f"{run.path} holds its sweep but not its policy (policies are not shipped): "
                  f"showing the stored {run.sweep.name}; retrain the run locally to sweep again")
            return frame
    folder, n, episodes = check_sweep_parameters(run_dir, n_preferences, episodes_per_preference)
    from e2m2.learn.policy import sweep_trained_run

    frame = sweep_trained_run(folder, n, episodes, progress=progress)[0]
    print(f"wrote {RunDir(folder).sweep}: {len(frame)} preferences")
    return frame


# --- 03_figures ------------------------------------------------------------------------------
def check_figures_parameters(results_dir: Any, profile: Any) -> Path:
    """Validate ``03``'s parameters; returns the results root (``<results_dir>``) as a path.

    Raises:
        ConfigError: an unknown profile, or no ``<results_dir>/<profile>`` folder
            (:func:`e2m2.runs.profile_dir`).
    """
    root = project_path(results_dir, "results_dir")
    profile_dir(root, profile)
    return root
