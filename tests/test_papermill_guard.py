"""The papermill wrapper runs a command again only when its kernel failed to start, and turns
Ctrl-C or SIGTERM into one interrupt of the kernel, so that a training cell checkpoints."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from e2m2.launch import papermill_guard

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
    command = flaky_command(counter, 2, "RuntimeError: " + papermill_guard.KERNEL_START_FAILURE)
    assert papermill_guard.run_with_retries(command, tries=3) == 0
    assert runs_of(counter) == 3
    err = capfd.readouterr().err
    assert err.count(papermill_guard.KERNEL_START_FAILURE) == 2  # relayed, not swallowed
    assert "try 2 of 3" in err and "try 3 of 3" in err


def test_retries_stop_after_tries_and_pass_the_status_on(tmp_path):
    counter = tmp_path / "runs"
    command = flaky_command(counter, 5, papermill_guard.KERNEL_START_FAILURE, status=7)
    assert papermill_guard.run_with_retries(command, tries=2) == 7
    assert runs_of(counter) == 2


def test_a_failing_notebook_is_not_run_again(tmp_path):
    counter = tmp_path / "runs"
    command = flaky_command(counter, 1, "PapermillExecutionError: ValueError in cell 4",
                            status=1)
    assert papermill_guard.run_with_retries(command, tries=3) == 1
    assert runs_of(counter) == 1


def test_the_command_line_validates_its_arguments(tmp_path):
    def cli(*args):
        return subprocess.run([sys.executable, "-m", "e2m2.launch.papermill_guard", *args],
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
        assert all("-m e2m2.launch.papermill_guard " in line for line in lines), target
        # the analysis notebooks a set ships are written without their run times; the
        # training and sweep notebooks are logs and keep them
        for line in lines:
            output = line.split(f"notebooks/{target}.ipynb ", 1)[1].split()[0]
            stable = f"--stable-output {output} -- " in line
            assert stable == (target in ("03_figures", "04_routing", "05_preference_shift")), (
                target, line[:300])


def test_a_missing_command_is_one_clear_line():
    done = subprocess.run([sys.executable, "-m", "e2m2.launch.papermill_guard", "--",
                           "/nonexistent/papermill"], cwd=REPO, capture_output=True, text=True,
                          check=False)
    assert done.returncode == 127
    assert done.stderr.strip() == "papermill_guard: '/nonexistent/papermill' not found"


CHECKPOINT_SECONDS = 7
"""How long the stand-in training cell below takes to "write its checkpoint" once stopped:
longer than papermill's own shutdown of a kernel (SIGINT, SIGTERM at 2.5 s, SIGKILL at 5 s)."""


