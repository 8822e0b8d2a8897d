"""The notebooks: committed without outputs, one `parameters` cell of scalars that matches the
package's list, no code of their own (no def/class), bad parameters stopped in the first cell
with a clear message, and the three of them run end to end under papermill on the analytic
task with tiny budgets."""

from __future__ import annotations

import ast
import json
import os
import subprocess
from pathlib import Path

import nbformat
import pandas as pd
import pytest

from e2m2.launch import inputs, notebook_support
from e2m2.launch.verify import SET_HV_RTOL
from e2m2.runs import READER_DIR_VARIABLE

REPO = Path(__file__).resolve().parent.parent
NOTEBOOKS = REPO / "notebooks"
PAPERMILL = REPO / ".venv" / "bin" / "papermill"
EXPECTED_PARAMETERS = {
    "01_train.ipynb": notebook_support.TRAIN_PARAMETERS,
    "02_preference_sweep.ipynb": notebook_support.SWEEP_PARAMETERS,
    "03_figures.ipynb": notebook_support.FIGURES_PARAMETERS,
    "04_routing.ipynb": notebook_support.ROUTING_PARAMETERS,
    "05_preference_shift.ipynb": notebook_support.SHIFT_PARAMETERS,
}
# a run of the analytic task that takes a few seconds (tiny networks, 300 steps)
TINY_RUN = ["-p", "env", "Analytic-2", "-p", "method", "e2m2", "-p", "seed", "0",
            "-p", "profile", "smoke", "-p", "total_steps", "300", "-p", "eval_every", "150",
            "-p", "n_eval_preferences", "3",
            "-p", "overrides", "start_steps=100; batch_size=32; buffer_size=300; "
            "hidden_sizes=[16, 16]; critic_hidden_sizes=[16, 16]; checkpoint_every=1000; "
            "log_every=50; reference_point=[0, 0]; actor_lr=1e-3"]


def _code(cell) -> str:
    """A code cell's source without IPython magics (``%matplotlib inline``)."""
    return "\n".join(line for line in cell.source.splitlines()
                     if not line.lstrip().startswith(("%", "!")))


def _parameters_cell(notebook):
    tagged = [c for c in notebook.cells if "parameters" in c.metadata.get("tags", [])]
    assert len(tagged) == 1, "exactly one cell tagged `parameters`"
    return tagged[0]


@pytest.fixture(params=sorted(EXPECTED_PARAMETERS), scope="module")
def notebook(request):
    return request.param, nbformat.read(NOTEBOOKS / request.param, as_version=4)


def test_every_notebook_is_listed():
    assert sorted(p.name for p in NOTEBOOKS.glob("*.ipynb")) == sorted(EXPECTED_PARAMETERS)


def test_committed_without_outputs(notebook):
    name, nb = notebook
    nbformat.validate(nb)
    assert nb.metadata["kernelspec"]["name"] == "e2m2"
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, name
        assert "papermill" not in cell.metadata and "execution" not in cell.metadata, name
    assert "papermill" not in nb.metadata, name


def test_papermill_reads_every_parameter_with_its_comment(notebook):
    """papermill's own reading of the parameters cell (what ``-p`` and ``--help-notebook``
    see) names every parameter: a comment it cannot parse drops the name, and ``-p`` then
    warns "Passed unknown parameter"."""
    import papermill

    name, _ = notebook
    inferred = papermill.inspect_notebook(str(NOTEBOOKS / name))
    assert tuple(inferred) == tuple(EXPECTED_PARAMETERS[name])
    assert all(p["help"] for p in inferred.values()), inferred


def test_parameters_cell_holds_scalars_matching_the_package(notebook):
    name, nb = notebook
    cell = _parameters_cell(nb)
    names = []
    for node in ast.parse(cell.source).body:
        assert isinstance(node, ast.Assign) and len(node.targets) == 1, ast.dump(node)
        value = node.value
        if isinstance(value, ast.UnaryOp):  # -1, -3.5
            value = value.operand
        assert isinstance(value, ast.Constant), f"{name}: {ast.unparse(node)} is not a scalar"
        names.append(node.targets[0].id)
    assert tuple(names) == tuple(EXPECTED_PARAMETERS[name])
    # the parameters come first (after markdown), then the cell that validates them
    position = nb.cells.index(cell)
    assert all(c.cell_type == "markdown" for c in nb.cells[:position])
    following = nb.cells[position + 1]
    assert following.cell_type == "code" and "from e2m2." in following.source  # the package


def test_no_definitions_in_notebooks(notebook):
    name, nb = notebook
    for cell in nb.cells:
        if cell.cell_type != "code":
            continue
        for node in ast.walk(ast.parse(_code(cell))):
            assert not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef
                                  | ast.Lambda), f"{name}: {ast.unparse(node)[:60]}"


