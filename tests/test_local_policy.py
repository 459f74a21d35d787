"""rsl-rl smoke training of the shared local policy, checkpoints, loading and evaluation."""

import csv
import json
import math
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
import torch

import agents
import segmented_arm_env as sae
from agents.checkpoints import SHIPPED, load_checkpoint
from agents.cli import main
from agents.train.local import make_runner, train
from segmented_arm_env.views.multiagent import COORDINATOR


@pytest.fixture(scope="module")
def smoke_checkpoint(tmp_path_factory):
    log_dir = tmp_path_factory.mktemp("local")
    result = train(num_envs=16, num_segments=2, iterations=3, seed=0, log_dir=str(log_dir))
    return result


def test_smoke_training_writes_a_loadable_checkpoint(smoke_checkpoint):
    data = load_checkpoint(smoke_checkpoint["checkpoint"])
    assert data["infos"]["kind"] == "local" and data["iter"] == 2
    assert smoke_checkpoint["segment_samples_per_s"] > 0
    controller = agents.load(smoke_checkpoint["checkpoint"], kind="local", num_segments=5)
    env = sae.parallel_env(num_segments=5)  # trained on 2 segments, runs unchanged on 5
    obs, _ = env.reset(seed=0)
    actions = controller.act(obs)
    assert set(actions) == set(env.segment_agents)
    assert all(a.shape == (6,) and np.all(np.abs(a) <= 1) for a in actions.values())
    actions[COORDINATOR] = env.tip_positions.astype(np.float32)
    env.step(actions)


def test_losses_are_finite():
    runner, env = make_runner(8, 2, seed=1, log_dir=None)
    alg, obs = runner.alg, env.get_observations()
    alg.train_mode()
    with torch.inference_mode():
        for _ in range(runner.cfg["num_steps_per_env"]):
            obs, rewards, dones, extras = env.step(alg.act(obs))
            alg.process_env_step(obs, rewards, dones, extras)
        alg.compute_returns(obs)
    losses = alg.update()
    assert losses and all(math.isfinite(v) for v in losses.values()), losses


def test_resume_continues_from_the_checkpoint(smoke_checkpoint, tmp_path):
    result = train(num_envs=16, num_segments=2, iterations=2, seed=0, log_dir=str(tmp_path),
                   resume=smoke_checkpoint["checkpoint"])
    before, after = load_checkpoint(smoke_checkpoint["checkpoint"]), load_checkpoint(result["checkpoint"])
    assert (before["iter"], before["infos"]["iterations_done"]) == (2, 3)  # iterations 0, 1, 2
    assert (after["iter"], after["infos"]["iterations_done"]) == (4, 5)  # then 3 and 4: none run twice
    assert result["checkpoint"].endswith("model_4.pt")


@pytest.mark.parametrize("content", [b"", b"not a torch file at all", b"PK\x03\x04garbage"])
def test_corrupt_checkpoint_names_the_file(tmp_path, content):
    path = tmp_path / "broken.pt"
    path.write_bytes(content)
    with pytest.raises(ValueError, match="broken.pt"):
        agents.load(str(path), kind="local", num_segments=4)


def test_foreign_checkpoint_and_missing_file(tmp_path):
    path = tmp_path / "other.pt"
    torch.save({"weights": 1}, path)
    with pytest.raises(ValueError, match="not a segarm local checkpoint"):
        load_checkpoint(path)
    with pytest.raises(ValueError, match="no such file"):
        load_checkpoint(tmp_path / "missing.pt")
    with pytest.raises(ValueError, match="kind"):
        agents.load("default", kind="octopus")


def test_default_checkpoint_is_shipped():
    assert (SHIPPED / "local_clone.pt").is_file()
    data = load_checkpoint("default")
    assert data["infos"]["kind"] == "local" and data["infos"]["num_segments_trained"] == 4


