"""What the router learned (notebook 04_routing): router weights against a hand-built router,
expert ablations on the analytic task against its closed form, the collapse diagnostic and the
training curves on hand-made frames, the plots, the notebook's parameter checks and layout."""

from __future__ import annotations

import ast
import inspect
import math
import shutil
import subprocess
from pathlib import Path

import nbformat
import numpy as np
import pandas as pd
import pytest
import torch

from e2m2.analysis import plots, plots_routing
from e2m2.analysis.routing import (
    DEAD_THRESHOLD,
    FROZEN_THRESHOLD,
    agent_label,
    collapse_diagnostic,
    routing_training_curves,
)
from e2m2.config import ConfigError, build_config
from e2m2.eval.routing import (
    ABLATION_COLUMNS,
    ROUTER_GRID_POINTS,
    ablated_alpha,
    ablation_policy,
    ablation_variants,
    expert_ablations,
    router_weights,
)
from e2m2.launch import cli
from e2m2.launch import notebook_support as support
from e2m2.launch import routing as pipeline
from e2m2.launch.inputs import boolean_parameter
from e2m2.learn.build import build_learner
from e2m2.learn.networks import Dims
from e2m2.metrics import sweep_metrics
from e2m2.preferences import evaluation_sweep

torch.set_num_threads(1)

REPO = Path(__file__).resolve().parent.parent
NOTEBOOK = REPO / "notebooks" / "04_routing.ipynb"
ANALYTIC = Dims(n_agents=2, obs_dim=3, state_dim=1, action_dim=1, n_objectives=2)
"""Analytic-2's sizes: 2 agents, observation (elapsed fraction, one-hot agent), one action."""
HORIZON = 5
# each expert's constant action (agent x expert) and each agent's router (weight [d, M], bias)
CONSTANTS = np.array([[0.6, -0.2, 0.9, -0.7], [0.1, 0.5, -0.4, 0.3]])
ROUTER_W = np.array([[[2.0, -1.0, 0.0, 0.5], [-1.0, 1.5, 0.3, 0.0]],
                     [[0.0, 1.0, -2.0, 0.7], [1.2, -0.5, 0.4, 0.0]]])
ROUTER_B = np.array([[0.1, -0.2, 0.0, 0.3], [-0.4, 0.0, 0.2, 0.1]])


def _cfg(method: str = "e2m2", **overrides):
    return build_config("smoke", env="Analytic-2", method=method, reference_point=(0.0, 0.0),
                        hidden_sizes=(8, 8), critic_hidden_sizes=(8, 8), **overrides)


def _hand_built(constant_experts: bool = True):
    """An e2m2 learner on Analytic-2 whose router is ROUTER_W / ROUTER_B and, with
    ``constant_experts``, whose expert (i, m) outputs CONSTANTS[i, m] whatever it sees (zero
    trunk-to-expert weights, bias atanh(c): tanh(bias) = c)."""
    cfg = _cfg()
    learner = build_learner(cfg.algorithm, ANALYTIC, seeds=0)
    actor = learner.actor
    with torch.no_grad():
        actor.router.weight.copy_(torch.as_tensor(ROUTER_W, dtype=torch.float32)[None])
        actor.router.bias.copy_(torch.as_tensor(ROUTER_B, dtype=torch.float32)[None])
        if constant_experts:
            layer = actor.expert_layers[0]
            layer.weight.zero_()
            layer.bias.copy_(torch.as_tensor(np.arctanh(CONSTANTS), dtype=torch.float32)
                             .view(1, 2, 4, 1))
    return learner, cfg


def _softmax_alpha(prefs: np.ndarray) -> np.ndarray:
    """The router's alpha [n, A, M] in float64 numpy."""
    logits = np.einsum("nd,adm->nam", prefs, ROUTER_W) + ROUTER_B[None]
    logits -= logits.max(axis=-1, keepdims=True)
    e = np.exp(logits)
    return e / e.sum(axis=-1, keepdims=True)


