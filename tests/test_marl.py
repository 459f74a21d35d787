"""MAPPO / IPPO baselines: the segments view rsl-rl trains on, smoke training, the controller, the CLI."""

import json
import math

import numpy as np
import pytest
import torch

import agents
import segmented_arm_env as sae
from agents.checkpoints import checkpoint_kind, load_checkpoint
from agents.cli import main
from agents.evaluation import evaluate_batched
from agents.policies.goal_setter import FEATURES
from agents.policies.marl import MarlController
from agents.train import marl
from agents.train.marl import SegmentsReachVecEnv


@pytest.mark.parametrize("critic", ["central", "local"])
def test_view_meets_rsl_rl(critic):
    b, n, cycles = 3, 4, 5
    env = SegmentsReachVecEnv(b, num_segments=n, critic=critic, max_cycles=cycles, terminate_on_success=False)
    assert env.num_envs == b * n and env.num_actions == 6 and env.max_episode_length == cycles
    assert env.cfg.reward_mode == "dense" and env.episode_length_buf.shape == (b * n,)
    obs = env.get_observations()
    critic_dim = FEATURES + (12 * n + 4 if critic == "central" else 0)
    assert obs.batch_size == torch.Size([b * n])
    assert obs["policy"].shape == (b * n, FEATURES) and obs["critic"].shape == (b * n, critic_dim)
    for t in range(cycles):
        obs, rewards, dones, extras = env.step(torch.rand(b * n, 6) * 2 - 1)
        assert rewards.shape == dones.shape == extras["time_outs"].shape == (b * n,)
        assert "log" in extras and torch.isfinite(obs["critic"]).all()
        per_arm = rewards.reshape(b, n)  # every segment gets its arm's global (dense) reward
        assert torch.equal(per_arm, per_arm[:, :1].expand(b, n))
        torch.testing.assert_close(per_arm[:, 0], -env.last_distance.float() + (env.last_distance < 0.05).float())
        assert bool((dones.reshape(b, n) == dones.reshape(b, n)[:, :1]).all())  # shared per arm
        assert bool((dones == (t == cycles - 1)).all()) and bool((extras["time_outs"] == dones).all())
    assert bool((env.episode_length_buf == 0).all())  # finished arms restarted inside step()
    with pytest.raises(ValueError, match="shape"):
        env.step(torch.zeros(b, 6))
    with pytest.raises(ValueError, match="critic"):
        SegmentsReachVecEnv(1, critic="both")


def test_view_inputs_match_the_controller(tmp_path):
    """The batched view and the PettingZoo controller compute the same inputs from the same arm and goal."""
    checkpoint = marl.train("ippo", num_envs=2, num_segments=3, iterations=1, log_dir=str(tmp_path),
                            progress=False, max_cycles=10)["checkpoint"]
    controller = agents.load(checkpoint, kind="marl", num_segments=3)
    env = sae.parallel_env(num_segments=3)
    obs, _ = env.reset(seed=4)
    view = SegmentsReachVecEnv(1, num_segments=3, critic="local")
    view.engine.reset(goal=torch.as_tensor(env.goal, dtype=torch.float32)[None],
                      q=torch.as_tensor(env.joint_angles, dtype=torch.float32).reshape(1, 3, 6))
    x, tips = controller.inputs(obs)
    torch.testing.assert_close(x, view.get_observations()["policy"], atol=1e-4, rtol=1e-4)
    np.testing.assert_allclose(tips.numpy(), env.tip_positions, atol=1e-6)


