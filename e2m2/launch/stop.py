"""``python -m e2m2 stop`` (``make stop``): stop what trains below a results folder, each
process after its checkpoint, and say the step each fleet reached.

A long set is trained across sittings: stopped, then resumed by the same command. Every run
that trains holds a ``flock`` on its folder's ``.lock`` (a fleet's runs: the same process), so
the processes that train below a folder are the holders of those locks
(:meth:`e2m2.runs.RunDir.training_pid`, read from ``/proc/locks``), however they were started:
``make reproduce`` (the holder is the notebook's kernel), papermill, JupyterLab or
``python -m e2m2 train``. Each gets one SIGINT, which the training loop turns into a checkpoint
at the step it reached and a clean stop (:mod:`e2m2.learn.loop`; a kernel's papermill then
records the interrupted cell and ``make`` stops). This waits until the process lets go of its
locks, then reads the step from the newest checkpoint of the fleet.

``one_at_a_time`` waits for each process before signalling the next: checkpoints are then
written one after the other, for a machine whose memory or disk cannot take them at once.
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from e2m2.config import ConfigError
from e2m2.runs import FLEET_PREFIX, LOCK_FILE, RunDir, checkpoint_step, folder_seed

STOP_SIGNAL = signal.SIGINT
"""What each training process gets: what Ctrl-C and Jupyter's "interrupt kernel" send, which the
training loop (and, outside training, ipykernel) takes as a request to stop."""
POLL_SECONDS = 0.5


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


@dataclass
class Stopped:
    """What one stop came to."""

    trainer: Trainer
    seconds: float
    """From the signal to the process letting go of its locks."""
    step: int | None
    """The step of the newest checkpoint once it stopped (where a resume starts); None when
    there is none."""
    written_after_signal: bool
    """Whether that checkpoint was written after the signal (False: the process ended without
    a new one, or the newest was written the moment the signal came)."""


def _checkpoint_folder(runs: list[RunDir]) -> RunDir:
    """The fleet folder (``fleet-seeds-...`` beside the runs) whose seeds are these runs', or the
    run's own folder for one run (:func:`e2m2.runs.fleet_dir`'s layout, found without the
    order the seeds were given in)."""
    if len(runs) == 1:
        return runs[0]
    seeds = sorted(folder_seed(run.path.name) or 0 for run in runs)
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
    root = Path(root)
    if not root.is_dir():
        raise ConfigError(f"--results-dir={str(root)!r} is not allowed: no such folder")
    by_pid: dict[int, list[RunDir]] = {}
    for lock in sorted(root.rglob(LOCK_FILE)):
        run = RunDir(lock.parent)
        pid = run.training_pid()
        if pid is not None:
            by_pid.setdefault(pid, []).append(run)
    trainers = []
    for pid, runs in sorted(by_pid.items()):
        runs.sort(key=lambda run: (folder_seed(run.path.name) is None,
                                   folder_seed(run.path.name) or 0, run.path.name))
        trainers.append(Trainer(pid, runs, _checkpoint_folder(runs)))
    return trainers


def _holds_a_lock(trainer: Trainer) -> bool:
    return any(run.training_pid() == trainer.pid for run in trainer.runs)


def _wait(trainer: Trainer, sent: float, timeout: float) -> float:
    """Wait until ``trainer`` lets go of its locks (or is gone); the seconds since ``sent``.

    Raises:
        TimeoutError: it still holds one after ``timeout`` seconds.
    """
    while _holds_a_lock(trainer):
        if time.monotonic() - sent > timeout:
            raise TimeoutError(
                f"pid {trainer.pid} still trains {trainer.checkpoints.path} {timeout:.0f} s "
                f"after the signal (still writing its checkpoint, or busy where it does not "
                f"check for one); nothing more was sent to it")
        time.sleep(POLL_SECONDS)
    return time.monotonic() - sent


def _stopped(trainer: Trainer, seconds: float, signalled_at: float) -> Stopped:
    """``trainer``'s stop, read from its newest checkpoint file once it has stopped."""
    files = trainer.checkpoints.checkpoint_files()
    if not files:
        return Stopped(trainer, seconds, None, False)
    # an atomic write's file carries the time its bytes were written (1 s for coarse clocks)
    after = files[0].stat().st_mtime >= signalled_at - 1.0
    return Stopped(trainer, seconds, checkpoint_step(files[0].name), after)


def stop_training(root: str | Path, one_at_a_time: bool = False, timeout: float = 900.0,
                  say: Callable[[str], None] = print) -> list[Stopped]:
    """Send every process that trains below ``root`` one SIGINT and wait until each has
    written its checkpoint and let go of its runs; ``[]`` when nothing trains there.

    With ``one_at_a_time`` each process is waited for before the next is signalled.
    ``say`` gets a line as each stop is sent and as each ends.

    Raises:
        ConfigError: ``root`` is not a folder, or ``timeout`` is not positive.
        TimeoutError: a process still holds its locks ``timeout`` seconds after its signal.
    """
    if not timeout > 0:
        raise ConfigError(f"--timeout={timeout!r} is not allowed: seconds, more than 0")
    trainers = live_trainers(root)
    batches = [[t] for t in trainers] if one_at_a_time else [trainers]
    done: list[Stopped] = []
    for batch in batches:
        sent = {}
        for trainer in batch:
            wall = time.time()
            try:
                os.kill(trainer.pid, STOP_SIGNAL)
            except ProcessLookupError:  # it ended on its own meanwhile
                pass
            sent[trainer.pid] = (time.monotonic(), wall)
            say(f"stopping {_label(trainer, root)} (pid {trainer.pid}): it writes its "
                f"checkpoint, then stops")
        for trainer in batch:
            started, wall = sent[trainer.pid]
            stopped = _stopped(trainer, _wait(trainer, started, timeout), wall)
            say(_stopped_line(stopped, root))
            done.append(stopped)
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
    if stopped.step is None:
        return f"{head}ended after {stopped.seconds:.0f} s with no checkpoint (it starts over)"
    if stopped.written_after_signal:
        return (f"{head}stopped at step {stopped.step:,} after {stopped.seconds:.0f} s, its "
                f"checkpoint written; the same command resumes it from there")
    return (f"{head}ended after {stopped.seconds:.0f} s without a new checkpoint; the newest, "
            f"from before the signal, is step {stopped.step:,} (where the same command resumes "
            f"it)")