def _analytic_return(actions: np.ndarray) -> np.ndarray:
    """Closed-form return of a constant joint action per row ([n, A] -> [n, 2]): every step
    pays g (cos theta, sin theta), theta = pi/4 (1 + u), u the mean action and g = 1 - the
    mean squared disagreement."""
    u = actions.mean(axis=1)
    g = 1.0 - ((actions - u[:, None]) ** 2).mean(axis=1)
    theta = 0.25 * np.pi * (1.0 + u)
    return HORIZON * np.stack([g * np.cos(theta), g * np.sin(theta)], axis=1)


def _ablated_numpy(alpha: np.ndarray, ablation: str, agent, expert) -> np.ndarray:
    out = alpha.copy()
    if ablation == "only":
        out[:, agent, :] = 0.0
        out[:, agent, expert] = 1.0
    elif ablation == "without":
        out[:, agent, expert] = 0.0
        out[:, agent, :] /= out[:, agent, :].sum(axis=-1, keepdims=True)
    return out


# --- router weights --------------------------------------------------------------------------
def test_router_weights_are_the_softmax_of_a_hand_built_router():
    learner, cfg = _hand_built()
    frame = router_weights(learner, 11, cfg=cfg)
    assert list(frame.columns) == ["pref_index", "w_x", "w_y", "agent", "expert", "alpha"]
    assert len(frame) == 11 * 2 * 4
    grid = frame.drop_duplicates("pref_index")[["w_x", "w_y"]].to_numpy()
    np.testing.assert_allclose(grid[:, 0], np.linspace(0.0, 1.0, 11))  # both ends included
    np.testing.assert_allclose(grid.sum(axis=1), 1.0)
    expected = _softmax_alpha(grid)
    got = frame["alpha"].to_numpy().reshape(11, 2, 4)
    np.testing.assert_allclose(got, expected, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(got.sum(axis=-1), 1.0, atol=1e-6)
    # w = (0, 1): the logits are W[1] + b, e.g. agent 0's (-0.9, 1.3, 0.3, 0.3)
    logits = np.array([-0.9, 1.3, 0.3, 0.3])
    np.testing.assert_allclose(got[0, 0], np.exp(logits) / np.exp(logits).sum(), rtol=1e-6)
    # a bare actor: generic objective names, same numbers
    bare = router_weights(learner.actor, 11)
    assert list(bare.columns[1:3]) == ["w_objective0", "w_objective1"]
    np.testing.assert_array_equal(bare["alpha"].to_numpy(), frame["alpha"].to_numpy())


def test_methods_without_experts_are_refused():
    cfg = _cfg("moma-td3")
    learner = build_learner(cfg.algorithm, ANALYTIC, seeds=0)
    with pytest.raises(ConfigError, match="is a moma-td3 run: its actor has no experts"):
        router_weights(learner, cfg=cfg)
    with pytest.raises(ConfigError, match="no experts"):
        expert_ablations(learner, cfg, progress=False)
    with pytest.raises(ConfigError, match="is a path: pass its learner, .*load_policy"):
        router_weights(REPO / "results" / "quick" / "Ant-2x4" / "e2m2" / "seed0")
    with pytest.raises(ConfigError, match="pass cfg"):
        expert_ablations(_hand_built()[0], None, progress=False)


# --- the alpha override ----------------------------------------------------------------------
def test_ablated_alpha_one_hot_and_renormalised():
    alpha = torch.tensor([[[[0.1, 0.2, 0.3, 0.4], [0.25, 0.25, 0.25, 0.25]]]])  # [1, 1, 2, 4]
    only = ablated_alpha(alpha, 0, 2, "only")
    assert only[0, 0, 0].tolist() == [0.0, 0.0, 1.0, 0.0]
    assert torch.equal(only[0, 0, 1], alpha[0, 0, 1])  # the other agent keeps its router
    without = ablated_alpha(alpha, 0, 3, "without")
    torch.testing.assert_close(without[0, 0, 0], torch.tensor([1 / 6, 2 / 6, 3 / 6, 0.0]))
    assert torch.equal(without[0, 0, 1], alpha[0, 0, 1])
    assert ablated_alpha(alpha, None, None, "none") is alpha
    assert torch.equal(alpha[0, 0, 0], torch.tensor([0.1, 0.2, 0.3, 0.4]))  # not modified
    # all the weight on the removed expert (the others underflowed to 0): they share it
    peaked = torch.tensor([[[[0.0, 0.0, 1.0, 0.0]]]])
    torch.testing.assert_close(ablated_alpha(peaked, 0, 2, "without")[0, 0, 0],
                               torch.tensor([1 / 3, 1 / 3, 0.0, 1 / 3]))
    for args, message in (((0, 4, "only"), "expert=4"), ((2, 0, "only"), "agent=2"),
                          ((0, 0, "drop"), "ablation='drop'")):
        with pytest.raises(ValueError, match=message):
            ablated_alpha(alpha, *args)
    assert ablation_variants(2, 4)[:3] == [("none", None, None), ("only", 0, 0),
                                           ("without", 0, 0)]
    assert len(ablation_variants(2, 4)) == 17 and len(ablation_variants(3, 1)) == 4


def test_unablated_policy_is_the_actor_bit_for_bit():
    learner, _ = _hand_built(constant_experts=False)
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(9, 2, 3)).astype(np.float32)
    w = rng.dirichlet([1.0, 1.0], size=9).astype(np.float32)
    actor = learner.run_actor(0)
    np.testing.assert_array_equal(ablation_policy(actor)(obs, w), learner.act(obs, w))


