"""Where runs and sets live: a shipped set and the one commit it was trained from
(:func:`shipped_sets`, :func:`set_provenance`), the reader's folder for what is recomputed
(:func:`reader_copy`, :func:`reader_run`), a profile's name (:func:`check_profile`), a set's
folder (:func:`set_folder`), the protocol a new run shares with its set
(:func:`check_joins_set`) and a fleet's folder (:func:`fleet_dir`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from e2m2.config import PROFILES, ConfigError
from e2m2.runs.read import read_config
from e2m2.runs.rundir import RunDir
from e2m2.runs.schema import CONFIG_FILE, ResultsFileError

# --- shipped sets ------------------------------------------------------------------------------
SET_REPORT = "summary.md"
"""A folder holding this file (the report :mod:`e2m2.analysis.report` writes) is a *set*: the
runs under it were trained together and are compared with each other."""


def shipped_sets(results_dir: str | os.PathLike) -> list[Path]:
    """Every set under ``results_dir``: the folders that hold a ``summary.md``, sorted."""
    return sorted(p.parent for p in Path(results_dir).rglob(SET_REPORT))


def set_provenance(root: str | os.PathLike) -> str:
    """The one commit every run under ``root`` was trained from, from a clean tree.

    A comparison is only as good as the code behind it: runs trained from different commits,
    or with uncommitted changes, may not be the same experiment. Each run's ``config.json``
    records ``provenance.git_commit`` and ``provenance.git_dirty`` when it starts.

    Raises:
        ResultsFileError: naming every run without a recorded commit or trained from a dirty
            tree, and, when the commits differ, each commit with its runs; or no run at all.
    """
    root = Path(root)
    runs = sorted(p.parent for p in root.rglob(CONFIG_FILE))
    if not runs:
        raise ResultsFileError(f"{root} holds no run (no {CONFIG_FILE} below it)")
    by_commit: dict[str, list[Path]] = {}
    problems = []
    for run_dir in runs:
        recorded = read_config(run_dir).get("provenance") or {}
        commit, dirty = recorded.get("git_commit"), recorded.get("git_dirty")
        if not commit:
            problems.append(f"{run_dir} records no git commit")
            continue
        if dirty is not False:
            problems.append(f"{run_dir} was trained from a tree with uncommitted changes "
                            f"(git_dirty={dirty!r})")
        by_commit.setdefault(str(commit), []).append(run_dir)
    if len(by_commit) > 1:
        problems.append(f"its runs come from {len(by_commit)} commits: " + "; ".join(
            f"{commit[:10]} ({len(dirs)} run(s), e.g. {dirs[0]})"
            for commit, dirs in sorted(by_commit.items())))
    if problems:
        raise ResultsFileError(f"set {root} is not from one clean commit: "
                               + "; ".join(problems) + ". Retrain it from one clean commit "
                               "(make reproduce on a committed tree)")
    return next(iter(by_commit))


# --- what a reader recomputes -----------------------------------------------------------------
READER_DIR = "local"
"""The reader's own folder (git-ignored): a stored result recomputed on request (a sweep, GIFs)
is written below it, at the stored file's own relative path, never over the stored file."""
READER_DIR_VARIABLE = "E2M2_LOCAL_DIR"
"""An environment variable naming another reader's folder than ``<repository>/local``."""


REPOSITORY_ROOT = Path(__file__).resolve().parents[2]
"""The checkout that holds this package (``make`` and papermill run from here)."""


def reader_copy(path: str | os.PathLike, root: str | os.PathLike = REPOSITORY_ROOT) -> Path:
    """Where a recomputed copy of ``path`` goes: ``<reader's folder>/<path relative to
    root>``, the reader's folder being ``$E2M2_LOCAL_DIR`` or else ``<root>/local`` (a path
    outside ``root`` keeps all its parts below it)."""
    path, root = Path(path).resolve(), Path(root).resolve()
    try:
        relative = path.relative_to(root)
    except ValueError:
        relative = Path(*path.parts[1:])
    base = os.environ.get(READER_DIR_VARIABLE) or root / READER_DIR
    return Path(base) / relative


def reader_run(run_dir: str | os.PathLike) -> Path:
    """The reader's copy of a run folder (:func:`reader_copy`), created with the run's
    ``config.json`` so that what is recomputed there reads as that run's."""
    import shutil

    run = RunDir(run_dir)
    out = reader_copy(run.path)
    out.mkdir(parents=True, exist_ok=True)
    shutil.copy2(run.config, RunDir(out).config)
    return out


# --- a profile, a set's folder --------------------------------------------------------------------
def check_profile(profile: Any) -> str:
    """``profile`` when it is one of :data:`e2m2.config.PROFILES`; a ConfigError otherwise."""
    if not isinstance(profile, str) or profile not in PROFILES:
        raise ConfigError(f"profile={profile!r} is not allowed: one of {', '.join(PROFILES)}")
    return profile


RUN_DEPTH = 3
"""A set's runs are ``<set>/<env>/<method>/seed<k>/``: three folders below the set."""
def _runs_at_depth(folder: Path, depth: int) -> list[Path]:
    return sorted(p.parent for p in folder.glob("/".join(["*"] * depth + [CONFIG_FILE])))


