"""Tasks as modules: a task added as one class plus its registration runs in every view, unchanged."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import api_test, parallel_api_test

import segmented_arm_env as sae
from segmented_arm_env.tasks import TASKS, ReachTask, Term, register, task_class
from segmented_arm_env.tasks.base import Inputs, total


def squared(x: Inputs):
    return x.dist * x.dist


@register("reach_near")
class NearReach(ReachTask):
    """Goals from 2% of the joint range (near the straight pose), a squared-distance cost, short episodes."""

    defaults = {"max_cycles": 25, "reward_mode": "sparse"}

    def goal_angles(self, engine, k):
        return 0.02 * engine.sample_q(k, 6 * engine.n)

    def target_terms(self):
        return (*super().target_terms(), Term("squared", -0.5, squared))


def test_registry_and_defaults():
    assert {"reach", "local", "obstacles", "failures", "reach_near"} <= set(TASKS)
    assert task_class("reach_near") is NearReach
    assert sae.make_config(task="obstacles").num_obstacles == 1 and sae.make_config(task="failures").joint_failures == 4
    cfg = sae.make_config(task="reach_near", reward_mode="dense")
    assert (cfg.task, cfg.max_cycles, cfg.reward_mode) == ("reach_near", 25, "dense")  # given options win
    local = sae.make_config(task="local")
    assert (local.subgoal_source, local.reward_mode, local.subgoal_hold, local.terminate_on_success) == \
        ("random", "progress", 5, False)
    assert sae.make_config().task == "reach" and sae.make_config(subgoal_source="random").reward_mode == "dense"
    with pytest.raises(ValueError, match="task: expected one of"):
        sae.parallel_env(task="nope")
    with pytest.raises(TypeError, match="Task subclass"):
        register("bad")(object)


def test_new_task_in_the_pettingzoo_views():
    env = sae.parallel_env(num_segments=2, task="reach_near")
    parallel_api_test(env, num_cycles=30)
    api_test(sae.env(num_segments=2, task="reach_near"), num_cycles=30)
    env.reset(seed=0)
    # its goals: near the straight pose's end effector (0, 0, 2)
    assert np.linalg.norm(env.goal - np.array([0.0, 0.0, 2.0])) < 0.3
    _, rewards, _, trunc, infos = env.step({a: env.action_space(a).sample() * 0 for a in env.agents}
                                           | {sae.COORDINATOR: env.tip_positions.astype(np.float32)})
    d = infos["coordinator_0"]["distance_to_goal"]
    sparse = 0.0 if infos["coordinator_0"]["is_success"] else -1.0
    assert rewards["coordinator_0"] == pytest.approx(sparse - 0.5 * d * d)  # summed terms, window of one step
    d0 = infos["segment_0"]["subgoal_distance"]
    assert rewards["segment_0"] == pytest.approx((0.0 if d0 < 0.05 else -1.0) - 0.5 * d0 * d0)


def test_new_task_in_the_gymnasium_view():
    env = gym.make("SegmentedArmReach-v0", num_segments=2, task="reach_near", reward_mode="dense")
    check_env(env.unwrapped)
    obs, _ = env.reset(seed=1)
    obs, reward, *_ = env.step(env.action_space.sample())
    d = np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"])
    assert reward == pytest.approx(-d - 0.5 * d * d + (d < 0.05), abs=1e-5)
    assert env.unwrapped.compute_reward(obs["achieved_goal"], obs["desired_goal"], {}) == pytest.approx(reward,
                                                                                                        abs=1e-5)


def test_new_task_in_the_batched_views():
    torch.set_num_threads(1)
    local = sae.LocalSegmentsVecEnv(8, num_segments=3, task="reach_near", subgoal_source="random")
    flat = sae.FlatArmVecEnv(8, num_segments=3, task="reach_near")
    for env in (local, flat):
        with torch.inference_mode():
            _, reward, _, extras = env.step(torch.zeros(env.num_envs, env.num_actions))
        assert {"/reward/sparse", "/reward/squared"} <= set(extras["log"])
        # the logged terms are the reward's parts
        assert float(extras["log"]["/reward/sparse"] + extras["log"]["/reward/squared"]) == \
            pytest.approx(float(reward.mean()), abs=1e-5)
        assert float((env.engine.goal - torch.tensor([0.0, 0.0, 3.0])).norm(dim=-1).max()) < 0.3


def test_reward_terms_by_mode():
    cfg = sae.make_config(action_penalty=0.1, success_bonus=2.0)
    names = {mode: [t.name for t in ReachTask(cfg.replace(reward_mode=mode)).target_terms()]
             for mode in ("dense", "sparse", "progress")}
    assert names == {"dense": ["distance", "success", "collision"], "sparse": ["sparse", "collision"],
                     "progress": ["progress", "success", "collision"]}
    no_penalty = cfg.replace(collision_penalty=0.0)
    assert [t.name for t in ReachTask(no_penalty).target_terms()] == ["distance", "success"]
    assert [t.name for t in ReachTask(cfg).segment_terms()] == ["action"]  # a zero scale leaves a term out
    d = np.array([[0.01, 0.5]])
    log = {}
    out = total(ReachTask(cfg).target_terms(), Inputs(d, d < 0.05, None, 0.05), log=log)
    np.testing.assert_allclose(out, [[2.0 - 0.01, -0.5]])
    np.testing.assert_allclose(log["distance"], -d)