def test_ablation_actions_are_the_experts_constants_and_their_renormalised_blend():
    learner, _ = _hand_built()
    actor = learner.run_actor(0)
    prefs = evaluation_sweep(4)
    obs = np.zeros((4, 2, 3), dtype=np.float32)
    alpha = _softmax_alpha(prefs)
    only = ablation_policy(actor, 1, 2, "only")(obs, prefs)[..., 0]
    np.testing.assert_allclose(only[:, 1], CONSTANTS[1, 2], rtol=1e-6)  # tanh(atanh(-0.4))
    np.testing.assert_allclose(only[:, 0], (alpha[:, 0] * CONSTANTS[0]).sum(-1), rtol=1e-5)
    without = ablation_policy(actor, 0, 1, "without")(obs, prefs)[..., 0]
    rest = alpha[:, 0].copy()
    rest[:, 1] = 0.0
    np.testing.assert_allclose(without[:, 0], (rest * CONSTANTS[0]).sum(-1) / rest.sum(-1),
                               rtol=1e-5)


def test_ablations_on_the_analytic_task_match_its_closed_form():
    learner, cfg = _hand_built()
    n = 5
    frame = expert_ablations(learner, cfg, n_preferences=n, progress=False)
    assert list(frame.columns) == [*ABLATION_COLUMNS, "return_x", "return_y"]
    assert len(frame) == 17
    assert frame["ablation"].tolist()[:3] == ["none", "only", "without"]
    assert frame["agent"].isna().tolist() == [True] + [False] * 16
    prefs = evaluation_sweep(n)
    alpha = _softmax_alpha(prefs)
    base_hv = None
    for row in frame.itertuples():
        agent = None if pd.isna(row.agent) else int(row.agent)
        expert = None if pd.isna(row.expert) else int(row.expert)
        blend = _ablated_numpy(alpha, row.ablation, agent, expert)
        actions = (blend * CONSTANTS[None]).sum(axis=-1)  # [n, A]
        returns = _analytic_return(actions)
        expected = sweep_metrics(returns, prefs, (0.0, 0.0))
        base_hv = expected["hypervolume"] if base_hv is None else base_hv
        assert row.hypervolume == pytest.approx(expected["hypervolume"], rel=1e-5)
        assert row.eum == pytest.approx(expected["eum"], rel=1e-5)
        assert row.return_x == pytest.approx(returns[:, 0].mean(), rel=1e-5)
        assert row.return_y == pytest.approx(returns[:, 1].mean(), rel=1e-5)
        assert row.hv_change == pytest.approx(expected["hypervolume"] - base_hv, abs=1e-4)
        assert row.hv_change_rel == pytest.approx(row.hv_change / frame["hypervolume"][0])
    # "only m" on both agents' constant experts: the closed form of one constant joint action
    only = frame[(frame["ablation"] == "only") & (frame["agent"] == 0) & (frame["expert"] == 2)]
    assert only["return_x"].iloc[0] == pytest.approx(_analytic_return(np.column_stack(
        [np.full(n, 0.9), (alpha[:, 1] * CONSTANTS[1]).sum(-1)]))[:, 0].mean(), rel=1e-5)
    assert frame["hv_change"].iloc[0] == 0.0