@pytest.mark.parametrize("algo", ["mappo", "ippo"])
def test_smoke_training_and_controller(tmp_path, algo):
    result = marl.train(algo, num_envs=8, num_segments=2, iterations=20, seed=0, log_dir=str(tmp_path),
                        max_cycles=20)
    assert result["arm_steps"] == 20 * 32 * 8 and result["segment_samples"] == 2 * result["arm_steps"]
    data = load_checkpoint(result["checkpoint"], "marl")
    infos = data["infos"]
    assert infos["kind"] == "marl" and infos["algo"] == algo and infos["critic"] == marl.CRITICS[algo]
    assert infos["obs_dim"] == FEATURES and infos["iterations_done"] == 20 and infos["env_cfg"]["max_cycles"] == 20
    assert infos["critic_obs_dim"] == FEATURES + (12 * 2 + 4 if algo == "mappo" else 0)
    assert "critic_state_dict" in data and checkpoint_kind(result["checkpoint"]) == "marl"
    assert list(tmp_path.glob("events.out.tfevents.*"))  # TensorBoard
    ev = evaluate_batched(result["checkpoint"], num_arms=6, seed=1, num_segments=3)  # any N
    start = marl.train(algo, num_envs=8, num_segments=2, iterations=0, seed=0, log_dir=str(tmp_path / "start"),
                       max_cycles=20, progress=False)
    untrained = evaluate_batched(start["checkpoint"], num_arms=6, seed=1, num_segments=3)
    # it learns, and what it learns on 2 segments carries to 3: 0.32-0.59 of the untrained start's final error
    # measured (train seeds 0-3, both algorithms)
    assert ev["episodes"] == 6 and ev["num_segments"] == 3
    assert ev["mean_final_error"] < 0.75 * untrained["mean_final_error"], (ev, untrained)
    assert math.isfinite(ev["mean_final_error"]) and ev["controller"] == algo
    for n in (2, 3):  # the shared segment policy runs on another N
        controller = agents.load(result["checkpoint"], kind="marl", num_segments=n)
        env = sae.parallel_env(num_segments=n, max_cycles=12)
        obs, _ = env.reset(seed=3)
        controller.reset()
        while env.agents:
            actions = controller.act(obs)
            assert set(actions) == set(env.possible_agents)
            assert all(actions[a].shape == (6,) and np.abs(actions[a]).max() <= 1 for a in env.segment_agents)
            np.testing.assert_allclose(actions[sae.COORDINATOR], env.tip_positions, atol=1e-5)
            obs, *_ = env.step(actions)
    resumed = marl.train(algo, num_envs=8, num_segments=2, iterations=1, seed=0, log_dir=str(tmp_path / "more"),
                         resume=result["checkpoint"], progress=False, max_cycles=20)
    assert load_checkpoint(resumed["checkpoint"], "marl")["infos"]["iterations_done"] == 21


def test_controller_rejects_bad_input(tmp_path):
    checkpoint = marl.train("ippo", num_envs=2, num_segments=2, iterations=1, log_dir=str(tmp_path),
                            progress=False)["checkpoint"]
    controller = MarlController(checkpoint, num_segments=2)
    env = sae.parallel_env(num_segments=3)
    obs, _ = env.reset(seed=0)
    with pytest.raises(ValueError, match="num_segments=3"):
        controller.act(obs)
    obs.pop("segment_1")
    with pytest.raises(ValueError, match="missing"):
        MarlController(checkpoint, num_segments=3).act(obs)
    with pytest.raises(ValueError, match="a segarm marl checkpoint, not flat"):
        agents.load(checkpoint, kind="flat", num_segments=2)
    local = tmp_path / "local.pt"
    torch.save({"actor_state_dict": {}, "infos": {"kind": "local"}}, local)
    with pytest.raises(ValueError, match="a segarm local checkpoint, not marl"):
        agents.load(str(local), kind="marl", num_segments=2)
    with pytest.raises(ValueError, match="no shipped 'marl'"):
        agents.load("default", kind="marl", num_segments=2)
    with pytest.raises(ValueError, match="algo"):
        marl.make_runner("vdn", 1, 2, 0, None)


def test_cli(tmp_path, capsys):
    for what in ("mappo", "ippo"):
        with pytest.raises(SystemExit) as exc:
            main(["train", "--help"])
        assert exc.value.code == 0
        assert what in capsys.readouterr().out
    checkpoint = marl.train("mappo", num_envs=2, num_segments=2, iterations=1, log_dir=str(tmp_path),
                            progress=False, max_cycles=15)["checkpoint"]
    capsys.readouterr()
    assert main(["evaluate", checkpoint, "--task", "reach", "--num-segments", "3", "--episodes", "2", "--seed",
                 "1000", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["episodes"] == 2 and out["num_segments"] == 3 and out["controller"] == "mappo"
    errors = []
    for seed in (1000, 1001):  # the same episodes played through the controller: the CLI reports them
        controller = agents.load(checkpoint, kind="marl", num_segments=3)
        env = sae.parallel_env(num_segments=3, max_cycles=15)
        obs, _ = env.reset(seed=seed)
        while env.agents:
            obs, *_ = env.step(controller.act(obs))
        errors.append(float(np.linalg.norm(env.tip_positions[-1] - env.goal)))
    assert out["max_cycles"] == 15 and out["mean_final_error"] == pytest.approx(np.mean(errors), abs=1e-6)
    assert out["success_rate"] == 0.0 and out["mean_steps"] == 15  # one iteration on two arms: 1.3-2.8 m away
