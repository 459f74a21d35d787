"""The ``line`` goal-setter: every segment's sub-goal evenly spaced on the straight segment from the arm's base to
the goal, in the world frame. Nothing learned, no IK: the reference a learned goal-setter must beat over the same
local policy (it separates the goal-setter's gain from the local policy's)."""

from __future__ import annotations

import numpy as np

from segmented_arm_env import ArmKinematics
from segmented_arm_env.config import make_config

from ..policies.fields import SEGMENT_FIELDS, coordinator_fields


class LineGoalSetter:
    """``plan`` (of :class:`~agents.policies.hierarchical.HierarchicalController`): segment i of N aims at
    ``base + (i + 1) / N * (goal - base)``; the base-frame targets follow from the observed joint angles."""

    def __init__(self, num_segments: int):
        self.n = num_segments
        self.kin = ArmKinematics(make_config(num_segments=num_segments).arm)
        self.goal = coordinator_fields(num_segments)["goal"]
        self.share = (np.arange(1, num_segments + 1) / num_segments)[:, None]

    def reset(self) -> None:
        pass

    def plan(self, segments: np.ndarray, coordinator_obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q = np.asarray(segments[:, SEGMENT_FIELDS["q"]], dtype=float).reshape(-1)
        frames = np.concatenate([np.eye(4)[None], self.kin.tip_frames(q)[:-1]])  # each segment's base frame
        base = frames[0, :3, 3]
        world = base + self.share * (np.asarray(coordinator_obs[self.goal], dtype=float) - base)
        local = np.einsum("nji,nj->ni", frames[:, :3, :3], world - frames[:, :3, 3])
        return world.astype(np.float32), local.astype(np.float32)
