"""Environments: objectives, observations, the batched stepper against MaMuJoCo, the analytic
task's front, seeding, termination vs truncation, and input validation."""

from __future__ import annotations

import numpy as np
import pytest

import e2m2.envs as envs
from e2m2.envs import analytic

AGENTS = ("agent_0", "agent_1")


def _dict_actions(actions: np.ndarray) -> dict[str, np.ndarray]:
    return {a: actions[i] for i, a in enumerate(AGENTS)}


@pytest.fixture(scope="module")
def ant():
    return envs.make("Ant-2x4")


def test_objectives_sum_to_scalar_reward_over_long_rollout(ant):
    rng = np.random.default_rng(0)
    ant.reset(seed=3)
    contact_nonzero = 0
    for _ in range(2000):
        obs, rew, term, trunc, info = ant.step(_dict_actions(rng.uniform(-1, 1, (2, 4))))
        vec = rew["agent_0"]
        assert vec.shape == (2,)
        i = info["agent_0"]
        assert vec[0] + vec[1] == pytest.approx(i["scalar_reward"], abs=1e-12)
        assert vec[1] == i["reward_ctrl"] <= 0.0
        assert vec[0] == i["reward_forward"] + i["reward_survive"] + i["reward_contact"]
        contact_nonzero += i["reward_contact"] != 0.0
        np.testing.assert_array_equal(rew["agent_0"], rew["agent_1"])  # one team reward
        if term["agent_0"] or trunc["agent_0"]:
            ant.reset()
    assert contact_nonzero > 0  # the contact term is exercised


def test_observation_contents_match_mamujoco_joints_and_torso(ant):
    obs, _ = ant.reset(seed=1)
    base = ant.mamujoco.single_agent_env.unwrapped
    qpos, qvel = base.data.qpos, base.data.qvel
    model = base.model
    joints = {"agent_0": ("hip_1", "ankle_1", "hip_2", "ankle_2"),
              "agent_1": ("hip_3", "ankle_3", "hip_4", "ankle_4")}
    for agent, names in joints.items():
        o = obs[agent]
        assert o.shape == (19,)
        own_pos = sorted(qpos[model.joint(n).qposadr[0]] for n in names)
        own_vel = sorted(qvel[model.joint(n).dofadr[0]] for n in names)
        assert sorted(o[0:8:2]) == own_pos  # positions and velocities interleaved per joint
        assert sorted(o[1:8:2]) == own_vel
        np.testing.assert_array_equal(o[8:13], qpos[2:7])  # torso z + quaternion
        np.testing.assert_array_equal(o[13:19], qvel[0:6])  # torso linear + angular velocity
    assert ant.state().shape == (105,)
    # the action partition: front legs for agent_0, back legs for agent_1
    parts = ant.mamujoco.agent_action_partitions
    assert [n.act_ids for n in parts[0]] == [2, 3, 4, 5]
    assert [n.act_ids for n in parts[1]] == [6, 7, 0, 1]


def test_parallel_api_and_reward_space(ant):
    from pettingzoo.test import parallel_api_test

    parallel_api_test(envs.make("Ant-2x4"), num_cycles=50)
    space = ant.reward_space("agent_0")
    assert space.shape == (2,)
    assert ant.objective_names == ("speed", "efficiency")


@pytest.mark.parametrize("name", ["Ant-4x2", "HalfCheetah-2x3", "HalfCheetah-6x1",
                                  "Walker2d-2x3", "Hopper-3x1", "HalfCheetah-2x3-FwdBwd"])
def test_the_other_robots_pass_the_parallel_api_test_with_two_objectives(name):
    from pettingzoo.test import parallel_api_test

    env = envs.make(name)
    parallel_api_test(env, num_cycles=50)
    assert env.reward_space(env.possible_agents[0]).shape == (2,)
    assert len(env.objective_names) == 2


