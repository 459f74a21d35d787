"""The local PPO configuration (fewer, larger update passes), its overrides, the CLI's --env / --ppo, and the
throughput benchmark's smoke run."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from agents.algorithms.dagger import clone_loss
from agents.checkpoints import load_checkpoint, policy_from_checkpoint
from agents.cli import main
from agents.train.local import LEGACY_PPO, LOCAL_PPO, TEACHING, local_ppo_config, make_runner

ROOT = Path(__file__).resolve().parents[1]


def test_local_ppo_defaults_and_overrides():
    cfg = local_ppo_config(seed=3)
    assert cfg["seed"] == 3
    assert {k: cfg["algorithm"][k] for k in LOCAL_PPO["algorithm"]} == LOCAL_PPO["algorithm"]
    legacy = local_ppo_config(0, LEGACY_PPO)["algorithm"]
    assert (legacy["num_learning_epochs"], legacy["num_mini_batches"]) == (5, 4)
    mixed = local_ppo_config(0, {"algorithm": {"entropy_coef": 0.0}, "num_steps_per_env": 16})
    assert mixed["num_steps_per_env"] == 16 and mixed["algorithm"]["entropy_coef"] == 0.0
    assert mixed["algorithm"]["num_learning_epochs"] == LOCAL_PPO["algorithm"]["num_learning_epochs"]
    assert local_ppo_config(0)["algorithm"]["gamma"] == 0.97  # (the rest is TRAIN_CFG's, untouched)


def test_runner_uses_and_records_the_ppo_config():
    runner, _ = make_runner(4, 2, seed=0, log_dir=None, ppo={"algorithm": {"num_learning_epochs": 1}})
    assert runner.alg.num_learning_epochs == 1
    assert runner.alg.num_mini_batches == LOCAL_PPO["algorithm"]["num_mini_batches"]
    assert runner.meta["ppo"]["algorithm"]["num_learning_epochs"] == 1


def test_cli_train_local_env_and_ppo_settings(tmp_path, capsys):
    log_dir = tmp_path / "rl"
    assert main(["train", "local", "--num-envs", "4", "--num-segments", "2", "--iterations", "2", "--log-dir",
                 str(log_dir), "--env", "hold_penalty=2", "subgoal_hold=20", "--ppo", "num_learning_epochs=1",
                 "--threads", "1"]) == 0
    assert '"checkpoint"' in capsys.readouterr().out
    infos = load_checkpoint(log_dir / "model_1.pt")["infos"]
    assert infos["env_cfg"]["hold_penalty"] == 2 and infos["env_cfg"]["subgoal_hold"] == 20
    assert infos["env_cfg"]["goal_tolerance"] == 0.03  # (the training default stays)
    assert infos["ppo"]["algorithm"]["num_learning_epochs"] == 1


def test_cli_train_local_beta_actor_stays_in_bounds(tmp_path, capsys):
    """--distribution beta: the checkpoint records rsl-rl's Beta distribution, and the loaded actor's actions (its
    mean) and PPO's samples lie inside [-1, 1] whatever the observation."""
    log_dir = tmp_path / "beta"
    assert main(["train", "local", "--num-envs", "4", "--num-segments", "2", "--iterations", "2", "--log-dir",
                 str(log_dir), "--distribution", "beta", "--threads", "1"]) == 0
    capsys.readouterr()
    infos = load_checkpoint(log_dir / "model_1.pt")["infos"]
    assert infos["actor_cfg"]["distribution_cfg"]["class_name"] == "BetaDistribution"
    actor, _ = policy_from_checkpoint(log_dir / "model_1.pt")
    obs = TensorDict({"policy": 50 * torch.randn(256, infos["obs_dim"])}, batch_size=[256])
    with torch.no_grad():
        for stochastic in (False, True):
            action = actor(obs, stochastic_output=stochastic)
            assert action.shape == (256, 6) and bool((action.abs() <= 1).all())
    # the imitation losses compare the Beta's mean, not its raw (2, 6) parameters, with the expert's labels
    labels = torch.zeros(256, 6)
    loss = clone_loss(actor, obs["policy"], labels, torch.ones(256))
    with torch.no_grad():
        assert torch.isclose(loss, (actor(obs) ** 2).mean())
    with pytest.raises(ValueError, match="distribution"):
        local_ppo_config(0, distribution="cauchy")
    # resuming it with the other distribution: a clear error, not a state-dict mismatch
    assert main(["train", "local", "--num-envs", "4", "--num-segments", "2", "--iterations", "1", "--resume",
                 str(log_dir / "model_1.pt"), "--log-dir", str(tmp_path / "again"), "--threads", "1"]) == 2
    assert "--distribution beta" in capsys.readouterr().err


