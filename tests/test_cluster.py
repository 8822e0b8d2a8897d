"""``python -m e2m2 launch`` / ``make reproduce RUNNER=ray|slurm`` (e2m2/launch/cluster.py).

Fast: bad input (an unknown backend or RUNNER, an unreachable Ray address, a missing optional
package, a bad value) is one line and exit 2 with nothing written, and a launch's tasks are the
plan's fleets. Slow (``make test-slow``): a tiny smoke-profile fleet on a local Ray cluster
(2 CPUs) whose worker is SIGKILLed mid-run, and on submitit's local executor pre-empted
(SIGUSR2) mid-run; each time the task runs again, resumes from the fleet's checkpoint, and every
results file equals an uninterrupted local launch's.
"""

from __future__ import annotations

import fcntl
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from e2m2.config import ConfigError, build_config
from e2m2.launch import cluster
from e2m2.launch.cli import main
from e2m2.launch.cluster import (
    CheckpointableFleetTask,
    FleetTask,
    SlurmOptions,
    launch,
    plan_tasks,
)
from e2m2.launch.plan import fleets_of, plan_runs
from e2m2.runs import RunDir, fleet_dir

REPO = Path(__file__).resolve().parent.parent
ENV = "Analytic-2"
SEEDS = [0, 1]
TINY = dict(total_steps=600, start_steps=300, eval_every=300, n_eval_preferences=3,
            batch_size=32, buffer_size=600, hidden_sizes=(16, 16),
            critic_hidden_sizes=(16, 16), checkpoint_every=200, log_every=100)
"""A smoke-profile fleet of seconds: checkpoints at steps 200 and 400."""


def _launch_code(argv: list[str]) -> int:
    """``python -m e2m2 launch ...``'s exit code (argparse's errors exit through SystemExit)."""
    try:
        return main(["launch", *argv])
    except SystemExit as stop:
        return int(stop.code)


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("error: ")
    return err[0]


# --- bad input: one line, exit 2, nothing written --------------------------------------------
@pytest.mark.parametrize(("argv", "says"), [
    (["--backend", "kubernetes"], "invalid choice: 'kubernetes'"),
    (["--backend", "ray", "--ray-address", "127.0.0.1:1"], "is not reachable"),
    (["--backend", "ray", "--ray-address", "no-port"], "host:port"),
    (["--backend", "ray", "--ray-num-cpus", "0"], "--ray-num-cpus=0"),
    (["--backend", "local", "--precision", "fp8"], "precision='fp8'"),
    (["--backend", "local", "--methods", "e2m2 nope"], "method='nope'"),
    (["--backend", "local", "--seeds", "0 0"], "repeated"),
    (["--backend", "local", "--fleet-size", "0"], "fleet_size=0"),
    (["--backend", "local", "--env", "Nowhere-1"], "Nowhere-1"),
    (["--backend", "local", "--total-steps", "10"], "total_steps"),
    (["--backend", "local", "--device", "tpu"], "device='tpu'"),
    (["--backend", "local", "--env", ""], "env=''"),
    (["--backend", "local", "--methods", ""], "methods=[]"),
    (["--backend", "local", "--seeds", "0 abc"], "--seeds"),
    (["--backend", "ray", "--seeds", "-1"], "--seeds"),
    (["--backend", "local", "--fleet-size", "abc"], "--fleet-size"),
    (["--backend", "slurm", "--slurm-time-min", "0"], "--slurm-time-min=0"),
    (["--backend", "local", "--sweep-episodes", "0"], "--sweep-episodes=0"),
    (["--backend", "local", "--sweep-preferences", "1"], "--sweep-preferences=1"),
])
def test_bad_input_is_one_line_exit_2_and_nothing_written(tmp_path, capsys, argv, says):
    results = tmp_path / "results"
    code = _launch_code(["--profile", "smoke", "--results-dir", str(results), *argv])
    assert code == 2
    assert says in _one_error_line(capsys)
    assert not results.exists()


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has CUDA")
def test_a_cuda_fleet_without_cuda_is_bad_input_before_training(tmp_path, capsys):
    assert _launch_code(["--backend", "local", "--profile", "smoke", "--device", "cuda",
                         "--results-dir", str(tmp_path / "r")]) == 2
    assert "device='cuda' is not allowed" in _one_error_line(capsys)
    assert not (tmp_path / "r").exists()