def _rollout(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    out = [obs["agent_0"]]
    for a in actions:
        obs, rew, term, trunc, _ = env.step(_dict_actions(a))
        out.append(np.concatenate([obs["agent_0"], rew["agent_0"]]))
        if term["agent_0"] or trunc["agent_0"]:
            break
    return np.concatenate(out)


def test_same_seed_same_trajectory(ant):
    actions = np.random.default_rng(5).uniform(-1, 1, (100, 2, 4))
    np.testing.assert_array_equal(_rollout(ant, 7, actions), _rollout(ant, 7, actions))
    assert not np.array_equal(_rollout(ant, 7, actions), _rollout(ant, 8, actions))


def test_batched_stepper_equals_mamujoco_including_autoreset():
    n_copies, steps = 3, 1200  # > 1000: every copy ends (falls or is truncated) at least once
    batched = envs.make_batched("Ant-2x4", n_copies)
    refs = [envs.make("Ant-2x4") for _ in range(n_copies)]
    obs, info = batched.reset(seed=20)
    for n, ref in enumerate(refs):
        ref_obs, _ = ref.reset(seed=20 + n)
        for i, a in enumerate(AGENTS):
            np.testing.assert_array_equal(obs[n, i], ref_obs[a])
        np.testing.assert_array_equal(info["state"][n], ref.state())
    rng = np.random.default_rng(0)
    ends = np.zeros(n_copies, int)
    for _ in range(steps):
        actions = rng.uniform(-1, 1, (n_copies, 2, 4))
        obs, rew, term, trunc, info = batched.step(actions)
        for n, ref in enumerate(refs):
            r_obs, r_rew, r_term, r_trunc, _ = ref.step(_dict_actions(actions[n]))
            np.testing.assert_array_equal(rew[n], r_rew["agent_0"])
            assert term[n] == r_term["agent_0"] and trunc[n] == r_trunc["agent_0"]
            if term[n] or trunc[n]:
                ends[n] += 1
                for i, a in enumerate(AGENTS):
                    np.testing.assert_array_equal(info["final_obs"][n, i], r_obs[a])
                np.testing.assert_array_equal(info["final_state"][n], ref.state())
                r_obs, _ = ref.reset()  # unseeded: continues the copy's own generator
            for i, a in enumerate(AGENTS):
                np.testing.assert_array_equal(obs[n, i], r_obs[a])
            np.testing.assert_array_equal(info["state"][n], ref.state())
    assert (ends >= 1).all()


def test_termination_and_truncation_are_kept_apart():
    batched = envs.make_batched("Ant-2x4", 2, autoreset=False)
    batched.reset(seed=0)
    zero = np.zeros((2, 2, 4))
    for t in range(1, 1001):
        _, rew, term, trunc, _ = batched.step(zero)
        assert not term.any()  # standing still stays healthy
        assert trunc.all() == (t == 1000)
    # an unhealthy torso terminates: lift it above the healthy range z in [0.2, 1.0]
    batched.reset(seed=0)
    batched.datas[0].qpos[2] = 1.5
    _, rew, term, trunc, _ = batched.step(zero)
    assert term.tolist() == [True, False] and not trunc.any()
    assert rew[0, 0] < 0.5 < rew[1, 0]  # no survival bonus when unhealthy


def test_batched_checkpoint_state_continues_bit_for_bit():
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, (60, 2, 2, 4))
    a = envs.make_batched("Ant-2x4", 2)
    a.reset(seed=4)
    for t in range(30):
        a.step(actions[t])
    saved = a.get_state()
    rest_a = [a.step(actions[t])[1] for t in range(30, 60)]
    b = envs.make_batched("Ant-2x4", 2)
    b.set_state(saved)
    rest_b = [b.step(actions[t])[1] for t in range(30, 60)]
    np.testing.assert_array_equal(np.array(rest_a), np.array(rest_b))


def test_active_mask_steps_only_active_copies():
    batched = envs.make_batched("Ant-2x4", 2, autoreset=False)
    obs0, _ = batched.reset(seed=0)
    actions = np.ones((2, 2, 4)) * 0.5
    obs, rew, term, trunc, _ = batched.step(actions, active=np.array([True, False]))
    assert not np.array_equal(obs[0], obs0[0])
    np.testing.assert_array_equal(obs[1], obs0[1])
    assert (rew[1] == 0).all() and not term[1] and not trunc[1]


def test_bad_names_and_options_are_rejected_with_clear_messages():
    with pytest.raises(ValueError, match=r"unknown scenario 'Ant-3x9'.*Ant-2x4"):
        envs.make("Ant-3x9")
    with pytest.raises(ValueError, match=r"agent_obsk=-1"):
        envs.make("Ant-2x4", agent_obsk=-1)
    with pytest.raises(ValueError, match=r"local_categories"):
        envs.make("Ant-2x4", local_categories=[["qpos", "velocity"]])
    with pytest.raises(ValueError, match=r"not accepted.*bogus_option"):
        envs.make("Ant-2x4", bogus_option=3)
    with pytest.raises(ValueError, match=r"num_envs=0"):
        envs.make_batched("Ant-2x4", 0)
    with pytest.raises(ValueError, match=r"actions have shape"):
        envs.make_batched("Ant-2x4", 2).step(np.zeros((2, 4)))
    bad = np.zeros((1, 2, 4))
    bad[0, 1, 2] = np.nan
    with pytest.raises(ValueError, match=r"non-finite action"):
        envs.make_batched("Ant-2x4", 1).step(bad)
    import dataclasses

    from e2m2.envs.batched import BatchedMaMuJoCo

    unwritten = dataclasses.replace(envs.SCENARIOS["Ant-2x4"], name="Ant-9x9",
                                    has_batched_stepper=False)
    with pytest.raises(ValueError, match=r"does not support Ant-9x9"):
        BatchedMaMuJoCo(unwritten, 1)


