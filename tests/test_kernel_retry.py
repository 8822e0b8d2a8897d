"""The papermill wrapper runs a command again only when its kernel failed to start."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from e2m2.launch import kernel_retry

REPO = Path(__file__).resolve().parent.parent


def flaky_command(counter: Path, fail_times: int, message: str, status: int = 1) -> list[str]:
    """A command that fails ``fail_times`` times printing ``message`` to stderr, then
    succeeds; each run appends a line to ``counter``."""
    code = (f"import sys, pathlib\np = pathlib.Path({str(counter)!r})\n"
            "runs = len(p.read_text().splitlines()) if p.exists() else 0\n"
            "p.write_text('run\\n' * (runs + 1))\n"
            f"if runs < {fail_times}:\n"
            f"    print({message!r}, file=sys.stderr)\n"
            f"    sys.exit({status})\n")
    return [sys.executable, "-c", code]


def runs_of(counter: Path) -> int:
    return len(counter.read_text().splitlines())


def test_a_kernel_that_did_not_start_is_started_again(tmp_path, capfd):
    counter = tmp_path / "runs"
    command = flaky_command(counter, 2, "RuntimeError: " + kernel_retry.KERNEL_START_FAILURE)
    assert kernel_retry.run_with_retries(command, tries=3) == 0
    assert runs_of(counter) == 3
    err = capfd.readouterr().err
    assert err.count(kernel_retry.KERNEL_START_FAILURE) == 2  # relayed, not swallowed
    assert "try 2 of 3" in err and "try 3 of 3" in err


def test_retries_stop_after_tries_and_pass_the_status_on(tmp_path):
    counter = tmp_path / "runs"
    command = flaky_command(counter, 5, kernel_retry.KERNEL_START_FAILURE, status=7)
    assert kernel_retry.run_with_retries(command, tries=2) == 7
    assert runs_of(counter) == 2


def test_a_failing_notebook_is_not_run_again(tmp_path):
    counter = tmp_path / "runs"
    command = flaky_command(counter, 1, "PapermillExecutionError: ValueError in cell 4",
                            status=1)
    assert kernel_retry.run_with_retries(command, tries=3) == 1
    assert runs_of(counter) == 1


def test_the_command_line_validates_its_arguments(tmp_path):
    def cli(*args):
        return subprocess.run([sys.executable, "-m", "e2m2.launch.kernel_retry", *args],
                              cwd=REPO, capture_output=True, text=True, check=False)
    done = cli("--tries", "0", "--", sys.executable, "-c", "pass")
    assert done.returncode == 2 and "--tries 0 is not allowed: at least 1" in done.stderr
    done = cli("--")
    assert done.returncode == 2 and "no command given" in done.stderr
    counter = tmp_path / "runs"
    done = cli("--", *flaky_command(counter, 0, ""))
    assert done.returncode == 0 and runs_of(counter) == 1


def test_every_notebook_of_make_reproduce_runs_through_the_wrapper():
    done = subprocess.run(["make", "-n", "reproduce", "PROFILE=smoke", "RESULTS=/nonexistent"],
                          cwd=REPO, capture_output=True, text=True, check=False)
    for target in ("01_train", "02_preference_sweep", "03_figures", "04_routing",
                   "05_preference_shift"):
        lines = [line for line in done.stdout.splitlines()
                 if f"notebooks/{target}.ipynb" in line]
        assert lines, (target, done.stdout[-2000:] + done.stderr[-2000:])
        assert all("-m e2m2.launch.kernel_retry -- " in line for line in lines), target


def test_a_missing_command_is_one_clear_line():
    done = subprocess.run([sys.executable, "-m", "e2m2.launch.kernel_retry", "--",
                           "/nonexistent/papermill"], cwd=REPO, capture_output=True, text=True,
                          check=False)
    assert done.returncode == 127
    assert done.stderr.strip() == "kernel_retry: '/nonexistent/papermill' not found"
