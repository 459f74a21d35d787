"""The pixels observation (``observation_mode="pixels"``): three MuJoCo cameras' images in the Gymnasium env's
observation and coordinator_0's (a Dict), the joint angles alone beside them, headless, and refused by the batched
views."""

import gymnasium as gym
import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import segmented_arm_env as sae
from segmented_arm_env.views.vec_env import FlatArmVecEnv


@pytest.mark.parametrize("backend", ["kinematic", "mujoco"])
def test_the_goal_env_observes_three_cameras_and_the_joint_angles(backend):
    env = sae.SegmentedArmReachEnv(num_segments=2, observation_mode="pixels", backend=backend)
    state = sae.SegmentedArmReachEnv(num_segments=2, backend=backend)
    obs, _ = env.reset(seed=3)
    ref, _ = state.reset(seed=3)
    assert env.observation_space.contains(obs) and set(obs) == {"observation", "achieved_goal", "desired_goal",
                                                                 "pixels"}
    assert obs["pixels"].shape == (3, 128, 128, 3) and obs["pixels"].dtype == np.uint8
    np.testing.assert_array_equal(obs["observation"], ref["observation"][:12])  # (the joint angles alone)
    np.testing.assert_array_equal(obs["desired_goal"], ref["desired_goal"])
    views = obs["pixels"].reshape(3, -1).astype(int)
    assert all(np.abs(views[i] - views[j]).mean() > 1.0 for i, j in ((0, 1), (1, 2), (0, 2)))  # (three viewpoints)
    action = np.ones(12, dtype=np.float32)
    nxt, reward, *_ = env.step(action)
    ref_nxt, ref_reward, *_ = state.step(action)
    assert reward == ref_reward and np.abs(nxt["pixels"].astype(int) - obs["pixels"]).mean() > 0.05  # (it moved)
    assert env.compute_reward(nxt["achieved_goal"], nxt["desired_goal"], None) == reward
    env.close()


def test_the_goal_marker_shows_in_the_images_and_depth_is_optional():
    env = sae.SegmentedArmReachEnv(num_segments=1, observation_mode="pixels", pixel_size=64, pixel_depth=True)
    near, _ = env.reset(seed=0, options={"goal": [0.3, 0.3, 0.6]})
    far, _ = env.reset(seed=0, options={"goal": [-0.3, -0.3, 0.6]})
    assert near["pixels"].shape == (3, 64, 64, 3) and near["depth"].shape == (3, 64, 64)
    np.testing.assert_array_equal(near["observation"], far["observation"])  # (the same pose: only the goal moved)
    green = lambda px: (px[..., 1].astype(int) - px[..., 0] > 60) & (px[..., 1].astype(int) - px[..., 2] > 60)  # noqa: E731
    assert green(near["pixels"]).sum() > 0 and not np.array_equal(green(near["pixels"]), green(far["pixels"]))
    assert near["depth"].dtype == np.float32 and 0.0 < near["depth"].min() < 10.0
    assert env.observation_space.contains(near)


def test_the_coordinator_observes_images_under_the_pettingzoo_api():
    env = sae.parallel_env(num_segments=2, observation_mode="pixels", pixel_size=32, max_cycles=6)
    space = env.observation_space(sae.COORDINATOR)
    assert isinstance(space, gym.spaces.Dict) and space["pixels"].shape == (3, 32, 32, 3)
    assert space["observation"].shape == (12,)
    obs, _ = env.reset(seed=0)
    assert space.contains(obs[sae.COORDINATOR]) and obs["segment_0"].shape == env.observation_space("segment_0").shape
    parallel_api_test(sae.parallel_env(num_segments=2, observation_mode="pixels", pixel_size=16, max_cycles=4),
                      num_cycles=4)


def test_bad_pixel_settings_are_refused_by_name():
    with pytest.raises(ValueError, match="observation_mode"):
        sae.SegmentedArmReachEnv(observation_mode="images")
    with pytest.raises(ValueError, match="pixel_size"):
        sae.SegmentedArmReachEnv(observation_mode="pixels", pixel_size=4)
    with pytest.raises(ValueError, match="observation_mode: the batched views observe states"):
        FlatArmVecEnv(4, num_segments=1, observation_mode="pixels")
