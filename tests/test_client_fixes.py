"""What client libraries trip on, fixed at the root: the flat coordinator action, Python's wording for unknown
keywords, the GoalEnv reward from its own observation, and headless rendering by default."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

import segmented_arm_env as sae


def test_continuous_flat_coordinator_action_is_the_same_action_flattened():
    flat, box = (sae.parallel_env(num_segments=3, coordinator_action=a) for a in ("continuous_flat", "continuous"))
    assert flat.action_space(sae.COORDINATOR).shape == (9,) and box.action_space(sae.COORDINATOR).shape == (3, 3)
    assert np.array_equal(flat.action_space(sae.COORDINATOR).high, box.action_space(sae.COORDINATOR).high.ravel())
    rng = np.random.default_rng(0)
    flat.reset(seed=1)
    box.reset(seed=1)
    for _ in range(15):
        seg = {a: rng.uniform(-1, 1, 6).astype(np.float32) for a in flat.segment_agents}
        target = (box.tip_positions + rng.uniform(-0.2, 0.2, (3, 3))).astype(np.float32)
        a = flat.step({**seg, sae.COORDINATOR: target.reshape(-1)})
        b = box.step({**seg, sae.COORDINATOR: target})
        assert all(np.array_equal(a[0][k], b[0][k]) for k in b[0]) and a[1] == b[1]
    with pytest.raises(ValueError, match=r"coordinator_0.*\(9,\)"):
        flat.step({**seg, sae.COORDINATOR: target})


@pytest.mark.parametrize("make", [lambda **kw: sae.parallel_env(**kw),
                                  lambda **kw: gym.make("SegmentedArmReach-v0", **kw),
                                  lambda **kw: sae.FlatArmVecEnv(2, **kw)])
def test_unknown_keywords_in_pythons_wording(make):
    with pytest.raises(TypeError, match="got an unexpected keyword argument 'frameskip'") as err:
        make(frameskip=4)
    assert "known options" in str(err.value) and "frame_skip" in str(err.value)


@pytest.mark.parametrize("cfg", [{}, {"reward_mode": "sparse"}, {"num_obstacles": 2, "success_bonus": 3.0}])
def test_goal_env_reward_is_compute_reward_of_its_observation(cfg):
    env = gym.make("SegmentedArmReach-v0", num_segments=2, **cfg)
    env.reset(seed=0)
    for _ in range(40):
        obs, reward, term, trunc, info = env.step(env.action_space.sample())
        assert reward == env.unwrapped.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)  # bit for bit
        if term or trunc:
            env.reset()


def test_headless_rendering_needs_no_mujoco_gl():
    code = ("import os, segmented_arm_env as sae\n"
            "assert os.environ['MUJOCO_GL'] == 'egl'\n"
            "for _ in range(2):\n"
            "    env = sae.parallel_env(num_segments=1, render_mode='rgb_array', render_width=64, render_height=64)\n"
            "    env.reset(seed=0)\n"
            "    assert env.render().shape == (64, 64, 3)\n"
            "    env.close()\n")
    environ = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY")}
    out = subprocess.run([sys.executable, "-c", code], env=environ, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]


@pytest.mark.parametrize("source", ["random", "ik"])
def test_segments_only_envs_have_homogeneous_agents(source):
    from pettingzoo.test import parallel_api_test

    env = sae.parallel_env(num_segments=3, subgoal_source=source)
    assert env.possible_agents == ["segment_0", "segment_1", "segment_2"]
    for a in env.possible_agents:
        assert env.observation_space(a) == env.observation_space("segment_0")
        assert env.action_space(a) == env.action_space("segment_0")
    parallel_api_test(env, num_cycles=30)
    with pytest.raises(ValueError, match="unknown agent"):
        env.reset(seed=0)
        env.step({a: np.zeros(6, np.float32) for a in env.agents} | {sae.COORDINATOR: np.zeros((3, 3))})


def test_ik_source_hands_out_the_oracle_plan_and_a_dls_arm_reaches_the_goal():
    from agents.experts.ik import DLSSegmentController
    from segmented_arm_env.engine import oracle

    env = sae.parallel_env(num_segments=3, subgoal_source="ik")
    kin = sae.ArmKinematics(env.cfg.arm)
    obs, _ = env.reset(seed=2)
    q, goal = env.joint_angles, env.goal
    obs, *_ = env.step({a: np.zeros(6, np.float32) for a in env.agents})  # (zero actions: the pose stays)
    planned = oracle.plan(kin, q, goal)[1]
    for i, a in enumerate(env.segment_agents):
        np.testing.assert_allclose(obs[a][9:12], planned[i], atol=1e-5)  # its sub-goal, in its base frame
    segments, wins = DLSSegmentController(env.cfg), 0
    for ep in range(5):
        obs, _ = env.reset(seed=100 + ep)
        while env.agents:
            obs, _, _, _, infos = env.step(segments.act(obs))
        wins += infos["segment_0"]["is_success"]
    assert wins >= 4
    import torch

    torch.set_num_threads(1)
    vec = sae.LocalSegmentsVecEnv(4, num_segments=2, subgoal_source="ik")
    with torch.inference_mode():
        obs, *_ = vec.step(torch.zeros(vec.num_envs, 6))
    assert torch.isfinite(obs["policy"]).all()


@pytest.mark.parametrize("cfg", [{"subgoal_source": "random"}, {"subgoal_source": "ik"}, {"subgoal_frame": "base"}])
def test_finite_segment_bounds_where_the_subgoals_are_held_in_base_frames(cfg):
    spaces = [sae.parallel_env(num_segments=n, **cfg).observation_space("segment_0") for n in (1, 3, 6)]
    assert all(s == spaces[0] for s in spaces)
    assert np.isfinite(spaces[0].low).all() and np.isfinite(spaces[0].high).all()
    env = sae.parallel_env(num_segments=3, max_cycles=60, **cfg)
    for ep in range(4):  # random play stays inside them
        obs, _ = env.reset(seed=ep)
        while env.agents:
            for a in env.segment_agents:
                assert env.observation_space(a).contains(obs[a]), a
            obs, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})


@pytest.mark.parametrize("n", [1, 4])
def test_world_frame_subgoals_have_finite_bounds_and_play_stays_inside(n):
    """The default env (coordinator, world-frame sub-goals): finite bounds that grow with N (a world point seen from a
    moving base), the same shape for every N; the coordinator's most extreme targets stay inside them."""
    env = sae.parallel_env(num_segments=n, max_cycles=30)
    space = env.observation_space("segment_0")
    assert np.isfinite(space.low).all() and np.isfinite(space.high).all()
    assert space.shape == sae.parallel_env(num_segments=n + 5).observation_space("segment_0").shape
    rng = np.random.default_rng(n)
    for ep in range(3):
        obs, _ = env.reset(seed=ep)
        while env.agents:
            for a in env.agents:
                assert env.observation_space(a).contains(obs[a]), a
            acts = {a: env.action_space(a).sample() for a in env.agents}
            box = env.action_space(sae.COORDINATOR)  # corners of the reach box, the farthest sub-goals there are
            acts[sae.COORDINATOR] = np.where(rng.random(box.shape) < 0.5, box.low, box.high).astype(np.float32)
            obs, *_ = env.step(acts)


