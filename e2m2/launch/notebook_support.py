"""What the notebooks call: parameter checks, the preference sweep of a trained run, logs.

The notebooks (``notebooks/0*.ipynb``) stay thin: a ``parameters`` cell of scalars, then one
cell that validates those parameters and calls into the package, then plots. Everything they
need beyond :mod:`e2m2.learn.loop` and :mod:`e2m2.analysis.plots` lives here, so that it is tested and
reusable outside Jupyter.

Parameters arrive from papermill as Python values or as strings (``-p x 1e-3``, ``-y``, or a
list written as ``"[64, 64]"``); every check here accepts both and raises
:class:`e2m2.config.ConfigError` (a ``ValueError``) naming the value and what is allowed.

Importing this module does not import torch (it only silences tqdm's "IProgress not found"
warning: progress bars are text in these kernels); only :func:`sweep_policy` (which loads a policy)
does, when it is called. ``03_figures`` therefore runs without the training stack.
"""

from __future__ import annotations

import numbers
import os
import warnings
from pathlib import Path
from typing import Any

import pandas as pd

from e2m2 import runs as results
from e2m2.config import PROFILES, ConfigError, RunConfig, build_config, flat_fields

# ipywidgets is not in the lock, so tqdm's notebook bar falls back to text (which papermill logs
# well); its warning about that would only clutter every executed notebook.
warnings.filterwarnings("ignore", message="IProgress not found")

REPOSITORY_ROOT = Path(__file__).resolve().parent.parent
"""The checkout that holds this package (``make`` and papermill run from here)."""
NOTEBOOKS_DIR = REPOSITORY_ROOT / "notebooks"
"""Where the notebooks live; JupyterLab starts their kernels in this folder."""

TRAIN_PARAMETERS = ("env", "method", "seed", "profile", "results_dir",
                    *(name for name in flat_fields()
                      if name not in ("env", "method", "seed", "profile", "results_dir")))
"""Parameters of ``01_train.ipynb``: every config field (None = the profile's default)."""
SWEEP_PARAMETERS = ("run_dir", "n_preferences", "episodes_per_preference")
"""Parameters of ``02_preference_sweep.ipynb``."""
FIGURES_PARAMETERS = ("results_dir", "profile")
"""Parameters of ``03_figures.ipynb``."""


def project_path(path: str | os.PathLike) -> Path:
    """``path`` as the notebooks mean it: relative paths are relative to the repository root.

    papermill (``make reproduce``) runs kernels in the caller's folder, the repository root,
    while JupyterLab runs them in ``notebooks/``; resolving against the root there too means
    ``results_dir="results"`` is the same folder either way. Elsewhere a relative path is
    relative to the working directory; absolute paths are returned unchanged.
    """
    if not isinstance(path, str | os.PathLike) or os.fspath(path) == "":
        raise ConfigError(f"path={path!r} is not allowed: a non-empty path")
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
def train_config(**parameters: Any) -> RunConfig:
    """The validated :class:`RunConfig` of ``01_train``'s parameters.

    ``parameters`` are :data:`TRAIN_PARAMETERS` (``None`` = the profile's default); strings are
    coerced as on the command line. ``results_dir`` is resolved by :func:`project_path`.

    Raises:
        ConfigError: an unknown parameter or a value that is not allowed.
    """
    unknown = sorted(set(parameters) - set(TRAIN_PARAMETERS))
    if unknown:
        raise ConfigError(f"unknown parameter(s) {unknown}; known: {', '.join(TRAIN_PARAMETERS)}")
    values = dict(parameters)
    profile = values.pop("profile", "paper")
    if values.get("results_dir") is not None:
        values["results_dir"] = os.fspath(project_path(values["results_dir"]))
    return build_config(profile, **values)


def read_training_logs(run_dir: str | os.PathLike) -> tuple[pd.DataFrame, pd.DataFrame]:
    """A run's ``metrics.csv`` and ``train_log.csv`` (empty frames where not written yet)."""
    _, metrics, _ = results.read_run(run_dir)
    log_path = Path(run_dir) / "train_log.csv"
    train_log = pd.read_csv(log_path) if log_path.is_file() else pd.DataFrame(columns=["step"])
    return metrics, train_log


