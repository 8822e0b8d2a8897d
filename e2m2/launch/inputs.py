"""Checking what a notebook or a command is given, and saying when a stored result is read.

Parameters arrive from papermill as Python values or as strings (``-p x 1e-3``, ``-y``); every
check here accepts both and raises :class:`e2m2.config.ConfigError` (a ``ValueError``) naming
the value and what is allowed. The notebook glue (:mod:`e2m2.launch.notebook_support`), the
routing and preference-shift pipelines (:mod:`e2m2.launch.routing`, :mod:`e2m2.launch.shift`)
and their commands share them. Importing it silences tqdm's "IProgress not found" warning
(every notebook imports it, through the glue or a pipeline). No torch.
"""

from __future__ import annotations

import numbers
import os
import warnings
from pathlib import Path
from typing import Any

from e2m2.config import ConfigError
from e2m2.runs import REPOSITORY_ROOT

# ipywidgets is not in the lock, so tqdm's notebook bar falls back to text (which papermill logs
# well); its warning about that would only clutter every executed notebook.
warnings.filterwarnings("ignore", message="IProgress not found")

NOTEBOOKS_DIR = REPOSITORY_ROOT / "notebooks"
"""Where the notebooks live; JupyterLab starts their kernels in this folder."""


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


def boolean_parameter(name: str, value: Any) -> bool:
    """A yes/no parameter: a bool, 0 / 1, or papermill's strings (``"True"``, ``"false"``,
    ``"yes"``, ``"0"``, ...)."""
    if isinstance(value, bool):
        return value
    if isinstance(value, numbers.Integral) and value in (0, 1):
        return bool(value)
    if isinstance(value, str) and value.strip().lower() in ("true", "false", "yes", "no", "1",
                                                            "0"):
        return value.strip().lower() in ("true", "yes", "1")
    raise ConfigError(f"{name}={value!r} is not allowed: True or False")


def figure_file(stem: Path, fmt: str) -> Path:
    """``<stem>.<fmt>``, the file :func:`e2m2.analysis.plots.save_figure` writes."""
    return Path(f"{stem}.{fmt}")


def stored_note(what: str, where: Path, again: Path) -> None:
    """The one line shown where a stored result is read instead of computed again."""
    print(f"showing the stored {what} ({where}); recompute=True (--recompute) computes it "
          f"again on this machine into {again}, leaving the stored files as they are")
