"""Flat baselines (PPO through rsl-rl, DQN over joint steps), phase 2b and the paper experiment at smoke size."""

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

import agents
import segmented_arm_env as sae
from agents.algorithms.dqn import DQNConfig
from agents.checkpoints import load_checkpoint
from agents.cli import PAPER_METHODS, main
from agents.evaluation import evaluate_batched
from agents.experiments import paper
from agents.policies.flat import action_table
from agents.train import flat
from agents.train.finetune import finetune_local
from agents.train.ik_step_dqn import train

TINY = DQNConfig(num_arms=8, env_steps=40, learning_starts=16, batch_size=16, target_update=10, eps_decay=20)


def test_flat_ppo_smoke(tmp_path):
    result = flat.train(num_envs=64, num_segments=2, iterations=20, seed=0, log_dir=str(tmp_path))
    data = load_checkpoint(result["checkpoint"], "flat")
    assert data["infos"]["kind"] == "flat" and data["infos"]["num_actions"] == 12
    start = flat.train(num_envs=64, num_segments=2, iterations=0, seed=0, log_dir=str(tmp_path / "start"))
    ev, untrained = (evaluate_batched(r["checkpoint"], num_arms=32, seed=1) for r in (result, start))
    # it learns: the final error falls below the untrained start's (0.59-0.79 of it measured over train seeds 0-4;
    # holding still ends 1.96 away)
    assert ev["episodes"] == 32 and ev["mean_final_error"] < 0.95 * untrained["mean_final_error"]


def _flat_obs_of(env) -> np.ndarray:
    """FlatArmVecEnv's observation layout, from the env's own state: q, tips, goal, goal - end effector."""
    tips = env.tip_positions
    return np.concatenate([env.joint_angles, tips.reshape(-1), env.goal, env.goal - tips[-1]]).astype(np.float32)