def test_pettingzoo_api_test_gives_no_infinite_bound_warning():
    from pettingzoo.test import api_test

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        api_test(sae.env(num_segments=3), num_cycles=10)
    assert not [w for w in caught if "infinity" in str(w.message)], [str(w.message) for w in caught]


def test_torchrun_ranks_get_their_gpu_seed_and_log_dir(monkeypatch):
    """rsl-rl's multi-GPU path: under torchrun each process trains on cuda:LOCAL_RANK with its own seed; ranks > 0
    log apart and do not ship. (NCCL itself needs GPUs: not run here.)"""
    import argparse

    from agents.cli.train import distributed

    def args(**kw):
        return argparse.Namespace(**{"what": "local", "algo": None, "device": "cuda", "seed": 3, "log_dir": "runs/x",
                                     **kw})

    assert distributed(a := args()) == 0 and a.device == "cuda" and a.seed == 3  # (no torchrun: unchanged)
    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setenv("RANK", "1")
    monkeypatch.setenv("LOCAL_RANK", "1")
    assert distributed(a := args()) == 1
    assert (a.device, a.seed, a.log_dir) == ("cuda:1", 4, "runs/x/rank1")
    assert distributed(args(what="flat", algo="ppo")) == 1
    with pytest.raises(ValueError, match="--device"):
        distributed(args(device="cpu"))
    with pytest.raises(ValueError, match="rsl-rl PPO recipes"):
        distributed(args(what="subgoals"))
