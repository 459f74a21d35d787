"""Flat DDPG and TD3: one deterministic actor over all 6N joints on ``FlatArmVecEnv``, fixed or adaptive exploration.

The flat baselines' env (``agents.train.flat.FLAT_ENV``: 400 steps per episode, the progress reward) and
:mod:`agents.algorithms.td3` (see there for the exploration rule and why it applies to this reward as it is); or,
with ``reward="sparse"`` (implied by ``her``, ``demonstrations`` or ``curiosity``), the Fetch study's binary reward
and :mod:`agents.algorithms.her` (episodes of ``episode_length`` steps; HER, demonstrations of the classical IK
reference :class:`~agents.experts.ik.IKPlanner`, named as the checkpoint's ``teacher``, and curiosity). The
checkpoint is rsl-rl's flat format (kind ``"flat"``, the actor an rsl-rl ``MLPModel`` with a tanh), so
``segarm evaluate CKPT`` and ``agents.load(CKPT, "flat", N)`` play it as they play flat PPO (the binary-reward ones
on reach episodes of ``episode_length`` steps, ending at the goal).
"""

from __future__ import annotations

from dataclasses import asdict, replace
from pathlib import Path

import torch

from segmented_arm_env.views.vec_env import FlatArmVecEnv

from ..algorithms import her as goal_learner
from ..algorithms import td3
from ..algorithms.td3 import Algo, Exploration, TD3Config
from ..checkpoints import write
from .flat import FLAT_ENV

IK_TEACHER = "IKPlanner (whole-chain DLS IK reference, agents/experts/ik.py)"
GOAL_CONFIG = {"hidden": (128, 128), "gamma": 0.98, "tau": 0.05, "learning_rate": 1e-3, "action_l2": 1.0,
               "demo_batch": 64}
"""The binary reward's settings over :func:`agents.algorithms.td3.config`: HER's reference code's discount (50-step
episodes), fast targets (Polyak 0.95), learning rate and action penalty, on smaller networks. Measured at 6 DOF, HER
+ 100 demonstrations, 1M arm-steps of 32 arms, seed 0: 91.4 % held-out success, against 62.1 % with TD3's own
discount, Polyak rate, learning rate and no action penalty (benchmarks/RESULTS.md)."""


def train(num_segments: int = 2, algo: Algo = "td3", exploration: Exploration = "fixed", seed: int = 0,
          env_steps: int = 3000, num_arms: int = 64, log_dir: str | None = "runs/td3", progress: bool = True,
          config: TD3Config | None = None, save_every: int | None = None, reward: str | None = None,
          her: int = 0, demonstrations: int = 0, curiosity: float = 0.0, episode_length: int = 50,
          updates: int | None = None, **env_cfg) -> dict:
    """Train flat ``algo`` (``"td3"`` or ``"ddpg"``) with ``exploration`` for ``env_steps`` batched steps of
    ``num_arms`` arms; returns ``checkpoint`` (``{log_dir}/{algo}_{env_steps}.pt``; None without ``log_dir``),
    ``history`` (rows of :func:`agents.algorithms.td3.learn`) and ``wall_time_s``.

    ``config``: the rest of the settings (default :func:`agents.algorithms.td3.config` of ``algo``, with
    :data:`GOAL_CONFIG` on the binary reward; its ``num_arms``, ``env_steps``, ``exploration`` and the
    arguments below are replaced by the arguments; ``updates``: gradient steps per env step where given).
    ``env_cfg``: env settings over ``FLAT_ENV``. ``save_every``: also a checkpoint every this many env steps.

    ``reward``: ``"progress"`` (default) or ``"sparse"`` (the binary reward; the default where ``her``,
    ``demonstrations`` or ``curiosity`` is given): then :func:`agents.algorithms.her.learn` with ``her`` hindsight
    goals per transition, ``demonstrations`` episodes of the IK reference and curiosity weight ``curiosity``, in
    episodes of ``episode_length`` steps.
    """
    goal_conditioned, given = bool(her or demonstrations or curiosity), env_cfg.pop("reward_mode", None)
    if reward is not None and given is not None and reward != given:
        raise ValueError(f"reward: {reward!r} and reward_mode={given!r} disagree (one of them is enough)")
    reward = reward or given or ("sparse" if goal_conditioned else "progress")
    if goal_conditioned and reward != "sparse":
        raise ValueError(f"reward: --her, --demonstrations and --curiosity learn from the binary reward ('sparse'), "
                         f"got {reward!r}")
    base = td3.config(algo, **(GOAL_CONFIG if reward == "sparse" else {})) if config is None else config
    cfg = replace(base, num_arms=num_arms, env_steps=env_steps, exploration=exploration, her=her,
                  demonstrations=demonstrations, curiosity=curiosity, episode_length=episode_length,
                  updates=base.updates if updates is None else updates)
    td3.check_reward(exploration, reward)
    if reward == "sparse":  # (the learner ends the episodes; evaluation: reach episodes of the same length)
        env_cfg = {"max_cycles": episode_length, **env_cfg, "reward_mode": "sparse"}
        train_cfg = {**env_cfg, "max_cycles": episode_length + 1, "terminate_on_success": False}
    else:
        env_cfg = train_cfg = {**FLAT_ENV, **env_cfg, "reward_mode": reward}
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    env = FlatArmVecEnv(num_arms, num_segments=num_segments, seed=seed, **train_cfg)
    obs_dim = int(env.get_observations()["policy"].shape[1])
    agent = td3.Agent(obs_dim, env.num_actions, cfg)
    teacher = IK_TEACHER if demonstrations else "none"

    def checkpoint(steps: int, history: list[dict]) -> Path:
        infos = {"kind": "flat", "algo": algo, "exploration": exploration, "num_segments_trained": num_segments,
                 "teacher": teacher, "reward": reward, "her": her, "demonstrations": demonstrations,
                 "curiosity": curiosity,
                 "env_cfg": env_cfg, "actor_cfg": td3.actor_cfg(cfg.hidden), "obs_dim": obs_dim,
                 "num_actions": env.num_actions, "td3_config": asdict(cfg), "seed": seed, "env_steps": steps,
                 "arm_steps": steps * num_arms, "history": history}
        return write(Path(log_dir) / f"{algo}_{steps}.pt",
                     {"actor_state_dict": agent.actor.state_dict(), "critic_state_dict": agent.critics.state_dict(),
                      "iter": steps, "infos": infos})

    save = None if log_dir is None else checkpoint
    if reward == "sparse":
        from ..experts.ik import IKPlanner

        parts = [s for s, on in (("HER", her), ("demos", demonstrations), ("curiosity", curiosity)) if on]
        return goal_learner.learn(env, agent, gen, IKPlanner(env.cfg.arm).joint_actions, log_dir, algo, save,
                                  save_every, progress, f"flat {algo.upper()} ({' + '.join(parts) or 'binary'})")
    return td3.learn(env, agent, gen, log_dir, algo, save, save_every, progress, f"flat {algo.upper()} ({exploration})")
