"""Figures from a small results folder with known numbers: what is drawn is what is in the files,
the written files are real PNG/PDF images, the styles are consistent, and figures never import
torch."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import matplotlib.colors as mcolors
import numpy as np
import pandas as pd
import pytest

from e2m2 import runs
from e2m2.analysis import plots, style
from e2m2.analysis.plots import (
    figure1_hypervolume,
    figure2_pareto_fronts,
    plot_sweep,
    plot_training_curves,
)
from e2m2.analysis.report import make_figures
from e2m2.analysis.stats import SUMMARY_COLUMNS
from e2m2.config import ConfigError
from e2m2.methods import METHOD_SPECS, OKABE_ITO, method_style

PROFILE = "smoke"
ENV = "Ant-2x4"
STEPS = (0, 100, 200)
REFERENCE_POINT = (0.0, -3000.0)
# hypervolume[method][seed] at STEPS
HYPERVOLUMES = {
    "e2m2": {0: (1.0, 4.0, 9.0), 1: (3.0, 6.0, 11.0)},
    "moma-td3": {0: (1.0, 2.0, 5.0), 1: (1.0, 4.0, 7.0)},
}
# the returns of seed 0's sweeps at every step (3 preferences): row 1 of moma-td3 is dominated
# by row 2, and e2m2 repeats a point (marked once)
RETURNS = {
    "e2m2": [[100.0, -200.0], [300.0, -400.0], [300.0, -400.0]],
    "moma-td3": [[50.0, -100.0], [80.0, -900.0], [90.0, -800.0]],
}
PREFERENCES = [[0.01, 0.99], [0.5, 0.5], [0.99, 0.01]]


def _write_run(root: Path, method: str, seed: int, complete: bool = True,
               reference_point=REFERENCE_POINT, profile: str = PROFILE) -> Path:
    run_dir = root / PROFILE / ENV / method / f"seed{seed}"
    runs.write_config(run_dir, {"env": ENV, "seed": seed, "profile": profile,
                                   "reference_point": list(reference_point),
                                   "algorithm": {"method": method}})
    hypervolumes = HYPERVOLUMES.get(method, HYPERVOLUMES["e2m2"])[seed]
    for step, hv in zip(STEPS, hypervolumes, strict=True):
        returns = np.asarray(RETURNS.get(method, RETURNS["e2m2"])) + seed  # seeds: shifted
        frame = runs.evaluation_frame(
            env=ENV, method=method, seed=seed, step=step, objectives=("speed", "efficiency"),
            preferences=PREFERENCES, returns=returns, episode_lengths=[1000, 1000, 1000],
            terminated=[0.0, 0.0, 0.0])
        row = dict(env=ENV, method=method, seed=seed, step=step, hypervolume=hv, eum=-1.0,
                   cardinality=2, sparsity=0.5, wall_time_s=1.0)
        runs.append_evaluation(run_dir, row, frame)
    if complete:
        runs.write_run_json(run_dir, {"env": ENV, "method": method, "seed": seed})
    return run_dir


@pytest.fixture(scope="module")
def results_root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("results")
    for method in HYPERVOLUMES:
        for seed in (0, 1):
            _write_run(root, method, seed)
    return root


@pytest.fixture(scope="module")
def loaded(results_root):
    return runs.load_results(results_root / PROFILE, complete_only=True)


def _hex(colour) -> str:
    return mcolors.to_hex(colour).lower()


# --- styles ----------------------------------------------------------------------------------
def test_method_styles_are_distinct_okabe_ito_colours():
    colours = [spec.colour for spec in METHOD_SPECS.values()]
    assert len(set(colours)) == len(colours)
    assert set(colours) <= set(OKABE_ITO.values())
    assert method_style("e2m2").label == "E2M2"
    assert method_style("moma-td3").label == "MOMA-AC (TD3, parameter-matched)"
    assert {"e2m2", "moma-td3", "e2m2-ddpg", "moma-ddpg", "ind-mo-td3"} <= set(METHOD_SPECS)
    assert method_style("new-method").label == "new-method"  # drawn, never an error
    # one home for the method styles and the palette: e2m2.methods
    for module in (plots, style):
        assert not hasattr(module, "METHOD_STYLE") and not hasattr(module, "MethodStyle")
    assert style.OKABE_ITO is OKABE_ITO and set(style.EXPERT_COLOURS) <= set(OKABE_ITO.values())


def test_step_and_point_formatting():
    assert [style.format_steps(x) for x in (0, 500, 50_000, 1_500_000, 2_000_000)] == [
        "0", "500", "50k", "1.5M", "2M"]
    assert style.format_point((0.0, -3000.0)) == "[0, -3000]"


# --- Figure 1 --------------------------------------------------------------------------------
def test_figure1_plots_mean_and_sem_across_seeds(loaded):
    metrics, _ = loaded
    fig, plotted = figure1_hypervolume(metrics, REFERENCE_POINT)
    assert list(plotted["method"].unique()) == ["e2m2", "moma-td3"]  # legend order
    for method, seeds in HYPERVOLUMES.items():
        rows = plotted[plotted["method"] == method]
        values = np.array([seeds[0], seeds[1]])
        np.testing.assert_allclose(rows["mean"], values.mean(axis=0))
        np.testing.assert_allclose(rows["sem"], values.std(axis=0, ddof=1) / math.sqrt(2))
        np.testing.assert_allclose(rows["lower"], rows["mean"] - rows["sem"])
        assert rows["step"].tolist() == list(STEPS)
        assert set(rows["n_seeds"]) == {2}
        assert set(rows["label"]) == {method_style(method).label}
    ax = fig.axes[0]
    lines = {line.get_label(): line for line in ax.get_lines()}
    e2m2_line = lines["E2M2"]
    np.testing.assert_allclose(e2m2_line.get_ydata(), [2.0, 5.0, 10.0])
    assert _hex(e2m2_line.get_color()) == method_style("e2m2").colour.lower()
    assert _hex(lines["MOMA-AC (TD3, parameter-matched)"].get_color()) == \
        method_style("moma-td3").colour.lower()
    assert len(ax.collections) == 2  # one SEM band per method
    assert "[0, -3000]" in ax.get_title() and "2 seeds" in ax.get_title()
    assert ax.get_xlabel() == "Environment steps" and ax.get_ylabel() == "Hypervolume"
    assert [t.get_text() for t in fig.legends[0].get_texts()] == [
        "E2M2", "MOMA-AC (TD3, parameter-matched)"]
    width, _ = fig.get_size_inches()
    assert width == pytest.approx(style.COLUMN_WIDTH_IN)


def test_figure1_single_seed_has_no_band(loaded):
    metrics, _ = loaded
    fig, plotted = figure1_hypervolume(metrics[metrics["seed"] == 0], REFERENCE_POINT, env=ENV)
    assert plotted["sem"].isna().all()
    assert len(fig.axes[0].collections) == 0
    assert "1 seed" in fig.axes[0].get_title()


def test_figure1_rejects_a_seed_missing_steps(loaded):
    metrics, _ = loaded
    short = metrics[~((metrics["seed"] == 1) & (metrics["step"] == 200))]
    with pytest.raises(ValueError, match="lacks step"):
        figure1_hypervolume(short, REFERENCE_POINT)
    with pytest.raises(ValueError, match="env='Nope' is not in"):
        figure1_hypervolume(metrics, REFERENCE_POINT, env="Nope")


# --- Figure 2 --------------------------------------------------------------------------------
def test_figure2_marks_and_connects_the_non_dominated_points(loaded):
    _, evaluations = loaded
    fig, plotted = figure2_pareto_fronts(evaluations, seed=0, reference_point=REFERENCE_POINT)
    assert set(plotted["step"]) == {200}  # the final step shared by both methods
    assert set(plotted["seed"]) == {0}
    moma = plotted[plotted["method"] == "moma-td3"].set_index("pref_index")
    assert moma["non_dominated"].to_dict() == {0: True, 1: False, 2: True}
    e2m2 = plotted[plotted["method"] == "e2m2"].set_index("pref_index")
    assert e2m2["non_dominated"].sum() == 2  # the repeated point counts once
    ax = fig.axes[0]
    fronts = {line.get_label(): line for line in ax.get_lines()}
    moma_line = fronts["MOMA-AC (TD3, parameter-matched), 2 of 3 on front"]
    np.testing.assert_allclose(moma_line.get_xdata(), [50.0, 90.0])  # sorted by speed
    np.testing.assert_allclose(moma_line.get_ydata(), [-100.0, -800.0])
    # every point drawn faint: one scatter per method (+ the reference point)
    faint = [c for c in ax.collections if c.get_alpha() is not None and c.get_alpha() < 0.5]
    assert sorted(len(c.get_offsets()) for c in faint) == [3, 3]
    assert "seed 0" in ax.get_title()
    assert ax.get_xlabel().startswith("Speed return")
    assert ax.get_ylabel().startswith("Efficiency return")


def test_figure2_step_choice(loaded):
    _, evaluations = loaded
    _, plotted = figure2_pareto_fronts(evaluations, seed=1, step=100)
    assert set(plotted["step"]) == {100} and set(plotted["seed"]) == {1}
    with pytest.raises(ValueError, match="no evaluation at step 150"):
        figure2_pareto_fronts(evaluations, seed=0, step=150)
    with pytest.raises(ValueError, match="seed=7 is not in"):
        figure2_pareto_fronts(evaluations, seed=7)


# --- one run ---------------------------------------------------------------------------------
def _long_train_log() -> pd.DataFrame:
    """A train_log.csv in long form: losses (actor only on the second interval), the router
    entropy of 2 agents and the utilisation of their 4 experts."""
    rows = [(100, "critic_loss", None, None, 2.0), (200, "critic_loss", None, None, 1.0),
            (100, "q_scalarised", None, None, 0.1), (200, "q_scalarised", None, None, 0.2),
            (100, "critic_grad_norm", None, None, 3.0), (200, "actor_loss", None, None, -0.5),
            (200, "router_entropy", 1, None, 1.2), (200, "router_entropy", 0, None, 1.3)]
    rows += [(200, "expert_utilisation", i, m, 0.25) for i in range(2) for m in range(4)]
    return pd.DataFrame(rows, columns=list(runs.TRAIN_LOG_COLUMNS))


def test_training_curves_plot_every_logged_series(loaded, tmp_path):
    metrics, _ = loaded
    run = metrics[(metrics["method"] == "e2m2") & (metrics["seed"] == 0)]
    # through the file, as the notebook reads it (agent / expert come back as floats, NaN)
    run_dir = runs.RunDir(tmp_path)
    run_dir.write_train_log(_long_train_log().to_dict("records"))
    train_log = run_dir.read_train_log()
    assert list(train_log.columns) == list(runs.TRAIN_LOG_COLUMNS)
    fig, plotted = plot_training_curves(run, train_log)
    panels = plotted.groupby("panel")["value"].apply(list).to_dict()
    assert panels["hypervolume"] == [1.0, 4.0, 9.0]
    assert panels["critic_loss"] == [2.0, 1.0]
    assert panels["actor_loss"] == [-0.5]  # logged on the second interval only
    assert set(plotted["panel"]) == {"hypervolume", "critic_loss", "actor_loss", "q_scalarised",
                                     "router_entropy", "expert_utilisation"}
    entropy = plotted[plotted["panel"] == "router_entropy"]
    assert entropy["agent"].tolist() == [0, 1] and entropy["value"].tolist() == [1.3, 1.2]
    assert entropy["series"].tolist() == ["agent 0", "agent 1"]
    usage = plotted[(plotted["panel"] == "expert_utilisation") & (plotted["agent"] == 1)]
    assert usage["expert"].tolist() == [0, 1, 2, 3]
    assert usage["series"].tolist() == [f"expert {m}" for m in range(4)]
    visible = [ax for ax in fig.axes if ax.get_visible()]
    titles = [ax.get_title() for ax in visible]
    assert titles == ["Evaluation hypervolume", "Critic loss", "Actor loss", "Scalarised Q",
                      "Router entropy", "Expert utilisation, agent 0",
                      "Expert utilisation, agent 1"]
    entropy_ax = visible[titles.index("Router entropy")]
    assert [t.get_text() for t in entropy_ax.get_legend().get_texts()] == [
        "agent 0", "agent 1", "uniform (log 4)"]

    moma = metrics[(metrics["method"] == "moma-td3") & (metrics["seed"] == 0)]
    critic_only = train_log[train_log["name"] == "critic_loss"]
    _, plotted = plot_training_curves(moma, critic_only)
    assert set(plotted["panel"]) == {"hypervolume", "critic_loss"}
    _, plotted = plot_training_curves(moma, None)  # before the first update
    assert set(plotted["panel"]) == {"hypervolume"}


def test_training_curves_reject_the_old_wide_log(loaded):
    metrics, _ = loaded
    wide = pd.DataFrame({"step": [100], "critic_loss": [1.0], "router_entropy_agent0": [1.0]})
    with pytest.raises(ValueError, match="long form"):
        plot_training_curves(metrics[metrics["seed"] == 0], wide)


def test_sweep_plot(loaded):
    _, evaluations = loaded
    sweep = evaluations[(evaluations["method"] == "moma-td3") & (evaluations["seed"] == 0)
                        & (evaluations["step"] == 200)]
    fig, plotted = plot_sweep(sweep)
    assert plotted.set_index("pref_index")["non_dominated"].to_dict() == {0: True, 1: False,
                                                                           2: True}
    assert len(fig.axes) == 3


# --- files -----------------------------------------------------------------------------------
def test_make_figures_writes_images_and_the_summary(tmp_path):
    for method in HYPERVOLUMES:
        for seed in (0, 1):
            _write_run(tmp_path, method, seed)
    _write_run(tmp_path, "e2m2-ddpg", 0, complete=False)  # unfinished: left out
    written = make_figures(tmp_path / PROFILE)
    root = tmp_path / PROFILE
    assert set(written) == {"figure1_png", "figure1_pdf", "figure2_png", "figure2_pdf",
                            "figure2_all_seeds_png", "figure2_all_seeds_pdf", "figure3_png",
                            "figure3_pdf", "summary_csv", "summary_md"}
    assert written["figure2_all_seeds_pdf"] == (
        root / "figures" / "figure2_pareto_fronts_all_seeds.pdf")
    assert written["figure1_png"] == root / "figures" / "figure1_hypervolume.png"
    assert written["figure3_png"] == root / "figures" / "figure3_few_seeds.png"
    assert written["figure2_pdf"] == root / "figures" / "figure2_pareto_fronts.pdf"
    for key, path in written.items():
        data = Path(path).read_bytes()
        if key.endswith("png"):
            assert data.startswith(b"\x89PNG\r\n\x1a\n") and len(data) > 10_000
        elif key.endswith("pdf"):
            assert data.startswith(b"%PDF") and len(data) > 5_000
    summary = pd.read_csv(root / "summary.csv")
    assert list(summary.columns) == list(SUMMARY_COLUMNS)
    assert summary["method"].tolist() == ["e2m2", "moma-td3"]
    e2m2 = summary.set_index("method").loc["e2m2"]
    assert e2m2["hypervolume_mean"] == pytest.approx(10.0)
    assert e2m2["hv_improvement"] == pytest.approx((10.0 - 6.0) / 6.0)
    assert math.isfinite(e2m2["hv_improvement_ci_low"])  # 2 seeds each: a bootstrap interval
    text = (root / "summary.md").read_text()
    assert "| Ant-2x4 | e2m2 |" in text and "| Ant-2x4 | moma-td3 |" in text
    assert "[0, -3000]" in text and "+66.7% vs moma-td3" in text
    assert "## Few seeds: robust statistics, take-off and speed of learning" in text
    assert "## What the final fronts are made of" in text
    assert "Figure 2 shows seed 0: the smallest seed every method ran" in text
    # mean final HV 10 against 6; 2 seeds per method cannot pass the rank test (p >= 1/3)
    assert ("**Does E2M2 learn faster, and does it end higher?** Neither can be told with 2 "
            "seeds") in text
    assert "Ends higher: cannot tell with 2 seeds (final HV +66.7% (means); P(E2M2 higher) " \
        in text
    assert not list(root.rglob(".*.tmp"))  # atomic writes leave no temporary files

    # the files are reproducible: drawing again gives the same bytes
    before = {k: Path(p).read_bytes() for k, p in written.items()}
    again = make_figures(tmp_path / PROFILE)
    assert {k: Path(p).read_bytes() for k, p in again.items()} == before


def test_make_figures_clear_errors(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        make_figures(tmp_path / PROFILE)
    _write_run(tmp_path, "e2m2", 0, complete=False)
    with pytest.raises(ValueError, match="no complete run"):
        make_figures(tmp_path / PROFILE)
    _write_run(tmp_path, "e2m2", 0)
    _write_run(tmp_path, "moma-td3", 0, reference_point=(0.0, -1000.0))
    with pytest.raises(ValueError, match="different hypervolume reference points"):
        make_figures(tmp_path / PROFILE)
    _write_run(tmp_path, "moma-td3", 0, profile="quick")
    with pytest.raises(ValueError, match=r"different profiles \['quick', 'smoke'\]"):
        make_figures(tmp_path / PROFILE)


def test_figures_never_import_torch(results_root):
    code = (
        "import sys\n"
        "from e2m2.analysis import report\nfrom e2m2.launch import notebook_support\n"
        f"report.make_figures({str(results_root / PROFILE)!r})\n"
        "support = notebook_support.check_figures_parameters("
        f"{str(results_root / PROFILE)!r})\n"
        "heavy = sorted(m for m in ('torch', 'mujoco', 'gymnasium') if m in sys.modules)\n"
        "assert not heavy, heavy\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, check=False)
    assert done.returncode == 0, done.stderr


def test_make_figures_draws_figure2_from_the_final_sweeps_when_every_run_has_one(
        tmp_path, monkeypatch):
    run_dirs = [_write_run(tmp_path, m, s) for m in HYPERVOLUMES for s in (0, 1)]
    seen = []
    original = plots.figure2_pareto_fronts

    def spy(evaluations, **kw):
        seen.append(evaluations)
        return original(evaluations, **kw)

    monkeypatch.setattr(plots, "figure2_pareto_fronts", spy)
    make_figures(tmp_path / PROFILE)
    assert len(seen[-1]) == 4 * len(STEPS) * len(PREFERENCES)  # the training evaluations
    assert "Final policies' sweeps" not in (tmp_path / PROFILE / "summary.md").read_text()
    for run_dir in run_dirs:  # now a 5-preference final sweep per run
        ev = runs.RunDir(run_dir).read_evaluations()
        sweep = pd.concat([ev[ev.step == 200]] * 2, ignore_index=True).head(5)
        sweep["pref_index"] = range(5)
        runs.RunDir(run_dir).write_sweep(sweep)
    make_figures(tmp_path / PROFILE)
    assert len(seen[-1]) == 4 * 5
    assert set(seen[-1]["pref_index"]) == set(range(5))
    text = (tmp_path / PROFILE / "summary.md").read_text()
    assert "Final policies' sweeps (`sweep.csv`, 5 preferences; Figure 2)" in text
    assert "3 preferences)" in text  # the training evaluations' table says its size too
