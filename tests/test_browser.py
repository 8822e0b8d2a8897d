"""`make lab` as a reader uses it: JupyterLab with the `e2m2` kernel, driven in a real browser.

Two tiny runs (E2M2 and MOMA-TD3 on the analytic task, seconds each) are trained into a
temporary results folder; copies of ``02_preference_sweep`` and ``03_figures`` whose
``parameters`` cells point at them are served by JupyterLab on 127.0.0.1 (a random port and
token, its own process group, always stopped), and headless Chromium (Debian's ``chromium``
and ``chromium-driver``) opens each one, runs it with the menu's Run > Run All Cells, and
checks what a reader would see: every code cell executed, no cell showing a traceback, every
figure rendered. A probe notebook with a cell that raises first shows that the error check
sees errors (JupyterLab 4 renders an error like a stderr stream, so the check reads the
traceback text; it also reads the outputs JupyterLab saves).

Screenshots (each notebook scrolled to its first figure, and every figure on its own) and
JupyterLab's log go to ``$E2M2_TEST_ARTIFACTS`` (default ``tests/artifacts/``, git-ignored).

Without a browser the tests are skipped with the command that installs one, except in CI
(``CI`` set, as CI services do), where a missing browser is a failure.
"""

from __future__ import annotations

import ast
import contextlib
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import time
import urllib.error
import urllib.request
from pathlib import Path

import nbformat
import pytest

from e2m2.launch import notebook_support

pytestmark = pytest.mark.slow  # a training, a JupyterLab and a browser (~1 min): make test-slow

REPO = Path(__file__).resolve().parent.parent
NOTEBOOKS = REPO / "notebooks"
VENV_BIN = REPO / ".venv" / "bin"
CHROMIUM = Path(os.environ.get("E2M2_CHROMIUM", "/usr/bin/chromium"))
CHROMEDRIVER = Path(os.environ.get("E2M2_CHROMEDRIVER", "/usr/bin/chromedriver"))
NO_BROWSER = "no chromium/chromedriver: apt-get install chromium chromium-driver"
ARTIFACTS = Path(os.environ.get("E2M2_TEST_ARTIFACTS") or REPO / "tests" / "artifacts")

RUN_TIMEOUT_S = 300  # Run All Cells of one notebook, on a busy 2-core machine
STDERR = "application/vnd.jupyter.stderr"
# a tiny run of the analytic task (as in tests/test_notebooks.py): a few seconds per method
TINY = dict(env="Analytic-2", seed=0, total_steps=300, start_steps=100, eval_every=150,
            n_eval_preferences=3, batch_size=32, buffer_size=300, hidden_sizes=(16, 16),
            critic_hidden_sizes=(16, 16), checkpoint_every=1000, log_every=50,
            reference_point=(0, 0), actor_lr=1e-3)
METHODS = ("e2m2", "moma-td3")
PROFILE = "smoke"


def in_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


def missing_browser() -> str | None:
    """Why no browser can run here (None: Chromium, its driver and selenium are present)."""
    missing = [str(p) for p in (CHROMIUM, CHROMEDRIVER) if not os.access(p, os.X_OK)]
    if missing:
        return f"{NO_BROWSER} (missing: {', '.join(missing)})"
    try:
        import selenium  # noqa: F401  (in the lock's dev set)
    except ImportError:
        return "selenium is not installed in .venv (make setup installs it from environment.lock)"
    return None


@pytest.fixture(scope="module")
def browser_available():
    reason = missing_browser()
    if reason is not None:
        if in_ci():
            pytest.fail(f"{reason}; CI must install the browser (.ci/run does)", pytrace=False)
        pytest.skip(reason)


# --- the runs and the notebooks -------------------------------------------------------------
@pytest.fixture(scope="module")
def results_dir(browser_available, tmp_path_factory) -> Path:
    """``<tmp>/results/Analytic-2/{e2m2,moma-td3}/seed0``, complete with policy.pt."""
    from e2m2.config import build_config
    from e2m2.learn.loop import train

    root = tmp_path_factory.mktemp("browser") / "results"
    for method in METHODS:
        train(build_config(PROFILE, method=method, results_dir=str(root), **TINY), progress=False)
    for method in METHODS:
        run = root / TINY["env"] / method / "seed0"
        assert (run / "run.json").is_file() and (run / "policy.pt").is_file(), run
    return root


