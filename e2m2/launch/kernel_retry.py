"""Run a papermill command: again when its Jupyter kernel failed to start, and stopped so that
a training kernel writes its checkpoint when Ctrl-C or SIGTERM arrive.

``python -m e2m2.launch.kernel_retry [--tries N] -- papermill ARGS...`` (the Makefile's
``$(PAPERMILL)``). The command's stderr is relayed line by line as it comes, so logs read as
before.

**A kernel that did not start.** A kernel's ports are picked by the papermill process (bind to
a free port, close it, write the connection file) and bound again by the kernel a moment later;
when other kernels start at the same time (``make -j2``, a second set on the machine) another
process can take the port in between. The kernel then dies with ``ZMQError: Address already in
use`` and papermill stops with "Kernel died before replying to kernel_info" (papermill issue
#511, jupyter_client issue #154). Nothing of the notebook ran, so running the command again is
safe; any other failure is the notebook's own and is passed on unchanged.

**Ctrl-C and SIGTERM.** Left to papermill, a Ctrl-C (or a SIGTERM to make's process group)
ends the kernel within 5 s: papermill shuts it down with jupyter_client's sequence, SIGINT,
SIGTERM 2.5 s later and SIGKILL at 5 s (``KernelManager.shutdown_wait_time``), and a kernel
whose papermill has died exits within a second (ipykernel's parent poller). A training fleet
stopped by SIGINT or SIGTERM writes its checkpoint first (:mod:`e2m2.learn.loop`), which takes
longer than that for a large fleet (25-30 s for a paper fleet of 5 at 470k steps), so the
checkpoint was cut off and the steps since the last periodic one were lost. Here (on Linux,
where ``/proc`` names the kernel) papermill starts with SIGINT and SIGTERM ignored, and this
process turns each one it receives into one SIGINT to the kernel: what Jupyter's "interrupt
kernel" sends. A training cell then checkpoints and stops, any other cell stops with
KeyboardInterrupt, papermill writes the executed notebook and exits, and this command exits
with 130 (as ``python -m e2m2 train`` does when interrupted); it is not run again. A second
Ctrl-C while the checkpoint is written changes nothing (Ctrl-\\ stops everything at once,
without a checkpoint); one that lands between two cells is lost, as in Jupyter, and the next
Ctrl-C stops the cell that follows. Before the kernel is up the command is killed (it has run
nothing). Elsewhere (no ``/proc``) papermill gets the signals itself, as before. The kernel
inherits SIGTERM ignored; papermill's shutdown of it still ends with SIGKILL.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

from e2m2.launch.errors import EXIT_INTERRUPTED

KERNEL_START_FAILURE = "Kernel died before replying to kernel_info"
"""What papermill (nbclient) prints when the kernel exited before it answered; no cell ran."""
DEFAULT_TRIES = 3
STOPPED_STATUS = EXIT_INTERRUPTED
"""The exit status after a Ctrl-C or SIGTERM stopped the command (as an interrupted
``python -m e2m2 train``)."""
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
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
    """While a command runs: each Ctrl-C or SIGTERM becomes one SIGINT to its kernels (or, before
    a kernel is up, a SIGKILL to the command, which has run nothing yet)."""

    def __init__(self) -> None:
        self.signal: int | None = None
        self.process: subprocess.Popen | None = None

    def __call__(self, signum: int, frame: object) -> None:
        self.signal = self.signal or signum
        process = self.process
        if process is None or process.poll() is not None:
            return
        kernels = kernel_pids(process.pid)
        name = signal.Signals(signum).name
        if not kernels:
            print(f"kernel_retry: {name}: no kernel is running yet; stopping the command",
                  file=sys.stderr, flush=True)
            process.kill()
            return
        for pid in kernels:
            try:
                os.kill(pid, signal.SIGINT)
            except ProcessLookupError:
                continue
        print(f"kernel_retry: {name}: interrupting the kernel (pid "
              f"{', '.join(map(str, kernels))}); a training run writes its checkpoint, then "
              f"stops (Ctrl-\\ stops at once, without it)", file=sys.stderr, flush=True)


def _relays_stops() -> bool:
    """Whether this machine lets the relay find a command's kernels (``/proc``)."""
    return (PROC / "self" / "stat").exists()


def _ignore_stop_signals() -> None:
    """In the command's process, before it runs: Ctrl-C and SIGTERM ignored, so that only the
    relay's SIGINT reaches its kernel and papermill stays to record the cell."""
    for signum in STOP_SIGNALS:
        signal.signal(signum, signal.SIG_IGN)


def run_once(command: Sequence[str], relay: _StopRelay | None = None) -> tuple[int, bool]:
    """Run ``command`` with its stderr relayed to ours; return its exit status and whether
    its kernel failed to start. With ``relay``, the command ignores Ctrl-C and SIGTERM and
    ``relay`` (installed for both) passes them on to its kernel."""
    failed_start = False
    previous = {}
    if relay is not None:
        previous = {s: signal.signal(s, relay) for s in STOP_SIGNALS}
    try:
        with subprocess.Popen(list(command), stderr=subprocess.PIPE, text=True,
                              errors="replace", bufsize=1,
                              preexec_fn=_ignore_stop_signals if relay else None) as process:
            if relay is not None:
                relay.process = process
            assert process.stderr is not None
            for line in process.stderr:
                sys.stderr.write(line)
                sys.stderr.flush()
                failed_start = failed_start or KERNEL_START_FAILURE in line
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
        print(f"kernel_retry: the kernel did not start (a port taken by another process "
              f"starting at the same time); try {attempt} of {tries}", file=sys.stderr,
              flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m e2m2.launch.kernel_retry",
        description="Run a papermill command: again when its kernel failed to start; Ctrl-C "
                    "and SIGTERM go to its kernel, so that a training run checkpoints.")
    parser.add_argument("--tries", type=int, default=DEFAULT_TRIES,
                        help=f"runs at most (default {DEFAULT_TRIES}, at least 1)")
    parser.add_argument("command", nargs=argparse.REMAINDER,
                        help="the command, after --")
    args = parser.parse_args(argv)
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    if args.tries < 1:
        parser.error(f"--tries {args.tries} is not allowed: at least 1")
    if not command:
        parser.error("no command given: python -m e2m2.launch.kernel_retry -- papermill ...")
    try:
        return run_with_retries(command, args.tries, relay_stops=_relays_stops())
    except FileNotFoundError:
        print(f"kernel_retry: {command[0]!r} not found", file=sys.stderr)
        return 127
    except KeyboardInterrupt:  # no relay (no /proc): Ctrl-C reached the command too
        return STOPPED_STATUS


if __name__ == "__main__":
    sys.exit(main())