def test_other_observation_options_stay_selectable():
    env = envs.make("Ant-2x4", agent_obsk=1, local_categories=None, global_categories=None)
    obs, _ = env.reset(seed=0)
    assert obs["agent_0"].shape[0] > 19  # MaMuJoCo's own defaults (neighbours, contacts)
    batched = envs.make_batched("Ant-2x4", 1, agent_obsk=1, local_categories=None,
                                global_categories=None)
    b_obs, _ = batched.reset(seed=0)
    np.testing.assert_array_equal(b_obs[0, 0, : obs["agent_0"].shape[0]], obs["agent_0"])


def test_registry_lists_the_suite():
    assert {"Ant-2x4", "HalfCheetah-2x3", "Walker2d-2x3", "Hopper-3x1", "Ant-4x2"} <= set(
        envs.SCENARIOS)
    env = envs.make("HalfCheetah-2x3")  # an entry, not a new code path: the ParallelEnv works
    env.reset(seed=0)
    _, rew, *_ = env.step({a: np.zeros(3) for a in env.possible_agents})
    assert rew["agent_0"].shape == (2,)


# --- the analytic task ----------------------------------------------------------------------
def test_analytic_optimal_actions_reach_the_exact_front():
    w = np.array([[0.01, 0.99], [0.5, 0.5], [0.99, 0.01], [0.3, 0.7]])
    u = analytic.optimal_action(w)
    np.testing.assert_allclose(u[1], 0.0, atol=1e-15)  # equal weights: theta = pi/4
    env = envs.make_batched("Analytic-2", len(w), autoreset=False)
    env.reset(seed=0)
    total = np.zeros((len(w), 2))
    for _ in range(5):
        _, rew, term, trunc, _ = env.step(np.repeat(u[:, None, None], 2, axis=1))
        total += rew
    assert trunc.all() and not term.any()
    np.testing.assert_allclose(total, analytic.optimal_returns(w), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(total, axis=1), 5.0)  # on the radius-T arc


def test_analytic_disagreement_and_other_angles_are_dominated_in_utility():
    rng = np.random.default_rng(0)
    w = np.array([0.3, 0.7])
    best = float(w @ analytic._reward(np.full(2, analytic.optimal_action(w)[0])))
    for a in rng.uniform(-1, 1, (2000, 2)):
        assert w @ analytic._reward(a) <= best + 1e-12
    # disagreement shrinks the reward vector (g < 1) at the same mean action
    np.testing.assert_allclose(analytic._reward(np.array([0.2, -0.2])),
                               0.96 * analytic._reward(np.array([0.0, 0.0])))


def test_analytic_hypervolume_closed_form():
    # two preferences: points 5*(cos t, sin t) for t = atan2(w1, w0); HV by hand
    w = np.array([[0.5, 0.5], [1 / (1 + np.sqrt(3)), np.sqrt(3) / (1 + np.sqrt(3))]])
    p1 = 5 * np.array([np.cos(np.pi / 4), np.sin(np.pi / 4)])
    p2 = 5 * np.array([np.cos(np.pi / 3), np.sin(np.pi / 3)])
    by_hand = (p1[0] - p2[0]) * p1[1] + p2[0] * p2[1]
    assert analytic.optimal_sweep_hypervolume(w) == pytest.approx(by_hand, rel=1e-12)
    # a dense sweep approaches the whole front's pi T^2 / 4
    dense = np.stack([np.linspace(0.001, 0.999, 4000), 1 - np.linspace(0.001, 0.999, 4000)], 1)
    assert analytic.optimal_sweep_hypervolume(dense) == pytest.approx(
        analytic.front_hypervolume(), rel=2e-3)