def with_parameters(name: str, values: dict, expected: tuple[str, ...]):
    """The committed notebook ``name`` with its ``parameters`` cell set to ``values``."""
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    (cell,) = [c for c in nb.cells if "parameters" in c.metadata.get("tags", [])]
    names = tuple(node.targets[0].id for node in ast.parse(cell.source).body)
    assert names == expected == tuple(values), f"{name}: parameters {names}"
    cell.source = "\n".join(f"{k} = {v!r}" for k, v in values.items())
    return nb


def probe_notebook():
    """A warning (stderr, not an error), a cell that raises, and a cell Run All never reaches."""
    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {"name": "e2m2", "display_name": "Python (e2m2)",
                                 "language": "python"}
    nb.cells = [nbformat.v4.new_code_cell(source) for source in (
        "import warnings\nwarnings.warn('only a warning')",
        "raise ValueError('the probe fails here')",
        "print('never reached')")]
    return nb


@pytest.fixture(scope="module")
def notebooks_dir(results_dir) -> Path:
    folder = results_dir.parent / "notebooks"
    folder.mkdir()
    run_dir = results_dir / TINY["env"] / "e2m2" / "seed0"
    notebooks = {
        "02_preference_sweep.ipynb": with_parameters(
            "02_preference_sweep.ipynb",
            {"run_dir": str(run_dir), "n_preferences": 4, "episodes_per_preference": 1,
             "render_steps": 0, "recompute": False},
            notebook_support.SWEEP_PARAMETERS),
        "03_figures.ipynb": with_parameters(
            "03_figures.ipynb", {"results_dir": str(results_dir)},
            notebook_support.FIGURES_PARAMETERS),
        "probe_error.ipynb": probe_notebook(),
    }
    for name, nb in notebooks.items():
        nbformat.validate(nb)
        nbformat.write(nb, folder / name)
    return folder


# --- JupyterLab -----------------------------------------------------------------------------
class Lab:
    """A JupyterLab server on 127.0.0.1 and its REST API (token in the query string)."""

    def __init__(self, port: int, token: str, process: subprocess.Popen, log: Path):
        self.port, self.token, self.process, self.log = port, token, process, log

    def url(self, path: str, query: str = "") -> str:
        return f"http://127.0.0.1:{self.port}{path}?{query}token={self.token}"

    def api(self, path: str, method: str = "GET"):
        request = urllib.request.Request(self.url(path), method=method)
        with urllib.request.urlopen(request, timeout=10) as response:
            body = response.read()
        return json.loads(body) if body else None

    def log_tail(self, n: int = 3000) -> str:
        return self.log.read_text(errors="replace")[-n:] if self.log.exists() else ""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def lab(notebooks_dir) -> Lab:
    """``jupyter lab`` on the notebooks' folder, alone in its process group, stopped after."""
    with serve_lab(notebooks_dir, notebooks_dir.parent / "jupyter") as server:
        yield server


DEFAULTS_PREFIX = "_defaults_"
"""Copies of the committed notebooks, run with their defaults (``notebooks/`` itself, so that
their relative paths mean the repository's ``results/``; removed after)."""


@pytest.fixture(scope="module")
def defaults_lab(browser_available, tmp_path_factory) -> Lab:
    """``jupyter lab`` on the repository's ``notebooks/``, serving a copy of each notebook:
    Run All saves outputs into the copy, never into the committed notebook."""
    copies = []
    try:
        for source in sorted(NOTEBOOKS.glob("0*.ipynb")):
            copy = NOTEBOOKS / f"{DEFAULTS_PREFIX}{source.name}"
            shutil.copyfile(source, copy)
            copies.append(copy)
        with serve_lab(NOTEBOOKS, tmp_path_factory.mktemp("defaults") / "jupyter") as server:
            yield server
    finally:
        for copy in copies:
            copy.unlink(missing_ok=True)


