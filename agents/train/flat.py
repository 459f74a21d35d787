"""The flat baselines: one policy over all 6N joints on ``FlatArmVecEnv``, no hierarchy.

Flat PPO (rsl-rl) and flat DQN over discretised joint steps (:func:`~agents.policies.flat.action_table`: hold, or
move one joint by ``+/-max_joint_step``). The paper's handicap in the flat methods' favour is the default: twice
the steps per episode (``max_cycles=400``), a wider initial action noise than the local policy's (PPO) and more
exploration (DQN: epsilon ends at 0.1, not 0.05). Flat DQN treats time-outs as terminal in its targets (the
observation carries no clock).
"""

from __future__ import annotations

import time
from dataclasses import asdict
from pathlib import Path

import torch

from segmented_arm_env.views.vec_env import FlatArmVecEnv

from ..algorithms import dqn
from ..algorithms.dqn import DQNConfig
from ..algorithms.ppo import SegarmRunner, ppo_config
from ..checkpoints import load_checkpoint, write
from ..policies.flat import action_table

FLAT_ENV = {"max_cycles": 400, "reward_mode": "progress"}


def flat_ppo_config(**top) -> dict:
    """Flat PPO's config: wider networks, more initial noise, a longer horizon than the local policy's."""
    return ppo_config([256, 256], init_std=0.6, gamma=0.99, **top)


FLAT_CFG = flat_ppo_config()


def make_runner(num_envs: int, num_segments: int, seed: int, log_dir: str | None, device: str = "cpu",
                save_interval: int | None = None, **env_cfg) -> tuple[SegarmRunner, FlatArmVecEnv]:
    torch.manual_seed(seed)
    env_cfg = {**FLAT_ENV, **env_cfg}
    env = FlatArmVecEnv(num_envs, num_segments=num_segments, device=device, seed=seed, **env_cfg)
    cfg = flat_ppo_config(seed=seed, save_interval=save_interval or FLAT_CFG["save_interval"])
    meta = {"kind": "flat", "num_segments_trained": num_segments, "env_cfg": env_cfg, "actor_cfg": FLAT_CFG["actor"],
            "obs_dim": int(env.get_observations()["policy"].shape[-1]), "num_actions": env.num_actions}
    return SegarmRunner(env, cfg, log_dir, device, meta), env


def train(num_envs: int = 512, num_segments: int = 4, iterations: int = 300, seed: int = 0,
          log_dir: str | None = "runs/flat_ppo", resume: str | None = None, device: str = "cpu",
          save_interval: int | None = None, **env_cfg) -> dict:
    """Train (or resume) flat PPO; returns the checkpoint path, wall time and env-step count."""
    runner, env = make_runner(num_envs, num_segments, seed, log_dir, device, save_interval, **env_cfg)
    if resume:
        load_checkpoint(resume, "flat")
        runner.load(resume)
    start = time.time()
    runner.learn(iterations)
    wall = time.time() - start
    path = str(Path(log_dir) / f"model_{runner.current_learning_iteration}.pt") if log_dir is not None else None
    steps = iterations * FLAT_CFG["num_steps_per_env"] * env.num_envs
    return {"checkpoint": path, "wall_time_s": wall, "arm_steps": steps, "arm_steps_per_s": steps / wall,
            "iterations": iterations}


class FlatTask:
    """Flat DQN's view of ``FlatArmVecEnv``: every arm chooses a joint step at every env step."""

    def __init__(self, env: FlatArmVecEnv, num_segments: int):
        self.env, self.table = env, action_table(num_segments)
        self.num_actions = len(self.table)

    def observe(self) -> torch.Tensor:
        return self.env.get_observations()["policy"]

    def deciding(self) -> None:
        return None

    def step(self, action: torch.Tensor, chosen: bool) -> dqn.Outcome:
        obs, reward, dones, _ = self.env.step(self.table[action])
        obs = obs["policy"]  # (the env restarts finished arms: their next state is unused, as terminal)
        successes = self.env.last_success[dones].tolist() if bool(dones.any()) else []
        return dqn.Outcome(None, reward.float(), obs, dones.float(), successes, obs)

    def distance(self) -> float:
        return float(self.env.last_distance.mean())


def default_dqn_config() -> DQNConfig:
    return DQNConfig(eps_end=0.1)


def train_dqn(num_segments: int = 4, seed: int = 0, config: DQNConfig | None = None,
              log_dir: str | None = "runs/flat_dqn", progress: bool = True, save_every: int | None = None,
              **env_cfg) -> dict:
    """Train flat DQN on ``FlatArmVecEnv``; returns the checkpoint path and statistics.

    ``save_every``: also write a checkpoint every this many env steps (learning curves).
    """
    cfg = config or default_dqn_config()
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    env_cfg = {**FLAT_ENV, **env_cfg}
    task = FlatTask(FlatArmVecEnv(cfg.num_arms, num_segments=num_segments, seed=seed, **env_cfg), num_segments)
    obs_dim = task.observe().shape[-1]
    qnet = dqn.q_network(obs_dim, cfg.hidden, task.num_actions)
    optim = torch.optim.Adam(qnet.parameters(), lr=cfg.learning_rate)

    def checkpoint(env_steps: int) -> Path:
        return write(Path(log_dir) / f"flat_dqn_{env_steps}.pt",
                     {"kind": "flat_dqn", "q_state_dict": qnet.state_dict(), "dqn_config": asdict(cfg),
                      "num_segments": num_segments, "env_cfg": env_cfg, "obs_dim": int(obs_dim)})

    return dqn.learn(task, qnet, optim, cfg, gen, 0, log_dir, "flat_dqn", None if log_dir is None else checkpoint,
                     save_every, progress, "flat DQN")
