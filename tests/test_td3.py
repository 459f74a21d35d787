"""Flat DDPG and TD3 (agents/algorithms/td3.py): the adaptive exploration rule, the two algorithms' flags, the
``segarm train ddpg`` / ``td3`` recipes at smoke size, and a short run that learns."""

import json

import numpy as np
import pytest
import torch

import agents
import segmented_arm_env as sae
from agents.algorithms import td3
from agents.checkpoints import load_checkpoint
from agents.cli import main
from agents.evaluation import evaluate_batched
from agents.train import td3 as recipe
from segmented_arm_env.views.vec_env import FlatArmVecEnv


def test_adaptive_epsilon_is_one_over_q_clipped_at_one():
    q = torch.tensor([-5.0, 0.0, 0.5, 1.0, 2.0, 4.0, 10.0, 20.0])
    expected = torch.tensor([1.0, 1.0, 1.0, 1.0, 0.5, 0.25, 0.1, 0.05])
    torch.testing.assert_close(td3.adaptive_epsilon(q), expected)


@pytest.mark.parametrize("q_value", [0.3, 4.0])
def test_adaptive_exploration_takes_random_actions_with_probability_eps(q_value):
    """Per arm: the actor's action (no Gaussian noise here) with probability 1 - eps, else a uniform random one."""
    cfg = td3.config("td3", exploration="adaptive", action_noise=0.0, hidden=(8,))
    agent = td3.Agent(5, 3, cfg)
    agent.value = lambda s, a, critics=None: torch.full((s.shape[0],), q_value)  # a critic that says Q = q_value
    state = torch.randn(20_000, 5, generator=torch.Generator().manual_seed(0))
    action, eps, q = td3.explore(agent, state, torch.Generator().manual_seed(1))
    random = (action != agent.actor.act(state)).any(-1)
    expected = 1.0 / max(1.0, q_value)
    assert torch.all(eps == expected) and torch.all(q == q_value)
    assert abs(float(random.float().mean()) - expected) < 0.015
    assert float(action[random].abs().max()) <= 1.0 and float(action[random].std()) > 0.5  # uniform on [-1, 1]
    fixed = td3.Agent(5, 3, td3.config("td3", exploration="fixed", action_noise=0.0, hidden=(8,)))
    action, eps, _ = td3.explore(fixed, state, torch.Generator().manual_seed(1))
    assert torch.all(eps == 0) and torch.equal(action, fixed.actor.act(state))
    constant = td3.Agent(5, 3, td3.config("td3", fixed_epsilon=0.3, action_noise=0.0, hidden=(8,)))
    action, eps, _ = td3.explore(constant, state, torch.Generator().manual_seed(1))
    random = (action != constant.actor.act(state)).any(-1)
    assert torch.all(eps == 0.3) and abs(float(random.float().mean()) - 0.3) < 0.015


def test_adaptive_exploration_refuses_rewards_that_are_never_a_gain():
    td3.check_reward("adaptive", "progress")
    td3.check_reward("fixed", "dense")
    with pytest.raises(ValueError, match="reward_mode='progress'"):
        recipe.train(1, "td3", "adaptive", env_steps=1, num_arms=2, log_dir=None, progress=False, reward_mode="dense")
    with pytest.raises(ValueError, match="exploration"):
        td3.config("td3", exploration="greedy")
    with pytest.raises(ValueError, match="fixed_epsilon"):
        td3.config("td3", fixed_epsilon=1.5)


def test_ddpg_and_td3_are_one_implementation_with_flags():
    ddpg, full = td3.config("ddpg"), td3.config("td3")
    assert (ddpg.twin, ddpg.policy_delay, ddpg.target_noise) == (False, 1, 0.0)
    assert (full.twin, full.policy_delay, full.target_noise) == (True, 2, 0.2)
    gen = torch.Generator().manual_seed(0)
    batch = [torch.randn(32, 4), torch.rand(32, 2) * 2 - 1, torch.randn(32), torch.randn(32, 4), torch.zeros(32)]
    for cfg, critics, actor_steps in ((ddpg, 1, [True] * 4), (full, 2, [False, True] * 2)):
        agent = td3.Agent(4, 2, cfg)
        assert len(agent.critics) == critics
        before = [p.clone() for p in agent.actor_target.parameters()]
        steps = [agent.update(batch, gen)[1] is not None for _ in range(4)]
        assert steps == actor_steps
        assert all(not torch.equal(b, p) for b, p in zip(before, agent.actor_target.parameters(), strict=True))
    with pytest.raises(ValueError, match="algo"):
        td3.config("sac")