def test_an_unreachable_ray_address_fails_before_ray_is_started(tmp_path, capsys):
    started = time.perf_counter()
    assert main(["launch", "--backend", "ray", "--profile", "smoke", "--results-dir",
                 str(tmp_path / "r"), "--ray-address", "127.0.0.1:1"]) == 2
    line = _one_error_line(capsys)
    assert "--ray-address='127.0.0.1:1' is not reachable" in line and "ray start" in line
    assert time.perf_counter() - started < 10
    assert not (tmp_path / "r").exists()
    import ray

    assert not ray.is_initialized()


@pytest.mark.parametrize(("backend", "package"), [("ray", "ray"), ("slurm", "submitit")])
def test_a_missing_optional_package_names_the_extra(tmp_path, capsys, monkeypatch, backend,
                                                    package):
    monkeypatch.setitem(sys.modules, package, None)  # import raises ImportError
    assert main(["launch", "--backend", backend, "--profile", "smoke", "--results-dir",
                 str(tmp_path / "r")]) == 2
    line = _one_error_line(capsys)
    assert f"needs the optional package {package}" in line
    assert 'pip install "e2m2[cluster]"' in line
    assert not (tmp_path / "r").exists()


def test_slurm_without_sbatch_is_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(shutil, "which", lambda name: None)
    assert main(["launch", "--backend", "slurm", "--profile", "smoke", "--results-dir",
                 str(tmp_path / "r")]) == 2
    assert "needs Slurm's sbatch on the PATH" in _one_error_line(capsys)
    assert not (tmp_path / "r").exists()


def test_the_python_api_checks_the_backend_and_the_overrides(tmp_path):
    with pytest.raises(cluster.BadInput, match="backend='k8s' is not allowed"):
        launch("k8s", "smoke", results_dir=str(tmp_path))
    with pytest.raises(ConfigError, match="overrides may not set seed"):
        plan_tasks("smoke", ENV, ["e2m2"], SEEDS, str(tmp_path), overrides={"seed": 3})
    with pytest.raises(ConfigError, match="unknown config field"):
        plan_tasks("smoke", ENV, ["e2m2"], SEEDS, str(tmp_path), overrides={"nope": 1})
    assert not list(tmp_path.iterdir())


def _make(*args: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("MAKE", "MFLAGS"))}
    keep_venv = ["-o", ".venv/.installed", "-o", ".venv/share/jupyter/kernels/e2m2/kernel.json"]
    return subprocess.run(["make", "--no-print-directory", "-C", str(REPO), *keep_venv, *args],
                          capture_output=True, text=True, timeout=120, check=False, env=env)


def test_make_runner(tmp_path):
    bad = _make("-n", "reproduce", "RUNNER=kubernetes", f"RESULTS={tmp_path}")
    assert bad.returncode == 2
    lines = bad.stderr.strip().splitlines()
    assert len(lines) == 1 and "RUNNER=kubernetes is not allowed: one of local, ray, slurm" \
        in lines[0]
    dry = _make("-n", "reproduce", "RUNNER=ray", "PROFILE=paper", "SEEDS=0 1 2",
                "FLEET_SIZE=2", "PRECISION=bf16", "RAY_ADDRESS=10.0.0.1:6379",
                f"RESULTS={tmp_path}")
    assert dry.returncode == 0, dry.stderr
    launch_line = [x for x in dry.stdout.splitlines() if "-m e2m2 launch" in x]
    # training and sweeps run in the launch; only the analysis notebooks run here, after it
    assert len(launch_line) == 1 and "01_train" not in dry.stdout
    assert "02_preference_sweep" not in dry.stdout
    notebooks = [x for x in dry.stdout.splitlines() if "papermill" in x]
    assert [x.split("notebooks/")[1].split(".ipynb")[0] for x in notebooks] == [
        "04_routing", "05_preference_shift"]
    assert dry.stdout.index("-m e2m2 launch") < dry.stdout.index("04_routing")
    for flag in ("--backend ray", "--profile paper", '--seeds "0 1 2"', "--fleet-size 2",
                 "--precision bf16", "--ray-address 10.0.0.1:6379", f"--results-dir {tmp_path}"):
        assert flag in launch_line[0]
    slurm = _make("-n", "reproduce", "RUNNER=slurm", "PROFILE=smoke", f"RESULTS={tmp_path}",
                  "LAUNCH_ARGS=--slurm-partition gpu")
    assert "--backend slurm" in slurm.stdout and "--slurm-partition gpu" in slurm.stdout
    local = _make("-n", "reproduce", "PROFILE=smoke", f"RESULTS={tmp_path}")
    assert "papermill" in local.stdout and "e2m2 launch" not in local.stdout


