"""``python -m e2m2 stop`` (``make stop``): stop what trains below a results folder on this
machine, each process after its checkpoint, and say the step each fleet reached.

A long set is trained across sittings: stopped, then resumed by the same command. Every run
that trains holds a ``flock`` on its folder's ``.lock`` (a fleet's runs: the same process), so
the processes that train below a folder are the holders of those locks
(:meth:`e2m2.runs.RunDir.training_pid`, read from ``/proc/locks``), however they were started
here: ``make reproduce`` (the holder is the notebook's kernel), papermill, JupyterLab,
``python -m e2m2 train``, a local Ray worker. Each gets one SIGINT, which the training loop
turns into a checkpoint at the step it reached and a clean stop (:mod:`e2m2.learn.loop`; a
kernel's papermill then records the interrupted cell and ``make`` stops). This waits until the
process lets go of its locks, then compares the fleet's newest checkpoint with the one before
the signal (no clocks involved).

A notebook whose kernel is still starting holds no lock yet: after each round the folder is
scanned again, until a scan finds nothing new (at most :data:`MAX_ROUNDS` rounds; a launcher
that keeps starting fleets, such as a Ray cluster with queued tasks, is stopped at its
source). Processes on other machines (a Slurm or Ray cluster) do not show in this machine's
``/proc/locks``.

``one_at_a_time`` waits for each process before signalling the next: checkpoints are then
written one after the other, for a machine whose memory or disk cannot take them at once.
"""

from __future__ import annotations

import json
import math
import os
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from e2m2.config import ConfigError
from e2m2.runs import (
    FLEET_PREFIX,
    LOCK_FILE,
    PROC_LOCKS,
    RunDir,
    checkpoint_step,
    folder_seed,
)

STOP_SIGNAL = signal.SIGINT
"""What each training process gets: what Ctrl-C and Jupyter's "interrupt kernel" send, which the
training loop (and, outside training, ipykernel) takes as a request to stop."""
POLL_SECONDS = 0.5
MAX_ROUNDS = 10
"""Scans of the folder for processes that started training while the last ones stopped."""


def _lock_table() -> str:
    """The text of ``/proc/locks``, read once for every run of a scan ("" where there is none)."""
    try:
        return Path(PROC_LOCKS).read_text()
    except OSError:
        return ""


@dataclass
class Trainer:
    """One live process that trains runs below the folder, and where its checkpoints go."""

    pid: int
    runs: list[RunDir]
    """The runs it holds the locks of (a fleet's runs, or one run), by seed (their folders'
    names, ``seed<k>``: a run that is starting may have no ``config.json`` yet)."""
    checkpoints: RunDir
    """The folder its checkpoints are written to: the fleet's folder, or the run's own."""

    @property
    def seeds(self) -> list[int | None]:
        return [folder_seed(run.path.name) for run in self.runs]

    def holds_a_lock(self, table: str | None = None) -> bool:
        table = _lock_table() if table is None else table
        return any(run.training_pid(table) == self.pid for run in self.runs)

    def newest_step(self) -> int | None:
        files = self.checkpoints.checkpoint_files()
        return checkpoint_step(files[0].name) if files else None


@dataclass
class Stopped:
    """What one stop came to."""

    trainer: Trainer
    seconds: float
    """From the signal to the process letting go of its locks."""
    step: int | None
    """The step of the newest checkpoint once it stopped (where a resume starts); None when
    there is none."""
    new_checkpoint: bool
    """Whether that checkpoint is another than the newest before the signal (False: the process
    ended without one, or was stopped in the step its periodic checkpoint had just been
    written, which it does not write twice)."""
    finished: bool = False
    """Every run of it completed (its checkpoints are then removed) before it stopped."""
    problem: str | None = None
    """Why it was not stopped (not allowed to signal it, or still busy past the timeout)."""


def _checkpoint_folder(runs: list[RunDir]) -> RunDir:
    """Where the process that trains ``runs`` writes its checkpoints: the fleet folder its runs'
    ``config.json`` names (``fleet.checkpoints``), else the ``fleet-seeds-...`` folder beside
    them whose seeds are theirs, else (one run) the run's own folder."""
    for run in runs:
        try:
            fleet = json.loads(run.config.read_text()).get("fleet")
        except (OSError, ValueError, AttributeError):
            continue
        if isinstance(fleet, dict) and isinstance(fleet.get("checkpoints"), str):
            return RunDir(run.path.parent / Path(fleet["checkpoints"]).parent.name)
    if len(runs) == 1:
        return runs[0]
    seeds = sorted(seed for seed in (folder_seed(run.path.name) for run in runs)
                   if seed is not None)
    for folder in sorted(runs[0].path.parent.glob(FLEET_PREFIX + "*")):
        named = folder.name[len(FLEET_PREFIX):].split("-")
        if all(s.isdigit() for s in named) and sorted(map(int, named)) == seeds:
            return RunDir(folder)
    return RunDir(runs[0].path.parent / (FLEET_PREFIX + "-".join(map(str, seeds))))


def live_trainers(root: str | Path) -> list[Trainer]:
    """The processes that train runs below ``root`` now, each with its runs (by pid).

    Raises:
        ConfigError: ``root`` is not a folder.
    """
    if not os.path.isdir(root):  # the string itself: Path("") would be "."
        raise ConfigError(f"--results-dir={str(root)!r} is not allowed: no such folder")
    root = Path(root)
    table = _lock_table()
    by_pid: dict[int, list[RunDir]] = {}
    for lock in sorted(root.rglob(LOCK_FILE)):
        run = RunDir(lock.parent)
        pid = run.training_pid(table)
        if pid is not None:
            by_pid.setdefault(pid, []).append(run)
    trainers = []
    for pid, runs in sorted(by_pid.items()):
        runs.sort(key=lambda run: (folder_seed(run.path.name) is None,
                                   folder_seed(run.path.name) or 0, run.path.name))
        trainers.append(Trainer(pid, runs, _checkpoint_folder(runs)))
    return trainers


