"""The engine's episode starts: initial angles, goals (the task's), sub-goals held at the start pose, obstacles and
failures (a mixin of :class:`~segmented_arm_env.engine.ArmEngine`)."""

from __future__ import annotations

from typing import Any

from .. import maths
from ..tasks import local as random_subgoals
from . import hazards
from .state import EngineState

Array = Any


class Episodes(EngineState):
    """Sampling and resets of an :class:`~segmented_arm_env.engine.ArmEngine`."""

    def sample_q(self, k: int, dof: int) -> Array:
        """(k, dof) joint angles uniform in the joint range (dof a multiple of 6)."""
        lo, hi = self.xp.tile(self.lower, (dof // 6,)), self.xp.tile(self.upper, (dof // 6,))
        return lo + self.uniform((k, dof)) * (hi - lo)

    def start_angles(self, k: int) -> Array:
        """(k, N, 6) initial joint angles: uniform within ``init_noise`` of straight, clipped to the range."""
        noise = self.cfg.init_noise
        return maths.clip(self.xp, (self.uniform((k, self.n, 6)) * 2.0 - 1.0) * noise, *self.limits)

    def end_effectors(self, q: Array) -> Array:
        """(k, 3) end-effector positions of the configurations ``q`` (k, 6N)."""
        return self.chain_frames_fn(q)[0][:, -1, :3, 3]

    def reset(self, ids: Array | None = None, goal: Array | None = None, q: Array | None = None,
              spheres: Array | None = None, failed: Array | None = None) -> None:
        """Start new episodes in rows ``ids`` (all rows when None); optional fixed goal (k, 3), angles (k, N, 6),
        obstacles (k, M, 4) in place of the random ones, failed joints (k, 6N) mask in place of the random ones."""
        xp, n = self.xp, self.n
        if ids is None:
            ids = xp.arange(self.b, device=self.device)
        k = ids.shape[0]
        if k == 0:
            return
        if q is None:
            q = self.start_angles(k)
        self.q_cmd[ids] = q
        self.q[ids] = q
        if self.backend is not None:
            self.backend.reset(q)
        goal_q = self.task.goal_angles(self, k) if goal is None else None
        rows = ids if k < self.b else None  # (some arms: the FK and frames of those only, their goals in one call)
        if goal is not None:
            self.goal[ids] = goal
        elif rows is None:
            self.goal[ids] = self.end_effectors(goal_q)
        self.steps[ids] = 0
        self.since_decision[ids] = 0
        self.decision[ids] = True
        self.coord_acc[ids] = 0.0
        self.subgoal_age[ids] = 0
        self.subgoal_streak[ids] = 0
        self.subgoal_met[ids] = False
        if self.random_subgoals:
            random_subgoals.reset(self, ids)
        self._kinematics(self.q, rows, None if rows is None else goal_q)
        if not self.random_subgoals:  # hold the pose until the coordinator speaks
            if self.local_subgoals:
                self.subgoal_local[ids] = maths.to_local(self.bases[ids], self.tips[ids])
            else:
                self.subgoal_world[ids] = self.tips[ids]
        self._frame_subgoals(rows)
        cfg, hz = self.cfg, self.hazards
        if (spheres is not None or cfg.num_obstacles or hz.obstacles_any or cfg.joint_failures or failed is not None
                or hz.any_failed):  # (free space with no failures: nothing to do)
            points = goal_points = None  # (the start pose's link points: to place obstacles clear of them, and to
            if spheres is None and cfg.num_obstacles:  # check it; those of the goal's pose, first: live views)
                if goal_q is not None:
                    goal_points = self.xp.asarray(self.chain_frames_fn(goal_q, joints=True)[2], copy=True)
                points = self.chain_frames_fn(self.q[ids].reshape(k, 6 * n), joints=True)[2]
            if failed is None and not cfg.joint_failures:
                hazards.clear_failures(self, ids)
            hazards.reset(self, ids, points, spheres, failed, goal_points)
            if hz.checks:  # (the new episodes' clearances and obstacle slots)
                if points is None:
                    points = self.chain_frames_fn(self.q[ids].reshape(k, 6 * n), joints=True)[2]
                hazards.check(self, points, count=False, rows=rows)
        if self.progress:
            self._measure_targets(rows)