# --- the tasks are the plan's fleets ---------------------------------------------------------
@pytest.mark.parametrize("fleet_size", [None, 1, 2, 3])
def test_a_launch_builds_the_fleets_of_the_plan(tmp_path, fleet_size):
    seeds = [0, 1, 2, 3, 4]
    methods = ["e2m2", "moma-td3"]
    plans, tasks = plan_tasks("paper", "Ant-2x4", methods, seeds, str(tmp_path), fleet_size,
                              {"precision": "bf16", "batch_size": 128})
    expected = [(m, tuple(f)) for m in methods for f in fleets_of(seeds, fleet_size)]
    assert [(t.method, t.seeds) for t in tasks] == expected
    make_plan = plan_runs("paper", "Ant-2x4", methods, seeds, str(tmp_path), fleet_size, "bf16")
    assert [(p.method, p.seed, p.fleet) for p in plans] == \
        [(p.method, p.seed, p.fleet) for p in make_plan]
    assert [p.run.path for p in plans] == [p.run.path for p in make_plan]
    for task in tasks:
        cfgs = task.configs()
        assert [c.seed for c in cfgs] == list(task.seeds)
        assert all(c.flat()["precision"] == "bf16" and c.flat()["batch_size"] == 128
                   for c in cfgs)
    assert not list(tmp_path.iterdir())  # planning writes nothing


def test_a_complete_fleet_is_not_a_task_and_a_partial_one_is_whole(tmp_path):
    for seed in (0, 1):  # the fleet of seeds 0 1 complete, seed 2 of the next fleet too
        cfg = build_config("smoke", env=ENV, method="e2m2", seed=seed, results_dir=str(tmp_path))
        RunDir(cfg.run_dir()).path.mkdir(parents=True)
        (RunDir(cfg.run_dir()).path / "run.json").write_text("{}")
    cfg = build_config("smoke", env=ENV, method="e2m2", seed=2, results_dir=str(tmp_path))
    RunDir(cfg.run_dir()).path.mkdir(parents=True)
    (RunDir(cfg.run_dir()).path / "run.json").write_text("{}")
    plans, tasks = plan_tasks("smoke", ENV, ["e2m2"], [0, 1, 2, 3], str(tmp_path), 2)
    assert [t.seeds for t in tasks] == [(2, 3)]  # train_fleet leaves seed 2 alone
    assert [p.complete for p in plans] == [True, True, True, False]


def test_the_slurm_task_checkpoints_as_itself_with_the_same_arguments():
    from submitit.helpers import Checkpointable, DelayedSubmission

    task = CheckpointableFleetTask()
    assert isinstance(task, Checkpointable)
    args = FleetTask("smoke", ENV, "e2m2", (0, 1), "r", {"total_steps": 600}).arguments()
    again = task.checkpoint(*args)
    assert isinstance(again, DelayedSubmission)
    assert again.function is task and again.args == args and again.kwargs == {}


# --- slow: a killed Ray worker and a pre-empted Slurm element resume bit for bit -------------
def _files(run_dir: str | Path) -> dict[str, pd.DataFrame]:
    run = RunDir(run_dir)
    out = {"metrics": run.read_metrics().drop(columns="wall_time_s"),
           "evaluations": pd.read_csv(run.evaluations), "train_log": run.read_train_log(),
           "sweep": run.read_sweep()}
    if run.episodes.is_file():
        out["episodes"] = run.read_episodes()
    return out


