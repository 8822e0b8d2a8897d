"""Run a papermill command: again when its Jupyter kernel failed to start, stopped so that a
training kernel writes its checkpoint when Ctrl-C or SIGTERM arrive, and, for an analysis
notebook a set ships, written without the run's times.

``python -m e2m2.launch.papermill_guard [--tries N] [--stable-output PATH] -- papermill
ARGS...`` (the Makefile's ``$(PAPERMILL)``). The command's stderr is relayed line by line as
it comes, so logs read as before.

**A kernel that did not start.** A kernel's ports are picked by the papermill process (bind to
a free port, close it, write the connection file) and bound again by the kernel a moment later;
when other kernels start at the same time (``make -j2``, a second set on the machine) another
process can take the port in between. The kernel then dies with ``ZMQError: Address already in
use`` and papermill stops with "Kernel died before replying to kernel_info" (papermill issue
#511, jupyter_client issue #154). Nothing of the notebook ran, so running the command again is
safe; any other failure is the notebook's own and is passed on unchanged.

**Ctrl-C and SIGTERM.** Left to papermill, a Ctrl-C (or a SIGTERM to the process group) ends
the kernel within 5 s: papermill shuts it down with jupyter_client's sequence, SIGINT, SIGTERM
2.5 s later and SIGKILL at 5 s (``KernelManager.shutdown_wait_time``), and a kernel whose
papermill has died exits within a second (ipykernel's parent poller). A training fleet stopped
by SIGINT or SIGTERM writes its checkpoint first (:mod:`e2m2.learn.loop`), which takes longer
than that for a large fleet (25-30 s for a paper fleet of 5 at 470k steps), so the checkpoint
was cut off and the steps since the last periodic one were lost. Here (on Linux, where
``/proc`` names the kernel) papermill starts with SIGINT and SIGTERM ignored, and this process
turns each one it receives into one SIGINT to the kernel's pid (the signal of Jupyter's
"interrupt kernel"). A training cell then checkpoints and stops, any other cell stops with
KeyboardInterrupt, papermill writes the executed notebook and exits, and this command exits
with 130 (as ``python -m e2m2 train`` does when interrupted); it is not run again.

- A second Ctrl-C while the checkpoint is written changes nothing; Ctrl-\\ stops everything
  at once, without a checkpoint.
- ipykernel ignores SIGINT while it starts and between two cells, as in Jupyter: a stop that
  lands there is lost (the line printed says so), and the next one stops the cell that runs.
  ``python -m e2m2 stop`` has no such gap: it signals the process that holds the runs' locks,
  which is training.
- Before the kernel is up the command is killed (it has run nothing); once the kernel has
  ended, papermill is left to finish writing the executed notebook.
- A signal ignored when this starts (a shell starts a script's background jobs with SIGINT
  ignored) stays ignored, for papermill too, as before.
- Elsewhere (no ``/proc``) papermill gets the signals itself, as before.
- The kernel inherits SIGTERM ignored; papermill's shutdown of it still ends with SIGKILL.

**An analysis notebook shipped with its set.** ``--stable-output PATH`` names the executed
notebook that the command writes; once the command has succeeded, the times papermill and the
kernel record in it (each cell's start, end and duration, the whole run's, the kernel's
message times) are taken out and the cell papermill injects for the parameters gets a fixed id
instead of a random one (:func:`strip_run_times`). The outputs stay as they are, so drawing a
set's analysis again gives the committed bytes when its results and the code have not changed,
and ``git diff`` shows only what did. A failed run keeps its times.

**A parameter the notebook does not have.** papermill only logs "Passed unknown parameter"
and runs the notebook with its default, so a misspelt ``-p n_preference 10`` would sweep the
default 100 preferences. A papermill command whose ``-p`` / ``-r`` names are not all in its
input notebook's ``parameters`` cell (``papermill.inspect_notebook``) is refused here, with one
line and exit 2, before anything runs (:func:`unknown_parameters`).

``make``'s recipes start this under ``trap : TERM`` so that bash waits for it on SIGTERM
instead of dying at once (it then runs ``:``); bash already waits on SIGINT.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from e2m2.launch.errors import EXIT_BAD_INPUT, EXIT_INTERRUPTED

KERNEL_START_FAILURE = "Kernel died before replying to kernel_info"
"""What papermill (nbclient) prints when the kernel exited before it answered; no cell ran."""
DEFAULT_TRIES = 3
STOPPED_STATUS = EXIT_INTERRUPTED
"""The exit status after a Ctrl-C or SIGTERM stopped the command (as an interrupted
``python -m e2m2 train``)."""
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
KERNEL_UP = "Executing notebook with kernel"
"""What papermill prints once its kernel has answered, before the first cell."""
KERNEL_PROGRAM = "ipykernel_launcher"
"""What a Jupyter kernel's command line holds (``python -m ipykernel_launcher -f ...``)."""
PROC = Path("/proc")