@pytest.mark.parametrize("what", ["ddpg", "td3"])
def test_train_recipe_smoke(tmp_path, capsys, what):
    """``segarm train ddpg|td3`` at smoke size: a flat checkpoint that segarm evaluate and agents.load play."""
    args = ["train", what, "--num-segments", "1", "--num-envs", "4", "--env-steps", "30", "--threads", "1",
            "--log-dir", str(tmp_path)]
    for exploration in ("fixed", "adaptive"):
        assert main([*args, "--exploration", exploration]) == 0
        out = capsys.readouterr().out
        result = json.loads(out[out.index("{") :])
        assert result["checkpoint"] == str(tmp_path / f"{what}_30.pt") and result["eval"]["episodes"] == 256
        last = result["last"]
        assert last["env_steps"] == 30 and last["arm_steps"] == 120
        assert (last["epsilon"] == 0.0) if exploration == "fixed" else (0.0 < last["epsilon"] <= 1.0)
    assert (tmp_path / "learning_curve.png").is_file()
    infos = load_checkpoint(result["checkpoint"], "flat")["infos"]
    assert (infos["algo"], infos["exploration"], infos["num_actions"]) == (what, "adaptive", 6)
    assert main(["evaluate", result["checkpoint"], "--task", "reach", "--num-segments", "1", "--episodes", "1",
                 "--json", "--out", ""]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["episodes"] == 1
    controller = agents.load(result["checkpoint"], kind="flat", num_segments=1)
    env = sae.parallel_env(num_segments=1, max_cycles=5)
    obs, _ = env.reset(seed=0)
    actions = controller.act(obs)
    assert actions["segment_0"].shape == (6,) and np.abs(actions["segment_0"]).max() <= 1.0


def test_history_rows():
    result = recipe.train(1, "ddpg", "adaptive", seed=0, env_steps=250, num_arms=8, log_dir=None, progress=False,
                          config=td3.config("ddpg", log_every=50, learning_starts=600, hidden=(32,)), max_cycles=20)
    rows = result["history"]
    assert result["checkpoint"] is None and [r["env_steps"] for r in rows] == [50, 100, 150, 200, 250]
    assert all(r["arm_steps"] == 8 * r["env_steps"] and r["episodes"] > 0 for r in rows)
    assert all(0.0 <= r["success_rate"] <= 1.0 and 0.0 < r["epsilon"] <= 1.0 for r in rows)
    assert np.isnan(rows[0]["critic_loss"]) and np.isfinite(rows[-1]["critic_loss"])  # (updates from 600 arm-steps on)


def test_td3_learns_to_reach_with_one_segment(tmp_path):
    """TD3, 6 DOF, 1000 env steps of 32 arms (~10-15 s on one core): the greedy actor's final distance falls well
    below holding still's (0.46 / 0.42 / 0.71 m with train seeds 0 / 1 / 2, against 0.90 m; the untrained actors, and
    seed 0 with learning rate 0, end 0.81-1.02 m away)."""
    result = recipe.train(1, "td3", "fixed", seed=0, env_steps=1000, num_arms=32, log_dir=str(tmp_path),
                          progress=False, max_cycles=100)
    evaluation = evaluate_batched(result["checkpoint"], 256, seed=10_000)
    start = FlatArmVecEnv(256, num_segments=1, seed=10_000, max_cycles=100, reward_mode="progress")
    still = float(start.get_observations()["policy"][:, -3:].norm(dim=-1).mean())  # (goal - end effector)
    assert evaluation["mean_final_error"] < 0.8 * still
    assert result["history"][-1]["success_rate"] > 0.0 and np.isfinite(result["history"][-1]["critic_loss"])
