"""The package layout: the pure modules and the analysis never load the training stack, and the
names of a run's files live in e2m2/runs/schema.py only (everything else goes through
RunDir)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "e2m2"
LIGHT_MODULES = (
    "e2m2.analysis.stats", "e2m2.analysis.report", "e2m2.analysis.plots",
    "e2m2.analysis.style", "e2m2.runs", "e2m2.io", "e2m2.methods", "e2m2.config",
    "e2m2.metrics", "e2m2.preferences", "e2m2.analysis.routing",
)
"""Modules that must import without torch, mujoco or gymnasium (``e2m2.runs`` imports every
module of its package)."""
HEAVY = ("torch", "mujoco", "gymnasium")
DOWNSTREAM = ("e2m2.envs", "e2m2.eval", "e2m2.learn", "e2m2.launch", "e2m2.bench")
"""Subpackages that the pure modules and the analysis never import (the import rule)."""
RUN_FILE_NAMES = ("metrics.csv", "evaluations.csv", "sweep.csv", "policy.pt", "run.json",
                  "config.json", "train_log.csv", "episodes.csv")
"""File names of a run folder that only :data:`RUN_FILE_NAMES_OWNER` may spell out."""
RUN_FILE_NAMES_OWNER = "runs/schema.py"
"""The module (a path below e2m2/) that defines the names of a run's files."""


def assert_import_loads_none_of(module: str, exact: tuple[str, ...],
                                prefixes: tuple[str, ...]) -> None:
    """Import ``module`` in a fresh interpreter: none of the modules ``exact`` nor any module
    whose name starts with one of ``prefixes`` may be loaded."""
    code = (f"import sys\nimport {module}\n"
            f"heavy = sorted(m for m in {exact!r} if m in sys.modules)\n"
            "assert not heavy, heavy\n"
            f"later = sorted(m for m in sys.modules if m.startswith({prefixes!r}))\n"
            "assert not later, later\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, check=False)
    assert done.returncode == 0, done.stderr[-2000:]


@pytest.mark.parametrize("module", LIGHT_MODULES)
def test_module_loads_no_training_stack(module):
    assert_import_loads_none_of(module, HEAVY, DOWNSTREAM)


def test_a_config_reads_the_scenario_registry_and_nothing_else_downstream():
    """The one import against the flow: a config checks its env name (and takes a scenario's
    own reference point) from ``e2m2.envs.registry``, a table of the standard library alone,
    imported inside the check; no other module of ``envs`` and nothing heavy is loaded."""
    code = ("import sys\nfrom e2m2.config import build_config\n"
            "build_config('paper', method='e2m2', seed=0)\n"
            "build_config('suite', method='moma-td3', seed=1, env='HalfCheetah-2x3-FwdBwd')\n"
            f"heavy = sorted(m for m in {HEAVY!r} if m in sys.modules)\n"
            f"later = sorted(m for m in sys.modules if m.startswith({DOWNSTREAM!r}))\n"
            "assert not heavy, heavy\n"
            "assert later == ['e2m2.envs', 'e2m2.envs.registry'], later\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, check=False)
    assert done.returncode == 0, done.stderr[-2000:]


@pytest.mark.parametrize("module", ["e2m2.eval.rollout", "e2m2.eval.sweep"])
def test_rollouts_sit_upstream_of_learn(module):
    # the training loop evaluates through these: importing learn from them would be a cycle
    assert_import_loads_none_of(module, ("torch",), ("e2m2.learn", "e2m2.analysis",
                                                     "e2m2.launch", "e2m2.bench"))


def _quoted_outside(owner: str, names, allowed=frozenset()) -> list[str]:
    """Every quoted ``name`` in the package's modules other than ``owner`` (a path below
    e2m2/: ``methods.py``, ``runs/schema.py``), except the (module, name) pairs in
    ``allowed``: a literal that should be read from ``owner``."""
    offenders = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if path == PACKAGE / owner:
            continue
        text = path.read_text(encoding="utf-8")
        offenders += [f"{path.relative_to(PACKAGE.parent)}: {quote}{name}{quote}"
                      for name in names for quote in ('"', "'")
                      if f"{quote}{name}{quote}" in text
                      and (str(path.relative_to(PACKAGE)), name) not in allowed]
    return offenders


def test_method_names_live_in_the_registry_only():
    from e2m2.methods import METHODS, multi_head_method

    allowed = {("io.py", "e2m2")}  # the package's own name (its version in the provenance)
    offenders = _quoted_outside("methods.py", METHODS, allowed)
    assert not offenders, offenders
    assert [multi_head_method(b) for b in ("td3", "ddpg")] == ["moma-td3", "moma-ddpg"]
    with pytest.raises(ValueError, match="no multi-head method"):
        multi_head_method("sac")


def test_run_file_names_live_in_runs_only():
    text = (PACKAGE / RUN_FILE_NAMES_OWNER).read_text(encoding="utf-8")
    unspelt = [name for name in RUN_FILE_NAMES if f'"{name}"' not in text]
    assert not unspelt, f"{RUN_FILE_NAMES_OWNER} does not define {unspelt}"
    offenders = _quoted_outside(RUN_FILE_NAMES_OWNER, RUN_FILE_NAMES)
    assert not offenders, "use e2m2.runs.RunDir instead of:\n" + "\n".join(offenders)


# --- the import graph ------------------------------------------------------------------------
def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> tuple[dict[str, set[str]], dict[str, set[str]]]:
    """Every module of the package -> the package modules it imports, and -> the top-level
    names of the other packages it imports: every ``import`` and ``from ... import`` in the
    file, inside functions too, relative ones resolved (``from e2m2.x import y`` is an edge to
    the module ``e2m2.x.y`` when there is one, else to ``e2m2.x``)."""
    files = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}
    graph: dict[str, set[str]] = {}
    outside: dict[str, set[str]] = {}
    for name, path in files.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        graph[name], outside[name] = set(), set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = package.split(".")[:len(package.split(".")) - (node.level - 1)]
                    base = ".".join([*anchor, *([base] if base else [])])
                targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in files else base
                           for alias in node.names]
            else:
                continue
            for target in targets:
                if target.split(".")[0] != "e2m2":
                    outside[name].add(target.split(".")[0])
                    continue
                while target not in files:
                    target = target.rpartition(".")[0]
                if target != name:
                    graph[name].add(target)
    return graph, outside


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(module: str) -> None:
        index[module] = low[module] = len(index)
        stack.append(module)
        for target in sorted(graph[module]):
            if target not in index:
                visit(target)
                low[module] = min(low[module], low[target])
            elif target in stack:
                low[module] = min(low[module], index[target])
        if low[module] == index[module]:
            component = []
            while not component or component[-1] != module:
                component.append(stack.pop())
            if len(component) > 1:
                found.append(sorted(component))

    for module in sorted(graph):
        if module not in index:
            visit(module)
    return found