def set_folder(results_dir: Any) -> Path:
    """``results_dir`` as a set's folder: one layout for every set, its runs at
    ``<results_dir>/<env>/<method>/seed<k>/`` (their profile recorded in their configs) and
    its summary, figures and executed notebooks beside them.

    Raises:
        ConfigError: one line for an empty path; a path that does not exist (naming where a
            profile folder of the old layout went: ``<set>/<profile>`` whose parent holds the
            runs, as every shipped set that moved); or a folder that holds no run at that
            depth but sets below it (naming them: pass one of them).
    """
    if not isinstance(results_dir, str | os.PathLike) or os.fspath(results_dir) == "":
        raise ConfigError(f"results_dir={results_dir!r} is not allowed: a non-empty path (a "
                          "set's folder, e.g. results/quick)")
    given = os.fspath(results_dir)
    root = Path(results_dir)
    if root.exists() and not root.is_dir():
        raise ConfigError(f"results_dir={given!r} is not allowed: it is a file; a set's folder "
                          "(e.g. results/quick)")
    if not root.is_dir():
        if root.name in PROFILES and _runs_at_depth(root.parent, RUN_DEPTH):
            raise ConfigError(f"results_dir={given!r} is not allowed: every set is now "
                              f"results/<set>/ with no profile folder inside, and this set is "
                              f"{os.fspath(root.parent)}")
        raise ConfigError(f"results_dir={given!r} is not allowed: {root} does not exist "
                          "(train some runs first, e.g. `make reproduce PROFILE=quick "
                          f"RESULTS={given}`)")
    if not _runs_at_depth(root, RUN_DEPTH):
        for depth in range(RUN_DEPTH):  # a run's folder (0), a method's (1), an env's (2)
            if _runs_at_depth(root, depth):
                above = Path(os.path.abspath(root)).parents[RUN_DEPTH - depth - 1]
                raise ConfigError(f"results_dir={given!r} is not allowed: it is inside a set "
                                  f"(a set holds its runs at <env>/<method>/seed<k>/): pass "
                                  f"the set's folder, "
                                  f"{above if root.is_absolute() else os.path.relpath(above)}")
        below = sorted({run.parents[RUN_DEPTH - 1] for depth in range(RUN_DEPTH + 1, 7)
                        for run in _runs_at_depth(root, depth)})
        if below:
            listed = ", ".join(os.fspath(p) for p in below[:8]) + (" ..." if len(below) > 8
                                                                   else "")
            raise ConfigError(f"results_dir={given!r} is not allowed: it is not a set's "
                              f"folder (no <env>/<method>/seed<k>/ in it) but holds sets: "
                              f"pass one of {listed}")
    return root


SET_PROTOCOL_FIELDS = ("profile", "total_steps", "eval_every", "n_eval_preferences",
                       "episodes_per_preference", "eval_seed", "reference_point",
                       "observations", "precision")
"""What the runs of one env in a set share: its figures, summary and tests compare them as
runs of one protocol. ``profile`` is shared by the whole set (the readers take it from the
runs' configs)."""


def folder_seed(name: str) -> int | None:
    """The seed a run folder's name gives (``seed<k>``: k); None for any other name."""
    return int(name[4:]) if name.startswith("seed") and name[4:].isdigit() else None


def _is_seed_folder(name: str) -> bool:
    return folder_seed(name) is not None


def check_joins_set(configs: Sequence[Any]) -> None:
    """New runs (``RunConfig`` s of one fleet) may join their set (``results_dir``) only under
    its protocol: :data:`SET_PROTOCOL_FIELDS` as the set's other runs recorded them, the
    profile against every run, the rest against the runs of the same env. The runs being
    trained are not compared with themselves (a resume is the checkpoint's check). So that a
    make target whose defaults are another profile's (``make routing RESULTS=results/quick``
    without ``PROFILE=quick``) stops in one line instead of training into a shipped set.

    Raises:
        ConfigError: naming the field, both values, a run that holds the other value and the
            way out.
    """
    if not configs:
        return
    cfg = configs[0]
    root = Path(cfg.results_dir)
    if not root.is_dir():
        return
    own = {Path(c.run_dir()).resolve() for c in configs}
    mine = cfg.flat_json()
    for folder in _runs_at_depth(root, RUN_DEPTH):
        # a trained run's folder is seed<k>; `evaluate --policy` writes reference/<env>/<policy>
        if folder.resolve() in own or not _is_seed_folder(folder.name):
            continue
        recorded = RunDir(folder).config_fields(("env",) + SET_PROTOCOL_FIELDS)
        theirs = json.loads(json.dumps(recorded))
        for name in SET_PROTOCOL_FIELDS if theirs["env"] == cfg.env else ("profile",):
            if theirs[name] != mine[name]:
                raise ConfigError(
                    f"{name}={mine[name]!r} is not allowed in results_dir="
                    f"{os.fspath(cfg.results_dir)!r}: its run {os.fspath(folder)} was trained "
                    f"with {name}={theirs[name]!r}, and a set is one protocol; train with the "
                    "set's settings, or into another results_dir")


# --- fleets ---------------------------------------------------------------------------------
FLEET_PREFIX = "fleet-seeds-"
"""Name prefix of a fleet's folder (its checkpoints and lock), next to its runs' folders."""


def fleet_dir(run_dirs: Sequence[str | os.PathLike], seeds: Sequence[int]) -> RunDir:
    """Where a fleet of runs keeps its checkpoints: the run's own folder for a fleet of one,
    else ``<results_dir>/<env>/<method>/fleet-seeds-<s0>-<s1>-...`` (a checkpoint
    holds every run of the fleet; each run still writes its own run folder)."""
    if len(run_dirs) == 1:
        return RunDir(run_dirs[0])
    return RunDir(Path(run_dirs[0]).parent / (FLEET_PREFIX + "-".join(str(s) for s in seeds)))