def kernel_pids(parent: int, proc: Path = PROC) -> list[int]:
    """The Jupyter kernels that process ``parent`` started: its children whose command line
    holds :data:`KERNEL_PROGRAM`, read from ``proc`` (Linux's ``/proc``); [] when there is
    none, or no ``proc``."""
    found = []
    for entry in proc.glob("[0-9]*"):
        try:
            stat = (entry / "stat").read_text()
            parent_pid = int(stat.rsplit(")", 1)[1].split()[1])  # the field after the state
            if parent_pid != parent:
                continue
            if KERNEL_PROGRAM.encode() in (entry / "cmdline").read_bytes():
                found.append(int(entry.name))
        except (OSError, ValueError, IndexError):  # a process that ended meanwhile
            continue
    return sorted(found)


class _StopRelay:
    """While a command runs: each Ctrl-C or SIGTERM becomes one SIGINT to its kernels; before a
    kernel is up, the command (which has run nothing) is killed; once its kernel has come and
    gone, papermill is left to finish writing the executed notebook."""

    def __init__(self) -> None:
        self.signals = self._relayed_signals()
        self.signal: int | None = None
        self.process: subprocess.Popen | None = None
        self.kernel_was_up = False
        """Set by the stderr relay at papermill's :data:`KERNEL_UP` line."""

    @staticmethod
    def _relayed_signals() -> tuple[int, ...]:
        """Those of :data:`STOP_SIGNALS` not ignored now: a shell starts a script's background
        jobs with SIGINT ignored, and they keep it so (as papermill did before)."""
        return tuple(s for s in STOP_SIGNALS if signal.getsignal(s) is not signal.SIG_IGN)

    def __call__(self, signum: int, frame: object) -> None:
        self.signal = self.signal or signum
        self.relay(signum)

    def relay(self, signum: int) -> None:
        process = self.process
        if process is None or process.returncode is not None:
            return  # not started yet (run_once relays it once it is) or ended
        name = signal.Signals(signum).name
        kernels = kernel_pids(process.pid)
        if not kernels and self.kernel_was_up:
            _say(f"papermill_guard: {name}: the kernel has ended; papermill writes the notebook")
            return
        if not kernels:
            _say(f"papermill_guard: {name}: no kernel is running yet; stopping the command")
            process.kill()
            return
        for pid in kernels:
            try:
                os.kill(pid, signal.SIGINT)
            except ProcessLookupError:
                continue
        _say(f"papermill_guard: {name}: interrupting the kernel (pid "
             f"{', '.join(map(str, kernels))}); a training run writes its checkpoint, then "
             f"stops (a kernel that is starting, or between two cells, ignores it: send it "
             f"again; Ctrl-\\ stops at once, without a checkpoint)")


def _say(line: str) -> None:
    """One line to stderr from a signal handler: a plain write, never print, which can be
    inside a write of the same stream when the signal comes (``RuntimeError: reentrant
    call``)."""
    os.write(sys.stderr.fileno(), (line + "\n").encode())


