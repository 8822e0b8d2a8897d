"""Run a papermill command, and run it again when its Jupyter kernel failed to start.

``python -m e2m2.launch.kernel_retry [--tries N] -- papermill ARGS...`` (the Makefile's
``$(PAPERMILL)``). A kernel's ports are picked by the papermill process (bind to a free port,
close it, write the connection file) and bound again by the kernel a moment later; when other
kernels start at the same time (``make -j2``, a second set on the machine) another process can
take the port in between. The kernel then dies with ``ZMQError: Address already in use`` and
papermill stops with "Kernel died before replying to kernel_info" (papermill issue #511,
jupyter_client issue #154). Nothing of the notebook ran, so running the command again is safe;
any other failure is the notebook's own and is passed on unchanged. The command's stderr is
relayed line by line as it comes, so logs read as before.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from collections.abc import Sequence

KERNEL_START_FAILURE = "Kernel died before replying to kernel_info"
"""What papermill (nbclient) prints when the kernel exited before it answered; no cell ran."""
DEFAULT_TRIES = 3


def run_once(command: Sequence[str]) -> tuple[int, bool]:
    """Run ``command`` with its stderr relayed to ours; return its exit status and whether
    its kernel failed to start."""
    failed_start = False
    with subprocess.Popen(list(command), stderr=subprocess.PIPE, text=True,
                          errors="replace", bufsize=1) as process:
        assert process.stderr is not None
        for line in process.stderr:
            sys.stderr.write(line)
            sys.stderr.flush()
            failed_start = failed_start or KERNEL_START_FAILURE in line
    return process.returncode, failed_start


def run_with_retries(command: Sequence[str], tries: int = DEFAULT_TRIES) -> int:
    """Run ``command`` up to ``tries`` times while it fails only because its kernel did not
    start; return the exit status of the last try."""
    for attempt in range(1, tries):
        status, failed_start = run_once(command)
        if status == 0 or not failed_start:
            return status
        print(f"kernel_retry: the kernel did not start (a port taken by another process "
              f"starting at the same time); try {attempt + 1} of {tries}", file=sys.stderr,
              flush=True)
    return run_once(command)[0]  # the last try: its status, whatever the cause


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m e2m2.launch.kernel_retry",
        description="Run a papermill command again when its kernel failed to start.")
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
        return run_with_retries(command, args.tries)
    except FileNotFoundError:
        print(f"kernel_retry: {command[0]!r} not found", file=sys.stderr)
        return 127
    except KeyboardInterrupt:  # Ctrl-C reached the command too; it has exited by now
        return 130


if __name__ == "__main__":
    sys.exit(main())
