"""The flat baseline: one rsl-rl PPO policy over all 6N joints (``FlatArmVecEnv``), no hierarchy.

The paper's handicap in the flat method's favour is the default: twice the steps per episode
(``max_cycles=400``) and a wider initial action noise than the local policy's.
"""

from __future__ import annotations

import copy
import time
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from segmented_arm_env.multiagent import COORDINATOR, segment_agent
from segmented_arm_env.vec_env import FlatArmVecEnv

from .local import TRAIN_CFG, SegarmRunner

FLAT_ENV = {"max_cycles": 400, "reward_mode": "progress"}
FLAT_CFG = copy.deepcopy(TRAIN_CFG)
FLAT_CFG["actor"].update(hidden_dims=[256, 256], distribution_cfg={"class_name": "GaussianDistribution",
                                                                   "init_std": 0.6})
FLAT_CFG["critic"].update(hidden_dims=[256, 256])
FLAT_CFG["algorithm"]["gamma"] = 0.99


def make_runner(num_envs: int, num_segments: int, seed: int, log_dir: str | None, device: str = "cpu",
                save_interval: int | None = None, **env_cfg) -> tuple[SegarmRunner, FlatArmVecEnv]:
    torch.manual_seed(seed)
    env_cfg = {**FLAT_ENV, **env_cfg}
    env = FlatArmVecEnv(num_envs, num_segments=num_segments, device=device, seed=seed, **env_cfg)
    cfg = copy.deepcopy(FLAT_CFG)
    cfg["seed"] = seed
    cfg["save_interval"] = save_interval or cfg["save_interval"]
    meta = {"kind": "flat", "num_segments_trained": num_segments, "env_cfg": env_cfg, "actor_cfg": FLAT_CFG["actor"],
            "obs_dim": int(env.get_observations()["policy"].shape[-1]), "num_actions": env.num_actions}
    return SegarmRunner(env, cfg, log_dir, device, meta), env


def train(num_envs: int = 512, num_segments: int = 4, iterations: int = 300, seed: int = 0,
          log_dir: str | None = "runs/flat_ppo", resume: str | None = None, device: str = "cpu",
          save_interval: int | None = None, **env_cfg) -> dict:
    """Train (or resume) flat PPO; returns the checkpoint path, wall time and env-step count."""
    from .checkpoints import load_checkpoint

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


def reach_episodes(env: FlatArmVecEnv, act) -> dict:
    """Run the first episode of every arm of ``env`` with ``act(obs) -> actions``; success rate and final error."""
    obs = env.get_observations()
    done_once = torch.zeros(env.num_envs, dtype=torch.bool)
    success, final = torch.zeros(env.num_envs, dtype=torch.bool), torch.zeros(env.num_envs)
    for _ in range(env.max_episode_length):  # every first episode ends by max_cycles
        obs, _, dones, _ = env.step(act(obs))
        ended = dones & ~done_once
        success |= ended & env.last_success
        final = torch.where(ended, env.last_distance.float(), final)
        done_once |= dones
    return {"episodes": env.num_envs, "success_rate": float(success.float().mean()),
            "mean_final_error": float(final.mean())}


@torch.inference_mode()
def evaluate_batched(checkpoint: str | Path, num_arms: int = 256, seed: int = 0) -> dict:
    """Reach success of a flat PPO checkpoint: one episode per arm, on its training env settings."""
    from .checkpoints import policy_from_checkpoint

    policy, meta = policy_from_checkpoint(checkpoint, kind="flat")
    n = int(meta["num_segments_trained"])
    env = FlatArmVecEnv(num_arms, num_segments=n, seed=seed, **meta["env_cfg"])
    result = reach_episodes(env, lambda obs: policy(obs).clamp(-1.0, 1.0))
    return {"task": "reach", "num_segments": n, "seed": seed, "controller": "flat-ppo", **result}


class FlatController:
    """A flat policy (PPO or DQN: one network for all 6N joints) playing a ``parallel_env`` of its N segments.

    Its input, ``FlatArmVecEnv``'s observation (joint angles 6N, tips 3N, goal 3, goal - end effector 3), is
    rebuilt from the PettingZoo observations (every segment's first six entries are its joint angles; the
    coordinator's hold the tips, end effector and goal). Every segment gets its six commands; ``coordinator_0``
    (a continuous coordinator) gets the current tips as sub-goals: the flat policy sets none, and they play no part
    in the global reward or success.
    """

    def __init__(self, checkpoint: str | Path = "default", num_segments: int = 4, device: str = "cpu"):
        from .checkpoints import checkpoint_kind, policy_from_checkpoint

        if checkpoint_kind(checkpoint, "flat") == "flat_dqn":
            from .flat_dqn import greedy_actor

            self._act, data = greedy_actor(checkpoint, device)
            trained, self.env_cfg, self.algo = int(data["num_segments"]), data["env_cfg"], "dqn"
        else:
            policy, meta = policy_from_checkpoint(checkpoint, device, "flat", num_segments)
            trained, self.env_cfg, self.algo = int(meta["num_segments_trained"]), meta["env_cfg"], "ppo"
            self._act = lambda x: policy(TensorDict({"policy": x}, batch_size=[x.shape[0]])).clamp(-1.0, 1.0)
        if num_segments != trained:
            raise ValueError(f"num_segments: this flat policy commands {6 * trained} joints ({trained} segments); "
                             f"got num_segments={num_segments} (a flat policy does not transfer to other N)")
        self.num_segments, self.device = num_segments, device
        self.agents = [segment_agent(i) for i in range(num_segments)]

    def reset(self) -> None:
        pass

    def observation(self, observations: dict) -> np.ndarray:
        """The flat observation (9N + 6,) from a PettingZoo observation dict."""
        n = self.num_segments
        missing = [a for a in (COORDINATOR, *self.agents) if a not in observations]
        if missing:
            raise ValueError(f"observations: missing {missing} (this controller plays {COORDINATOR} and "
                             f"{n} segments)")
        coord = np.asarray(observations[COORDINATOR], dtype=np.float32)
        if coord.shape != (6 * n + 8,):
            raise ValueError(f"observations[{COORDINATOR!r}]: expected shape ({6 * n + 8},) for {n} segments, "
                             f"got {coord.shape}")
        q = [np.asarray(observations[a], dtype=np.float32).reshape(-1)[:6] for a in self.agents]
        tips, ee, goal = coord[: 3 * n], coord[3 * n : 3 * n + 3], coord[3 * n + 3 : 3 * n + 6]
        obs = np.concatenate([*q, tips, goal, goal - ee])
        if obs.shape != (9 * n + 6,) or not np.isfinite(obs).all():
            raise ValueError(f"observations: expected finite segment observations starting with 6 joint angles, "
                             f"got shapes {[np.shape(observations[a]) for a in self.agents]}")
        return obs

    @torch.no_grad()
    def act(self, observations: dict) -> dict:
        obs = self.observation(observations)
        x = torch.as_tensor(obs, device=self.device)[None]
        joints = self._act(x)[0].cpu().numpy().reshape(self.num_segments, 6)
        actions = dict(zip(self.agents, joints, strict=True))
        actions[COORDINATOR] = obs[6 * self.num_segments : 9 * self.num_segments].reshape(self.num_segments, 3)
        return actions