# --- 02_preference_sweep ---------------------------------------------------------------------
def check_sweep_parameters(run_dir: Any, n_preferences: Any,
                           episodes_per_preference: Any) -> tuple[Path, int, int]:
    """Validate ``02``'s parameters: a complete, locally trained run and two counts.

    Returns:
        ``(run_dir, n_preferences, episodes_per_preference)`` as a path and two integers.

    Raises:
        ConfigError: naming the parameter (a missing folder, an unfinished run, a run without
            its ``policy.pt``, or a count below its minimum).
    """
    n = integer_parameter("n_preferences", n_preferences, 2)
    episodes = integer_parameter("episodes_per_preference", episodes_per_preference, 1)
    folder = project_path(run_dir)
    if not (folder / results.CONFIG_FILE).is_file():
        raise ConfigError(f"run_dir={os.fspath(run_dir)!r} is not allowed: {folder} is not a run "
                          "folder (no config.json); expected <results_dir>/<profile>/<env>/"
                          "<method>/seed<k>")
    if not results.is_complete(folder):
        raise ConfigError(f"run_dir={os.fspath(run_dir)!r} is not allowed: the run is not "
                          "complete (no run.json); finish it with 01_train first")
    if not (folder / results.POLICY_FILE).is_file():
        raise ConfigError(f"run_dir={os.fspath(run_dir)!r} is not allowed: it has no policy.pt "
                          "(policies are not shipped with results; retrain the run locally)")
    return folder, n, episodes


def sweep_policy(run_dir: Any, n_preferences: Any = 100, episodes_per_preference: Any = 1,
                 progress: bool = True) -> pd.DataFrame:
    """Sweep a complete run's final policy over preferences and write ``<run_dir>/sweep.csv``.

    The preferences are the paper's linear sweep (:func:`e2m2.preferences.evaluation_sweep`,
    ``n_preferences`` points from ``[0.01, 0.99]`` to ``[0.99, 0.01]``); each is rolled out
    ``episodes_per_preference`` times deterministically from the run's evaluation seeds, so
    with the run's own ``n_eval_preferences`` the rows equal its final evaluation.

    Returns:
        The written frame: env, method, seed, step (the policy's training steps), then
        :meth:`e2m2.eval.sweep.SweepResult.to_frame`'s columns (pref_index, ``w_*``,
        ``return_*``, episode_length, terminated).

    Raises:
        ConfigError: see :func:`check_sweep_parameters` (raised before anything is loaded).
    """
    folder = project_path(run_dir)
    shipped = folder / results.SWEEP_FILE
    if (results.is_complete(folder) and not (folder / results.POLICY_FILE).is_file()
            and shipped.is_file()):
        # results shipped with the repository carry their sweep but not their policy: show it
        n = integer_parameter("n_preferences", n_preferences, 2)
        episodes = integer_parameter("episodes_per_preference", episodes_per_preference, 1)
        frame = pd.read_csv(shipped)
        if frame["pref_index"].nunique() == n and episodes == 1:
            print(f"{folder} holds its sweep but not its policy (policies are not shipped): "
                  f"showing the stored {shipped.name}; retrain the run locally to sweep again")
            return frame
    folder, n, episodes = check_sweep_parameters(run_dir, n_preferences, episodes_per_preference)
    from e2m2.learn.loop import sweep_trained_run

    return sweep_trained_run(folder, n, episodes, progress=progress)[0]


# --- 03_figures ------------------------------------------------------------------------------
def check_figures_parameters(results_dir: Any, profile: Any) -> Path:
    """Validate ``03``'s parameters; returns the results root (``<results_dir>``) as a path.

    Raises:
        ConfigError: an unknown profile, or no ``<results_dir>/<profile>`` folder.
    """
    if profile not in PROFILES:
        raise ConfigError(f"profile={profile!r} is not allowed: one of {', '.join(PROFILES)}")
    root = project_path(results_dir)
    if not (root / profile).is_dir():
        raise ConfigError(f"results_dir={os.fspath(results_dir)!r} is not allowed: "
                          f"{root / profile} does not exist (train runs first, e.g. "
                          f"`make reproduce PROFILE={profile}`)")
    return root