def _papermill(notebook: str, output: Path, *parameters: str, timeout: int = 240,
               env: dict[str, str] | None = None, cwd: Path = REPO):
    """papermill on ``notebooks/<notebook>`` run from ``cwd``, with ``env`` added."""
    environment = {k: v for k, v in os.environ.items() if not k.startswith(("MAKE", "MFLAGS"))}
    return subprocess.run(
        [str(PAPERMILL), str(cwd / "notebooks" / notebook), str(output), "-k", "e2m2",
         "--no-progress-bar", *parameters],
        cwd=cwd, capture_output=True, text=True, timeout=timeout, check=False,
        env={**environment, **(env or {})})


@pytest.mark.slow
def test_every_notebook_with_its_defaults_leaves_the_shipped_results_as_they_were(tmp_path):
    """A reader's first session: a clean clone, every notebook run with its defaults (on the
    shipped quick set), and not one committed file under results/ changes."""
    clone = tmp_path / "clone"
    subprocess.run(["git", "clone", "--quiet", str(REPO), str(clone)], check=True)
    for notebook in sorted(EXPECTED_PARAMETERS):
        done = _papermill(notebook, tmp_path / notebook, timeout=900, cwd=clone,
                          env={READER_DIR_VARIABLE: str(tmp_path / "reader")})
        assert done.returncode == 0, (notebook, done.stderr[-2000:])
        status = subprocess.run(["git", "status", "--porcelain", "results/"], cwd=clone,
                                capture_output=True, text=True, check=True).stdout
        assert status == "", (notebook, status)
    assert not (tmp_path / "reader").exists()  # nothing was recomputed by default


def _failing_cell_id(output: Path) -> str:
    nb = json.loads(output.read_text())
    for cell in nb["cells"]:
        if any(o.get("output_type") == "error" for o in cell.get("outputs", [])):
            return cell["id"]
    raise AssertionError("no cell failed")


# each case starts a papermill kernel (10-16 s here); the same checks run in-process in
# tests/test_cli_inputs.py, so these run in make test-slow
@pytest.mark.slow
@pytest.mark.parametrize("notebook_name, parameters, message", [
    ("01_train.ipynb", ["-p", "total_steps", "-5"], "total_steps=-5 is not allowed"),
    # (every other parameter of every notebook: tests/test_cli_inputs.py, in-process)
    ("02_preference_sweep.ipynb", ["-p", "run_dir", "no/such/run"],
     "run_dir='no/such/run' is not a complete run with its policy: no such folder"),
    ("02_preference_sweep.ipynb", ["-p", "n_preferences", "1"],
     "n_preferences=1 is not allowed"),
    ("03_figures.ipynb", ["-p", "results_dir", "no/such/set"],
     "results_dir='no/such/set' is not allowed"),
])
def test_bad_parameter_fails_in_the_first_cell(tmp_path, notebook_name, parameters, message):
    output = tmp_path / "out.ipynb"
    given = ["-p", "results_dir", str(tmp_path)] if notebook_name == "01_train.ipynb" else []
    done = _papermill(notebook_name, output, *given, *parameters)
    assert done.returncode != 0
    assert "ConfigError" in done.stderr and message in done.stderr, done.stderr[-2000:]
    nb = nbformat.read(NOTEBOOKS / notebook_name, as_version=4)
    first_code = nb.cells[nb.cells.index(_parameters_cell(nb)) + 1]
    assert _failing_cell_id(output) == first_code.id  # nothing ran past the checks


def test_figures_notebook_stops_in_its_first_cell_on_a_damaged_results_file(tmp_path):
    """A results file cut off mid-row: 03 fails in the cell after its parameters with the one
    line of a ResultsFileError (a ConfigError) naming the file and line; nothing is drawn."""
    import shutil

    from e2m2.config import ConfigError
    from e2m2.runs import ResultsFileError, RunDir

    assert issubclass(ResultsFileError, ConfigError)
    results_dir = tmp_path / "results"
    shutil.copytree(REPO / "results" / "quick" / "Ant-2x4", results_dir / "Ant-2x4")
    metrics = RunDir(results_dir / "Ant-2x4" / "e2m2" / "seed0").metrics
    lines = metrics.read_text().splitlines(keepends=True)
    metrics.write_text("".join(lines[:-1]) + lines[-1][:20])
    output = tmp_path / "out.ipynb"
    done = _papermill("03_figures.ipynb", output, "-p", "results_dir", str(results_dir))
    assert done.returncode != 0
    message = f"ResultsFileError: {metrics} line {len(lines)} has 4 fields (cut off?)"
    assert message in done.stderr, done.stderr[-2000:]
    nb = nbformat.read(NOTEBOOKS / "03_figures.ipynb", as_version=4)
    assert _failing_cell_id(output) == nb.cells[nb.cells.index(_parameters_cell(nb)) + 1].id
    assert not (results_dir / "figures").exists()