@contextlib.contextmanager
def serve_lab(root_dir: Path, state: Path):
    """``jupyter lab`` on ``root_dir`` with its state under ``state``, alone in its process
    group, stopped after."""
    notebooks_dir = root_dir
    for sub in ("config", "data", "runtime", "settings", "workspaces", "ipython"):
        (state / sub).mkdir(parents=True, exist_ok=True)
    # no news toast, no update check (and no request leaving the machine)
    notification = state / "settings" / "@jupyterlab" / "apputils-extension"
    notification.mkdir(parents=True)
    (notification / "notification.jupyterlab-settings").write_text(
        json.dumps({"fetchNews": "false", "checkForUpdates": False}))
    # no autosave: the test's own save is the only write, and it reads the file only after
    # that save has its answer (jupyter_server writes in place; a read during a write answers
    # 400 "Unreadable Notebook", or moves the half-written file aside)
    docmanager = state / "settings" / "@jupyterlab" / "docmanager-extension"
    docmanager.mkdir(parents=True)
    (docmanager / "plugin.jupyterlab-settings").write_text(json.dumps({"autosave": False}))
    env = {k: v for k, v in os.environ.items() if not k.startswith(("MAKE", "MFLAGS"))}
    env.update(JUPYTER_CONFIG_DIR=str(state / "config"), JUPYTER_DATA_DIR=str(state / "data"),
               JUPYTER_RUNTIME_DIR=str(state / "runtime"), IPYTHONDIR=str(state / "ipython"),
               JUPYTERLAB_SETTINGS_DIR=str(state / "settings"),
               JUPYTERLAB_WORKSPACES_DIR=str(state / "workspaces"),
               PATH=f"{VENV_BIN}{os.pathsep}{env.get('PATH', '')}")
    port, token = free_port(), secrets.token_hex(24)
    log = state / "jupyterlab.log"
    with log.open("w") as out:
        process = subprocess.Popen(
            [str(VENV_BIN / "jupyter"), "lab", "--no-browser", "--ServerApp.ip=127.0.0.1",
             f"--ServerApp.port={port}", "--ServerApp.port_retries=0",
             f"--IdentityProvider.token={token}", f"--ServerApp.root_dir={notebooks_dir}",
             "--ServerApp.open_browser=False", "--allow-root"],
            cwd=notebooks_dir, env=env, stdout=out, stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL, start_new_session=True)
    server = Lab(port, token, process, log)
    try:
        deadline = time.monotonic() + 120
        while True:
            if process.poll() is not None:
                pytest.fail(f"jupyter lab exited ({process.returncode}):\n{server.log_tail()}")
            try:
                server.api("/api/status")
                break
            except (urllib.error.URLError, OSError):
                if time.monotonic() > deadline:
                    pytest.fail(f"jupyter lab did not answer in 120 s:\n{server.log_tail()}")
                time.sleep(0.5)
        specs = server.api("/api/kernelspecs")["kernelspecs"]
        assert "e2m2" in specs, f"no `e2m2` kernel in {sorted(specs)}: run make setup"
        argv = specs["e2m2"]["spec"]["argv"]
        assert Path(argv[0]) == VENV_BIN / "python", f"the e2m2 kernel runs {argv[0]}"
        yield server
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGTERM)  # the server and its kernels
            try:
                process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                process.wait(timeout=30)
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(log, ARTIFACTS / "jupyterlab.log")


# --- the browser ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def driver(lab):
    with chromium() as browser:
        yield browser


@pytest.fixture(scope="module")
def defaults_driver(defaults_lab):
    """A browser of its own for the notebooks run with their defaults (no state shared with
    the other lab's pages)."""
    with chromium() as browser:
        yield browser


