"""The goal-conditioned learner of the Fetch study (agents/algorithms/her.py): its layout and reward are the env's,
HER's future relabelling, the demonstrations of the IK reference with the Q-filter, the curiosity bonus, the
``segarm train td3 --her --demonstrations K --curiosity W`` recipe and its refusals."""

import json

import numpy as np
import pytest
import torch

import segmented_arm_env as sae
from agents.algorithms import her, td3
from agents.checkpoints import load_checkpoint
from agents.cli import main
from agents.evaluation import evaluate_batched
from agents.experts.ik import IKPlanner
from agents.train import td3 as recipe
from segmented_arm_env.views.vec_env import FlatArmVecEnv

SPARSE = {"reward_mode": "sparse", "terminate_on_success": False, "max_cycles": 51}


@pytest.mark.parametrize("n", [1, 3])
def test_layout_finds_the_goal_and_the_end_effector_in_the_flat_observation(n):
    env = FlatArmVecEnv(5, num_segments=n, seed=1, **SPARSE)
    obs, layout, f = env.get_observations()["policy"], her.GoalLayout.of(n), env.fields()
    assert torch.equal(obs[:, layout.goal], f.goal) and torch.equal(obs[:, layout.end], f.tips[:, -1])
    torch.testing.assert_close(obs[:, layout.error], f.goal - f.tips[:, -1])
    torch.testing.assert_close(layout.with_goal(obs, obs[:, layout.goal]), obs)
    goal = torch.randn(5, 3)
    moved = layout.with_goal(obs, goal)
    assert torch.equal(moved[:, layout.goal], goal) and torch.equal(moved[:, : 9 * n], obs[:, : 9 * n])
    torch.testing.assert_close(moved[:, layout.error], goal - f.tips[:, -1])


def test_the_relabelled_reward_is_the_goal_envs_compute_reward():
    env = FlatArmVecEnv(4, num_segments=2, seed=0, **SPARSE)
    gym_env = sae.SegmentedArmReachEnv(num_segments=2, reward_mode="sparse")
    achieved = torch.randn(400, 3)
    goal = achieved + torch.randn(400, 3) * torch.linspace(0.0, 0.2, 400)[:, None]  # (both sides of tolerance)
    ours = her.goal_reward(env, achieved, goal).numpy()
    theirs = gym_env.compute_reward(achieved.numpy(), goal.numpy(), None)
    np.testing.assert_array_equal(ours, theirs)
    assert set(np.unique(ours)) == {-1.0, 0.0}