def _assert_same_runs(got: Path, expected: Path) -> None:
    for seed in SEEDS:
        a = expected / ENV / "e2m2" / f"seed{seed}"
        b = got / ENV / "e2m2" / f"seed{seed}"
        want, have = _files(a), _files(b)
        assert want.keys() == have.keys()
        for name, frame in want.items():
            pd.testing.assert_frame_equal(have[name], frame, obj=f"seed{seed}/{name}")
        pa = torch.load(a / "policy.pt", weights_only=True)["actor"]
        pb = torch.load(b / "policy.pt", weights_only=True)["actor"]
        for key in pa:
            np.testing.assert_array_equal(pa[key].numpy(), pb[key].numpy())
    for name in ("summary.csv", "figures/figure1_hypervolume.png",
                 "figures/figure2_pareto_fronts.pdf"):
        assert (got / name).is_file()


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory) -> Path:
    """The reference: the same launch, here (``--backend local``), never interrupted."""
    root = tmp_path_factory.mktemp("local")
    report = launch("local", "smoke", ENV, ["e2m2"], SEEDS, str(root), 2, TINY)
    assert report.ok
    assert [r["status"] for r in report.outcomes[0].runs] == ["trained", "trained"]
    return root


class Interrupter(threading.Thread):
    """Once the fleet's first checkpoint exists and its runs are still being written, send
    ``signum`` to the process that holds the run's lock (the pid it wrote into ``.lock``),
    after checking that it is a process of ``kind`` (a Ray worker, a submitit job)."""

    def __init__(self, root: Path, signum: int, kind: str):
        super().__init__(daemon=True)
        self.root, self.signum, self.kind = root, signum, kind
        self.pid: int | None = None
        self.problem = "the fleet's checkpoint never appeared"

    def run(self) -> None:
        runs = [RunDir(build_config("smoke", env=ENV, method="e2m2", seed=s,
                                    results_dir=str(self.root), **TINY).run_dir())
                for s in SEEDS]
        fleet = fleet_dir([r.path for r in runs], SEEDS)
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and not fleet.has_checkpoint():
            time.sleep(0.02)
        if not fleet.has_checkpoint():
            return
        pid = int(runs[0].lock.read_text().strip())
        with open(runs[0].lock) as handle:  # still held: the run is live
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
                fcntl.flock(handle, fcntl.LOCK_UN)
                self.problem = "the fleet finished before it could be interrupted"
                return
            except BlockingIOError:
                pass
        command = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        if self.kind not in command:
            self.problem = f"pid {pid} is not a {self.kind} process: {command}"
            return
        os.kill(pid, self.signum)
        self.pid, self.problem = pid, None


@pytest.mark.slow  # a local Ray cluster, two workers, one SIGKILL (~1 min)
def test_a_killed_ray_worker_is_retried_and_its_fleet_resumes_bit_for_bit(tmp_path,
                                                                           uninterrupted):
    root = tmp_path / "ray"
    killer = Interrupter(root, signal.SIGKILL, "ray")
    killer.start()
    lines: list[str] = []
    started = time.perf_counter()
    report = launch("ray", "smoke", ENV, ["e2m2"], SEEDS, str(root), 2, TINY, ray_num_cpus=2,
                    say=lines.append)
    print(f"ray launch with a killed worker: {time.perf_counter() - started:.0f} s")
    print("\n".join(lines))
    killer.join(timeout=5)
    assert killer.problem is None, killer.problem
    assert report.ok, lines
    runs = report.outcomes[0].runs
    assert [r["status"] for r in runs] == ["resumed", "resumed"]  # it ran again, from a checkpoint
    assert all(r["pid"] != killer.pid for r in runs)  # in another worker
    assert not fleet_dir([p.run.path for p in report.plans], SEEDS).path.exists()
    _assert_same_runs(root, uninterrupted)
    import ray

    assert not ray.is_initialized()  # the launch stopped the cluster it started


@pytest.mark.slow  # submitit's local executor, one pre-emption and requeue (~1 min)
def test_a_preempted_slurm_element_is_requeued_and_resumes_bit_for_bit(tmp_path,
                                                                       uninterrupted):
    root = tmp_path / "slurm"
    preempt = Interrupter(root, signal.SIGUSR2, "submitit")  # Slurm's pre-emption signal
    preempt.start()
    lines: list[str] = []
    started = time.perf_counter()
    report = launch("slurm", "smoke", ENV, ["e2m2"], SEEDS, str(root), 2, TINY,
                    slurm=SlurmOptions(cluster="local", time_min=60), say=lines.append)
    print(f"slurm (local executor) launch with a pre-emption: "
          f"{time.perf_counter() - started:.0f} s")
    print("\n".join(lines))
    preempt.join(timeout=5)
    assert preempt.problem is None, preempt.problem
    assert report.ok, lines
    assert [r["status"] for r in report.outcomes[0].runs] == ["resumed", "resumed"]
    logs = "".join(p.read_text() for p in (root / "executed" / "slurm").glob("*_log.*"))
    assert "this job is preempted" in logs and "Requeued job" in logs
    assert logs.count("train_fleet_task: e2m2 seeds 0 1") == 2  # the element ran twice
    _assert_same_runs(root, uninterrupted)


