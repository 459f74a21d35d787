"""Phase 2a: the coordinator trained over the frozen shared local policy, on the batched engine.

The DQN coordinator (:mod:`agents.policies.ik_step`): double DQN, target network, replay, linear or
exponential epsilon decay; one transition per arm and decision window. The continuous variant: rsl-rl PPO chooses
the plan's step; its rsl-rl view has one row per arm and acts at every env step, as ``coordinator_0`` does in the
PettingZoo env (the action is applied when the arm's coordinator decides and ignored in between; the reward is
the window's global reward, paid when the window closes).
"""

from __future__ import annotations

import time
from dataclasses import asdict
from functools import partial
from pathlib import Path

import torch

from segmented_arm_env.views.decision_env import DecisionVecEnv

from ..algorithms import dqn
from ..algorithms.dqn import DQNConfig
from ..algorithms.ppo import SegarmRunner, ppo_config
from ..checkpoints import load_checkpoint, policy_from_checkpoint, write
from ..experts.ik import IKPlanner
from ..policies.ik_step import (
    STEPS,
    PlanActions,
    agnostic_features,
    continuous_observation,
    features,
    obs_size,
    step_size,
)
from ..policies.local import local_actions

# window reward = distance gained, and a bonus on success worth about a whole episode's progress: the coordinator
# must prefer plans that end at the goal over plans that only get close fast
SUCCESS_BONUS = 20.0
# sub-goals go to each segment in its own base frame of the plan; the controllers carry them so in an env of
# either frame
SUBGOAL_FRAME = "base"


def coordinator_ppo_config(**top) -> dict:
    """The continuous coordinator's PPO config: smaller networks, more initial noise, a longer horizon; the critic
    sees the actor's observation."""
    return ppo_config([64, 64], init_std=0.5, gamma=0.99, obs_groups={"actor": ["policy"], "critic": ["policy"]},
                      **top)


PPO_CFG = coordinator_ppo_config()


def _env_cfg(env_cfg: dict) -> dict:
    return {"reward_mode": "progress", "success_bonus": SUCCESS_BONUS, "subgoal_frame": SUBGOAL_FRAME, **env_cfg}


class PlanVecEnv(DecisionVecEnv):
    """rsl-rl view of the DQN coordinator over a frozen local policy: one row per arm, the action an index into the
    plan table (:data:`~agents.policies.ik_step.STEPS`), applied when the arm decides and ignored in between.

    Observation ``policy``: the coordinator's features (N-agnostic with ``agnostic``). ``step`` returns the window's
    coordinator reward (paid when the window closes) and in ``extras``: ``decided`` (the arms whose action was
    applied in this step), ``closed`` (their window closed: a decision is due or the episode ended),
    ``final_observation`` (the observations before the finished arms were reset) and ``successes`` (of the episodes
    that ended). :attr:`deciding` says which arms choose in the next step.
    """

    def __init__(self, num_envs: int, num_segments: int = 4, local: str = "default", seed: int = 0,
                 agnostic: bool = False, policy=None, **cfg):
        policy = policy if policy is not None else policy_from_checkpoint(local)[0]
        super().__init__(num_envs, num_segments, partial(local_actions, policy), "cpu", seed, observe=self._features,
                         final=self._features, **_env_cfg(cfg))
        self.policy, self.features = policy, agnostic_features if agnostic else features
        self.reach, self.plans = float(self.cfg.arm.reach), PlanActions(self.cfg.arm)
        self.num_actions = len(STEPS)

    def _features(self, fields) -> torch.Tensor:
        return self.features(fields.tips, fields.goal, self.reach)

    def step(self, actions: torch.Tensor):
        coord = self.plans(self, actions) if bool(self.deciding.any()) else None
        obs, reward, done, extras = super().step(coord)
        extras["successes"] = extras["outcome"].success[done].tolist() if bool(done.any()) else []
        return obs, reward, done, extras


class IKStepTask:
    """The DQN coordinator's learner side of :class:`PlanVecEnv`: an arm's transition opens when it decides and
    closes with its window (its next decision, or the end of its episode), carrying the window's reward."""

    def __init__(self, env: PlanVecEnv):
        self.env, self.num_actions = env, env.num_actions
        self.pending = torch.zeros(env.num_envs, dtype=torch.bool)
        self._distance = torch.zeros(env.num_envs)

    def observe(self) -> torch.Tensor:
        return self.env.get_observations()["policy"]

    def deciding(self) -> torch.Tensor:
        return self.env.deciding

    def step(self, action: torch.Tensor, chosen: bool) -> dqn.Outcome:
        obs, reward, dones, extras = self.env.step(action)
        self.pending |= extras["decided"]
        closing = self.pending & extras["closed"]
        self.pending &= ~closing
        self._distance = self.env.last_distance
        return dqn.Outcome(closing, reward, extras["final_observation"], extras["terminal"].float(),
                           extras["successes"], obs["policy"])

    def distance(self) -> float:
        return float(self._distance.mean())