def test_the_cycle_finder_finds_a_cycle():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}
    assert import_cycles(graph) == [["a", "b", "c"]]
    assert import_cycles({"a": {"b"}, "b": set()}) == []


def test_the_package_has_no_import_cycle():
    graph, _ = import_graph()
    # the graph sees imports inside functions and relative ones
    assert "e2m2.learn.loop" in graph["e2m2.launch.cli"]  # inside cmd_train
    assert "e2m2.runs" in graph["e2m2.learn.loop"]
    assert "e2m2.envs.registry" in graph["e2m2.envs"]
    assert {"e2m2.launch.errors", "e2m2.launch.plan", "e2m2.launch.cluster"} <= graph[
        "e2m2.launch.cli"]
    assert import_cycles(graph) == []


def test_nothing_under_analysis_imports_torch_or_mujoco():
    graph, outside = import_graph()
    analysis = sorted(m for m in graph if m.startswith("e2m2.analysis"))
    assert "e2m2.analysis.report" in analysis and "matplotlib" in outside["e2m2.analysis.plots"]
    assert {m: sorted(outside[m] & {"torch", "mujoco"}) for m in analysis
            if outside[m] & {"torch", "mujoco"}} == {}


def test_eval_works_on_policy_callables_and_imports_nothing_from_learn():
    # a run folder's entry points (load policy.pt, then sweep, shift, render) live downstream,
    # in e2m2.learn.policy; eval itself rolls out any policy(obs, w)
    graph, _ = import_graph()
    assert "e2m2.eval.rollout" in graph["e2m2.learn.policy"]  # the graph sees these edges
    offenders = {module: sorted(t for t in targets if t.startswith("e2m2.learn"))
                 for module, targets in graph.items()
                 if module.startswith("e2m2.eval") and any(t.startswith("e2m2.learn")
                                                           for t in targets)}
    assert offenders == {}
