"""The layout of e2m2.envs: light modules import no MuJoCo, robots are data checked against
Gymnasium, every scenario with a batched stepper has a robot spec, module docstrings."""

from __future__ import annotations

import ast
import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import e2m2.envs as envs
from e2m2.envs import base, registry, robots

ENVS_DIR = Path(envs.__file__).parent


def test_light_modules_import_neither_mujoco_nor_gymnasium():
    code = ("import e2m2.envs, e2m2.envs.analytic, e2m2.envs.base, e2m2.envs.robots, "
            "e2m2.envs.registry, e2m2.envs.dims, sys; "
            "heavy = [m for m in ('mujoco', 'gymnasium', 'pettingzoo') if m in sys.modules]; "
            "assert not heavy, heavy")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def test_every_module_has_a_purpose_line_and_points_nowhere_outside():
    for path in sorted(ENVS_DIR.glob("*.py")):
        text = path.read_text()
        doc = ast.get_docstring(ast.parse(text))
        assert doc and doc.splitlines()[0].strip(), f"{path.name}: no one-line docstring"
        assert "shared/" not in text, f"{path.name} points outside the repository"


def test_every_batched_scenario_has_a_robot_spec_paying_its_terms():
    for scenario in envs.SCENARIOS.values():
        if scenario.kind != "mamujoco" or not scenario.has_batched_stepper:
            continue
        spec = robots.get_robot(scenario.robot)
        for objective in scenario.objectives:
            assert set(objective.terms) <= set(spec.reward_terms), (scenario.name, objective)
    with pytest.raises(ValueError, match="no RobotSpec for robot 'Humanoid'"):
        robots.get_robot("Humanoid")


def test_robot_specs_reject_inconsistent_data():
    ant = robots.ROBOTS["Ant"]
    with pytest.raises(ValueError, match="healthy_reward"):
        dataclasses.replace(ant, healthy_reward=None)
    with pytest.raises(ValueError, match="contact_force_range"):
        dataclasses.replace(ant, contact_force_range=None)
    with pytest.raises(ValueError, match="velocity_noise"):
        dataclasses.replace(ant, velocity_noise="gaussian")
    with pytest.raises(ValueError, match="healthy_angle_range"):
        dataclasses.replace(ant, healthy_angle_range=(-1.0, 1.0))
    assert ant.configured({"ctrl_cost_weight": 0.1, "agent_obsk": 0}).ctrl_cost_weight == 0.1
    assert robots.ROBOTS["HalfCheetah"].reward_terms == ("reward_forward", "reward_ctrl")


def test_base_generator_is_gymnasiums():
    from gymnasium.utils import seeding

    for seed in (0, 7, 2**31 - 1):
        ours, (theirs, _) = base.np_random(seed), seeding.np_random(seed)
        assert ours.bit_generator.state == theirs.bit_generator.state
        np.testing.assert_array_equal(ours.standard_normal(5), theirs.standard_normal(5))
    with pytest.raises(ValueError, match="seed=-1"):
        base.np_random(-1)


def test_objective_total_sums_terms_in_order():
    speed = registry.SCENARIOS["Ant-2x4"].objectives[0]
    values = {"reward_forward": 1.0, "reward_survive": 2.0, "reward_contact": -0.5, "x": 9.0}
    assert speed.total(values) == 2.5


def test_robot_options_reach_the_batched_stepper_as_they_reach_gymnasium():
    options = dict(ctrl_cost_weight=0.2, healthy_z_range=(0.3, 1.0), contact_cost_weight=1e-3)
    batched = envs.make_batched("Ant-2x4", 1, **options)
    ref = envs.make("Ant-2x4", **options)
    assert batched.robot.ctrl_cost_weight == 0.2
    batched.reset(seed=3)
    ref.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(100):
        actions = rng.uniform(-1, 1, (1, 2, 4))
        _, rew, term, trunc, _ = batched.step(actions)
        _, r_rew, r_term, _, _ = ref.step({a: actions[0, i] for i, a in
                                           enumerate(ref.possible_agents)})
        np.testing.assert_array_equal(rew[0], r_rew["agent_0"])
        assert term[0] == r_term["agent_0"]
        if term[0]:
            break


def test_a_spec_that_disagrees_with_gymnasium_fails_loudly(monkeypatch):
    wrong = dataclasses.replace(robots.ROBOTS["Walker2d"], ctrl_cost_weight=0.5)
    monkeypatch.setitem(robots.ROBOTS, "Walker2d", wrong)
    with pytest.raises(ValueError, match=r"Walker2d.ctrl_cost_weight=0.5 .* disagrees"):
        envs.make_batched("Walker2d-2x3", 1)
    missing = dataclasses.replace(robots.ROBOTS["Hopper"], healthy_state_range=None)
    monkeypatch.setitem(robots.ROBOTS, "Hopper", missing)
    with pytest.raises(ValueError, match=r"Hopper.healthy_state_range=None .* disagrees"):
        envs.make_batched("Hopper-3x1", 1)