def _wait(trainer: Trainer, sent: float, timeout: float) -> float:
    """Wait until ``trainer`` lets go of its locks (or is gone); the seconds since ``sent``.

    Raises:
        TimeoutError: it still holds one after ``timeout`` seconds.
    """
    while trainer.holds_a_lock():
        if time.monotonic() - sent > timeout:
            raise TimeoutError(
                f"pid {trainer.pid} still trains {timeout:.0f} s after the signal (still "
                f"writing its checkpoint, or busy where it does not check for one); nothing "
                f"more was sent to it")
        time.sleep(POLL_SECONDS)
    return time.monotonic() - sent


def _signal(trainer: Trainer) -> str | None:
    """Send ``trainer`` the stop; why it could not be sent, or None."""
    try:
        os.kill(trainer.pid, STOP_SIGNAL)
    except ProcessLookupError:
        return None  # it ended on its own meanwhile: waiting finds it gone
    except PermissionError:
        return f"not allowed to signal pid {trainer.pid} (another user's process)"
    return None


def _stop_batch(batch: list[Trainer], timeout: float, root: str | Path,
                say: Callable[[str], None]) -> list[Stopped]:
    """Signal every trainer of ``batch``, then wait for each."""
    sent = []
    for trainer in batch:
        if not trainer.holds_a_lock():  # ended since the scan: its pid may be another's now
            continue
        before = trainer.newest_step()
        started = time.monotonic()
        problem = _signal(trainer)
        if problem is None:
            say(f"stopping {_label(trainer, root)} (pid {trainer.pid}): it writes its "
                f"checkpoint, then stops")
        sent.append((trainer, before, started, problem))
    done = []
    for trainer, before, started, problem in sent:
        if problem is not None:
            done.append(Stopped(trainer, 0.0, trainer.newest_step(), False, problem=problem))
        else:
            try:
                seconds = _wait(trainer, started, timeout)
            except TimeoutError as err:
                done.append(Stopped(trainer, time.monotonic() - started, trainer.newest_step(),
                                    False, problem=str(err)))
            else:
                step = trainer.newest_step()
                done.append(Stopped(trainer, seconds, step, step is not None and step != before,
                                    finished=all(run.is_complete() for run in trainer.runs)))
        say(_stopped_line(done[-1], root))
    return done


def stop_training(root: str | Path, one_at_a_time: bool = False, timeout: float = 900.0,
                  say: Callable[[str], None] = print) -> list[Stopped]:
    """Send every process that trains below ``root`` one SIGINT and wait until each has
    written its checkpoint and let go of its runs; ``[]`` when nothing trains there. The folder
    is scanned again after each round (see the module's docstring). A process that cannot be
    signalled, or still trains ``timeout`` seconds after its signal, is reported with its
    ``problem`` and the others go on.

    With ``one_at_a_time`` each process is waited for before the next is signalled.
    ``say`` gets a line as each stop is sent and as each ends.

    Raises:
        ConfigError: ``root`` is not a folder, or ``timeout`` is not positive and finite.
    """
    if not (timeout > 0 and math.isfinite(timeout)):
        raise ConfigError(f"--timeout={timeout!r} is not allowed: seconds, more than 0 and "
                          "finite")
    done: list[Stopped] = []
    seen: set[int] = set()
    for _ in range(MAX_ROUNDS):
        trainers = [t for t in live_trainers(root) if t.pid not in seen]
        if not trainers:
            return done
        seen.update(t.pid for t in trainers)
        for batch in ([[t] for t in trainers] if one_at_a_time else [trainers]):
            done.extend(_stop_batch(batch, timeout, root, say))
    if any(t.pid not in seen for t in live_trainers(root)):
        say(f"processes still start training below {root} after {MAX_ROUNDS} rounds: stop "
            f"what launches them")
    return done


def _label(trainer: Trainer, root: str | Path) -> str:
    try:
        where = trainer.checkpoints.path.relative_to(root)
    except ValueError:
        where = trainer.checkpoints.path
    if None in trainer.seeds:
        return f"{where} ({', '.join(run.path.name for run in trainer.runs)})"
    seeds = ", ".join(map(str, trainer.seeds))
    return f"{where} (seed{'s' if len(trainer.seeds) > 1 else ''} {seeds})"


def _stopped_line(stopped: Stopped, root: str | Path) -> str:
    head = f"{_label(stopped.trainer, root)}: "
    if stopped.problem is not None:
        return f"{head}not stopped: {stopped.problem}"
    if stopped.finished:
        return f"{head}finished training before it stopped (every run complete)"
    if stopped.step is None:
        return f"{head}ended after {stopped.seconds:.0f} s with no checkpoint (it starts over)"
    if stopped.new_checkpoint:
        return (f"{head}stopped at step {stopped.step:,} after {stopped.seconds:.0f} s, its "
                f"checkpoint written; the same command resumes it from there")
    return (f"{head}stopped after {stopped.seconds:.0f} s at its newest checkpoint, step "
            f"{stopped.step:,}, written before the signal (none newer); the same command "
            f"resumes it from there")