@pytest.mark.slow  # three kernels and a training (~25 s): in make test-slow, so make test < 5 min
def test_notebooks_run_end_to_end_on_the_analytic_task(tmp_path):
    results_dir = tmp_path / "results"
    executed = tmp_path / "executed"
    executed.mkdir()

    train = _papermill("01_train.ipynb", executed / "01.ipynb", *TINY_RUN,
                       "-p", "results_dir", str(results_dir))
    assert train.returncode == 0, train.stderr[-3000:]
    assert "Passed unknown parameter" not in train.stderr
    run_dir = results_dir / "Analytic-2" / "e2m2" / "seed0"
    assert (run_dir / "run.json").is_file()
    config = json.loads((run_dir / "config.json").read_text())["config"]
    assert config["total_steps"] == 300 and config["algorithm"]["hidden_sizes"] == [16, 16]
    assert config["algorithm"]["actor_lr"] == 1e-3
    images = [o for c in json.loads((executed / "01.ipynb").read_text())["cells"]
              for o in c.get("outputs", []) if "image/png" in o.get("data", {})]
    assert len(images) == 2  # learning curves and router weights

    again = _papermill("01_train.ipynb", executed / "01b.ipynb", *TINY_RUN,
                       "-p", "results_dir", str(results_dir))
    assert again.returncode == 0 and "already complete" in (executed / "01b.ipynb").read_text()

    sweep = _papermill("02_preference_sweep.ipynb", executed / "02.ipynb",
                       "-p", "run_dir", str(run_dir), "-p", "n_preferences", "4")
    assert sweep.returncode == 0, sweep.stderr[-3000:]
    frame = pd.read_csv(run_dir / "sweep.csv")
    assert list(frame.columns) == ["env", "method", "seed", "step", "pref_index", "w_x", "w_y",
                                   "return_x", "return_y", "episode_length", "terminated"]
    assert len(frame) == 4 and set(frame["step"]) == {300} and set(frame["method"]) == {"e2m2"}

    drawn = _papermill("03_figures.ipynb", executed / "03.ipynb",
                       "-p", "results_dir", str(results_dir))
    assert drawn.returncode == 0, drawn.stderr[-3000:]
    for stem in ("figure1_hypervolume", "figure2_pareto_fronts"):
        for fmt in ("png", "pdf"):
            assert (results_dir / "figures" / f"{stem}.{fmt}").stat().st_size > 1000
    summary = pd.read_csv(results_dir / "summary.csv")
    assert summary["method"].tolist() == ["e2m2"]


def test_parameter_helpers(tmp_path, monkeypatch):
    assert inputs.integer_parameter("n", "1e2", 2) == 100  # papermill strings
    assert inputs.integer_parameter("n", 7.0, 2) == 7
    for bad in (1, "many", 2.5, True):
        with pytest.raises(notebook_support.ConfigError, match="n=.* is not allowed"):
            inputs.integer_parameter("n", bad, 2)
    # JupyterLab runs kernels in notebooks/: relative paths still mean the repository root
    monkeypatch.chdir(NOTEBOOKS)
    assert inputs.project_path("results") == REPO / "results"
    monkeypatch.chdir(tmp_path)
    assert inputs.project_path("results") == Path("results")
    assert inputs.project_path(tmp_path) == tmp_path
    cfg = notebook_support.train_config(env="Analytic-2", profile="smoke", seed="3",
                                        results_dir=str(tmp_path), total_steps="2e3",
                                        overrides="hidden_sizes=[8, 8]; reference_point=[0, 0]")
    assert (cfg.seed, cfg.total_steps, cfg.algorithm.hidden_sizes) == (3, 2000, (8, 8))
    assert cfg.reference_point == (0.0, 0.0)
    with pytest.raises(notebook_support.ConfigError, match="unknown parameter"):
        notebook_support.train_config(total_step=5)
    for overrides, message in [("batch_size", "'batch_size' is not field=value"),
                               ("batch_sise=3", "unknown field 'batch_sise'"),
                               ("gamma=0.9; gamma=0.8", "gamma is given twice"),
                               ("total_steps=10", "total_steps, which is a parameter"),
                               (5, "a string such as")]:
        with pytest.raises(notebook_support.ConfigError, match=message):
            notebook_support.train_config(profile="smoke", total_steps=100,
                                          overrides=overrides)


