"""``python -m e2m2 stop``: every process that trains below a folder gets one SIGINT, writes its
checkpoint and is waited for; the step each fleet reached is read from its checkpoint."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from e2m2.launch import stop
from e2m2.runs import RunDir

pytestmark = pytest.mark.skipif(not Path("/proc/locks").exists(), reason="reads /proc/locks")

REPO = Path(__file__).resolve().parent.parent

FAKE_TRAINER = """
import fcntl, json, os, signal, sys, time
from pathlib import Path
runs, checkpoints, step, behaviour = [Path(p) for p in json.loads(sys.argv[1])], \\
    Path(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
held = []
for run in runs:
    run.mkdir(parents=True, exist_ok=True)
    handle = open(run / ".lock", "w")
    fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    handle.write(str(os.getpid()))
    handle.flush()
    held.append(handle)
got = []
signal.signal(signal.SIGINT, lambda s, f: got.append((s, time.time())))
if behaviour == "ignores":
    signal.signal(signal.SIGINT, signal.SIG_IGN)
print("ready", flush=True)
while not got:
    time.sleep(0.01)
if behaviour == "checkpoints":
    time.sleep(1.0)  # writing it
    (checkpoints / "checkpoint").mkdir(parents=True, exist_ok=True)
    (checkpoints / "checkpoint" / f"step-{step:010d}.pt").write_bytes(b"state")
print(json.dumps({"signal": got[0][0], "at": got[0][1], "ended": time.time()}), flush=True)
sys.exit(130)
"""


def fake_trainer(runs: list[Path], checkpoints: Path, step: int,
                 behaviour: str = "checkpoints") -> subprocess.Popen:
    """A process that holds the runs' locks as training does and, on SIGINT, writes
    ``checkpoint/step-<step>.pt`` into ``checkpoints`` after 1 s (``behaviour`` "checkpoints"),
    ends without one ("ends") or ignores the signal ("ignores")."""
    process = subprocess.Popen([sys.executable, "-c", FAKE_TRAINER,
                                json.dumps([str(r) for r in runs]), str(checkpoints), str(step),
                                behaviour], stdout=subprocess.PIPE, text=True)
    assert process.stdout.readline().strip() == "ready"
    return process


def report(process: subprocess.Popen) -> dict:
    out = process.communicate(timeout=30)[0]
    assert process.returncode == 130, out
    return json.loads(out.strip().splitlines()[-1])


def test_a_fleet_and_a_run_are_stopped_after_their_checkpoints(tmp_path):
    method = tmp_path / "Ant-2x4" / "e2m2"
    fleet = [method / "seed3", method / "seed1"]  # given out of order, as SEEDS="3 1"
    old = method / "fleet-seeds-3-1" / "checkpoint"
    old.mkdir(parents=True)
    (old / "step-0000000100.pt").write_bytes(b"older")
    single = tmp_path / "Ant-2x4" / "moma-td3" / "seed0"
    trainers = [fake_trainer(fleet, method / "fleet-seeds-3-1", 1234),
                fake_trainer([single], single, 987)]
    (tmp_path / "Ant-2x4" / "e2m2" / "seed7").mkdir()  # a finished run: no live lock
    (tmp_path / "Ant-2x4" / "e2m2" / "seed7" / ".lock").write_text("12345")

    found = stop.live_trainers(tmp_path)
    assert [(t.pid, t.seeds) for t in found] == sorted([(trainers[0].pid, [1, 3]),
                                                        (trainers[1].pid, [0])])
    lines: list[str] = []
    stopped = stop.stop_training(tmp_path, say=lines.append)
    by_pid = {s.trainer.pid: s for s in stopped}
    fleet_stop, run_stop = by_pid[trainers[0].pid], by_pid[trainers[1].pid]
    assert (fleet_stop.step, fleet_stop.new_checkpoint) == (1234, True)
    assert fleet_stop.trainer.checkpoints.path == method / "fleet-seeds-3-1"
    assert (run_stop.step, run_stop.new_checkpoint) == (987, True)
    assert all(s.seconds >= 0.9 for s in stopped)  # it waited for the writes (1 s each)
    for process in trainers:
        assert report(process)["signal"] == stop.STOP_SIGNAL
    assert any(re.fullmatch(r"Ant-2x4/e2m2/fleet-seeds-3-1 \(seeds 1, 3\): stopped at step "
                            r"1,234 after \d+ s, its checkpoint written; the same command "
                            r"resumes it from there", line) for line in lines), lines
    assert any(line.startswith("Ant-2x4/moma-td3/seed0 (seed 0): stopped at step 987")
               for line in lines)
    assert sum(line.startswith("stopping ") for line in lines) == 2
    assert stop.live_trainers(tmp_path) == []


def test_one_at_a_time_signals_the_next_only_after_the_last_has_stopped(tmp_path):
    runs = [tmp_path / "Ant-2x4" / method / "seed0" for method in ("e2m2", "moma-td3")]
    processes = [fake_trainer([run], run, 500) for run in runs]
    stopped = stop.stop_training(tmp_path, one_at_a_time=True, say=lambda line: None)
    assert [s.step for s in stopped] == [500, 500]
    first, second = sorted((report(p) for p in processes), key=lambda r: r["at"])
    assert second["at"] >= first["ended"]  # its checkpoints were written one after the other


def test_a_process_that_ends_without_a_checkpoint_is_said_so(tmp_path):
    run = tmp_path / "Ant-2x4" / "e2m2" / "seed0"
    (run / "checkpoint").mkdir(parents=True)
    (run / "checkpoint" / "step-0000000300.pt").write_bytes(b"earlier")
    process = fake_trainer([run], run, 0, behaviour="ends")
    lines: list[str] = []
    [stopped] = stop.stop_training(tmp_path, say=lines.append)
    assert (stopped.step, stopped.new_checkpoint, stopped.problem) == (300, False, None)
    assert "at its newest checkpoint, step 300, written before the signal (none newer)" in lines[-1]
    report(process)


def test_a_process_that_does_not_stop_is_reported_and_the_others_are_still_stopped(tmp_path):
    stuck = tmp_path / "Ant-2x4" / "e2m2" / "seed0"
    other = tmp_path / "Ant-2x4" / "moma-td3" / "seed0"
    ignoring = fake_trainer([stuck], stuck, 0, behaviour="ignores")
    stopping = fake_trainer([other], other, 40)
    try:
        started = time.monotonic()
        lines: list[str] = []
        # 5 s: a stand-in that does stop needs a moment to be scheduled on a loaded machine
        # (1 s failed about one time in three beside a training set on 2 cores)
        stopped = stop.stop_training(tmp_path, one_at_a_time=True, timeout=5.0,
                                     say=lines.append)
        assert time.monotonic() - started < 20
        by_pid = {s.trainer.pid: s for s in stopped}
        assert by_pid[ignoring.pid].problem.startswith(
            f"pid {ignoring.pid} still trains 5 s after the signal")
        assert by_pid[stopping.pid].step == 40 and by_pid[stopping.pid].problem is None
        assert any(": not stopped: pid" in line for line in lines)
        assert ignoring.poll() is None  # still running: it was not killed
        report(stopping)
    finally:
        ignoring.kill()
        ignoring.wait()


def test_a_process_it_may_not_signal_is_reported(tmp_path, monkeypatch):
    run = tmp_path / "Ant-2x4" / "e2m2" / "seed0"
    process = fake_trainer([run], run, 0)
    try:
        def not_allowed(pid, signum):
            raise PermissionError(1, "Operation not permitted")
        monkeypatch.setattr(stop.os, "kill", not_allowed)
        [stopped] = stop.stop_training(tmp_path, say=lambda line: None)
        assert stopped.problem == (f"not allowed to signal pid {process.pid} (another user's "
                                   "process)")
    finally:
        monkeypatch.undo()
        process.kill()
        process.wait()


def test_a_fleet_that_finishes_meanwhile_is_said_to_have_finished(tmp_path, monkeypatch):
    run = tmp_path / "Ant-2x4" / "e2m2" / "seed0"
    process = fake_trainer([run], run, 0, behaviour="ends")
    monkeypatch.setattr(stop.RunDir, "is_complete", lambda self: True)
    lines: list[str] = []
    [stopped] = stop.stop_training(tmp_path, say=lines.append)
    assert stopped.finished and lines[-1].endswith("finished training before it stopped "
                                                   "(every run complete)")
    report(process)


def test_a_fleet_that_takes_its_locks_while_others_stop_is_stopped_in_the_next_round(tmp_path):
    first = tmp_path / "Ant-2x4" / "e2m2" / "seed0"
    late = tmp_path / "Ant-2x4" / "moma-td3" / "seed0"
    early = fake_trainer([first], first, 10)
    starting = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(0.6)\n"
                                 + FAKE_TRAINER, json.dumps([str(late)]), str(late), "20",
                                 "checkpoints"], stdout=subprocess.PIPE, text=True)
    stopped = stop.stop_training(tmp_path, say=lambda line: None)
    assert sorted((s.trainer.pid, s.step) for s in stopped) == sorted(
        [(early.pid, 10), (starting.pid, 20)])
    report(early)
    report(starting)


def test_the_checkpoint_folder_is_the_one_the_runs_config_names(tmp_path):
    method = tmp_path / "Ant-2x4" / "e2m2"
    runs = [RunDir(method / f"seed{k}") for k in (0, 1)]
    for folder in ("fleet-seeds-0-1", "fleet-seeds-1-0"):
        (method / folder).mkdir(parents=True)
    assert stop._checkpoint_folder(runs).path == method / "fleet-seeds-0-1"  # by its seeds
    runs[1].path.mkdir()
    runs[1].config.write_text(json.dumps({"config": {}, "fleet": {
        "seeds": [1, 0], "checkpoints": "results/x/Ant-2x4/e2m2/fleet-seeds-1-0/checkpoint"}}))
    assert stop._checkpoint_folder(runs).path == method / "fleet-seeds-1-0"  # as training said
    assert stop._checkpoint_folder(runs[:1]).path == runs[0].path  # one run: its own


def test_the_command_line_checks_its_input_and_says_when_nothing_trains(tmp_path):
    def cli(*args):
        return subprocess.run([sys.executable, "-m", "e2m2", "stop", *args], cwd=REPO,
                              capture_output=True, text=True, check=False)
    done = cli("--results-dir", str(tmp_path / "none"))
    assert done.returncode == 2
    assert done.stderr.strip() == (f"error: --results-dir={str(tmp_path / 'none')!r} is not "
                                   "allowed: no such folder")
    done = cli("--results-dir", str(tmp_path), "--timeout", "0")
    assert done.returncode == 2
    assert "--timeout=0.0 is not allowed: seconds, more than 0" in done.stderr
    done = cli("--results-dir", str(tmp_path))
    assert done.returncode == 0
    assert done.stdout.strip() == f"nothing trains below {tmp_path} on this machine"


def test_a_training_fleet_stops_at_the_step_its_checkpoint_records(tmp_path):
    """A real fleet (``python -m e2m2 train --seeds 0 1``, Analytic-2, tiny networks)."""
    command = [sys.executable, "-m", "e2m2", "train", "--profile", "smoke", "--env",
               "Analytic-2", "--method", "e2m2", "--seeds", "0", "1", "--results-dir",
               str(tmp_path), "--total-steps", "1000000", "--start-steps", "100",
               "--eval-every", "1000000", "--checkpoint-every", "200", "--log-every", "100",
               "--batch-size", "16", "--buffer-size", "100000", "--hidden-sizes", "8",
               "--critic-hidden-sizes", "8", "--n-eval-preferences", "3",
               "--reference-point", "[0, 0]", "--no-progress"]
    process = subprocess.Popen(command, cwd=REPO, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    fleet = RunDir(tmp_path / "Analytic-2" / "e2m2" / "fleet-seeds-0-1")
    deadline = time.monotonic() + 240
    while not fleet.has_checkpoint():  # the first periodic checkpoint, at step 200
        assert process.poll() is None and time.monotonic() < deadline, process.communicate()
        time.sleep(0.05)
    [stopped] = stop.stop_training(tmp_path, say=lambda line: None)
    err = process.communicate(timeout=60)[1]
    assert process.returncode == 130, err[-3000:]
    step = int(re.search(r"interrupted at step (\d+); checkpoint written", err).group(1))
    assert step >= 200 and stopped.step == step
    # a stop in the step of the periodic checkpoint writes none more (the same state)
    assert stopped.new_checkpoint == (step != 200)
    assert stopped.trainer.seeds == [0, 1] and stopped.trainer.checkpoints.path == fleet.path
