"""The hard-sub-goal replay coordinator of the local policy's training (agents/train/local.py HardReplay)."""

import pytest
import torch

from agents.checkpoints import load_checkpoint
from agents.cli import main
from agents.train.local import HardReplay
from segmented_arm_env.views.vec_env import LocalSegmentsVecEnv


def _env(coordinator, **cfg):
    return LocalSegmentsVecEnv(8, num_segments=2, seed=0, coordinator=coordinator, subgoal_frame="base",
                               subgoal_period=4, max_cycles=12, goal_tolerance=0.03, **cfg)


def test_missed_subgoals_enter_the_buffer_and_replays_come_from_it():
    replay = HardReplay(hold=0.0, replay=1.0, seed=0)
    env = _env(replay)
    env.reset()
    zero = torch.zeros(env.num_envs, 6)
    env.step(zero)  # the first decision: fresh random sub-goals (nothing missed yet)
    assert replay.size == 0
    first = env.fields().subgoal_local.clone()
    for _ in range(4):  # standing still misses them all; the next decision replays them
        env.step(zero)
    missed = env.last_subgoal_distance > env.cfg.goal_tolerance
    assert replay.size == int(missed.sum()) > 0
    assert torch.allclose(replay.buffer.data[0][: replay.size].sort(0).values, first[missed].float().sort(0).values)
    now = env.fields().subgoal_local.reshape(-1, 1, 3).float()
    assert (now - replay.buffer.data[0][: replay.size]).norm(dim=-1).min(1).values.max() < 1e-5  # every one a replay


def test_hold_subgoals_and_short_windows_stay_out_of_the_buffer():
    replay = HardReplay(hold=1.0, replay=0.5, seed=0)
    env = _env(replay)
    env.reset()
    for _ in range(10):
        env.step(torch.ones(env.num_envs, 6))
    assert replay.size == 0  # hold sub-goals are never replayed
    with pytest.raises(ValueError, match="replay"):
        HardReplay(0.5, 1.5)


def test_buffer_is_a_bounded_fifo():
    replay = HardReplay(0.5, 0.5, capacity=4)
    replay.push(torch.arange(18.0).reshape(6, 3))
    assert replay.size == 4 and replay.added == 6
    assert set(replay.buffer.data[0][:, 0].tolist()) == {6.0, 9.0, 12.0, 15.0}


def test_replay_hard_smoke_train(tmp_path, capsys):
    assert main(["train", "local", "--num-envs", "8", "--num-segments", "2", "--iterations", "2", "--threads", "1",
                 "--hold-subgoals", "0.5", "--replay-hard", "0.4", "--env", "subgoal_frame=base",
                 "subgoal_period=4", "--log-dir", str(tmp_path)]) == 0
    data = load_checkpoint(str(tmp_path / "model_1.pt"))
    assert data["infos"]["subgoals"].startswith("hard_replay(hold=0.5, replay=0.4")