def _relays_stops() -> bool:
    """Whether this machine lets the relay find a command's kernels (``/proc``)."""
    return (PROC / "self" / "stat").exists()


def _ignoring(signals: Sequence[int]) -> Callable[[], None]:
    """What the command's process runs before it starts: ``signals`` ignored, so that only
    the relay's SIGINT reaches its kernel and papermill stays to record the cell."""
    def ignore() -> None:
        for signum in signals:
            signal.signal(signum, signal.SIG_IGN)
    return ignore


RUN_TIME_FIELDS = ("start_time", "end_time", "duration")
"""The fields of papermill's metadata (the notebook's and each cell's) that time the run."""
INJECTED_TAG = "injected-parameters"
"""The tag of the cell papermill inserts with the parameters; also its id here."""


def strip_run_times(path: Path) -> None:
    """Take the run's times out of the executed notebook at ``path``, and give the cell of the
    injected parameters the id :data:`INJECTED_TAG`: papermill's :data:`RUN_TIME_FIELDS`, the
    kernel's ``execution`` message times, papermill's random id of that cell. Outputs,
    parameters and each cell's status are kept; the file is written as papermill writes it
    (``nbformat``)."""
    import nbformat  # with papermill (the notebooks extra), not a dependency of the package

    notebook = nbformat.read(path, as_version=nbformat.NO_CONVERT)
    for metadata in (notebook.metadata, *(cell.metadata for cell in notebook.cells)):
        for field in RUN_TIME_FIELDS:
            metadata.get("papermill", {}).pop(field, None)
    for cell in notebook.cells:
        cell.metadata.pop("execution", None)
        if INJECTED_TAG in cell.metadata.get("tags", ()) and "id" in cell:
            cell.id = INJECTED_TAG
    nbformat.write(notebook, path)


def run_once(command: Sequence[str], relay: _StopRelay | None = None) -> tuple[int, bool]:
    """Run ``command`` with its stderr relayed to ours; return its exit status and whether
    its kernel failed to start. With ``relay``, the command ignores the signals ``relay``
    takes (Ctrl-C and SIGTERM, unless ignored here already) and ``relay`` passes them on to
    its kernel."""
    failed_start = False
    signals = relay.signals if relay is not None else ()
    previous = {s: signal.signal(s, relay) for s in signals}
    try:
        with subprocess.Popen(list(command), stderr=subprocess.PIPE, text=True,
                              errors="replace", bufsize=1,
                              preexec_fn=_ignoring(signals) if signals else None) as process:
            if relay is not None:
                relay.process = process
                if relay.signal is not None:  # it came while the command was being started
                    relay.relay(relay.signal)
            assert process.stderr is not None
            for line in process.stderr:
                sys.stderr.write(line)
                sys.stderr.flush()
                failed_start = failed_start or KERNEL_START_FAILURE in line
                if relay is not None and KERNEL_UP in line:
                    relay.kernel_was_up = True
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        if relay is not None:
            relay.process = None
    return process.returncode, failed_start


def run_with_retries(command: Sequence[str], tries: int = DEFAULT_TRIES,
                     relay_stops: bool = False) -> int:
    """Run ``command`` up to ``tries`` times while it fails only because its kernel did not
    start; return the exit status of the last try. With ``relay_stops``, Ctrl-C and SIGTERM
    go to its kernel (see the module's docstring) and end the tries: the status is then
    :data:`STOPPED_STATUS` unless the command succeeded all the same."""
    relay = _StopRelay() if relay_stops else None
    attempt = 1
    while True:
        status, failed_start = run_once(command, relay)
        if relay is not None and relay.signal is not None:
            return status if status == 0 else STOPPED_STATUS
        if status == 0 or not failed_start or attempt == tries:
            return status
        attempt += 1
        print(f"papermill_guard: the kernel did not start (a port taken by another process "
              f"starting at the same time); try {attempt} of {tries}", file=sys.stderr,
              flush=True)