# --- the collapse diagnostic and the training curves --------------------------------------------
def _hand_weights() -> pd.DataFrame:
    """Seed 0 on 5 grid points: agent 0 hands over from expert 0 to 1 (expert 2 stays at 0.02:
    dead), agent 1 barely moves (frozen); seed 1 is seed 0 with experts 0 and 2 swapped."""
    w0 = np.linspace(0.0, 1.0, 5)
    blends = {0: np.stack([0.9 - 0.8 * w0, 0.08 + 0.8 * w0, np.full(5, 0.02)], axis=1),
              1: np.stack([0.5 + 0.02 * w0, 0.3 - 0.02 * w0, np.full(5, 0.2)], axis=1)}
    rows = []
    for seed, order in ((0, [0, 1, 2]), (1, [2, 1, 0])):
        for p in range(5):
            for agent, alpha in blends.items():
                for expert in range(3):
                    rows.append({"seed": seed, "pref_index": p, "w_a": w0[p], "w_b": 1 - w0[p],
                                 "agent": agent, "expert": expert,
                                 "alpha": alpha[p, order[expert]]})
    return pd.DataFrame(rows)


def test_collapse_diagnostic_finds_the_dead_expert_and_the_frozen_agent():
    diag = collapse_diagnostic(_hand_weights())
    assert (diag.dead_threshold, diag.frozen_threshold) == (DEAD_THRESHOLD, FROZEN_THRESHOLD)
    dead = diag.experts[diag.experts["dead"]]
    assert dead[["seed", "agent", "expert"]].values.tolist() == [[0, 0, 2], [1, 0, 0]]
    agents = diag.agents.set_index(["seed", "agent"])
    assert agents["frozen"].to_dict() == {(0, 0): False, (0, 1): True, (1, 0): False,
                                          (1, 1): True}
    assert agents.loc[(0, 0), "tv_ends"] == pytest.approx(0.8)
    assert agents.loc[(0, 1), "tv_ends"] == pytest.approx(0.02)
    assert agents.loc[(0, 1), "tv_max"] == pytest.approx(0.02)
    assert agents.loc[(0, 0), "n_dead"] == 1 and agents.loc[(0, 1), "n_dead"] == 0
    assert agents["modes"].tolist() == ["0 > 1", "0", "2 > 1", "2"]
    assert agents["n_modes"].tolist() == [2, 1, 2, 1]
    # agent 0 of seed 0: expert 0 leads up to w_a = 0.5 (0.5 against 0.48), then expert 1
    dom = diag.dominant[(diag.dominant["seed"] == 0) & (diag.dominant["agent"] == 0)]
    assert dom["dominant_expert"].tolist() == [0, 0, 0, 1, 1]
    np.testing.assert_allclose(dom["margin"], [0.82, 0.42, 0.02, 0.38, 0.78])
    seg = diag.segments[(diag.segments["seed"] == 0) & (diag.segments["agent"] == 0)]
    assert seg[["dominant_expert", "w_start", "w_end", "points"]].values.tolist() == [
        [0, 0.0, 0.5, 3], [1, 0.75, 1.0, 2]]
    ends = diag.ends[(diag.ends["seed"] == 0) & (diag.ends["agent"] == 0)]
    np.testing.assert_allclose(ends[["w_a", "alpha_0", "alpha_1", "alpha_2",
                                     "dominant_expert"]].to_numpy(dtype=float),
                               [[0.0, 0.9, 0.08, 0.02, 0], [1.0, 0.1, 0.88, 0.02, 1]])
    stricter = collapse_diagnostic(_hand_weights(), dead_threshold=0.01, frozen_threshold=0.01)
    assert not stricter.experts["dead"].any() and not stricter.agents["frozen"].any()
    with pytest.raises(ValueError, match="dead_threshold=2"):
        collapse_diagnostic(_hand_weights(), dead_threshold=2)
    with pytest.raises(ValueError, match="incomplete"):
        collapse_diagnostic(_hand_weights().iloc[1:])


