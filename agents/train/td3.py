"""Flat DDPG and TD3: one deterministic actor over all 6N joints on ``FlatArmVecEnv``, fixed or adaptive exploration.

The flat baselines' env (``agents.train.flat.FLAT_ENV``: 400 steps per episode, the progress reward) and
:mod:`agents.algorithms.td3` (see there for the exploration rule and why it applies to this reward as it is). The
checkpoint is rsl-rl's flat format (kind ``"flat"``, the actor an rsl-rl ``MLPModel`` with a tanh), so
``segarm evaluate CKPT`` and ``agents.load(CKPT, "flat", N)`` play it as they play flat PPO.
"""

from __future__ import annotations

from dataclasses import asdict, replace
from pathlib import Path

import torch

from segmented_arm_env.views.vec_env import FlatArmVecEnv

from ..algorithms import td3
from ..algorithms.td3 import Algo, Exploration, TD3Config
from ..checkpoints import write
from .flat import FLAT_ENV


def train(num_segments: int = 2, algo: Algo = "td3", exploration: Exploration = "fixed", seed: int = 0,
          env_steps: int = 3000, num_arms: int = 64, log_dir: str | None = "runs/td3", progress: bool = True,
          config: TD3Config | None = None, save_every: int | None = None, **env_cfg) -> dict:
    """Train flat ``algo`` (``"td3"`` or ``"ddpg"``) with ``exploration`` for ``env_steps`` batched steps of
    ``num_arms`` arms; returns ``checkpoint`` (``{log_dir}/{algo}_{env_steps}.pt``; None without ``log_dir``),
    ``history`` (rows of :func:`agents.algorithms.td3.learn`) and ``wall_time_s``.

    ``config``: the rest of the settings (default :func:`agents.algorithms.td3.config` of ``algo``; its
    ``num_arms``, ``env_steps`` and ``exploration`` are replaced by the arguments). ``env_cfg``: env settings over
    ``FLAT_ENV``. ``save_every``: also a checkpoint every this many env steps.
    """
    base = td3.config(algo) if config is None else config
    cfg = replace(base, num_arms=num_arms, env_steps=env_steps, exploration=exploration)
    env_cfg = {**FLAT_ENV, **env_cfg}
    td3.check_reward(exploration, env_cfg["reward_mode"])
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    env = FlatArmVecEnv(num_arms, num_segments=num_segments, seed=seed, **env_cfg)
    obs_dim = int(env.get_observations()["policy"].shape[1])
    agent = td3.Agent(obs_dim, env.num_actions, cfg)

    def checkpoint(steps: int, history: list[dict]) -> Path:
        infos = {"kind": "flat", "algo": algo, "exploration": exploration, "num_segments_trained": num_segments,
                 "env_cfg": env_cfg, "actor_cfg": td3.actor_cfg(cfg.hidden), "obs_dim": obs_dim,
                 "num_actions": env.num_actions, "td3_config": asdict(cfg), "seed": seed, "env_steps": steps,
                 "arm_steps": steps * num_arms, "history": history}
        return write(Path(log_dir) / f"{algo}_{steps}.pt",
                     {"actor_state_dict": agent.actor.state_dict(), "critic_state_dict": agent.critics.state_dict(),
                      "iter": steps, "infos": infos})

    return td3.learn(env, agent, gen, log_dir, algo, None if log_dir is None else checkpoint, save_every, progress,
                     f"flat {algo.upper()} ({exploration})")