@pytest.mark.slow  # a Ray cluster started beforehand, reached through its address (~40 s)
def test_a_launch_on_an_existing_ray_cluster_reached_by_its_address(tmp_path, uninterrupted):
    from ray.cluster_utils import Cluster

    head = Cluster(initialize_head=True, head_node_args={"num_cpus": 2,
                                                         "include_dashboard": False})
    try:
        port = head.address.rpartition(":")[2]
        lines: list[str] = []
        report = launch("ray", "smoke", ENV, ["e2m2"], SEEDS, str(tmp_path / "ray"), 2, TINY,
                        ray_address=f"127.0.0.1:{port}", say=lines.append)
        print("\n".join(lines))
        assert report.ok, lines
        assert f"on Ray cluster 127.0.0.1:{port}" in lines[0]
        assert [r["status"] for r in report.outcomes[0].runs] == ["trained", "trained"]
        _assert_same_runs(tmp_path / "ray", uninterrupted)
        import ray

        assert not ray.is_initialized()  # disconnected; the cluster itself keeps running
        assert head.head_node.remaining_processes_alive()
    finally:
        head.shutdown()


def test_the_command_line_passes_every_option_to_launch(tmp_path, monkeypatch):
    seen = {}

    def fake_launch(*args, **kwargs):
        seen.update(args=args, kwargs=kwargs)
        return cluster.LaunchReport("ray", [], [], figures={"summary_md": Path("x")})

    monkeypatch.setattr(cluster, "launch", fake_launch)
    assert main(["launch", "--backend", "ray", "--profile", "paper", "--env", "HalfCheetah-2x3",
                 "--methods", "e2m2,moma-td3", "--seeds", "0 1 2", "--fleet-size", "2",
                 "--precision", "bf16", "--total-steps", "1000000", "--device", "cuda",
                 "--results-dir", str(tmp_path), "--ray-address", "10.0.0.1:6379",
                 "--ray-num-cpus", "4", "--sweep-preferences", "50",
                 "--sweep-episodes", "3"]) == 0
    assert seen["args"] == ("ray", "paper", "HalfCheetah-2x3", ["e2m2", "moma-td3"], [0, 1, 2],
                            str(tmp_path), 2, {"precision": "bf16", "total_steps": 1000000,
                                               "device": "cuda"})
    assert seen["kwargs"]["ray_address"] == "10.0.0.1:6379"
    assert seen["kwargs"]["ray_num_cpus"] == 4
    assert seen["kwargs"]["slurm"] == SlurmOptions()
    assert (seen["kwargs"]["sweep_preferences"], seen["kwargs"]["sweep_episodes"]) == (50, 3)
    # Slurm's options go with --backend slurm (sbatch faked on the PATH)
    sbatch = tmp_path / "bin" / "sbatch"
    sbatch.parent.mkdir()
    sbatch.write_text("#!/bin/sh\n")
    sbatch.chmod(0o755)
    monkeypatch.setenv("PATH", f"{sbatch.parent}:{os.environ['PATH']}")
    assert main(["launch", "--backend", "slurm", "--profile", "paper", "--results-dir",
                 str(tmp_path), "--slurm-partition", "gpu", "--slurm-time-min", "720"]) == 0
    assert seen["kwargs"]["slurm"] == SlurmOptions(partition="gpu", time_min=720)


