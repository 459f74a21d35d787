"""Scripted references (no learning): a Pinocchio IK-oracle coordinator and per-segment DLS tracking.

These are the classical baseline the learned policies are measured against. The coordinator is an *oracle*:
it solves damped-least-squares IK for the whole chain with the arm's true model and hands every segment the
tip position of that solution as its sub-goal, re-planned from the current pose at every decision step. Each
segment then tracks its own sub-goal from its local observation alone (a DLS step on its own 6 joints).
"""

from __future__ import annotations

import math

import numpy as np

from segmented_arm_env import ArmKinematics, ArmSpec
from segmented_arm_env.config import EnvConfig
from segmented_arm_env.kinematics import dls_step
from segmented_arm_env.multiagent import COORDINATOR, segment_agent
from segmented_arm_env.task import SEGMENT_FIELDS


def solve_ik(kin: ArmKinematics, goal: np.ndarray, q0: np.ndarray, **kwargs) -> np.ndarray:
    """Whole-chain DLS IK within the joint limits (:meth:`ArmKinematics.solve_ik`)."""
    return kin.solve_ik(goal, q0, **kwargs)


class IKCoordinator:
    """Oracle coordinator: sub-goals = segment tips of a whole-chain IK solution from the current pose.

    ``act`` returns the plan's world-frame tips (``coordinator_0``'s action in a default env); after it,
    ``local_targets`` holds the same tips each in its segment's base frame of the planned configuration.
    """

    def __init__(self, cfg: EnvConfig):
        from .planning import IKPlanner

        if cfg.coordinator_action == "discrete":
            raise ValueError("IKCoordinator drives the continuous coordinator action (world-frame tip targets)")
        self.cfg = cfg
        self.planner = IKPlanner(cfg.arm)
        self._plan: np.ndarray | None = None
        self.local_targets: np.ndarray | None = None

    def reset(self) -> None:
        self._plan = self.local_targets = None

    def act(self, obs: np.ndarray, q: np.ndarray, goal: np.ndarray, replan: bool | None = None):
        """World-frame tip targets; re-planned when the env says the coordinator acts (or when ``replan``)."""
        if replan is None:
            replan = obs[6 * self.cfg.num_segments + 6] > 0.5
        if replan or self._plan is None:
            planned = self.planner.plan_angles(q, goal, math.inf)
            world, base = self.planner.targets(planned)
            self._plan, self.local_targets = world.astype(np.float32), base.astype(np.float32)
        return self._plan


class DLSSegmentController:
    """Local tracking from a segment's own observation: one DLS step of its 6 joints toward its sub-goal.

    Needs only the segment's joint angles and its sub-goal error in its base frame, so the same controller runs
    every segment of an arm of any N.
    """

    def __init__(self, cfg: EnvConfig, damping: float = 0.05, gain: float = 1.0):
        self.cfg, self.damping, self.gain = cfg, damping, gain
        self.kin = ArmKinematics(ArmSpec(num_segments=1, segment=cfg.arm.segment))
        self.agents = [segment_agent(i) for i in range(cfg.num_segments)]

    def reset(self) -> None:
        pass

    def act(self, observations: dict) -> dict:
        """Actions for every ``segment_*`` agent (the coordinator's is the caller's)."""
        return {a: self.act_one(observations[a]) for a in self.agents}

    def act_one(self, obs: np.ndarray) -> np.ndarray:
        q, err = obs[SEGMENT_FIELDS["q"]].astype(float), obs[SEGMENT_FIELDS["error"]].astype(float)
        dq = self.gain * dls_step(self.kin.jacobian(q), err, self.damping)
        if self.cfg.action_mode == "absolute":
            lo, hi = self.cfg.arm.segment.lower, self.cfg.arm.segment.upper
            target = np.clip(q + dq, lo, hi)
            return (2 * (target - lo) / (hi - lo) - 1).astype(np.float32)
        return np.clip(dq / self.cfg.max_joint_step, -1.0, 1.0).astype(np.float32)


class IKHierarchy:
    """The IK-oracle coordinator over any segment controller (``act(obs)`` for the ``segment_*`` agents).

    ``act(observations) -> actions`` for every agent of a ``parallel_env``. The oracle needs the true joint
    angles and goal; it reads them from the env it is bound to. ``subgoal_frame="base"`` (default): each segment
    is handed its target in its own base frame of the plan (in a world-frame env through a
    :class:`~agents.hierarchy.Relay`, the env getting the plan's world-frame tips); ``"world"``: the env's
    world-frame sub-goals as they are, each segment chasing its point while the segments above it move.
    """

    def __init__(self, env, segments, subgoal_frame: str = "base"):
        from .hierarchy import Relay

        if subgoal_frame not in ("world", "base"):
            raise ValueError(f"subgoal_frame: expected 'world' or 'base', got {subgoal_frame!r}")
        self.env, self.segments = env, segments
        self.coordinator = IKCoordinator(env.cfg)
        self.agents = [segment_agent(i) for i in range(env.cfg.num_segments)]
        self.base_env = env.cfg.subgoal_frame == "base"
        relay = subgoal_frame == "base" and not self.base_env
        self.relay = Relay(env.cfg.subgoal_period, env.cfg.goal_tolerance) if relay else None

    def reset(self) -> None:
        self.coordinator.reset()
        self.segments.reset()
        if self.relay is not None:
            self.relay.reset()

    def act(self, observations: dict) -> dict:
        due = None  # the env's acting flag decides when the oracle plans, or else the relay
        if self.relay is not None:
            stack = np.stack([np.asarray(observations[a], dtype=np.float32) for a in self.agents])
            stack, due = self.relay.step(stack)
            observations = {**observations, **dict(zip(self.agents, stack, strict=True))}
        actions = self.segments.act(observations)
        coord = self.coordinator.act(observations[COORDINATOR], self.env.joint_angles, self.env.goal, due)
        if due:
            self.relay.plan(self.coordinator.local_targets)
        actions[COORDINATOR] = self.coordinator.local_targets if self.base_env else coord
        return actions


class ScriptedController(IKHierarchy):
    """The classical reference: IK-oracle coordinator + DLS tracking in every segment (no learning)."""

    def __init__(self, env, subgoal_frame: str = "base"):
        super().__init__(env, DLSSegmentController(env.cfg), subgoal_frame)