@pytest.mark.parametrize("algo", ["ppo", "dqn"])
def test_flat_controller_plays_a_parallel_env(tmp_path, algo, capsys):
    if algo == "ppo":
        checkpoint = flat.train(num_envs=16, num_segments=2, iterations=2, seed=0, log_dir=str(tmp_path))["checkpoint"]
    else:
        checkpoint = flat.train_dqn(2, seed=0, config=TINY, log_dir=str(tmp_path), progress=False)["checkpoint"]
    controller = agents.load(checkpoint, kind="flat", num_segments=2)
    assert controller.algo == algo
    env = sae.parallel_env(num_segments=2, max_cycles=30)
    obs, _ = env.reset(seed=3)
    steps = 0
    while env.agents:
        np.testing.assert_allclose(controller.observation(obs), _flat_obs_of(env), atol=1e-5)
        actions = controller.act(obs)
        assert set(actions) == set(env.possible_agents)
        assert all(actions[a].shape == (6,) and np.abs(actions[a]).max() <= 1 for a in env.segment_agents)
        np.testing.assert_allclose(actions[sae.COORDINATOR], env.tip_positions, atol=1e-5)  # holds: no sub-goals
        obs, *_ = env.step(actions)
        steps += 1
    assert steps >= 1
    with pytest.raises(ValueError, match="num_segments"):
        agents.load(checkpoint, kind="flat", num_segments=3)
    with pytest.raises(ValueError, match="missing"):
        controller.act({"segment_0": obs["segment_0"]})
    with pytest.raises(ValueError, match="joint angles"):
        controller.act({**obs, "segment_1": obs["segment_1"][:10]})
    with pytest.raises(ValueError, match="not agents"):
        controller.act({**obs, "segment_7": obs["segment_1"]})
    if algo == "ppo":
        with pytest.raises(ValueError, match="flat checkpoint, not local"):
            agents.load(checkpoint, kind="local", num_segments=2)
    assert main(["evaluate", checkpoint, "--task", "reach", "--num-segments", "2", "--episodes", "2", "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["controller"] == f"flat-{algo}" and result["episodes"] == 2 and result["max_cycles"] == 400


def test_flat_dagger_learns_from_the_planner(tmp_path):
    small = {"num_envs": 32, "rounds": 8, "steps": 40, "updates": 25, "batch_size": 1024, "progress": False}
    result = flat.train_dagger(2, seed=0, log_dir=str(tmp_path), save_every=4, **small)
    data = load_checkpoint(result["checkpoint"], "flat")
    assert data["infos"]["kind"] == "flat" and "ClearancePlanner" in data["infos"]["teacher"]
    assert result["arm_steps"] == data["infos"]["arm_steps"] == 8 * 40 * 32
    assert sorted(p.name for p in tmp_path.glob("model_*.pt")) == ["model_4.pt", "model_8.pt"]
    frozen = flat.train_dagger(2, seed=0, log_dir=str(tmp_path / "frozen"), learning_rate=0.0, **small)
    ev, untrained = (evaluate_batched(r["checkpoint"], num_arms=64, seed=1) for r in (result, frozen))
    # it learns: 0.44-0.58 of the untrained student's final error measured over train seeds 0-2
    assert ev["controller"] == "flat-dagger" and ev["mean_final_error"] < 0.75 * untrained["mean_final_error"]


def test_flat_dqn_action_table_and_smoke(tmp_path):
    table = action_table(2)
    assert table.shape == (25, 12) and torch.all(table[0] == 0)
    assert torch.all(table.abs().sum(-1)[1:] == 1) and table[1, 0] == 1 and table[2, 0] == -1
    small = {"num_arms": 16, "learning_starts": 16, "batch_size": 64, "target_update": 50, "eps_decay": 200}
    result = flat.train_dqn(2, seed=0, config=DQNConfig(env_steps=400, **small), log_dir=str(tmp_path), progress=False)
    assert math.isfinite(result["final_loss"])
    start = flat.train_dqn(2, seed=0, config=DQNConfig(env_steps=0, **small), log_dir=str(tmp_path / "start"),
                           progress=False)
    ev, untrained = (evaluate_batched(r["checkpoint"], num_arms=32, seed=1) for r in (result, start))
    # it learns: 0.55-0.60 of the untrained start's final error measured over train seeds 0-3
    assert ev["episodes"] == 32 and ev["mean_final_error"] < 0.8 * untrained["mean_final_error"]


def test_phase_2b_finetunes_the_local_policy(tmp_path):
    coord = train(2, "default", seed=0, config=TINY, log_dir=str(tmp_path / "a"), progress=False)
    result = finetune_local(coord["checkpoint"], iterations=2, num_envs=8, log_dir=str(tmp_path / "b"))
    local = load_checkpoint(result["checkpoint"])
    both = load_checkpoint(result["hierarchical_checkpoint"], "coordinator")
    assert local["infos"]["subgoals"] == "coordinator"
    for key, value in local["actor_state_dict"].items():
        assert torch.equal(both["local"]["actor_state_dict"][key], value)


def test_phase_2b_on_several_arm_sizes_at_once(tmp_path):
    coord = train(2, "default", seed=0, config=TINY, log_dir=str(tmp_path / "a"), progress=False, agnostic=True)
    result = finetune_local(coord["checkpoint"], num_envs=4, log_dir=str(tmp_path / "b"), num_segments=[2, 3],
                            demonstrations=1)
    infos = load_checkpoint(result["checkpoint"])["infos"]
    assert infos["demonstration_segments"] == [2, 3] and infos["demonstration_arm_steps"] == 48 * (4 + 8 // 3)
    with pytest.raises(ValueError, match="num_segments"):  # a per-N coordinator fine-tunes on its own N only
        finetune_local(train(2, "default", seed=0, config=TINY, log_dir=str(tmp_path / "c"),
                             progress=False)["checkpoint"], num_envs=4, num_segments=[2, 3])


def test_continuous_coordinator_smoke(tmp_path):
    from agents.policies.ik_step import step_size
    from agents.train.ik_step_dqn import IKStepVecEnv, train_ppo

    assert step_size(torch.tensor([-1.0, 1.0])).tolist() == pytest.approx([0.05, 0.05 * 2**7])
    env = IKStepVecEnv(4, num_segments=2, subgoal_period=3, max_cycles=8)
    obs = env.get_observations()["policy"]
    assert obs.shape == (4, 10) and torch.all(obs[:, -1] == 1)  # every arm decides at reset
    for _ in range(9):
        obs, rewards, dones, extras = env.step(torch.zeros(4, 1))
    assert torch.isfinite(rewards).all() and "time_outs" in extras
    result = train_ppo(2, num_envs=8, iterations=2, log_dir=str(tmp_path))
    ev = evaluate_batched(result["checkpoint"], num_arms=8, seed=1)
    # over the IK planner and the shipped local policy, any step size reaches: 8 / 8 measured, trained or untrained
    assert ev["coordinator"] == "ppo" and ev["success_rate"] >= 0.75


@pytest.mark.parametrize("equal_wall", [False, pytest.param(True, marks=pytest.mark.slow)])  # (True: 45-155 s)
def test_paper_experiment_smoke(tmp_path, equal_wall):
    rows = paper.run(segments=(2,), seeds=(0,), arm_steps=8000, out=tmp_path, count_pretraining=False,
                     eval_arms=8, progress=False, equal_wall=equal_wall)
    walls = {m + paper.WALL for m in paper.METHODS if m not in ("hierarchical", "line")} if equal_wall else set()
    assert {r["method"] for r in rows} == set(paper.METHODS) | walls
    assert all(r["arm_steps"] == (0 if r["method"].startswith("line") else 8000) for r in rows
               if r["method"] not in walls)
    # at equal arm-steps the DAgger hierarchy (over the shipped local policy) and line (nothing to learn) reach, the
    # learners from reward and the flat student not yet: 8, 8, 7 of 8 and 8 of 8 against 0 of 8 each measured on
    # seeds 0-2 (at equal wall-clock time, at most 1 of 8)
    success = {r["method"]: r["success_rate"] for r in rows}
    untrained = [m for m in paper.METHODS if m not in ("hierarchical", "line")]
    assert min(success["hierarchical"], success["line"]) >= 0.5 > max(success[m] for m in untrained), success
    teachers = {r["method"]: r["teacher"] for r in rows if r["method"] in paper.METHODS}
    assert {m for m, t in teachers.items() if t.startswith("none")} == set(paper.METHODS) - {"hierarchical",
                                                                                              "flat-dagger"}
    assert "ClearancePlanner" in teachers["hierarchical"] and "ClearancePlanner" in teachers["flat-dagger"]
    phase1 = {r["method"]: r["phase1_arm_steps"] for r in rows}
    assert phase1["reward-only-dqn"] == phase1["reward-only-apg"] == phase1["line"] == 2626 * 32 * 128  # PPO alone
    assert phase1["flat-ppo"] == phase1["mappo"] == phase1["flat-dagger"] == 0
    for name in ("paper.csv", "paper_curves.csv", "paper_reward.csv", "fig5_success.png", "fig6_reward.png",
                 "table1.md"):
        assert (tmp_path / name).stat().st_size > 0
    assert "| 12 | reward-only-apg | none | 1 | 8,000 | 10,756,096 |" in (tmp_path / "table1.md").read_text()
    assert paper.pretraining_arm_steps() == 30 * 48 * 256  # the shipped policy: 30 DAgger rounds of 48 steps
    curve = list(csv.DictReader((tmp_path / "paper_curves.csv").open()))
    assert {c["method"] for c in curve} == set(paper.METHODS) | walls  # held-out success at several checkpoints
    assert len([c for c in curve if c["method"] == "hierarchical"]) >= 2
    assert {"mappo", "ippo"} <= set(paper.METHODS) and PAPER_METHODS == paper.METHODS  # (the CLI's choices)
    # --merge: the recorded 1M MAPPO / IPPO runs replace this smoke run's at 12 DOF, seed 0; the rest stays
    recorded = Path(__file__).parents[1] / "benchmarks" / "paper_marl_1m"
    merged = paper.merge([tmp_path, recorded], tmp_path / "merged")
    before = {(r["method"], r["dof"], r["seed"]): r for r in rows}
    after = {(r["method"], r["dof"], r["seed"]): r for r in merged}
    assert len(after) == len(merged) == 27 + len(rows) - 3  # (hierarchical, mappo, ippo at 12 DOF, seed 0 replaced)
    assert after[("mappo", 48, 2)]["teacher"] == "none"  # (rows recorded before the teacher column get it)
    assert after[("mappo", 12, 0)]["arm_steps"] == 1_000_000
    assert after[("flat-dqn", 12, 0)] == before[("flat-dqn", 12, 0)]
    assert {c["arm_steps"] for c in csv.DictReader((tmp_path / "merged" / "paper_curves.csv").open())
            if c["method"] == "mappo" and c["dof"] == "12" and c["seed"] == "0"} >= {"16384", "999424"}
    assert [r["dof"] for r in merged] == sorted(r["dof"] for r in merged)
    assert (tmp_path / "merged" / "fig5_success.png").stat().st_size > 0
    assert "| 48 | mappo | none | 3 | 1,000,000 | 0 |" in (tmp_path / "merged" / "table1.md").read_text()
    with pytest.raises(ValueError, match="merge: .* no paper.csv"):
        paper.merge([tmp_path / "merged" / "nothing"], tmp_path / "m2")


def test_cli_experiment_paper_merge(tmp_path, capsys):
    recorded = Path(__file__).parents[1] / "benchmarks"
    assert main(["experiment", "paper", "--merge", str(recorded / "paper_learned"), str(recorded / "paper_marl_1m"),
                 "--out", str(tmp_path), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    at_48 = {r["method"]: r["arm_steps"] for r in rows if r["dof"] == 48 and paper.WALL not in r["method"]}
    assert at_48 == {"hierarchical": 50_000, "flat-ppo": 50_000, "flat-dqn": 50_000, "mappo": 1_000_000,
                     "ippo": 1_000_000}
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["paper.csv", "paper_curves.csv", "paper_reward.csv", "fig5_success.png", "fig6_reward.png", "table1.md"])


def test_cli_train_coordinator_and_flat(tmp_path, capsys):
    import json

    from agents.cli import main

    assert main(["train", "ik-step-dqn", "--num-segments", "2", "--num-envs", "8", "--env-steps", "60",
                 "--log-dir", str(tmp_path / "c"), "--threads", "1"]) == 0
    out = capsys.readouterr().out
    result = json.loads(out[out.index("{") :])
    assert result["checkpoint"].endswith("coordinator_60.pt") and result["eval"]["num_segments"] == 2
    assert (tmp_path / "c" / "learning_curve.png").is_file()
    table = (tmp_path / "c" / "learning_curve.md").read_text()  # CSV + PNG + markdown table (DESIGN.md section 6)
    assert "| iteration | coordinator/episode_success |" in table and sorted(result["learning_curve"]) == sorted(
        str(tmp_path / "c" / f"learning_curve.{ext}") for ext in ("csv", "png", "md"))
    assert main(["train", "flat", "--num-segments", "2", "--num-envs", "16", "--iterations", "2",
                 "--log-dir", str(tmp_path / "f"), "--threads", "1"]) == 0
    out = capsys.readouterr().out
    assert json.loads(out[out.index("{") :])["eval"]["controller"] == "flat-ppo"
    assert main(["train", "flat", "--algo", "dqn", "--num-segments", "2", "--num-envs", "8", "--env-steps", "60",
                 "--log-dir", str(tmp_path / "d"), "--threads", "1"]) == 0
    out = capsys.readouterr().out
    assert json.loads(out[out.index("{") :])["eval"]["controller"] == "flat-dqn"


def test_shipped_flat_default_plays_its_arm():
    controller = agents.load("default", kind="flat", num_segments=4)
    env = sae.parallel_env(num_segments=4, max_cycles=5)
    obs, _ = env.reset(seed=0)
    while env.agents:
        obs, *_ = env.step(controller.act(obs))
    with pytest.raises(ValueError, match="num_segments"):
        agents.load("default", kind="flat", num_segments=5)


def test_shipped_flat_policy_plays_envs_with_obstacles_and_failures():
    """The flat policy reads the arm's fields alone: obstacle slots and health flags after them change nothing."""
    controller = agents.load("default", kind="flat", num_segments=4)
    plain = sae.parallel_env(num_segments=4)
    hazards = sae.parallel_env(num_segments=4, num_obstacles=1, joint_failures=2, observe_failures=True)
    obs, _ = plain.reset(seed=2)
    with_slots, _ = hazards.reset(seed=2)
    assert with_slots[sae.COORDINATOR].shape != obs[sae.COORDINATOR].shape
    first = controller.observation(with_slots)
    np.testing.assert_array_equal(first[:24], controller.observation(obs)[:24])  # (the same start angles)
    while hazards.agents:
        with_slots, *_ = hazards.step(controller.act(with_slots))