def train(num_segments: int = 4, local_checkpoint: str = "default", seed: int = 0, config: DQNConfig | None = None,
          log_dir: str | None = "runs/coordinator", resume: str | None = None, progress: bool = True,
          save_every: int | None = None, agnostic: bool = False, **env_cfg) -> dict:
    """Train the DQN coordinator with the local policy frozen; returns the checkpoint path and statistics.

    ``resume`` restores the Q-network, the optimiser and the step count (so epsilon goes on decaying), not the
    replay buffer. ``save_every``: also write a checkpoint every this many env steps (learning curves).
    ``agnostic``: the input does not depend on N (:func:`~agents.policies.ik_step.agnostic_features`), so the
    checkpoint coordinates an arm of any N.
    """
    cfg = config or DQNConfig()
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    policy = policy_from_checkpoint(local_checkpoint)[0]
    env_cfg = _env_cfg(env_cfg)
    task = IKStepTask(PlanVecEnv(cfg.num_arms, num_segments, seed=seed, agnostic=agnostic, policy=policy,
                                      **env_cfg))
    qnet = dqn.q_network(obs_size(num_segments, agnostic), cfg.hidden, len(STEPS))
    optim = torch.optim.Adam(qnet.parameters(), lr=cfg.learning_rate)
    start_step = 0
    if resume:
        data = load_checkpoint(resume, "coordinator")
        qnet.load_state_dict(data["q_state_dict"])
        optim.load_state_dict(data["optimizer"])
        start_step = int(data["env_steps"])

    def checkpoint(env_steps: int) -> Path:
        path = Path(log_dir) / f"coordinator_{env_steps}.pt"
        save(path, qnet, optim, env_steps, cfg, num_segments, local_checkpoint, env_cfg, agnostic)
        return path

    return dqn.learn(task, qnet, optim, cfg, gen, start_step, log_dir, "coordinator",
                     None if log_dir is None else checkpoint, save_every, progress, "coordinator DQN")


def save(path: str | Path, qnet, optim, env_steps: int, cfg: DQNConfig, num_segments: int,
         local_checkpoint: str, env_cfg: dict, agnostic: bool = False) -> None:
    """A self-contained hierarchical checkpoint: the Q-network and the local policy it was trained over."""
    local = load_checkpoint(local_checkpoint)
    write(path, {"kind": "coordinator", "q_state_dict": qnet.state_dict(), "optimizer": optim.state_dict(),
                 "env_steps": env_steps, "dqn_config": asdict(cfg), "num_segments": num_segments,
                 "steps_table": list(STEPS), "env_cfg": env_cfg, "local_source": str(local_checkpoint),
                 "agnostic": agnostic,
                 "local": {"actor_state_dict": local["actor_state_dict"], "infos": local["infos"]}})


class IKStepVecEnv(DecisionVecEnv):
    """rsl-rl view of the coordinator over a frozen local policy: rows = arms, one action (the plan's step)."""

    def __init__(self, num_envs: int, num_segments: int = 4, local: str = "default", seed: int = 0, **cfg):
        self.policy = policy_from_checkpoint(local)[0]
        super().__init__(num_envs, num_segments, partial(local_actions, self.policy), "cpu", seed,
                         observe=self._observe, **_env_cfg(cfg))
        self.planner = IKPlanner(self.cfg.arm)
        self.reach = float(self.cfg.arm.reach)
        self.num_actions = 1

    def _observe(self, fields) -> torch.Tensor:
        return continuous_observation(fields, self.reach)

    def step(self, actions: torch.Tensor):
        coord = self.planner(self, step_size(actions[:, 0].detach())) if bool(self.deciding.any()) else None
        obs, reward, done, extras = super().step(coord)
        return obs, reward, done, {"time_outs": extras["time_outs"], "log": extras["log"]}


def train_ppo(num_segments: int = 4, num_envs: int = 128, iterations: int = 100, seed: int = 0,
              log_dir: str | None = "runs/coordinator_ppo", local: str = "default") -> dict:
    """Train the continuous coordinator (rsl-rl PPO) over the frozen local policy ``local``."""
    torch.manual_seed(seed)
    env = IKStepVecEnv(num_envs, num_segments, local, seed)
    cfg = coordinator_ppo_config(seed=seed)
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
