"""Flat DQN over discretised joint steps: one Q-network for the whole arm, no hierarchy (the paper's baseline).

Action ``0`` holds; action ``1 + 2j`` / ``2 + 2j`` moves joint ``j`` by ``+`` / ``-max_joint_step``, so the
action set has ``12N + 1`` entries. The paper's handicap in the flat method's favour is the default: twice the
steps per episode (``max_cycles=400``) and more exploration (epsilon ends at 0.1, not 0.05). Time-outs are
treated as terminal in the targets (the observation carries no clock).
"""

from __future__ import annotations

import copy
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from segmented_arm_env.vec_env import FlatArmVecEnv

from .checkpoints import load_checkpoint
from .dqn import DQNConfig, Replay, epsilon, q_network, update
from .flat import FLAT_ENV, reach_episodes


def action_table(num_segments: int) -> torch.Tensor:
    """(12N + 1, 6N) joint actions in [-1, 1]: hold, then +/- one joint at a time."""
    dof = 6 * num_segments
    table = torch.zeros(2 * dof + 1, dof)
    idx = torch.arange(dof)
    table[1 + 2 * idx, idx] = 1.0
    table[2 + 2 * idx, idx] = -1.0
    return table


def default_config() -> DQNConfig:
    return DQNConfig(eps_end=0.1)


def train(num_segments: int = 4, seed: int = 0, config: DQNConfig | None = None, log_dir: str | None = "runs/flat_dqn",
          progress: bool = True, save_every: int | None = None, **env_cfg) -> dict:
    """Train flat DQN on ``FlatArmVecEnv``; returns the checkpoint path and statistics.

    ``save_every``: also write a checkpoint every this many env steps (learning curves).
    """
    cfg = config or default_config()
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    env_cfg = {**FLAT_ENV, **env_cfg}
    env = FlatArmVecEnv(cfg.num_arms, num_segments=num_segments, seed=seed, **env_cfg)
    table = action_table(num_segments)
    obs = env.get_observations()["policy"]
    qnet = q_network(obs.shape[-1], cfg.hidden, len(table))
    target = copy.deepcopy(qnet)
    optim = torch.optim.Adam(qnet.parameters(), lr=cfg.learning_rate)
    replay = Replay(cfg.buffer_size, obs.shape[-1])
    writer = None
    if log_dir is not None:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(log_dir)
    successes, losses, t0, b = [], [], time.time(), cfg.num_arms
    for step in tqdm(range(cfg.env_steps), disable=not progress, desc="flat DQN"):
        with torch.no_grad():
            greedy = qnet(obs).argmax(-1)
        explore = torch.rand(b, generator=gen) < epsilon(cfg, step)
        a = torch.where(explore, torch.randint(len(table), (b,), generator=gen), greedy)
        nxt, reward, dones, _ = env.step(table[a])
        nxt = nxt["policy"]
        replay.add(obs, a, reward.float(), nxt, dones.float())
        if bool(dones.any()):
            successes += env.last_success[dones].tolist()
        obs = nxt
        if len(replay) >= cfg.learning_starts:
            losses.append(update(qnet, target, optim, replay.sample(cfg.batch_size, gen), cfg))
        if (step + 1) % cfg.target_update == 0:
            target.load_state_dict(qnet.state_dict())
        if log_dir is not None and save_every and (step + 1) % save_every == 0 and step + 1 < cfg.env_steps:
            _save(Path(log_dir) / f"flat_dqn_{step + 1}.pt", qnet, cfg, num_segments, env_cfg, obs.shape[-1])
        if writer is not None and (step + 1) % 50 == 0:
            writer.add_scalar("flat_dqn/epsilon", epsilon(cfg, step), step + 1)
            writer.add_scalar("flat_dqn/distance_to_goal", float(env.last_distance.mean()), step + 1)
            if successes:
                writer.add_scalar("flat_dqn/episode_success", float(np.mean(successes[-200:])), step + 1)
            if losses:
                writer.add_scalar("flat_dqn/loss", float(np.mean(losses[-50:])), step + 1)
    result = {"env_steps": cfg.env_steps, "arm_steps": cfg.env_steps * b, "episodes": len(successes),
              "wall_time_s": time.time() - t0, "checkpoint": None,
              "train_success_last_200": float(np.mean(successes[-200:])) if successes else 0.0,
              "final_loss": float(np.mean(losses[-50:])) if losses else float("nan")}
    if log_dir is not None:
        writer.close()
        path = Path(log_dir) / f"flat_dqn_{cfg.env_steps}.pt"
        _save(path, qnet, cfg, num_segments, env_cfg, obs.shape[-1])
        result["checkpoint"] = str(path)
    return result


def _save(path: Path, qnet, cfg: DQNConfig, num_segments: int, env_cfg: dict, obs_dim: int) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"kind": "flat_dqn", "q_state_dict": qnet.state_dict(), "dqn_config": asdict(cfg),
                "num_segments": num_segments, "env_cfg": env_cfg, "obs_dim": int(obs_dim)}, path)


def greedy_actor(checkpoint: str | Path, device: str = "cpu"):
    """``act(obs (K, D)) -> (K, 6N)`` greedy joint steps of a flat DQN checkpoint, and its metadata."""
    data = load_checkpoint(checkpoint, "flat_dqn")
    n, cfg = int(data["num_segments"]), data["dqn_config"]
    table = action_table(n).to(device)
    qnet = q_network(int(data["obs_dim"]), tuple(cfg["hidden"]), len(table))
    try:
        qnet.load_state_dict(data["q_state_dict"])
    except RuntimeError as exc:
        raise ValueError(f"checkpoint {checkpoint}: Q-network weights do not match ({exc})") from exc
    qnet = qnet.to(device).eval()
    return (lambda x: table[qnet(x).argmax(-1)]), data


@torch.no_grad()
def evaluate_batched(checkpoint: str | Path, num_arms: int = 256, seed: int = 0) -> dict:
    """Greedy reach success of a flat DQN checkpoint: one episode per arm, on its training env settings."""
    act, data = greedy_actor(checkpoint)
    n = int(data["num_segments"])
    env = FlatArmVecEnv(num_arms, num_segments=n, seed=seed, **data["env_cfg"])
    result = reach_episodes(env, lambda obs: act(obs["policy"]))
    return {"task": "reach", "num_segments": n, "seed": seed, "controller": "flat-dqn", **result}
