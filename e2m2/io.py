"""Files written safely, and where a result came from: the one atomic writer and provenance.

Every file the package writes (results, figures, checkpoints, policies) goes through
:func:`atomic_write`, so a process killed at any moment leaves the old or the new file, never
a truncated one. :func:`provenance` records the code version, packages and machine.
Imports nothing heavy (torch only inside :func:`atomic_torch_save`).
"""

from __future__ import annotations

import contextlib
import datetime
import importlib.metadata
import json
import os
import platform
import socket
import subprocess
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

PROVENANCE_PACKAGES = ("torch", "numpy", "mujoco", "gymnasium", "gymnasium-robotics",
                       "pettingzoo", "moocore", "pandas", "e2m2")
"""Distributions whose versions :func:`provenance` records (read from metadata, not imported)."""


# --- atomic writes ---------------------------------------------------------------------------
def _fsync_dir(folder: Path) -> None:
    """Flush the folder entry so that the rename itself survives a power cut (POSIX only)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # some file systems (and Windows) cannot fsync a folder; the rename still holds
    finally:
        os.close(fd)


def atomic_write(path: str | os.PathLike, write: Callable[[BinaryIO], None]) -> None:
    """Replace ``path`` with what ``write(handle)`` writes, so that readers see the old or the
    new file only: the one atomic writer of the package.

    The bytes go to a hidden temporary file in the same folder (same file system, so the
    rename is atomic), are fsynced, then ``os.replace``-d onto ``path``, and the folder entry
    is fsynced. On any failure, including Ctrl-C or a full disk, the temporary file is removed
    and ``path`` is untouched. A SIGKILL can leave a ``.<name>.*.tmp`` file behind, never a
    truncated ``path``. Missing parent folders are created.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(tmp, 0o644)  # mkstemp makes 0600 files; results are meant to be shared
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    _fsync_dir(path.parent)


def remove_stale_temporaries(folder: str | os.PathLike) -> list[Path]:
    """Remove the ``.<name>.*.tmp`` files that writers killed mid-write left in ``folder``
    (call it only while holding the folder's lock: a live writer's file looks the same).
    Returns what was removed."""
    removed = []
    for tmp in Path(folder).glob(".*.tmp"):
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
            removed.append(tmp)
    return removed


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """:func:`atomic_write` of ``data``."""
    atomic_write(path, lambda handle: handle.write(data))


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """:func:`atomic_write` of ``text`` as UTF-8, verbatim (CSV from pandas carries its own
    newlines)."""
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_torch_save(obj: Any, path: str | os.PathLike) -> None:
    """:func:`atomic_write` of ``torch.save(obj)`` (torch is imported only here, so this
    module stays light for the analysis)."""
    import torch

    atomic_write(path, lambda handle: torch.save(obj, handle))


def torch_load(path: str | os.PathLike, mmap: bool = False) -> Any:
    """What :func:`atomic_torch_save` wrote, loaded with ``weights_only=True`` so that a pickle
    that would run code is refused; any file torch cannot read (cut short, not torch's, a
    forbidden pickle) is a ValueError saying why, in one line. With ``mmap`` the tensors map
    the file instead of being read into memory (their pages are the page cache's, which the
    kernel can drop), until the last of them is gone."""
    import pickle

    import torch

    try:
        return torch.load(path, weights_only=True, mmap=mmap)
    except (RuntimeError, EOFError, OSError, ValueError, pickle.UnpicklingError) as err:
        reason = " ".join(str(err).split())[:200]
        raise ValueError(f"torch cannot read it ({reason})") from None


def json_default(obj: Any) -> Any:
    """JSON for the numpy scalars/arrays and paths that configs and metrics carry."""
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if isinstance(obj, datetime.datetime | datetime.date):
        return obj.isoformat()
    if isinstance(obj, set | frozenset):
        return sorted(obj)
    raise TypeError(f"{type(obj).__name__} {obj!r} cannot be written to JSON")


def atomic_write_json(path: str | os.PathLike, obj: Any) -> None:
    """:func:`atomic_write_text` of ``obj`` as indented JSON (numpy values become numbers).

    Non-finite floats are written as Python's ``NaN`` / ``Infinity`` (read back by ``json``
    and pandas, though not by strict JSON parsers).
    """
    atomic_write_text(path, json.dumps(obj, indent=2, default=json_default) + "\n")


def now() -> str:
    """Local time with its UTC offset, to the second (unambiguous and readable)."""
    return datetime.datetime.now().astimezone().isoformat(timespec="seconds")