def test_training_curves_average_entropy_and_sorted_utilisation_over_seeds():
    rows = []
    for seed, entropy, usage in ((0, 1.0, (0.7, 0.3)), (1, 0.5, (0.2, 0.8))):
        rows += [{"seed": seed, "step": 10, "name": "critic_loss", "agent": np.nan,
                  "expert": np.nan, "value": 3.0},
                 {"seed": seed, "step": 10, "name": "router_entropy", "agent": 0,
                  "expert": np.nan, "value": entropy}]
        rows += [{"seed": seed, "step": 10, "name": "expert_utilisation", "agent": 0,
                  "expert": m, "value": u} for m, u in enumerate(usage)]
    rows.append({"seed": 0, "step": 20, "name": "router_entropy", "agent": 0, "expert": np.nan,
                 "value": 0.9})
    curves = routing_training_curves(pd.DataFrame(rows))
    assert set(curves["name"]) == {"router_entropy", "expert_utilisation",
                                   "expert_utilisation_sorted"}
    entropy = curves[curves["name"] == "router_entropy"].set_index("step")
    assert entropy.loc[10, "mean"] == pytest.approx(0.75)
    assert entropy.loc[10, "sem"] == pytest.approx(0.25)  # std 0.3536 / sqrt(2)
    assert entropy.loc[20, "n_seeds"] == 1 and math.isnan(entropy.loc[20, "sem"])
    by_index = curves[curves["name"] == "expert_utilisation"]
    assert by_index["mean"].tolist() == pytest.approx([0.45, 0.55])
    ranked = curves[curves["name"] == "expert_utilisation_sorted"]
    assert ranked["expert"].tolist() == [0, 1]
    assert ranked["mean"].tolist() == pytest.approx([0.75, 0.25])


# --- plots -------------------------------------------------------------------------------------
def test_routing_plots_draw_their_frames(tmp_path):
    weights = _hand_weights().assign(env="Ant-2x4")
    fig, drawn = plots_routing.plot_routing_weights(weights)
    assert len(fig.axes) == 4 and len(drawn) == len(weights)
    assert fig.axes[1].get_title() == "seed 0, agent 1 (back legs)"
    assert agent_label("Ant-2x4", 0) == "agent 0 (front legs)" and agent_label("X", 3) == \
        "agent 3"
    ablations = pd.DataFrame([
        {"seed": s, "agent": a, "expert": m, "ablation": k, "hypervolume": 1.0,
         "hv_change": -0.1 * (m + 1 if m is not None else 0),
         "hv_change_rel": -0.1 * (m + 1 if m is not None else 0)}
        for s in (0, 1) for a, m, k in [(None, None, "none")] + [
            (a, m, k) for a in (0, 1) for m in range(3) for k in ("only", "without")]])
    fig, cells = plots_routing.plot_expert_ablations(ablations, env="Ant-2x4")
    assert len(cells) == 2 * 2 * 3 * 2
    assert cells["value"].tolist()[:2] == pytest.approx([-10.0, -20.0])
    log = pd.DataFrame([{"seed": s, "step": t, "name": "router_entropy", "agent": a,
                         "expert": np.nan, "value": 1.0} for s in (0, 1) for t in (1, 2)
                        for a in (0, 1)])
    fig, shown = plots_routing.plot_routing_training(routing_training_curves(log))
    assert len(shown) == 4
    written = plots.save_figure(fig, tmp_path / "training")
    assert all(p.stat().st_size > 0 for p in written.values())


# --- the notebook's package function and its parameters ------------------------------------------
def test_boolean_parameter():
    assert boolean_parameter("ablations", "False") is False
    assert boolean_parameter("ablations", "yes") is True
    assert boolean_parameter("ablations", 1) is True
    with pytest.raises(ConfigError, match="ablations='maybe' is not allowed: True or False"):
        boolean_parameter("ablations", "maybe")