def test_her_relabels_with_a_later_end_effector_of_the_same_episode():
    n, length = 1, 6
    layout = her.GoalLayout.of(n)
    episodes = her.Episodes(10 * length, length, 9 * n + 6, 6 * n)
    s = torch.zeros(10, length, 9 * n + 6)
    s[..., layout.goal] = 100.0
    s2 = s.clone()
    s2[..., layout.end] = (torch.arange(10)[:, None] * length + torch.arange(length))[..., None].float()  # (e, t)
    episodes.add(s, torch.zeros(10, length, 6 * n), s2)
    gen = torch.Generator().manual_seed(0)
    ss, _, ss2, goal = episodes.sample(4000, gen, layout, her=0)
    assert torch.all(goal == 100.0) and torch.equal(ss, ss.new_zeros(ss.shape) + s[0, 0])
    ss, _, ss2, goal = episodes.sample(4000, gen, layout, her=4)
    relabelled = goal[:, 0] != 100.0
    assert 0.75 < float(relabelled.float().mean()) < 0.85  # (k = 4: 80 %)
    own = ss2[:, layout.end][:, 0]  # e * T + t of the sampled transition
    future = goal[relabelled, 0]
    assert torch.all(future >= own[relabelled]) and torch.all(future // length == own[relabelled] // length)
    assert torch.all(ss[relabelled][:, layout.goal] == goal[relabelled])
    assert len(torch.unique(future - own[relabelled])) == length  # (every offset 0 .. T - 1 drawn)


def test_the_demonstrations_are_the_ik_references_and_reach_the_goal():
    env = FlatArmVecEnv(8, num_segments=1, seed=3, **SPARSE)
    teacher = IKPlanner(env.cfg.arm).joint_actions
    s, a, s2 = her.record_demonstrations(env, teacher, 10, 30)
    assert s.shape == (10, 30, 15) and a.shape == (10, 30, 6) and s2.shape == s.shape
    assert torch.equal(s[:, 1:], s2[:, :-1]) and a.abs().max() <= 1.0  # (two rounds of 8 arms, cut to 10)
    layout = her.GoalLayout.of(1)
    final = torch.linalg.vector_norm(s2[:, -1, layout.end] - s2[:, -1, layout.goal], dim=-1)
    assert float((final < env.cfg.goal_tolerance).float().mean()) >= 0.8


@pytest.mark.parametrize("q_filter", [True, False])
def test_the_q_filter_decides_which_demonstrations_are_cloned(q_filter):
    agent = td3.Agent(15, 6, td3.config("td3", policy_delay=1, q_filter=q_filter, hidden=(32,)))
    gen = torch.Generator().manual_seed(0)
    s, a = torch.randn(64, 15), 2 * torch.rand(64, 6) - 1
    batch = [s, a, -torch.ones(64), torch.randn(64, 15), torch.zeros(64)]
    agent.update(batch, gen, demo_rows=16, target_range=(-100.0, 0.0))
    with torch.no_grad():
        pi = agent.actor.act(s[-16:])
        better = agent.critics[0](torch.cat([s[-16:], a[-16:]], -1))[:, 0] > \
            agent.critics[0](torch.cat([s[-16:], pi], -1))[:, 0]
    rate = agent.stats["q_filter"]
    assert rate == 1.0 if not q_filter else 0.0 <= rate <= 1.0
    assert np.isfinite(agent.stats["bc_loss"]) and better.shape == (16,)


def test_the_curiosity_bonus_is_the_forward_models_error_and_falls_as_it_learns():
    torch.manual_seed(0)
    curiosity = her.Curiosity(4, 2, (32,), eta=2.0, lr=1e-2)
    s, a = torch.randn(128, 4), torch.randn(128, 2)
    s2 = s + 0.5 * torch.cat([a, a], -1)
    with torch.no_grad():
        expected = (curiosity.net(torch.cat([s, a], -1)) - (s2 - s)).square().sum(-1)
    first = curiosity.bonus(s, a, s2)
    torch.testing.assert_close(first, expected)  # (eta / 2 = 1)
    for _ in range(200):
        last = curiosity.bonus(s, a, s2)
    assert float(last.mean()) < 0.1 * float(first.mean())


def test_the_recipe_trains_her_demonstrations_and_curiosity_and_evaluate_plays_it(tmp_path, capsys):
    log_dir = tmp_path / "her"
    assert main(["train", "td3", "--her", "--demonstrations", "4", "--curiosity", "0.5", "--num-segments", "1",
                 "--env-steps", "100", "--episode-length", "20", "--num-envs", "64", "--threads", "1",
                 "--log-dir", str(log_dir)]) == 0
    capsys.readouterr()
    ckpt = log_dir / "td3_100.pt"
    infos = load_checkpoint(ckpt, "flat")["infos"]
    assert infos["teacher"].startswith("IKPlanner") and infos["reward"] == "sparse"
    assert (infos["her"], infos["demonstrations"], infos["curiosity"]) == (4, 4, 0.5)
    assert infos["env_cfg"] == {"max_cycles": 20, "reward_mode": "sparse"}
    history = infos["history"]
    assert [r["env_steps"] for r in history] == [100]  # (a row per 100 env steps; updates from 5000 transitions)
    assert 0.0 <= history[0]["q_filter"] <= 1.0 and history[0]["curiosity"] > 0.0 and history[0]["episodes"] == 320
    assert main(["evaluate", str(ckpt), "--task", "reach", "--num-segments", "1", "--episodes", "16", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["controller"] == "flat-td3" and result["episodes"] == 16 and 0.0 <= result["success_rate"] <= 1.0
    plain = recipe.train(1, "ddpg", reward="sparse", env_steps=40, num_arms=4, log_dir=None, progress=False,
                         episode_length=20)  # (the ablation's "plain": the binary reward, nothing else)
    assert len(plain["history"]) == 1 and np.isnan(plain["history"][-1]["bc_loss"])


def test_refusals_name_what_is_wrong():
    with pytest.raises(ValueError, match="reward: --her"):
        recipe.train(1, her=4, reward="progress", env_steps=10, num_arms=2, log_dir=None, progress=False)
    with pytest.raises(ValueError, match="exploration='adaptive'"):
        recipe.train(1, exploration="adaptive", her=4, env_steps=10, num_arms=2, log_dir=None, progress=False)
    with pytest.raises(ValueError, match="curiosity: expected >= 0"):
        td3.config("td3", curiosity=-1.0)
    env = FlatArmVecEnv(2, num_segments=1, seed=0, **SPARSE)
    agent = td3.Agent(15, 6, td3.config("td3", demonstrations=2, env_steps=10))
    with pytest.raises(ValueError, match="demonstrations: 2 episodes need a teacher"):
        her.learn(env, agent, torch.Generator(), progress=False)
    with pytest.raises(ValueError, match="terminate_on_success=False and max_cycles > 50"):
        her.learn(FlatArmVecEnv(2, num_segments=1, seed=0, reward_mode="sparse"), agent, torch.Generator(),
                  progress=False)
    with pytest.raises(ValueError, match="reward_mode: the goal-conditioned"):
        her.learn(FlatArmVecEnv(2, num_segments=1, seed=0, **{**SPARSE, "reward_mode": "dense"}), agent,
                  torch.Generator(), progress=False)
    with pytest.raises(SystemExit):
        main(["train", "td3", "--curiosity", "-1"])


def test_her_learns_to_reach_with_one_segment(tmp_path):
    """TD3 + HER on the binary reward, 6 DOF, 2500 env steps of 32 arms (80k arm-steps, ~15-35 s on one core): the
    greedy actor ends 0.30 / 0.48 / 0.32 m from the goal (train seeds 0 / 1 / 2; 3.5-12.5% success) where holding
    still ends ~0.9 m away, and the binary reward without HER, 1200 env steps, 0.64-0.72 m."""
    result = recipe.train(1, seed=0, env_steps=2500, num_arms=32, log_dir=str(tmp_path), progress=False, her=4)
    evaluation = evaluate_batched(result["checkpoint"], 256, seed=10_000)
    start = FlatArmVecEnv(256, num_segments=1, seed=10_000, max_cycles=50, reward_mode="sparse")
    still = float(start.get_observations()["policy"][:, -3:].norm(dim=-1).mean())  # (goal - end effector)
    assert evaluation["mean_final_error"] < 0.6 * still and evaluation["success_rate"] > 0.02


def test_the_shipped_td3_her_demos_reaches_and_names_its_teacher():
    """td3-her-demos: 96.9% of 256 batched episodes (seed 10000), 98.0% of 200 PettingZoo ones (seed 1000); here
    64 batched episodes of seed 20000."""
    infos = load_checkpoint("td3-her-demos", "flat")["infos"]
    assert infos["teacher"].startswith("IKPlanner") and (infos["her"], infos["demonstrations"]) == (4, 100)
    assert infos["arm_steps"] == 1_000_000 and infos["reward"] == "sparse"
    assert evaluate_batched("td3-her-demos", 64, seed=20_000)["success_rate"] >= 0.85