# --- provenance ------------------------------------------------------------------------------
def _git(args: Sequence[str], cwd: Path) -> str | None:
    """Output of a read-only git command, or None when git or the repository is missing."""
    try:
        # --no-optional-locks: `git status` must not rewrite the index of a tree in use
        done = subprocess.run(["git", "--no-optional-locks", *args], cwd=cwd,
                              capture_output=True, text=True, timeout=10, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout if done.returncode == 0 else None


def proc_kib_field(path: str, key: str) -> int | None:
    """Bytes of the ``<key>: <n> kB`` line of a Linux ``/proc`` table (``/proc/meminfo``'s
    ``MemAvailable``, ``/proc/self/status``'s ``RssAnon``), None where it cannot be read."""
    try:
        with open(path, encoding="ascii") as handle:
            for line in handle:
                if line.startswith(f"{key}:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


PROC_LOCKS = "/proc/locks"
"""Linux's table of the file locks held now (``man 5 proc``)."""


def flock_holders(table: str) -> dict[tuple[int, int, int], int]:
    """Who holds each ``flock`` in ``table``, the text of :data:`PROC_LOCKS`: (device major,
    minor, inode) -> pid, from lines like ``1: FLOCK  ADVISORY  WRITE 27142 fe:00:5589259 0 EOF``
    (device as hex major:minor). Waiters (``1: -> FLOCK ...``) and POSIX locks do not count."""
    holders = {}
    for line in table.splitlines():
        fields = line.split()
        if len(fields) < 6 or fields[1] != "FLOCK":
            continue
        try:
            major, minor, inode = fields[5].split(":")
            holders[(int(major, 16), int(minor, 16), int(inode))] = int(fields[4])
        except ValueError:
            continue
    return holders


def cpu_model() -> str | None:
    """This CPU's model name (``/proc/cpuinfo``; else ``platform.processor()``), or None."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as handle:
            for line in handle:
                if line.lower().startswith(("model name", "hardware", "processor\t: ")):
                    name = line.split(":", 1)[1].strip()
                    if name and not name.isdigit():
                        return name
    except OSError:
        pass
    return platform.processor() or None


def _version(distribution: str) -> str | None:
    try:
        return importlib.metadata.version(distribution)
    except importlib.metadata.PackageNotFoundError:
        return None


OUTPUT_FOLDERS = ("results",)
"""Top-level folders of the repository that hold outputs, not code: files in them never make
the tree dirty (a fleet's first run folder must not make its second run's record dirty)."""


def git_state(folder: Path, outputs: Sequence[str | os.PathLike] = ()
              ) -> tuple[str | None, bool | None]:
    """``(HEAD commit, dirty)`` of the repository holding ``folder`` (None, None without one);
    see :func:`provenance` for what counts as dirty."""
    top = _git(["rev-parse", "--show-toplevel"], folder)
    if top is None:
        return None, None
    head = _git(["rev-parse", "HEAD"], folder)
    root = Path(top.strip())
    excluded = [root / name for name in OUTPUT_FOLDERS] + [Path(p).resolve() for p in outputs]
    status = _git(["status", "--porcelain", "-z", "--untracked-files=all"], folder)
    dirty = None if status is None else any(
        not _inside(root / entry[3:], excluded) for entry in status.split("\0")
        if len(entry) > 3)
    return (head.strip() if head else None), dirty


def _inside(path: Path, folders: Sequence[Path]) -> bool:
    path = path.resolve()
    return any(path == folder or folder in path.parents for folder in folders)


def provenance(outputs: Sequence[str | os.PathLike] = ()) -> dict[str, Any]:
    """Where and with what a result was made: code version, packages, machine.

    Keys: ``git_commit`` (HEAD of the repository that contains this package, or None: no git,
    no repository, or no commit yet), ``git_dirty`` (True when tracked files are modified or
    untracked, non-ignored files exist outside the output folders, :data:`OUTPUT_FOLDERS`
    and ``outputs``; None without a repository), ``packages`` (distribution
    -> version or None, read from metadata so that nothing heavy is imported), ``python``,
    ``python_executable``, ``platform``, ``machine``, ``cpu_model`` (``/proc/cpuinfo``),
    ``cpu_count`` (logical CPUs), ``cpus_usable`` (this process's affinity), ``hostname``.
    Callers add torch threads and GPU themselves (this module never imports torch).
    """
    commit, dirty = git_state(Path(__file__).resolve().parent, outputs)
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
    return {
        "git_commit": commit,
        "git_dirty": dirty,
        "packages": {name: _version(name) for name in PROVENANCE_PACKAGES},
        "python": platform.python_version(),
        "python_executable": sys.executable,
        "platform": platform.platform(),
        "machine": platform.machine(),
        "cpu_model": cpu_model(),
        "cpu_count": os.cpu_count(),
        "cpus_usable": usable,
        "hostname": socket.gethostname(),
    }
