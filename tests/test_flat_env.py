"""The Gymnasium view: env_checker, GoalEnv reward, same task maths as the multi-agent env."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import segmented_arm_env as sae
from segmented_arm_env.views.multiagent import COORDINATOR


def test_check_env_with_every_render_mode(monkeypatch):
    """gymnasium's checker makes the env in every render mode of its metadata: 'human' on a machine without a display
    warns and draws nothing instead of failing."""
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.warns(RuntimeWarning, match="needs a display"):
        check_env(gym.make("SegmentedArmReach-v0", num_segments=2).unwrapped)
    env = sae.parallel_env(num_segments=2, render_mode="human")
    env.reset(seed=0)
    with pytest.warns(RuntimeWarning, match="needs a display"):
        assert env.render() is None
    assert env.render() is None  # (warned once)


@pytest.mark.parametrize("n", [1, 4])
@pytest.mark.parametrize("backend", ["kinematic", "mujoco"])
def test_check_env(n, backend):
    env = gym.make("SegmentedArmReach-v0", num_segments=n, backend=backend)
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=0)
    assert obs["observation"].shape == (9 * n,) and env.action_space.shape == (6 * n,)
    assert "is_success" in info


def test_compute_reward_is_vectorised_and_matches_step():
    env = gym.make("SegmentedArmReach-v0", num_segments=2, max_episode_steps=20).unwrapped
    obs, _ = env.reset(seed=3)
    obs, r, term, trunc, info = env.step(env.action_space.sample())
    assert r == pytest.approx(env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info), abs=1e-5)
    ach = np.random.default_rng(0).normal(size=(5, 3))
    des = ach.copy()
    des[:2] += 1.0
    rewards = env.compute_reward(ach, des, [info] * 5)
    assert rewards.shape == (5,)
    np.testing.assert_allclose(rewards[2:], 1.0)  # within tolerance: the success bonus
    np.testing.assert_allclose(rewards[:2], -np.sqrt(3.0))
    sparse = gym.make("SegmentedArmReach-v0", reward_mode="sparse").unwrapped
    np.testing.assert_allclose(sparse.compute_reward(ach, des, None), [-1, -1, 0, 0, 0])


def test_flat_and_multi_agent_envs_share_the_task():
    """Same seed and joint commands: same goal, same arm, same global reward (one engine behind both)."""
    flat = gym.make("SegmentedArmReach-v0", num_segments=3).unwrapped
    multi = sae.parallel_env(num_segments=3)
    fo, _ = flat.reset(seed=11)
    multi.reset(seed=11)
    np.testing.assert_allclose(fo["desired_goal"], multi.goal.astype(np.float32))
    rng = np.random.default_rng(1)
    for _ in range(30):
        a = rng.uniform(-1, 1, 18).astype(np.float32)
        fo, fr, *_ = flat.step(a)
        acts = {f"segment_{i}": a[6 * i : 6 * i + 6] for i in range(3)}
        acts[COORDINATOR] = multi.tip_positions.astype(np.float32)
        _, _, _, _, infos = multi.step(acts)
        np.testing.assert_allclose(fo["observation"][:18], multi.joint_angles, atol=1e-6)
        assert infos["segment_0"]["distance_to_goal"] == pytest.approx(-fr, abs=1e-6)
        if not multi.agents:
            break