def test_sweep_parameters_name_run_dir_and_what_is_missing(tmp_path):
    from e2m2 import runs

    def message(run_dir):
        with pytest.raises(notebook_support.ConfigError) as info:
            notebook_support.check_sweep_parameters(run_dir, 4, 1)
        return str(info.value)

    run = runs.RunDir(tmp_path / "run")
    assert message(run.path) == (f"run_dir={str(run.path)!r} is not a complete run with "
                                 "its policy: no such folder")
    run.path.mkdir()
    assert "not a run folder (no config.json)" in message(run.path)
    run.write_config({"seed": 0})
    assert "no run.json" in message(run.path)
    run.write_run_json({})
    assert "no policy.pt" in message(run.path)
    run.policy.write_bytes(b"")
    assert notebook_support.check_sweep_parameters(str(run.path), "4", 1) == (run.path, 4, 1)
    # 01_train's logs: metrics and the long-form training log, empty before they are written
    metrics, train_log = notebook_support.read_training_logs(run.path)
    assert metrics.empty and list(train_log.columns) == list(runs.TRAIN_LOG_COLUMNS)
    run.write_train_log([{"step": 10, "name": "router_entropy", "agent": 0, "expert": None,
                          "value": 1.0}])
    assert notebook_support.read_training_logs(run.path)[1]["name"].tolist() == [
        "router_entropy"]
    with pytest.raises(FileNotFoundError, match="not a run folder"):
        notebook_support.read_training_logs(tmp_path)


@pytest.mark.slow
def test_analysis_notebooks_run_on_a_fresh_clone_from_shipped_files(tmp_path):
    """02 (with GIFs), 04 and 05 run top to bottom on a copy of the shipped quick set alone:
    its policy.pt files are all they need, nothing is trained."""
    import shutil

    from e2m2.eval.render import backend_problem

    results = tmp_path / "results"
    shutil.copytree(REPO / "results" / "quick", results / "quick",
                    ignore=shutil.ignore_patterns("figures", "routing_*", "shift.csv"))
    run_dir = results / "quick" / "Ant-2x4" / "e2m2" / "seed0"
    shipped_sweep = (run_dir / "sweep.csv").read_bytes()
    render_steps = 0 if backend_problem() and not os.environ.get("CI") else 10
    reader = tmp_path / "reader"
    done = _papermill("02_preference_sweep.ipynb", tmp_path / "02.ipynb", "-p", "run_dir",
                      str(run_dir), "-p", "n_preferences", "100", "-p", "render_steps",
                      str(render_steps), "-p", "recompute", "True", timeout=600,
                      env={READER_DIR_VARIABLE: str(reader)})
    assert done.returncode == 0, done.stderr[-2000:]
    assert (run_dir / "sweep.csv").read_bytes() == shipped_sweep  # recomputed elsewhere
    [again] = reader.rglob("sweep.csv")
    # the shipped actor re-swept on this machine: the same front within the project's
    # tolerance (bit for bit only on a processor that rounds as the one it was trained on)
    from e2m2.metrics import sweep_metrics

    hv = [sweep_metrics(frame.filter(like="return_").to_numpy(),
                        frame.filter(like="w_").to_numpy(), (0.0, -3000.0))["hypervolume"]
          for frame in (pd.read_csv(run_dir / "sweep.csv"), pd.read_csv(again))]
    assert hv[1] == pytest.approx(hv[0], rel=SET_HV_RTOL)
    if render_steps:
        assert len(list(again.parent.glob("gifs/front_w*.gif"))) == 3
    done = _papermill("04_routing.ipynb", tmp_path / "04.ipynb", "-p", "results_dir",
                      str(results / "quick"), "-p", "n_preferences", "3", timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    ablations = pd.read_csv(results / "quick" / "routing_Ant-2x4_ablations.csv")
    assert len(ablations) == 2 * (1 + 2 * 2 * 4)  # 2 seeds x (unablated + 2 x agents x experts)
    done = _papermill("05_preference_shift.ipynb", tmp_path / "05.ipynb", "-p", "results_dir",
                      str(results / "quick"), timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    figures = results / "quick" / "figures"
    assert {p.name for p in figures.glob("*.png")} == {
        "routing_Ant-2x4_weights.png", "routing_Ant-2x4_training.png",
        "routing_Ant-2x4_ablations.png", "preference_shift_Ant-2x4.png"}
    for method in ("e2m2", "moma-td3"):
        assert (results / "quick" / "Ant-2x4" / method / "seed0" / "shift.csv").is_file()
