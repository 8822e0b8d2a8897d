"""Packaging: `pip install .` alone gives a working `e2m2`, and environment.lock is complete.

(a) builds a clean venv and installs a copy of the package, non-editable, with its declared
dependencies resolved by pip as it is configured (local wheels and/or PyPI: needs the network
where the wheels are not on disk; a minute or two). (b) checks that the project venv (the one
running the tests, built from environment.lock by `make setup`) is consistent and that the lock
pins every declared dependency inside its declared range.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
LOCK = REPO / "environment.lock"
PYPROJECT = REPO / "pyproject.toml"
# extras installed by `make setup` (through the lock), whose packages the lock must pin too
LOCKED_EXTRAS = ("notebooks", "cluster", "tensorboard", "dev")


def _lock() -> dict[str, Version]:
    pins: dict[str, Version] = {}
    for raw in LOCK.read_text().splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        name, sep, version = line.partition("==")
        assert sep and version and not any(c in version for c in "<>=!~,; "), (
            f"environment.lock: {raw!r} is not an exact pin")
        pins[canonicalize_name(name)] = Version(version)
    return pins


def _project() -> dict:
    return tomllib.loads(PYPROJECT.read_text())["project"]


def _clean_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME",
                                                            "VIRTUAL_ENV")}
    env["PYTHONNOUSERSITE"] = "1"
    return env


def _run(cmd: list[str], cwd: Path, timeout: float) -> subprocess.CompletedProcess:
    done = subprocess.run([str(c) for c in cmd], cwd=cwd, env=_clean_env(), capture_output=True,
                          text=True, timeout=timeout)
    assert done.returncode == 0, (
        f"{' '.join(map(str, cmd))} exited {done.returncode}\n"
        f"--- stdout\n{done.stdout[-4000:]}\n--- stderr\n{done.stderr[-4000:]}")
    return done


def test_pip_install_gives_a_working_package(tmp_path: Path) -> None:
    # a copy of what the wheel is built from: an in-tree build would leave build/ in the checkout
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(REPO / name, src / name)
    shutil.copytree(REPO / "e2m2", src / "e2m2",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    # torch at the lock's version: here the CPU wheel on disk. Unpinned, pip takes the newest
    # torch in range, which on PyPI for Linux x86-64 is the CUDA build (GBs of nvidia-* wheels).
    constraints = tmp_path / "constraints.txt"
    constraints.write_text(f"torch=={_lock()['torch']}\n")

    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", venv], tmp_path, 120)
    py = venv / "bin" / "python"
    _run([py, "-m", "pip", "install", "--quiet", "-c", constraints, src], tmp_path, 420)

    work = tmp_path / "work"  # not the checkout, so that the installed copy is the one imported
    work.mkdir()
    where = _run([py, "-c", "import e2m2; print(e2m2.__file__)"], work, 60).stdout.strip()
    assert Path(where).resolve().is_relative_to(venv.resolve()), where
    info = _run([py, "-m", "e2m2", "info"], work, 120).stdout
    assert "scenarios:" in info and "Ant-2x4" in info, info
    _run([venv / "bin" / "e2m2", "info"], work, 120)  # the console script
    # a few hundred steps exercise mujoco, gymnasium-robotics, pettingzoo, torch and moocore
    trained = _run([py, "-m", "e2m2", "train", "--profile", "smoke", "--results-dir", work / "res",
                    "--total-steps", "200", "--start-steps", "100", "--eval-every", "200",
                    "--n-eval-preferences", "2", "--episodes-per-preference", "1",
                    "--torch-threads", "1", "--no-progress"], work, 300)
    assert "trained:" in trained.stdout, trained.stdout
    _run([py, "-c", "import e2m2.analysis.plots"], work, 120)  # matplotlib
    _run([py, "-m", "pip", "check"], work, 120)


def test_lock_is_complete_and_consistent() -> None:
    # the project venv, built from environment.lock, has no broken requirements
    _run([sys.executable, "-m", "pip", "check"], REPO, 120)

    pins = _lock()
    project = _project()
    requirements = [("dependencies", r) for r in project["dependencies"]]
    extras = project.get("optional-dependencies", {})
    for extra in LOCKED_EXTRAS:
        requirements += [(f"[{extra}]", r) for r in extras.get(extra, [])]
    assert project["dependencies"], "pyproject.toml declares no runtime dependencies"

    problems = []
    for where, text in requirements:
        req = Requirement(text)
        name = canonicalize_name(req.name)
        if name == canonicalize_name(project["name"]):
            continue  # e2m2[notebooks] inside [dev]
        if req.marker is not None and not req.marker.evaluate({"extra": ""}):
            continue
        if name not in pins:
            problems.append(f"{where}: {text} is not pinned in environment.lock")
        elif not req.specifier.contains(pins[name], prereleases=True):
            problems.append(f"{where}: {text}, but environment.lock pins {name}=={pins[name]}")
    assert not problems, "\n".join(problems)