@pytest.mark.parametrize("argv, message", [(["--env", "warp_speed=9"], "--env: unknown setting"),
                                           (["--ppo", "epochs=3"], "--ppo: unknown setting"),
                                           (["--env", "hold_penalty=-1"], "hold_penalty")])
def test_cli_train_local_refuses_bad_settings(tmp_path, capsys, argv, message):
    code = main(["train", "local", "--num-envs", "2", "--iterations", "1", "--log-dir", str(tmp_path), *argv])
    assert code == 2 and message in capsys.readouterr().err


def test_cli_setting_needs_key_equals_value(capsys):
    with pytest.raises(SystemExit):
        main(["train", "local", "--env", "hold_penalty"])
    assert "KEY=VALUE" in capsys.readouterr().err


def test_train_throughput_benchmark_smoke():
    out = subprocess.run([sys.executable, "benchmarks/train_throughput.py", "--arms", "4", "--segments", "2",
                          "--iterations", "1", "--rounds", "1", "--threads", "1", "--engine-arms", "8", "--json"],
                         cwd=ROOT, capture_output=True, text=True, check=True, timeout=120,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    result = json.loads(out.stdout)
    old, new = result["training"]
    assert (old["epochs"], old["mini_batches"]) == (5, 4)
    assert (new["epochs"], new["mini_batches"]) == tuple(LOCAL_PPO["algorithm"][k] for k in
                                                         ("num_learning_epochs", "num_mini_batches"))
    assert old["segment_samples_per_s"] > 0 and new["segment_samples_per_s"] > 0
    assert set(result["engine_segment_steps_per_s"]) == {"4x2", "8x2"} and result["speedup"] > 0


@pytest.mark.parametrize("load, cores, threads", [(0.1, 2, 2), (1.2, 2, 1), (3.6, 2, 1), (0.0, 16, 16), (5.0, 16, 11)])
def test_auto_threads_leaves_the_busy_cores(monkeypatch, load, cores, threads):
    from agents.cli import train as train_cli

    monkeypatch.setattr(train_cli.os, "cpu_count", lambda: cores)
    monkeypatch.setattr(train_cli.os, "getloadavg", lambda: (load, load, load))
    assert train_cli.auto_threads() == threads


def test_auto_threads_without_a_load_average(monkeypatch):
    from agents.cli import train as train_cli

    def unavailable():
        raise OSError("no load average")

    monkeypatch.setattr(train_cli.os, "getloadavg", unavailable)
    assert train_cli.auto_threads() == (os.cpu_count() or 1)


def test_hold_or_reach_keeps_tips_or_draws_reachable_points():
    from agents.train.local import hold_or_reach
    from segmented_arm_env.tasks import local as local_task
    from segmented_arm_env.views.vec_env import LocalSegmentsVecEnv

    env = LocalSegmentsVecEnv(64, num_segments=3, seed=0)
    e = env.fields()
    always, never = hold_or_reach(1.0)(env), hold_or_reach(0.0)(env)
    assert torch.equal(always, e.tips)
    reach = (never - e.bases[..., :3, 3]).norm(dim=-1)  # a segment's reach from its base
    assert reach.max() <= local_task.draw(env.engine, 4096).norm(dim=-1).max() * 1.01
    assert not torch.isclose(never, e.tips).all(-1).any()
    half = hold_or_reach(0.5, seed=1)(env)
    kept = torch.isclose(half, e.tips).all(-1).float().mean()
    assert 0.35 < kept < 0.65
    with pytest.raises(ValueError, match="probability"):
        hold_or_reach(1.5)


def test_hold_or_reach_in_the_base_frame():
    """With subgoal_frame="base" the kept sub-goals are the tips in their own base frames, the others random points
    of the segment's reach there; the world-frame draws (the same generator) are those sub-goals moved to the world."""
    from agents.train.local import hold_or_reach
    from segmented_arm_env import maths
    from segmented_arm_env.views.vec_env import LocalSegmentsVecEnv

    def env(frame):
        return LocalSegmentsVecEnv(32, num_segments=3, seed=0, coordinator=lambda e: e.fields().tips,
                                   subgoal_frame=frame)

    base, world = env("base"), env("world")
    b = base.fields()
    assert torch.equal(hold_or_reach(1.0)(base), b.tip_local)
    assert torch.equal(hold_or_reach(1.0)(world), world.fields().tips)  # (both envs' generators drew alike)
    local, moved = hold_or_reach(0.5, seed=3)(base), hold_or_reach(0.5, seed=3)(world)
    kept = torch.isclose(local, b.tip_local).all(-1)
    assert 0.3 < kept.float().mean() < 0.7
    assert torch.allclose(maths.to_world(world.fields().bases, local)[~kept], moved[~kept], atol=1e-5)


def test_hold_or_reach_top_is_the_hold_task():
    from agents.train.local import hold_or_reach
    from segmented_arm_env.views.vec_env import LocalSegmentsVecEnv

    env = LocalSegmentsVecEnv(16, num_segments=3, seed=0, coordinator=lambda e: e.fields().tips)
    tips = env.fields().tips
    out = hold_or_reach(0.0, top=True)(env)
    assert torch.equal(out[:, :-1], tips[:, :-1]) and not torch.isclose(out[:, -1], tips[:, -1]).all(-1).any()
    assert hold_or_reach(0.5, top=True).description == "hold_or_reach(hold=0.5, top=True)"


def test_cli_train_local_hold_subgoals(tmp_path, capsys):
    log_dir = tmp_path / "hold"
    assert main(["train", "local", "--num-envs", "4", "--num-segments", "2", "--iterations", "1", "--log-dir",
                 str(log_dir), "--hold-subgoals", "0.5", "--env", "subgoal_period=40", "--threads", "1"]) == 0
    assert main(["train", "local", "--num-envs", "4", "--num-segments", "2", "--iterations", "1", "--log-dir",
                 str(tmp_path / "top"), "--hold-subgoals", "1", "--hold-top", "--threads", "1"]) == 0
    assert load_checkpoint(tmp_path / "top" / "model_0.pt")["infos"]["subgoals"] == "hold_or_reach(hold=1.0, top=True)"
    infos = load_checkpoint(log_dir / "model_0.pt")["infos"]
    assert infos["subgoals"] == "hold_or_reach(hold=0.5)" and infos["env_cfg"]["subgoal_period"] == 40


@pytest.mark.parametrize("name, distribution, at_least", [("local_ppo_beta.pt", "BetaDistribution", 0.9)])
def test_shipped_rl_local_policies_learned_by_ppo_alone(capsys, name, distribution, at_least):
    """The PPO-from-scratch local policies: no DAgger, no demonstration term, nothing taught on record; the Beta
    one reaches its sub-goals on a held-out seed of the local protocol."""
    path = ROOT / "agents" / "shipped" / name
    infos = load_checkpoint(path)["infos"]
    assert infos["kind"] == "local" and not set(TEACHING) & set(infos)  # PPO from scratch
    assert infos["actor_cfg"]["distribution_cfg"]["class_name"] == distribution
    assert main(["evaluate", str(path), "--task", "local", "--num-segments", "8", "--episodes", "20", "--seed", "321",
                 "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["task"] == "local" and at_least <= result["success_rate"] <= 1.0


def test_shipped_ppo_demo_local_policy_records_its_teaching_and_drives_the_default_hierarchy():
    path = ROOT / "agents" / "shipped" / "local_ppo_demo.pt"
    infos = load_checkpoint(path)["infos"]
    assert infos["kind"] == "local" and infos.get("demonstrations", 0) == 0  # no DAgger pre-training
    assert infos["demonstration_loss"] == {"learning_rate": 1e-3, "decay": 0.99, "from_iteration": 0}
    assert infos["iterations_done"] == 1500  # (the term fell below 1e-6 after 688: 812 of PPO alone)
    hierarchy = load_checkpoint("default", "hierarchical")
    assert hierarchy["info"]["local_source"] == "agents/shipped/local_ppo_demo.pt"  # (trained over it)
    ours = load_checkpoint(path)["actor_state_dict"]
    assert all(torch.equal(hierarchy["local"]["actor_state_dict"][k], v) for k, v in ours.items())