def test_analytic_parallel_env_api():
    from pettingzoo.test import parallel_api_test

    env = envs.make("Analytic-2", n_agents=3)
    parallel_api_test(env, num_cycles=20)
    obs, _ = env.reset(seed=0)
    assert obs["agent_2"].tolist() == [0.0, 0.0, 0.0, 1.0]
    _, rew, _, _, _ = env.step({a: np.array([0.0]) for a in env.possible_agents})
    np.testing.assert_allclose(rew["agent_0"], [np.cos(np.pi / 4), np.sin(np.pi / 4)])
    with pytest.raises(ValueError, match="n_agents=1"):
        envs.make("Analytic-2", n_agents=1)


MAMUJOCO_DEFAULT_OBS = dict(agent_obsk=1, local_categories=None, global_categories=None)


@pytest.mark.parametrize("name, n_agents, action_dim, options", [
    ("Ant-4x2", 4, 2, {}),
    ("Ant-2x4", 2, 4, MAMUJOCO_DEFAULT_OBS),  # neighbours' joints and contact forces
    ("HalfCheetah-2x3", 2, 3, {}),
    ("HalfCheetah-6x1", 6, 1, {}),
    ("Walker2d-2x3", 2, 3, {}),
    ("Hopper-3x1", 3, 1, {})])
def test_batched_stepper_equals_mamujoco_on_other_robots_and_options(name, n_agents, action_dim,
                                                                     options):
    batched = envs.make_batched(name, 2, **options)
    refs = [envs.make(name, **options) for _ in range(2)]
    agents = refs[0].possible_agents
    assert batched.n_agents == n_agents and batched.action_dim == action_dim
    obs, _ = batched.reset(seed=5)
    for n, ref in enumerate(refs):
        ref.reset(seed=5 + n)
    rng = np.random.default_rng(2)
    for _ in range(300):
        actions = rng.uniform(-1, 1, (2, n_agents, action_dim))
        obs, rew, term, trunc, info = batched.step(actions)
        for n, ref in enumerate(refs):
            r_obs, r_rew, r_term, r_trunc, r_info = ref.step(
                {a: actions[n, i] for i, a in enumerate(agents)})
            np.testing.assert_array_equal(rew[n], r_rew[agents[0]])
            if batched.scenario.sums_to_reward:
                assert rew[n].sum() == pytest.approx(r_info[agents[0]]["scalar_reward"],
                                                     abs=1e-12)
            assert term[n] == r_term[agents[0]] and trunc[n] == r_trunc[agents[0]]
            np.testing.assert_array_equal(info["state"][n] if not (term[n] or trunc[n])
                                          else info["final_state"][n], ref.state())
            if r_term[agents[0]] or r_trunc[agents[0]]:
                r_obs, _ = ref.reset()
            for i, a in enumerate(agents):
                np.testing.assert_array_equal(obs[n, i, : len(r_obs[a])], r_obs[a])


def test_suite_objectives_are_moma_acs():
    """Forward velocity and control cost (HalfCheetah, Walker2d: an exact split of the reward);
    Hopper's forward velocity and height as MO-Gymnasium's mo-hopper-2obj-v5 (both objectives
    carry the control cost and the healthy reward), checked against the info terms."""
    for name in ("HalfCheetah-2x3", "HalfCheetah-6x1", "Walker2d-2x3"):
        scenario = envs.get_scenario(name)
        assert scenario.sums_to_reward
        assert [o.terms[0] for o in scenario.objectives] == ["reward_forward", "reward_ctrl"]
    hopper = envs.get_scenario("Hopper-3x1")
    assert hopper.objective_names == ("speed", "height") and not hopper.sums_to_reward
    env = envs.make("Hopper-3x1")
    env.reset(seed=1)
    rng = np.random.default_rng(1)
    heights = []
    for _ in range(30):
        _, rew, term, _, info = env.step({a: rng.uniform(-1, 1, 1) for a in env.possible_agents})
        info = info["agent_0"]
        speed, height = rew["agent_0"]
        assert speed == info["x_velocity"] + info["reward_ctrl"] + info["reward_survive"]
        assert height == pytest.approx(10 * info["z_distance_from_origin"] + info["reward_ctrl"]
                                       + info["reward_survive"], abs=1e-12)
        heights.append(info["z_distance_from_origin"])
        if term["agent_0"]:
            break
    assert np.ptp(heights) > 0  # the height term moves


@pytest.mark.parametrize("name", ["HalfCheetah-2x3", "HalfCheetah-6x1", "Walker2d-2x3",
                                  "Hopper-3x1"])