def _stand_in_training_notebook(path: Path, folder: Path) -> None:
    """A notebook whose one cell behaves as a training cell: it waits for SIGINT or SIGTERM,
    writes a "checkpoint" for :data:`CHECKPOINT_SECONDS`, records the signals it got, then
    fails as ``TrainingInterrupted`` does."""
    import nbformat

    code = f"""
import json, os, signal, time
from pathlib import Path
folder = Path({str(folder)!r})
got = []
for s in (signal.SIGINT, signal.SIGTERM):
    signal.signal(s, lambda signum, frame: got.append(signum))
(folder / "started.tmp").write_text(str(os.getpid()))
(folder / "started.tmp").rename(folder / "started")  # whole when it appears
while not got:
    time.sleep(0.02)
time.sleep({CHECKPOINT_SECONDS})
(folder / "checkpoint.json").write_text(json.dumps(got))
raise RuntimeError("interrupted; checkpoint written")
"""
    notebook = nbformat.v4.new_notebook()
    notebook.cells = [nbformat.v4.new_code_cell(code)]
    notebook.metadata["kernelspec"] = {"name": "e2m2", "display_name": "Python (e2m2)",
                                       "language": "python"}
    nbformat.write(notebook, path)


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="finds the kernel in /proc")
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_or_sigterm_lets_a_training_kernel_finish_its_checkpoint(tmp_path, signum):
    notebook = tmp_path / "train.ipynb"
    _stand_in_training_notebook(notebook, tmp_path)
    papermill = Path(sys.executable).with_name("papermill")
    command = [sys.executable, "-m", "e2m2.launch.papermill_guard", "--", str(papermill), "-k",
               "e2m2", str(notebook), str(tmp_path / "out.ipynb")]
    # its own process group, as make's under a terminal: the signal goes to the whole group;
    # SIGINT as a terminal leaves it, whatever this test runner was started with
    process = subprocess.Popen(command, cwd=REPO, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, start_new_session=True,
                               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 120
    while not (tmp_path / "started").exists():
        assert process.poll() is None and time.monotonic() < deadline, process.communicate()
        time.sleep(0.05)
    kernel = int((tmp_path / "started").read_text())
    os.killpg(process.pid, signum)
    started = time.monotonic()
    out, err = process.communicate(timeout=120)
    assert process.returncode == papermill_guard.STOPPED_STATUS, err[-3000:]
    assert time.monotonic() - started >= CHECKPOINT_SECONDS  # it waited for the kernel
    # the kernel got one SIGINT (the relay's), never papermill's SIGTERM or SIGKILL
    assert json.loads((tmp_path / "checkpoint.json").read_text()) == [signal.SIGINT], err
    assert f"{signal.Signals(signum).name}: interrupting the kernel (pid {kernel})" in err
    assert err.count("interrupting the kernel") == 1 and "try 2" not in err  # not run again
    assert "interrupted; checkpoint written" in err  # papermill recorded the failed cell


def test_a_stop_before_the_kernel_is_up_kills_the_command_and_is_not_retried(tmp_path):
    counter = tmp_path / "runs"
    slow = [sys.executable, "-c", f"import pathlib, time\npathlib.Path({str(counter)!r})"
            ".write_text('run\\n')\nprint('started', flush=True)\ntime.sleep(60)"]
    process = subprocess.Popen([sys.executable, "-m", "e2m2.launch.papermill_guard", "--", *slow],
                               cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, start_new_session=True,
                               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    assert process.stdout.readline().strip() == "started"
    os.killpg(process.pid, signal.SIGINT)
    err = process.communicate(timeout=30)[1]
    assert process.returncode == papermill_guard.STOPPED_STATUS, err
    assert "SIGINT: no kernel is running yet; stopping the command" in err
    assert runs_of(counter) == 1


def test_kernel_pids_reads_the_children_that_run_a_kernel(tmp_path):
    def process(pid: int, parent: int, command: str) -> None:
        folder = tmp_path / str(pid)
        folder.mkdir()
        # a process name with a space and a parenthesis, as /proc/PID/stat may hold
        (folder / "stat").write_text(f"{pid} (py thon) x) S {parent} {pid} {pid} 0 -1\n")
        (folder / "cmdline").write_bytes(command.replace(" ", "\0").encode() + b"\0")

    process(10, 1, "papermill -k e2m2 a.ipynb b.ipynb")
    process(11, 10, "python -Xfrozen_modules=off -m ipykernel_launcher -f /tmp/k.json")
    process(12, 10, "python -c pass")  # papermill's other child: not a kernel
    process(13, 11, "python -m ipykernel_launcher -f /tmp/j.json")  # a grandchild
    process(14, 10, "python -m ipykernel_launcher -f /tmp/l.json")
    (tmp_path / "self").mkdir()
    assert papermill_guard.kernel_pids(10, proc=tmp_path) == [11, 14]
    assert papermill_guard.kernel_pids(11, proc=tmp_path) == [13]
    assert papermill_guard.kernel_pids(99, proc=tmp_path) == []
    assert papermill_guard.kernel_pids(10, proc=tmp_path / "none") == []


def test_a_stop_while_the_command_is_being_started_is_relayed_once_it_is(monkeypatch):
    class SignalledWhileStarting(subprocess.Popen):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            os.kill(os.getpid(), signal.SIGTERM)  # before run_once knows the process

    monkeypatch.setattr(papermill_guard.subprocess, "Popen", SignalledWhileStarting)
    started = time.monotonic()
    status = papermill_guard.run_with_retries(
        [sys.executable, "-c", "import time; time.sleep(30)"], relay_stops=True)
    assert status == papermill_guard.STOPPED_STATUS and time.monotonic() - started < 20
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # the relay is gone after it


def test_once_the_kernel_has_ended_papermill_is_left_to_write_the_notebook(capfd):
    relay = papermill_guard._StopRelay()
    with subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"]) as process:
        relay.process, relay.kernel_was_up = process, True  # a papermill without a kernel now
        relay(signal.SIGINT, None)
        assert process.poll() is None  # not killed
        process.kill()
    assert relay.signal == signal.SIGINT
    assert "SIGINT: the kernel has ended; papermill writes the notebook" in capfd.readouterr().err


def test_a_signal_ignored_at_the_start_stays_ignored():
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        assert papermill_guard._StopRelay().signals == (signal.SIGTERM,)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        assert papermill_guard._StopRelay().signals == (signal.SIGINT, signal.SIGTERM)
    finally:
        signal.signal(signal.SIGINT, previous)


def executed_notebook(started: str, cell_id: str):
    """A notebook as papermill writes it: an injected-parameters cell with a random id, run
    times in the notebook's and each cell's metadata, the kernel's message times."""
    import nbformat

    times = {"start_time": started, "end_time": started, "duration": 0.5}
    cells = [nbformat.v4.new_code_cell("results_dir = 'x'", id=cell_id),
             nbformat.v4.new_code_cell("print(1)", id="03-01")]
    cells[0].metadata = {"tags": ["injected-parameters"],
                         "papermill": {**times, "status": "completed", "exception": False}}
    cells[1].metadata = {"execution": {"iopub.status.busy": started},
                         "papermill": {**times, "status": "completed", "exception": False},
                         "tags": []}
    cells[1].outputs = [nbformat.v4.new_output("stream", name="stdout", text="1\n")]
    notebook = nbformat.v4.new_notebook(cells=cells)
    notebook.metadata["papermill"] = {**times, "parameters": {"results_dir": "x"},
                                      "exception": None}
    return notebook


def test_strip_run_times_leaves_what_the_run_showed_and_nothing_that_timed_it(tmp_path):
    import nbformat

    first, second = tmp_path / "first.ipynb", tmp_path / "second.ipynb"
    nbformat.write(executed_notebook("2026-12-20T16:16:23Z", "95bcdbd0"), first)
    nbformat.write(executed_notebook("2026-12-21T05:31:07Z", "7d7431e1"), second)
    assert first.read_bytes() != second.read_bytes()
    for path in (first, second):
        papermill_guard.strip_run_times(path)
    assert first.read_bytes() == second.read_bytes()
    notebook = json.loads(first.read_text())
    assert notebook["metadata"]["papermill"] == {"parameters": {"results_dir": "x"},
                                                 "exception": None}
    injected, printed = notebook["cells"]
    assert injected["id"] == "injected-parameters"
    assert injected["metadata"] == {"tags": ["injected-parameters"],
                                    "papermill": {"status": "completed", "exception": False}}
    assert printed["id"] == "03-01"
    assert printed["metadata"] == {"papermill": {"status": "completed", "exception": False},
                                   "tags": []}
    assert printed["outputs"] == [{"output_type": "stream", "name": "stdout", "text": ["1\n"]}]
    before = first.read_bytes()
    papermill_guard.strip_run_times(first)
    assert first.read_bytes() == before


def test_stable_output_is_stripped_only_after_the_command_succeeded(tmp_path):
    import nbformat

    def cli(*args):
        return subprocess.run([sys.executable, "-m", "e2m2.launch.papermill_guard", *args],
                              cwd=REPO, capture_output=True, text=True, check=False)

    source, output = tmp_path / "written.ipynb", tmp_path / "executed.ipynb"
    nbformat.write(executed_notebook("2026-12-21T05:31:07Z", "7d7431e1"), source)
    copy = ("import shutil, sys; shutil.copy(sys.argv[1], sys.argv[2]); "
            "sys.exit(int(sys.argv[3]))")
    done = cli("--stable-output", str(output), "--", sys.executable, "-c", copy,
               str(source), str(output), "0")
    assert done.returncode == 0, done.stderr
    assert "start_time" not in output.read_text()
    assert json.loads(output.read_text())["cells"][0]["id"] == "injected-parameters"
    # a failed notebook keeps its record as papermill wrote it
    done = cli("--stable-output", str(output), "--", sys.executable, "-c", copy,
               str(source), str(output), "1")
    assert done.returncode == 1 and output.read_bytes() == source.read_bytes()
    done = cli("--stable-output", str(tmp_path / "never.ipynb"), "--", sys.executable, "-c",
               "pass")
    assert done.returncode == 1
    assert f"--stable-output {tmp_path / 'never.ipynb'}: the command succeeded but wrote no " \
           "such notebook" in done.stderr
    done = cli("--stable-output", str(tmp_path / "executed.txt"), "--", sys.executable, "-c",
               "raise SystemExit(3)")
    assert done.returncode == 2
    assert f"--stable-output {tmp_path / 'executed.txt'} is not allowed: the executed " \
           "notebook's path, ending in .ipynb" in done.stderr


def test_a_parameter_the_notebook_does_not_have_stops_before_anything_runs(tmp_path, capfd):
    """papermill only warns of an unknown parameter and runs the notebook with its default;
    a misspelt -p n_preference would sweep 100 preferences. Here: exit 2, one line, nothing
    run (the fake papermill would write a marker)."""
    fake = tmp_path / "papermill"
    fake.write_text(f"#!/bin/sh\ntouch {tmp_path}/ran\n")
    fake.chmod(0o755)
    notebook = REPO / "notebooks" / "02_preference_sweep.ipynb"
    status = papermill_guard.main(["--", str(fake), "-k", "e2m2", "--log-output", str(notebook),
                                   str(tmp_path / "out.ipynb"), "-p", "run_dir", "x",
                                   "-p", "n_preference", "10"])
    assert status == 2
    assert capfd.readouterr().err.strip() == (
        f"papermill_guard: parameter 'n_preference' is not allowed for {notebook}: one of "
        "run_dir, n_preferences, episodes_per_preference, render_steps, recompute")
    assert not (tmp_path / "ran").exists()
    # the notebook's own names (and -r, and an option's value that looks like a name) pass
    assert papermill_guard.unknown_parameters([
        str(fake), "--cwd", "x", str(notebook), "out.ipynb", "-p", "run_dir", "x",
        "-r", "n_preferences", "10", "-p", "render_steps", "0"]) is None
    assert papermill_guard.unknown_parameters(["python", str(notebook), "-p", "x", "1"]) is None


def test_every_parameter_make_reproduce_passes_is_its_notebooks():
    """The Makefile's papermill calls pass only parameters their notebooks have (the guard
    would refuse the others before running)."""
    from papermill import inspect_notebook

    keep_venv = ["-o", ".venv/.installed", "-o", ".venv/share/jupyter/kernels/e2m2/kernel.json"]
    dry = subprocess.run(["make", "-n", "--no-print-directory", "-C", str(REPO), *keep_venv,
                          "reproduce", "PROFILE=smoke", "RESULTS=/nonexistent/set"],
                         capture_output=True, text=True, check=True)
    calls = [line.split() for line in dry.stdout.splitlines() if "papermill -k" in line]
    assert len(calls) >= 5
    for words in calls:
        notebook = next(w for w in words if w.startswith("notebooks/"))
        names = [words[i + 1] for i, w in enumerate(words) if w == "-p"]
        assert set(names) <= set(inspect_notebook(REPO / notebook)), (notebook, names)