@pytest.mark.parametrize("task", ["local", "hold", "reach"])
def test_evaluate_default_json(task, capsys, tmp_path):
    assert main(["evaluate", "default", "--task", task, "--num-segments", "4", "--episodes", "3", "--seed", "7",
                 "--json", "--out", str(tmp_path)]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for key in ("success_rate", "mean_final_error", "episodes", "num_segments"):
        assert key in result
    assert result["episodes"] == 3 and result["num_segments"] == 4
    # the shipped policy: 3 / 3 measured for every task on seeds 7, 8 and 100 (errors 0.01-0.05 m)
    assert result["success_rate"] >= 2 / 3 and math.isfinite(result["mean_final_error"])
    # the result also as CSV (one row per episode; per episode and segment for the local task), markdown and PNG
    assert result["files"] == {kind: str(tmp_path / f"evaluate.{kind}") for kind in ("csv", "md", "png")}
    with open(result["files"]["csv"], newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 3 * (4 if task == "local" else 1) and {r["seed"] for r in rows} == {"7", "8", "9"}
    assert np.mean([r["success"] == "True" for r in rows]) == pytest.approx(result["success_rate"])
    assert np.mean([float(r["final_error"]) for r in rows]) == pytest.approx(result["mean_final_error"])
    md = (tmp_path / "evaluate.md").read_text()
    assert f"| success_rate | {result['success_rate']:.4g} |" in md and f"task {task}" in md
    assert iio.imread(result["files"]["png"]).ndim == 3


def test_evaluate_writes_under_runs_by_default(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["evaluate", "default", "--task", "hold", "--num-segments", "2", "--episodes", "1", "--seed", "3",
                 "--json"]) == 0
    files = json.loads(capsys.readouterr().out)["files"]
    assert Path(files["csv"]) == Path("runs/evaluate/default_hold_n2_seed3/evaluate.csv")
    assert Path(files["csv"]).is_file()
    assert main(["evaluate", "default", "--task", "hold", "--num-segments", "2", "--episodes", "1", "--seed", "4",
                 "--json", "--out", ""]) == 0
    assert "files" not in json.loads(capsys.readouterr().out)
    assert not Path("runs/evaluate/default_hold_n2_seed4").exists()


def test_local_controller_names_the_agent_with_a_bad_observation():
    env = sae.parallel_env(num_segments=3)
    obs, _ = env.reset(seed=0)
    controller = agents.load("default", kind="local", num_segments=3)
    assert set(controller.act(obs)) == {"segment_0", "segment_1", "segment_2"}
    for bad, what in ((np.zeros(5), r"shape \(5,\)"), (np.full(35, np.nan), "NaN or inf")):
        with pytest.raises(ValueError, match=rf"observations\['segment_1'\].*shape \(35,\).*{what}"):
            controller.act({**obs, "segment_1": bad})
    with pytest.raises(ValueError, match="missing"):
        controller.act({k: v for k, v in obs.items() if k != "segment_2"})
    bigger, _ = sae.parallel_env(num_segments=5).reset(seed=0)  # more segments than it drives: none dropped silently
    with pytest.raises(ValueError, match=r"\['segment_3', 'segment_4'\].*num_segments=5"):
        controller.act(bigger)


def test_local_checkpoint_of_another_observation_layout_is_refused(tmp_path):
    data = load_checkpoint("default")
    assert data["infos"]["segment_obs"] == "q,tip,subgoal,error"
    del data["infos"]["segment_obs"]  # (what checkpoints of the earlier layout look like)
    torch.save(data, tmp_path / "old.pt")
    with pytest.raises(ValueError, match=r"old\.pt.*laid out as 'q,error,tip,subgoal'.*retrain"):
        agents.load(str(tmp_path / "old.pt"), kind="local", num_segments=4)


def test_critic_warmup_keeps_the_actor_and_frozen_normaliser(smoke_checkpoint, tmp_path):
    """Phase-2 fine-tuning: the critic warms up alone (the actor, its normalisation too, stay as trained), then PPO
    moves the actor at the configured learning rate."""
    before = load_checkpoint(smoke_checkpoint["checkpoint"])["actor_state_dict"]
    warm = train(num_envs=16, num_segments=2, iterations=0, seed=0, log_dir=str(tmp_path / "warm"),
                 resume=smoke_checkpoint["checkpoint"], critic_warmup=2, freeze_normalizer=True)
    data = load_checkpoint(warm["checkpoint"])
    assert all(torch.equal(before[k], v) for k, v in data["actor_state_dict"].items())
    critic = load_checkpoint(smoke_checkpoint["checkpoint"])["critic_state_dict"]
    assert not all(torch.equal(critic[k], v) for k, v in data["critic_state_dict"].items())
    moved = train(num_envs=16, num_segments=2, iterations=1, seed=0, log_dir=str(tmp_path / "ppo"),
                  resume=smoke_checkpoint["checkpoint"], critic_warmup=1, freeze_normalizer=True)
    after = load_checkpoint(moved["checkpoint"])["actor_state_dict"]
    assert not torch.equal(after["mlp.0.weight"], before["mlp.0.weight"])
    assert all(torch.equal(after[k], before[k]) for k in before if k.startswith("obs_normalizer"))
