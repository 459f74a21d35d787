"""Bad input: a clear error naming the field, and the env exactly as it was."""

import pickle

import numpy as np
import pytest

import segmented_arm_env as sae
from segmented_arm_env.views.multiagent import COORDINATOR


def snapshot(env):
    e = env._engine
    return pickle.dumps((e.q, e.q_cmd, e.steps, e.goal, e.subgoal_world, e.subgoal_local, e.since_decision,
                         e.decision, env.np_random.bit_generator.state, list(env.agents)))


def good_actions(env):
    acts = {a: np.zeros(6, np.float32) for a in env.segment_agents}
    acts[COORDINATOR] = env.tip_positions.astype(np.float32)
    return acts


@pytest.mark.parametrize("mutate, match", [
    (lambda a: a.update(segment_1=np.full(6, np.nan)), r"segment_1.*finite"),
    (lambda a: a.update(segment_0=np.array([0, 0, np.inf, 0, 0, 0])), r"segment_0.*finite"),
    (lambda a: a.update(segment_2=np.zeros(5)), r"segment_2.*shape \(6,\).*got shape \(5,\)"),
    (lambda a: a.update(segment_0=np.zeros((2, 6))), r"segment_0.*shape \(6,\)"),
    (lambda a: a.pop("segment_1"), r"missing.*segment_1"),
    (lambda a: a.pop(COORDINATOR), r"missing.*coordinator_0"),
    (lambda a: a.update(segment_9=np.zeros(6)), r"unknown agent.*segment_9"),
    (lambda a: a.update(coordinator_0=np.full((3, 3), np.nan)), r"coordinator_0.*finite"),
    (lambda a: a.update(coordinator_0=np.zeros(3)), r"coordinator_0.*shape \(3, 3\)"),
])
def test_bad_actions_raise_and_leave_state_untouched(mutate, match):
    env = sae.parallel_env(num_segments=3)
    env.reset(seed=0)
    env.step(good_actions(env))
    before = snapshot(env)
    acts = good_actions(env)
    mutate(acts)
    with pytest.raises(ValueError, match=match):
        env.step(acts)
    assert snapshot(env) == before
    env.step(good_actions(env))  # and the env still works


def test_non_numeric_action_is_a_type_error():
    env = sae.parallel_env(num_segments=1)
    env.reset(seed=0)
    acts = good_actions(env)
    acts["segment_0"] = "left"
    with pytest.raises((TypeError, ValueError), match="segment_0"):
        env.step(acts)
    with pytest.raises(TypeError, match="actions"):
        env.step([0] * 6)


def test_out_of_range_finite_actions_are_clipped():
    env = sae.parallel_env(num_segments=1)
    env.reset(seed=0, options={"q": np.zeros(6)})
    acts = good_actions(env)
    acts["segment_0"] = np.full(6, 50.0, np.float32)
    acts[COORDINATOR] = np.full((1, 3), 1e6, np.float32)
    env.step(acts)
    np.testing.assert_allclose(env.joint_angles, np.full(6, env.cfg.max_joint_step))
    np.testing.assert_allclose(env.subgoals, np.full((1, 3), env.cfg.arm.reach))


def test_discrete_coordinator_rejects_bad_index():
    env = sae.parallel_env(num_segments=2, coordinator_action="discrete")
    env.reset(seed=0)
    before = snapshot(env)
    acts = good_actions(env)
    for bad in (7, -1, 2.5, np.nan, "a"):
        acts[COORDINATOR] = bad
        with pytest.raises(ValueError, match="coordinator_0"):
            env.step(acts)
    assert snapshot(env) == before


def test_step_before_reset_or_after_done_is_clear():
    env = sae.parallel_env(num_segments=1, max_cycles=1)
    with pytest.raises(ValueError, match="reset"):
        env.step({})
    env.reset(seed=0)
    env.step(good_actions(env))
    with pytest.raises(ValueError, match="reset"):
        env.step(good_actions(env))


@pytest.mark.parametrize("kwargs, match", [
    ({"num_segments": 0}, "num_segments"),
    ({"backend": "bullet"}, "backend"),
    ({"subgoal_period": 0}, "subgoal_period"),
    ({"goal_tolerance": -0.1}, "goal_tolerance"),
    ({"max_cycles": 0}, "max_cycles"),
    ({"reward_mode": "shaped"}, "reward_mode"),
    ({"coordinator_action": "both"}, "coordinator_action"),
])
def test_impossible_configs(kwargs, match):
    with pytest.raises(ValueError, match=match):
        sae.parallel_env(**kwargs)


def test_unknown_config_option_is_a_type_error():
    with pytest.raises(TypeError, match="num_segment"):
        sae.parallel_env(num_segment=4)


