"""The continuous coordinator variant: rsl-rl PPO chooses how far each plan steps toward the IK solution.

Same plans as the DQN coordinator, with the discrete step table replaced by one continuous action
``a in [-1, 1]`` -> step ``0.05 * 2 ** (3.5 * (a + 1))`` rad (0.05 .. 6.4: the full solution). The rsl-rl view
has one row per arm and acts at every env step, as ``coordinator_0`` does in the PettingZoo env: the action
is applied when the arm's coordinator decides and ignored in between; the reward is the window's global
reward, paid when the window closes.
"""

from __future__ import annotations

import copy
import time
from pathlib import Path

import torch
from tensordict import TensorDict

from segmented_arm_env.config import make_config
from segmented_arm_env.vec_env import ArmVecEnv

from .checkpoints import policy_from_checkpoint
from .coordinator import SUBGOAL_FRAME, SUCCESS_BONUS, features
from .hierarchy import local_actions, reach_rollout
from .local import TRAIN_CFG, SegarmRunner
from .planning import IKPlanner

PPO_CFG = copy.deepcopy(TRAIN_CFG)
PPO_CFG["actor"].update(hidden_dims=[64, 64], distribution_cfg={"class_name": "GaussianDistribution",
                                                                 "init_std": 0.5})
PPO_CFG["critic"].update(hidden_dims=[64, 64])
PPO_CFG["algorithm"]["gamma"] = 0.99
PPO_CFG["obs_groups"] = {"actor": ["policy"], "critic": ["policy"]}


def step_size(action: torch.Tensor) -> torch.Tensor:
    """Continuous action in [-1, 1] -> joint-space step (rad) toward the IK solution."""
    return 0.05 * 2.0 ** (3.5 * (action.clamp(-1.0, 1.0) + 1.0))


def observation(engine, reach: float) -> torch.Tensor:
    """(B, 3N + 4): the DQN's input (tips, goal) and whether the coordinator acts this step."""
    return torch.cat([features(engine.tips, engine.goal, reach), engine.decision[:, None].float()], dim=-1)


class CoordinatorVecEnv(ArmVecEnv):
    """rsl-rl view of the coordinator over a frozen local policy: rows = arms, one action (the plan's step)."""

    def __init__(self, num_envs: int, num_segments: int = 4, local: str = "default", seed: int = 0, **cfg):
        cfg = {"reward_mode": "progress", "success_bonus": SUCCESS_BONUS, "subgoal_frame": SUBGOAL_FRAME, **cfg}
        super().__init__(num_envs, num_segments, "cpu", seed, subgoals=True, subgoal_source="coordinator",
                         coordinator_action="continuous", **cfg)
        self.policy = policy_from_checkpoint(local)[0]
        self.planner = IKPlanner(self.cfg.arm)
        self.reach = float(self.cfg.arm.reach)
        self.num_actions = 1

    def get_observations(self) -> TensorDict:
        return TensorDict({"policy": observation(self.engine, self.reach)}, batch_size=[self.num_envs])

    def step(self, actions: torch.Tensor):
        e = self.engine
        coord = self.planner(e, step_size(actions[:, 0].detach())) if bool(e.decision.any()) else None
        with torch.no_grad():
            out = e.step(local_actions(self.policy, e), coord)
        done, time_outs, log = self._finish(out)
        return self.get_observations(), out.coordinator_reward.float(), done, {"time_outs": time_outs, "log": log}


def train(num_segments: int = 4, num_envs: int = 128, iterations: int = 100, seed: int = 0,
          log_dir: str | None = "runs/coordinator_ppo", local: str = "default") -> dict:
    torch.manual_seed(seed)
    env = CoordinatorVecEnv(num_envs, num_segments, local, seed)
    cfg = copy.deepcopy(PPO_CFG)
    cfg["seed"] = seed
    meta = {"kind": "coordinator_ppo", "num_segments_trained": num_segments, "local_source": str(local),
            "actor_cfg": PPO_CFG["actor"], "obs_dim": 3 * num_segments + 4, "num_actions": 1,
            "subgoal_frame": env.cfg.subgoal_frame}
    runner = SegarmRunner(env, cfg, log_dir, "cpu", meta)
    t0 = time.time()
    runner.learn(iterations)
    wall = time.time() - t0
    path = str(Path(log_dir) / f"model_{runner.current_learning_iteration}.pt") if log_dir else None
    steps = iterations * cfg["num_steps_per_env"] * num_envs
    return {"checkpoint": path, "wall_time_s": wall, "arm_steps": steps, "iterations": iterations}


@torch.inference_mode()
def evaluate_batched(checkpoint: str | Path, num_arms: int = 256, seed: int = 0) -> dict:
    """Reach success with the actor's mean step at every decision, over the local policy it was trained with."""
    actor, meta = policy_from_checkpoint(checkpoint, kind="coordinator_ppo")
    n = int(meta["num_segments_trained"])
    local = policy_from_checkpoint(meta["local_source"])[0]
    arm = make_config(num_segments=n).arm
    planner, reach = IKPlanner(arm), float(arm.reach)

    def plan(engine):
        obs = TensorDict({"policy": observation(engine, reach)}, batch_size=[engine.b])
        return planner(engine, step_size(actor(obs)[:, 0]))

    frame = meta.get("subgoal_frame", "world")
    return {**reach_rollout(plan, local, n, num_arms, seed, subgoal_frame=frame), "coordinator": "ppo"}