@pytest.mark.parametrize("parameters, message", [
    ({"results_dir": "no/such/set"}, "results_dir='no/such/set' is not allowed: .* does not "
                                     "exist"),
    ({"env": "Nope-1x1"}, "env='Nope-1x1' is not allowed: .* holds no e2m2 runs of Nope-1x1"),
    ({"env": "../quick"}, "env='../quick' is not allowed: a scenario name"),
    ({"n_preferences": 1}, "n_preferences=1 is not allowed: an integer >= 2"),
    ({"episodes_per_preference": "0"}, "episodes_per_preference='0' is not allowed"),
    ({"ablations": "maybe"}, "ablations='maybe' is not allowed"),
    ({"env": "Ant-2x4"}, "holds no complete e2m2 run with its policy.pt"),
])
def test_routing_parameters_are_checked_first(tmp_path, parameters, message):
    (tmp_path / "quick" / "Ant-2x4" / "e2m2" / "seed0").mkdir(parents=True)  # unfinished
    values = {"results_dir": tmp_path / "quick", "env": "Ant-2x4", **parameters}
    with pytest.raises(ConfigError, match=message):
        pipeline.routing_analysis(**values)


@pytest.fixture(scope="module")
def tiny_results(tmp_path_factory):
    """Two E2M2 seeds of Analytic-2 trained for 300 steps (a few seconds) as one fleet."""
    from e2m2.learn.loop import fleet_configs, train_fleet

    root = tmp_path_factory.mktemp("results")
    cfg = build_config("smoke", env="Analytic-2", method="e2m2", results_dir=str(root),
                       total_steps=300, eval_every=150, n_eval_preferences=3, start_steps=100,
                       batch_size=32, buffer_size=300, hidden_sizes=(16, 16),
                       critic_hidden_sizes=(16, 16), checkpoint_every=1000, log_every=50,
                       reference_point=(0.0, 0.0))
    train_fleet(fleet_configs(cfg, [0, 1]), progress=False)
    return root


def test_routing_analysis_writes_its_tables_and_figures(tiny_results):
    result = pipeline.routing_analysis(tiny_results, "Analytic-2", n_preferences=3,
                                       progress=False)
    files = pipeline.routing_files(tiny_results, "Analytic-2")
    assert set(result.written) == {"weights_csv", "ablations_csv", *(
        f"{f}_{fmt}" for f in ("weights", "training", "ablations") for fmt in ("png", "pdf"))}
    assert result.written["weights_csv"] == files["weights_csv"]
    assert result.written["ablations_png"] == files["ablations_figure"].with_suffix(".png")
    weights = pd.read_csv(files["weights_csv"])
    assert list(weights.columns) == ["env", "method", "seed", "pref_index", "w_x", "w_y",
                                     "agent", "expert", "alpha"]
    assert len(weights) == 2 * ROUTER_GRID_POINTS * 2 * 4
    ablations = pd.read_csv(files["ablations_csv"])
    assert list(ablations.columns) == ["env", "method", "seed", *ABLATION_COLUMNS, "return_x",
                                       "return_y"]
    assert len(ablations) == 2 * 17
    assert (ablations.loc[ablations["ablation"] == "none", "hv_change"] == 0).all()
    assert len(result.diagnostic.agents) == 4 and len(result.diagnostic.experts) == 16
    assert set(result.curves["name"]) >= {"router_entropy", "expert_utilisation_sorted"}
    # the stacked weights are each seed's own router_weights
    from e2m2.learn.policy import load_policy

    seed1 = router_weights(load_policy(tiny_results / "Analytic-2" / "e2m2" /
                                       "seed1")[0], 101)
    np.testing.assert_array_equal(
        result.weights.loc[result.weights["seed"] == 1, "alpha"].to_numpy(),
        seed1["alpha"].to_numpy())