def test_goal_outside_workspace_and_bad_reset_options():
    env = sae.parallel_env(num_segments=2)
    env.reset(seed=0)
    before = snapshot(env)
    with pytest.raises(ValueError, match="outside the workspace"):
        env.reset(seed=1, options={"goal": [0.0, 0.0, 2.5]})
    with pytest.raises(ValueError, match="goal"):
        env.reset(options={"goal": [0.0, np.nan, 1.0]})
    with pytest.raises(ValueError, match=r"q.*shape \(12,\)"):
        env.reset(options={"q": np.zeros(6)})
    with pytest.raises(ValueError, match="joint range"):
        env.reset(options={"q": np.full(12, 3.0)})
    with pytest.raises(TypeError, match="reset options: expected a dict"):
        env.reset(seed=1, options="goal")
    with pytest.raises(ValueError, match="failed_joints"):
        env.reset(options={"failed_joints": [True]})  # (indices, not a mask)
    assert snapshot(env) == before


def test_kinematics_refuses_non_finite_angles():
    kin = sae.ArmKinematics(sae.ArmSpec(num_segments=2))
    q = np.zeros(12)
    q[7] = np.nan
    with pytest.raises(ValueError, match=r"q: joint angles must be finite.*\[7\]"):
        kin.tip_positions(q)


@pytest.mark.parametrize("n", [1, 3])
def test_goal_inside_the_reach_but_beyond_the_joint_limits_is_refused(n):
    """Below the base, almost an arm's length away: inside the reach sphere, but no pose within the joint limits
    (+-pi/2) gets there; every goal the env draws itself (the tip of a random valid pose) is accepted."""
    env = sae.parallel_env(num_segments=n)
    env.reset(seed=0)
    before = snapshot(env)
    with pytest.raises(ValueError, match=r"goal.*outside the workspace.*joint limits"):
        env.reset(seed=1, options={"goal": [0.0, 0.0, -(n - 0.1)]})
    assert snapshot(env) == before
    for seed in range(20):
        env.reset(seed=seed)
        goal = env.goal
        env.reset(seed=seed, options={"goal": goal})
        np.testing.assert_array_equal(env.goal, goal)


def test_refused_goal_leaves_the_frames_of_the_pose():
    """The reachability check runs IK on Pinocchio data of its own: after a refused goal the next step is the one
    an untouched twin takes (base-frame discrete sub-goals read the segments' frames before any FK)."""
    def make():
        env = sae.parallel_env(num_segments=3, subgoal_frame="base", coordinator_action="discrete")
        env.reset(seed=4)
        return env

    env, twin = make(), make()
    with pytest.raises(ValueError, match="outside the workspace"):
        env.reset(seed=9, options={"goal": [0.0, 0.0, -2.9]})
    actions = {a: np.full(6, 0.3, np.float32) for a in env.segment_agents} | {"coordinator_0": 1}
    for _ in range(3):
        ours, theirs = env.step(actions)[0], twin.step(actions)[0]
        for agent in ours:
            np.testing.assert_array_equal(ours[agent], theirs[agent])


def test_flat_env_bad_action():
    import gymnasium as gym

    env = gym.make("SegmentedArmReach-v0", num_segments=2).unwrapped
    env.reset(seed=0)
    q = env._engine.q.copy()
    with pytest.raises(ValueError, match=r"action.*shape \(12,\)"):
        env.step(np.zeros(6))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.full(12, np.nan))
    with pytest.raises(TypeError, match="real-valued.*complex"):
        env.step(np.full(12, 0.1 + 1j))
    np.testing.assert_array_equal(env._engine.q, q)


def test_gymnasium_env_refusing_a_goal_keeps_its_generator():
    import gymnasium as gym

    env, twin = (gym.make("SegmentedArmReach-v0", num_segments=1) for _ in range(2))
    env.reset(seed=2)
    twin.reset(seed=2)
    with pytest.raises(ValueError, match="outside the workspace"):
        env.reset(seed=99, options={"goal": [0.0, 0.0, -0.9]})
    np.testing.assert_array_equal(env.reset()[0]["desired_goal"], twin.reset()[0]["desired_goal"])


def test_complex_or_text_actions_are_refused_not_cast():
    env = sae.parallel_env(num_segments=2)
    env.reset(seed=0)
    before = snapshot(env)
    actions = {a: env.action_space(a).sample() for a in env.agents}
    for agent, bad in (("segment_1", np.full(6, 0.1 + 1j)), ("segment_0", np.array(["a"] * 6)),
                       ("coordinator_0", np.full((2, 3), 0.5 + 0j))):
        with pytest.raises(TypeError, match=rf"{agent}: expected a real-valued action"):
            env.step({**actions, agent: bad})
    assert snapshot(env) == before
    env.step({**actions, "segment_0": np.ones(6, dtype=int)})  # integers are numbers