def test_mamujoco_observations_are_mamujocos_defaults(name):
    """``observations="mamujoco"`` (the suite profile) gives exactly what a plain
    ``mamujoco_v1.parallel_env(robot, conf)`` observes, in the ParallelEnv and the batched
    stepper, over a rollout with resets."""
    from e2m2.envs.mamujoco import _import_mamujoco

    scenario = envs.get_scenario(name)
    plain = _import_mamujoco().parallel_env(scenario.robot, scenario.agent_conf)
    ours = envs.make(name, observations="mamujoco")
    batched = envs.make_batched(name, 1, observations="mamujoco")
    agents = plain.possible_agents
    p_obs, _ = plain.reset(seed=3)
    o_obs, _ = ours.reset(seed=3)
    b_obs, _ = batched.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(200):
        for i, a in enumerate(agents):
            np.testing.assert_array_equal(o_obs[a], p_obs[a])
            np.testing.assert_array_equal(b_obs[0, i, : len(p_obs[a])], p_obs[a])
        actions = rng.uniform(-1, 1, (1, batched.n_agents, batched.action_dim))
        step = {a: actions[0, i, : plain.action_space(a).shape[0]] for i, a in enumerate(agents)}
        p_obs, _, p_term, p_trunc, _ = plain.step(step)
        o_obs, *_ = ours.step(step)
        b_obs, *_ = batched.step(actions)
        if p_term[agents[0]] or p_trunc[agents[0]]:
            p_obs, _ = plain.reset()
            o_obs, _ = ours.reset()
    # MaMuJoCo's default observation depth is 1: every agent sees a neighbour's joints, so the
    # observation is longer than the paper's own-joints set
    paper = envs.make_batched(name, 1)
    assert batched.obs_dim > paper.obs_dim


def test_unknown_observation_set_is_rejected():
    with pytest.raises(ValueError, match="observations='local' is not allowed: one of paper, "
                                         "mamujoco"):
        envs.make_batched("HalfCheetah-2x3", 1, observations="local")
    with pytest.raises(ValueError, match="observations="):
        envs.make("Analytic-2", observations="x")


def test_forward_backward_cheetah_rewards_opposite_gaits():
    """HalfCheetah-2x3-FwdBwd: "forward" is HalfCheetah-v5's reward (x velocity - 0.1 |a|^2),
    "backward" the same with the velocity negated; their sum is -2 x the control cost, so
    standing still is the only policy with both at 0 and each objective's optimum is the
    other's worst. The reference point comes with the scenario (a fast runner's backward
    return is far below MOMA-AC's -1000)."""
    from e2m2.config import build_config

    scenario = envs.get_scenario("HalfCheetah-2x3-FwdBwd")
    assert scenario.objective_names == ("forward", "backward") and not scenario.sums_to_reward
    env = envs.make("HalfCheetah-2x3-FwdBwd")
    batched = envs.make_batched("HalfCheetah-2x3-FwdBwd", 1)
    env.reset(seed=4)
    batched.reset(seed=4)
    rng = np.random.default_rng(4)
    velocities = []
    for _ in range(50):
        actions = rng.uniform(-1, 1, (1, 2, 3))
        _, rew, _, _, info = env.step({a: actions[0, i] for i, a in enumerate(env.possible_agents)})
        _, b_rew, *_ = batched.step(actions)
        info = info["agent_0"]
        forward, backward = rew["agent_0"]
        ctrl = -0.1 * float(np.sum(actions ** 2))
        assert info["reward_ctrl"] == pytest.approx(ctrl, abs=1e-12)
        assert forward == info["x_velocity"] + info["reward_ctrl"]
        assert forward == pytest.approx(info["scalar_reward"], abs=1e-12)
        assert backward == pytest.approx(-info["x_velocity"] + ctrl, abs=1e-12)
        assert forward + backward == pytest.approx(2 * ctrl, abs=1e-12)
        np.testing.assert_array_equal(b_rew[0], rew["agent_0"])
        velocities.append(info["x_velocity"])
    assert min(velocities) < 0 < max(velocities)  # both signs occur: the objectives swap order
    assert build_config("suite", env="HalfCheetah-2x3-FwdBwd").reference_point == (-15000.0,
                                                                                     -15000.0)
    assert build_config("suite", env="HalfCheetah-2x3").reference_point == (-1000.0, -1000.0)
    assert build_config("suite", env="HalfCheetah-2x3-FwdBwd",
                        reference_point="[-5, -5]").reference_point == (-5.0, -5.0)