PARAMETER_FLAGS = ("-p", "--parameters", "-r", "--parameters_raw")
"""papermill's options that name one parameter (followed by its name and its value)."""
VALUE_OPTIONS = ("-f", "--parameters_file", "-y", "--parameters_yaml", "-b",
                 "--parameters_base64", "--engine", "--autosave-cell-every", "-k", "--kernel",
                 "-l", "--language", "--cwd", "--stdout-file", "--stderr-file", "--log-level",
                 "--start-timeout", "--start_timeout", "--execution-timeout")
"""papermill's other options that take one value (papermill 2.x's ``--help``)."""


def unknown_parameters(command: Sequence[str]) -> tuple[str, list[str], list[str]] | None:
    """``(notebook, unknown names, the notebook's names)`` of a papermill command whose ``-p`` /
    ``-r`` names are not all parameters of its input notebook; None when they are, or when
    the command is not papermill's or its input notebook cannot be read (papermill then says
    why itself)."""
    if not command or Path(command[0]).name != "papermill":
        return None
    names, positional, index = [], [], 1
    while index < len(command):
        word = command[index]
        if word in PARAMETER_FLAGS:
            names += command[index + 1:index + 2]
            index += 3
        elif word in VALUE_OPTIONS:
            index += 2
        else:
            if not word.startswith("-"):
                positional.append(word)
            index += 1
    if not names or not positional or not Path(positional[0]).is_file():
        return None
    from papermill import inspect_notebook

    try:
        known = list(inspect_notebook(positional[0]))
    except Exception:  # noqa: BLE001 - papermill reports a notebook it cannot read
        return None
    unknown = [name for name in names if name not in known]
    return (positional[0], unknown, known) if unknown else None


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m e2m2.launch.papermill_guard",
        description="Run a papermill command: again when its kernel failed to start; Ctrl-C "
                    "and SIGTERM go to its kernel, so that a training run checkpoints.")
    parser.add_argument("--tries", type=int, default=DEFAULT_TRIES,
                        help=f"runs at most (default {DEFAULT_TRIES}, at least 1)")
    parser.add_argument("--stable-output", type=Path, default=None, metavar="PATH",
                        help="the executed notebook the command writes: once it succeeds, "
                             "its run times are taken out (a notebook shipped with a set)")
    parser.add_argument("command", nargs=argparse.REMAINDER,
                        help="the command, after --")
    args = parser.parse_args(argv)
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    if args.tries < 1:
        parser.error(f"--tries {args.tries} is not allowed: at least 1")
    if not command:
        parser.error("no command given: python -m e2m2.launch.papermill_guard -- papermill ...")
    if args.stable_output is not None and args.stable_output.suffix != ".ipynb":
        parser.error(f"--stable-output {args.stable_output} is not allowed: the executed "
                     f"notebook's path, ending in .ipynb")
    refused = unknown_parameters(command)
    if refused is not None:
        notebook, unknown, known = refused
        print(f"papermill_guard: parameter {unknown[0]!r} is not allowed for {notebook}: one "
              f"of {', '.join(known)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        status = run_with_retries(command, args.tries, relay_stops=_relays_stops())
    except FileNotFoundError:
        print(f"papermill_guard: {command[0]!r} not found", file=sys.stderr)
        return 127
    except KeyboardInterrupt:  # no relay (no /proc): Ctrl-C reached the command too
        return STOPPED_STATUS
    if status == 0 and args.stable_output is not None:
        if not args.stable_output.is_file():
            print(f"papermill_guard: --stable-output {args.stable_output}: the command "
                  f"succeeded but wrote no such notebook", file=sys.stderr)
            return 1
        strip_run_times(args.stable_output)
    return status


if __name__ == "__main__":
    sys.exit(main())
