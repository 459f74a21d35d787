"""Learned coordinators: the DQN goal-setter (as in the paper) and the inputs of its continuous PPO variant.

Every ``subgoal_period`` steps (or once all sub-goals are reached) the coordinator of each arm picks one of a small
discrete set of sub-goal plans. Action ``k`` moves the whole chain a joint-space step of ``STEPS[k]`` rad toward
the Pinocchio DLS-IK solution for the goal (``inf``: the full solution) and hands every segment the tip of that
configuration: the DQN learns how far to commit at each decision. (There is no "hold" action: with a local policy
that stands still on its sub-goal it is a no-op whose next state is its own.) Input: the sparsified global state
(N x 3 tips + goal, scaled by the arm's reach), as in the paper, or an N-agnostic summary of it. The continuous
variant chooses the step itself: ``a in [-1, 1]`` -> ``0.05 * 2 ** (3.5 * (a + 1))`` rad (0.05 .. 6.4).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

from segmented_arm_env.config import make_config

from ..algorithms.dqn import DQNConfig, q_network
from ..checkpoints import load_checkpoint, resolve
from ..experts.ik import IKPlanner
from .fields import SEGMENT_FIELDS, coordinator_fields

STEPS = (0.1, 0.2, 0.4, 0.8, math.inf)  # the discrete action set: rad toward the IK solution


def features(tips: torch.Tensor, goal: torch.Tensor, reach: float) -> torch.Tensor:
    """(B, 3N + 3) DQN input: every tip, then the goal, world frame, divided by the arm's reach."""
    return torch.cat([tips.reshape(tips.shape[0], -1), goal], dim=-1).float() / reach


def agnostic_features(tips: torch.Tensor, goal: torch.Tensor, reach: float) -> torch.Tensor:
    """(B, 10) input of the N-agnostic coordinator: goal - end effector, end effector, goal, their distance."""
    ee = tips[:, -1]
    gap = goal - ee
    return torch.cat([gap, ee, goal, gap.norm(dim=-1, keepdim=True)], dim=-1).float() / reach


def obs_size(num_segments: int, agnostic: bool) -> int:
    return 10 if agnostic else 3 * num_segments + 3


def step_size(action: torch.Tensor) -> torch.Tensor:
    """Continuous coordinator action in [-1, 1] -> joint-space step (rad) toward the IK solution."""
    return 0.05 * 2.0 ** (3.5 * (action.clamp(-1.0, 1.0) + 1.0))


def continuous_observation(fields, reach: float) -> torch.Tensor:
    """(B, 3N + 4) input of the continuous coordinator from a batched view's ``fields()``: the DQN's (tips, goal) and
    whether it acts this step."""
    return torch.cat([features(fields.tips, fields.goal, reach), fields.deciding[:, None].float()], dim=-1)


class PlanActions:
    """Discrete coordinator action (B,) -> sub-goals for the deciding arms of a batched view (in its frame)."""

    def __init__(self, arm):
        self.ik, self.steps = IKPlanner(arm), torch.tensor(STEPS, dtype=torch.float64)

    def __call__(self, env, actions: torch.Tensor) -> torch.Tensor:
        return self.ik(env, self.steps[actions.cpu()])


class IKStepDQN:
    """Greedy DQN coordinator from a checkpoint: ``act(tips (B, N, 3), goal (B, 3)) -> action index (B,)``.

    An N-agnostic checkpoint (trained with ``agnostic=True``) coordinates any N; the others only theirs.
    ``plans`` turns its actions into sub-goals on a batched view, :meth:`plan` into one arm's tip targets.
    """

    def __init__(self, checkpoint: str | Path, num_segments: int = 4):
        data = load_checkpoint(checkpoint, "coordinator", num_segments)
        if [float(x) for x in data.get("steps_table", ())] != list(STEPS):
            raise ValueError(f"checkpoint {resolve(checkpoint, 'coordinator', num_segments)}: trained for the plan "
                             f"steps {data.get('steps_table')}, this version plans {list(STEPS)}; retrain it")
        self.agnostic = bool(data.get("agnostic", False))
        self.num_segments = num_segments if self.agnostic else int(data["num_segments"])
        self.features = agnostic_features if self.agnostic else features
        hidden = DQNConfig.from_dict(data["dqn_config"]).hidden
        self.qnet = q_network(obs_size(self.num_segments, self.agnostic), hidden, len(STEPS))
        try:
            self.qnet.load_state_dict(data["q_state_dict"])
        except RuntimeError as exc:
            raise ValueError(f"checkpoint {checkpoint}: Q-network weights do not match ({exc})") from exc
        self.qnet.eval()
        self.data = data
        self.subgoal_frame = data["env_cfg"].get("subgoal_frame", "world")  # the frame it was trained in
        arm = make_config(num_segments=self.num_segments).arm
        self.plans, self.reach = PlanActions(arm), float(arm.reach)

    def reset(self) -> None:
        pass

    @torch.no_grad()
    def act(self, tips: torch.Tensor, goal: torch.Tensor, reach: float) -> torch.Tensor:
        if not self.agnostic and tips.shape[1] != self.num_segments:
            raise ValueError(f"num_segments: this coordinator was trained for {self.num_segments} segments, "
                             f"got an arm of {tips.shape[1]}")
        return self.qnet(self.features(tips, goal, reach)).argmax(-1)

    def plan(self, segments: np.ndarray, coordinator_obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One arm's (N, 3) tip targets in the world frame and each in its segment's base frame, from its segment
        observations (N, D) and coordinator observation."""
        n, f = self.num_segments, coordinator_fields(self.num_segments)
        tips = torch.as_tensor(coordinator_obs[f["tips"]], dtype=torch.float64).reshape(1, n, 3)
        goal = torch.as_tensor(coordinator_obs[f["goal"]], dtype=torch.float64)
        k = int(self.act(tips, goal[None], self.reach)[0])
        q = segments[:, SEGMENT_FIELDS["q"]].reshape(-1).astype(float)
        world, base = self.plans.ik.targets(self.plans.ik.plan_angles(q, goal.numpy(), STEPS[k]))
        return world.astype(np.float32), base.astype(np.float32)