@contextlib.contextmanager
def chromium():
    """Headless Chromium through chromedriver, quit after."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    for argument in ("--headless=new", "--no-sandbox", "--disable-gpu",
                     "--disable-dev-shm-usage", "--window-size=1400,1000"):
        options.add_argument(argument)
    browser = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=options)
    try:
        yield browser
    finally:
        browser.quit()


def wait_for(what: str, condition, timeout: float, lab: Lab | None = None, poll: float = 0.5):
    """``condition()`` once truthy (its value), else a failure naming ``what``."""
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            tail = f"\nJupyterLab's log:\n{lab.log_tail()}" if lab else ""
            pytest.fail(f"timed out after {timeout:.0f} s waiting for {what}{tail}")
        time.sleep(poll)


# Whether the open notebook's tab shows unsaved changes (null: no tab). JupyterLab clears the
# mark when the server has answered the save, that is, when the file is written whole.
TAB_DIRTY_JS = """
const tab = document.querySelector('#jp-main-dock-panel .lm-TabBar-tab.lm-mod-current');
return tab === null ? null : tab.classList.contains('jp-mod-dirty');
"""

# What the open notebook shows: one call, so that a poll sees one consistent state.
NOTEBOOK_STATE_JS = """
const panel = document.querySelector('.jp-NotebookPanel:not(.lm-mod-hidden)');
if (!panel) { return null; }
const cells = [...panel.querySelectorAll('.jp-Notebook .jp-Cell.jp-CodeCell')];
return {
  kernel: (panel.querySelector('.jp-KernelName') || {}).textContent || '',
  cells: cells.map(cell => ({
    prompt: (cell.querySelector('.jp-InputArea-prompt') || {}).textContent || '',
    stderr: [...cell.querySelectorAll(
        '.jp-OutputArea-output[data-mime-type="STDERR_MIME"], '
        + '.jp-OutputArea-output[data-mime-type="application/vnd.jupyter.error"]')]
        .map(e => e.textContent),
    images: [...cell.querySelectorAll('.jp-OutputArea-output img')]
        .map(i => [i.complete, i.naturalWidth, i.naturalHeight]),
  })),
};
""".replace("STDERR_MIME", STDERR)


def is_traceback(text: str) -> bool:
    """An error output as JupyterLab 4 shows it (IPython's traceback), not a warning."""
    return "Traceback (most recent call last)" in text or text.lstrip().startswith("-" * 20)


def executed(prompt: str) -> bool:
    return prompt.strip().strip("[]:").isdigit()


def click_menu(driver, menu: str, command: str):
    """Menu bar ``menu``, then its item that runs ``command``: what a reader clicks."""
    from selenium.webdriver.common.by import By

    (item,) = [e for e in driver.find_elements(By.CSS_SELECTOR, ".lm-MenuBar-item")
               if e.text.strip() == menu]
    item.click()
    entry = wait_for(f"{command} in the {menu} menu", lambda: [
        e for e in driver.find_elements(
            By.CSS_SELECTOR, f'.lm-Menu .lm-Menu-item[data-command="{command}"]')
        if e.is_displayed()], 10)
    entry[0].click()


def run_in_lab(driver, lab: Lab, name: str) -> dict:
    """Open ``name`` in JupyterLab, check its kernel, Run All Cells from the menu and wait
    until nothing runs; returns the final :data:`NOTEBOOK_STATE_JS` and the saved notebook."""
    driver.get(lab.url(f"/lab/tree/{name}", "reset&"))  # reset: only this notebook is open
    state = lambda: driver.execute_script(NOTEBOOK_STATE_JS)  # noqa: E731
    wait_for(f"{name} to open", lambda: (s := state()) and s["cells"], 120, lab)

    def session():
        sessions = [s for s in lab.api("/api/sessions") if s["path"] == name]
        return sessions[0] if sessions and sessions[0]["kernel"] else None

    started = wait_for(f"a kernel for {name}", session, 120, lab)
    assert started["kernel"]["name"] == "e2m2", started
    wait_for(f"{name}'s kernel to be idle in the UI", lambda: "e2m2" in state()["kernel"]
             and driver.execute_script(
                 "const s = document.querySelector('.jp-NotebookPanel:not(.lm-mod-hidden) "
                 ".jp-Notebook-ExecutionIndicator'); return s && s.dataset.status;") == "idle",
             120, lab)
    assert state()["kernel"].strip() == "Python (e2m2)"
    assert all(not executed(c["prompt"]) for c in state()["cells"])  # nothing ran before

    click_menu(driver, "Run", "runmenu:run-all")

    def finished():
        cells = state()["cells"]
        if any("*" in c["prompt"] for c in cells):
            return None
        failed = any(is_traceback(t) for c in cells for t in c["stderr"])
        return cells if failed or all(executed(c["prompt"]) for c in cells) else None

    cells = wait_for(f"Run All Cells of {name}", finished, RUN_TIMEOUT_S, lab)
    kernel = lab.api(f"/api/kernels/{started['kernel']['id']}")
    wait_for(f"{name}'s kernel to be idle", lambda: lab.api(
        f"/api/kernels/{kernel['id']}")["execution_state"] == "idle", 60, lab)

    # the figures: each scrolled into view and loaded
    images = driver.find_elements("css selector", ".jp-NotebookPanel:not(.lm-mod-hidden) "
                                                  ".jp-OutputArea-output img")
    for image in images:
        driver.execute_script("arguments[0].scrollIntoView({block: 'center'});", image)
        wait_for(f"a figure of {name} to load", lambda image=image: driver.execute_script(
            "return arguments[0].complete;", image), 30, lab)
    cells = state()["cells"]

    # The server writes the file in place, so a read during the save can see half of it
    # (HTTP 400 "Unreadable Notebook"): read it once JupyterLab has the save's answer, which
    # is when the mark of unsaved changes (there after Run All, autosave off) goes.
    wait_for(f"{name}'s tab to mark its new outputs unsaved", lambda: driver.execute_script(
        TAB_DIRTY_JS) is True, 30, lab)
    click_menu(driver, "File", "docmanager:save")  # what JupyterLab holds, as a reader saves it
    wait_for(f"JupyterLab to finish saving {name}", lambda: driver.execute_script(
        TAB_DIRTY_JS) is False, 60, lab)
    saved = wait_for(f"{name} to be saved with its outputs", lambda: (
        nb := lab.api(f"/api/contents/{name}")["content"]) and any(
            c.get("outputs") for c in nb["cells"]) and nb, 60, lab)

    stem = Path(name).stem
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    if images:
        driver.execute_script(  # the first figure with the code that drew it
            "arguments[0].closest('.jp-Cell').scrollIntoView({block: 'start'});", images[0])
        time.sleep(0.5)
    driver.save_screenshot(str(ARTIFACTS / f"{stem}.png"))
    for index, image in enumerate(images, 1):
        driver.execute_script("arguments[0].scrollIntoView({block: 'center'});", image)
        image.screenshot(str(ARTIFACTS / f"{stem}_figure{index}.png"))
    lab.api(f"/api/sessions/{started['id']}", method="DELETE")  # its kernel stops
    return {"cells": cells, "saved": saved}


def errors_shown(cells: list[dict]) -> list[tuple[int, str]]:
    """(code cell number, start of the traceback) of every error the page shows."""
    return [(i, text[:2000]) for i, c in enumerate(cells, 1) for text in c["stderr"]
            if is_traceback(text)]


def errors_saved(nb: dict) -> list[tuple[int, str]]:
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    return [(i, f"{o['ename']}: {o['evalue']}") for i, c in enumerate(code, 1)
            for o in c.get("outputs", []) if o["output_type"] == "error"]


# --- the tests ------------------------------------------------------------------------------
def test_the_error_check_sees_an_error(driver, lab):
    """The probe: the raising cell is seen, in the page and in the saved outputs, and the
    warning before it is not an error; Run All stops there."""
    result = run_in_lab(driver, lab, "probe_error.ipynb")
    cells = result["cells"]
    shown = errors_shown(cells)
    assert [i for i, _ in shown] == [2] and "ValueError" in shown[0][1], shown
    assert "only a warning" in cells[0]["stderr"][0] and not is_traceback(cells[0]["stderr"][0])
    assert errors_saved(result["saved"]) == [(2, "ValueError: the probe fails here")]
    assert [executed(c["prompt"]) for c in cells] == [True, True, False]


@pytest.mark.parametrize("name, figures", [("02_preference_sweep.ipynb", 1),
                                           ("03_figures.ipynb", 2)])
def test_notebook_runs_in_jupyterlab_without_errors_and_draws_its_figures(
        driver, lab, name, figures):
    result = run_in_lab(driver, lab, name)
    cells = result["cells"]
    assert not errors_shown(cells), f"{name} shows an error: {errors_shown(cells)}"
    assert not errors_saved(result["saved"]), errors_saved(result["saved"])
    prompts = [c["prompt"] for c in cells]
    assert all(executed(p) for p in prompts), f"{name}: not every cell ran: {prompts}"
    rendered = [size for c in cells for done, *size in c["images"] if done and size[0] > 0]
    assert len(rendered) >= figures, f"{name}: figures rendered {rendered} of {figures}"
    assert all(w >= 200 and h >= 100 for w, h in rendered), rendered
    assert (ARTIFACTS / f"{Path(name).stem}.png").stat().st_size > 10_000


def _results_status() -> str:
    return subprocess.run(["git", "status", "--porcelain", "results/"], cwd=REPO,
                          capture_output=True, text=True, check=True).stdout


@pytest.mark.parametrize("name", sorted(p.name for p in NOTEBOOKS.glob("0*.ipynb")))
def test_every_notebook_with_its_defaults_runs_in_jupyterlab_and_leaves_results_as_they_were(
        defaults_driver, defaults_lab, name):
    """A reader opens each notebook and runs all its cells as it is: no error, and every
    committed file under results/ stays as it was (in CI's clean clone: git status empty)."""
    before = _results_status()
    if in_ci():
        assert before == "", before
    result = run_in_lab(defaults_driver, defaults_lab, f"{DEFAULTS_PREFIX}{name}")
    cells = result["cells"]
    assert not errors_shown(cells), f"{name} shows an error: {errors_shown(cells)}"
    assert all(executed(c["prompt"]) for c in cells), f"{name}: not every cell ran"
    assert _results_status() == before, (name, _results_status())