def test_the_slurm_memory_and_the_fleet_check_count_the_same_replay_bytes(monkeypatch):
    import math

    from e2m2.learn import loop

    paper = loop.fleet_configs(build_config("paper", env="Ant-2x4"), range(5))
    # 5 runs x 1e6 rows x 4 bytes * (2 agents * 2 * 19 obs + 2 * 105 state + 2 * 4 actions
    # + 2 preference + 1 done + 2 rewards)
    assert loop.fleet_replay_bytes(paper, loop.scenario_dims(paper[0])) == 5 * 10**6 * 1196
    assert cluster.fleet_memory_gb(paper) == math.ceil(2 * 5.98e9 / 2**30 + 2) == 14
    # an outer-loop fleet: 2 runs x 3 sub-policies x 600 rows x 84 bytes
    tiny = loop.fleet_configs(build_config("smoke", env=ENV, method="ma-td3",
                                           outer_loop_preferences=3, **TINY), SEEDS)
    assert loop.fleet_replay_bytes(tiny, loop.scenario_dims(tiny[0])) == 302_400
    monkeypatch.setattr(loop, "available_memory_bytes", lambda: 336_000)  # 0.9 x = 302_400
    assert loop.check_fleet(tiny).n_agents == 2
    monkeypatch.setattr(loop, "available_memory_bytes", lambda: 335_998)
    with pytest.raises(ConfigError, match="needs 0.0 GiB of replay memory"):
        loop.check_fleet(tiny)


def test_a_suite_launch_sweeps_each_run_and_rolls_it_out_on_moma_acs_eum_weights(tmp_path):
    """After its fleets, a launch of MOMA-AC's profile makes what `make reproduce
    PROFILE=suite` makes per run: its sweep.csv and its eum_sweep.csv, each once."""
    from e2m2.learn.loop import train

    fields = dict(total_steps=300, start_steps=100, eval_every=150, n_eval_preferences=3,
                  batch_size=32, buffer_size=300, hidden_sizes=(16, 16),
                  critic_hidden_sizes=(16, 16), checkpoint_every=1000, log_every=50,
                  reference_point=(0.0, 0.0))
    for method in ("e2m2", "moma-td3"):
        train(build_config("suite", env="Analytic-2", method=method, seed=0,
                           results_dir=str(tmp_path), **fields), progress=False)
    plans, tasks = plan_tasks("suite", "Analytic-2", ["e2m2", "moma-td3"], [0], str(tmp_path),
                              None, fields)
    assert not tasks
    said: list[str] = []
    report = cluster.LaunchReport("local", plans, tasks)
    cluster._sweep_and_draw(report, "suite", "Analytic-2", str(tmp_path), said.append)
    assert report.swept == [f for p in plans for f in (p.run.sweep, p.run.eum_sweep)]
    assert [len(p.run.read_eum_sweep()) for p in plans] == [50, 50]
    assert sum("on MOMA-AC's 50 EUM weights" in line for line in said) == 2
    again = cluster.LaunchReport("local", plans, tasks)
    cluster._sweep_and_draw(again, "suite", "Analytic-2", str(tmp_path), said.append)
    assert again.swept == []
    # SWEEP_PREFERENCES= and SWEEP_EPISODES= through make: the sweep takes them, not the
    # profile's 100 x 5
    plans[0].run.sweep.unlink()
    other = cluster.LaunchReport("local", plans, tasks)
    cluster._sweep_and_draw(other, "suite", "Analytic-2", str(tmp_path), said.append, 7, 2)
    assert other.swept == [plans[0].run.sweep]
    assert len(plans[0].run.read_sweep()) == 7
    assert any("(7 preferences x 2)" in line for line in said)


@pytest.mark.parametrize("options, message", [
    (dict(mem_gb=float("inf")), "--slurm-mem-gb=inf is not allowed: a finite number > 0"),
    (dict(partition="gpu; rm"), "--slurm-partition='gpu; rm' is not allowed: a partition name "
                                "(letters, digits, '_', '-', '.'; ',' between several)"),
    (dict(folder="AFILE"), "--slurm-folder='AFILE' is not allowed: it is a file; a folder")])
def test_slurm_options_refuse_what_sbatch_could_not_take(tmp_path, options, message):
    afile = tmp_path / "afile"
    afile.write_text("")
    if "folder" in options:
        options, message = {"folder": str(afile)}, message.replace("AFILE", str(afile))
    with pytest.raises(cluster.BadInput) as refused:
        SlurmOptions(cluster="local", **options).check()
    assert str(refused.value) == message
    SlurmOptions(cluster="local", partition="gpu,long", mem_gb=8.0).check()  # allowed