def test_routing_command_is_the_notebooks_pipeline(tiny_results, tmp_path, capsys):
    # the notebook's parameters are the pipeline's arguments, by name and order
    arguments = list(inspect.signature(pipeline.routing_analysis).parameters)
    assert [a for a in arguments if a != "progress"] == list(support.ROUTING_PARAMETERS)
    copy = tmp_path / "results"
    shutil.copytree(tiny_results, copy, ignore=shutil.ignore_patterns("routing_*", "figures"))
    code = cli.main(["routing", "--results-dir", str(copy), "--env",
                     "Analytic-2", "--no-ablations", "--no-progress"])
    out = capsys.readouterr().out
    assert code == 0 and "router weights at the two ends of the simplex" in out
    files = pipeline.routing_files(copy, "Analytic-2")
    assert files["weights_csv"].is_file() and not files["ablations_csv"].exists()
    assert str(files["weights_csv"]) in out
    assert len(pd.read_csv(files["weights_csv"])) == 2 * ROUTER_GRID_POINTS * 2 * 4
    code = cli.main(["routing", "--results-dir", str(copy), "--env",
                     "Analytic-2", "--n-preferences", "1"])
    assert code == 2
    assert "n_preferences=1 is not allowed: an integer >= 2" in capsys.readouterr().err


def test_routing_notebook_layout():
    nb = nbformat.read(NOTEBOOK, as_version=4)
    nbformat.validate(nb)
    assert nb.metadata["kernelspec"]["name"] == "e2m2"
    tagged = [c for c in nb.cells if "parameters" in c.metadata.get("tags", [])]
    assert len(tagged) == 1
    names = []
    for node in ast.parse(tagged[0].source).body:
        assert isinstance(node, ast.Assign) and isinstance(node.value, ast.Constant)
        names.append(node.targets[0].id)
    assert tuple(names) == support.ROUTING_PARAMETERS
    position = nb.cells.index(tagged[0])
    assert all(c.cell_type == "markdown" for c in nb.cells[:position])
    assert "= routing_analysis(" in nb.cells[position + 1].source
    for cell in nb.cells:
        assert "papermill" not in cell.metadata and "execution" not in cell.metadata
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None
            for node in ast.walk(ast.parse(cell.source)):
                assert not isinstance(node, ast.FunctionDef | ast.ClassDef | ast.Lambda)


@pytest.mark.slow
def test_routing_notebook_runs_under_papermill(tiny_results, tmp_path):
    output = tmp_path / "04.ipynb"
    done = subprocess.run(
        [str(REPO / ".venv" / "bin" / "papermill"), str(NOTEBOOK), str(output), "-k", "e2m2",
         "--no-progress-bar", "-p", "results_dir", str(tiny_results),
         "-p", "env", "Analytic-2", "-p", "n_preferences", "3"],
        cwd=REPO, capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    assert (tiny_results / "figures" / "routing_Analytic-2_ablations.png").is_file()


def test_untrained_router_reference_is_the_e2m2_routers_initial_draw():
    """:func:`e2m2.analysis.routing.untrained_tv_max` draws routers with numpy (analysis
    never imports torch) from :data:`e2m2.analysis.routing.ROUTER_INIT`: the blends of the
    network's own freshly drawn routers move by the same amounts (two-sample KS test over
    400 routers of 2 agents x 4 experts)."""
    import torch
    from scipy import stats as scipy_stats

    from e2m2.analysis import routing as routing_analysis
    from e2m2.envs.dims import Dims
    from e2m2.learn.networks import ExpertActor

    dims = Dims(n_agents=2, obs_dim=3, state_dim=1, action_dim=1, n_objectives=2)
    torch.manual_seed(0)
    actor = ExpertActor(dims, (4,), num_experts=4, runs=400)
    for run in range(400):
        actor.reset_run_(run)
    w0 = torch.linspace(0, 1, 21)
    grid = torch.stack([w0, 1 - w0], dim=1)
    with torch.no_grad():
        alpha = actor.route(grid.expand(400, -1, -1)).double().numpy()  # [runs, n, A, M]
    bound = 1 / 2 ** 0.5
    assert actor.router.weight.abs().max() <= bound and actor.router.bias.abs().max() <= bound
    tv = 0.5 * np.abs(alpha[:, :, None] - alpha[:, None]).sum(-1).max(axis=(1, 2))  # [runs, A]
    drawn_here = tv.mean(axis=1)
    reference = routing_analysis.untrained_tv_max(grid.numpy(), n_experts=4, n_agents=2)
    assert scipy_stats.ks_2samp(drawn_here, reference).pvalue > 0.01
    assert np.median(drawn_here) == pytest.approx(np.median(reference), abs=0.02)
