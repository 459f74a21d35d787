"""The engine's forward kinematics and frames: every segment's frames and tip from the angles, the sub-goals and tips
in the frames they are not held in, the errors and distances to the targets (a mixin of
:class:`~segmented_arm_env.engine.ArmEngine`, reading and writing its record)."""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import maths
from . import hazards
from .state import EngineState

Array = Any


class Frames(EngineState):
    """FK, frames, errors and distances of an :class:`~segmented_arm_env.engine.ArmEngine`."""

    def _kinematics(self, q: Array, ids: Array | None = None, goal_q: Array | None = None) -> None:
        """FK of the angles ``q`` (B, N, 6), just written into the record: every segment's frames and tip; with
        ``ids``, of those arms only (a reset of some arms: the others did not move), and with ``goal_q`` (k, 6N)
        their new goals too, the end effectors of those angles (in the same FK call)."""
        if ids is not None:
            k, q = ids.shape[0], q[ids].reshape(ids.shape[0], 6 * self.n)
            chain, local = self.chain_frames_fn(q if goal_q is None else self.xp.concat([q, goal_q]))
            if goal_q is not None:
                self.goal[ids] = chain[k:, -1, :3, 3]
                chain, local = chain[:k], None if local is None else local[:k]
            self._chain[ids] = chain
            self.tips[ids] = chain[:, 1:, :3, 3]
            self.tip_local[ids] = maths.to_local(self.bases[ids], self.tips[ids]) if local is None else local
            return
        if self.hazards.checks:
            chain, local, self.points = self.chain_frames_fn(q.reshape(self.b, 6 * self.n), joints=True)
        else:
            chain, local = self.chain_frames_fn(q.reshape(self.b, 6 * self.n))
        if chain is not self._chain:  # (the single env's FK returns the same live view every time)
            self._chain, self.frames, self.bases = chain, chain[:, 1:], chain[:, :-1]
            self._chain_tips = chain[:, 1:, :3, 3]
            if local is None:  # (Pinocchio: the base frames' R and t for the world -> base transform below)
                self._base_rt = self.bases[:, None, :, :3, :3], self.bases[:, None, :, :3, 3]
        self.tips[...] = self._chain_tips
        self._fk_local = local is not None
        if self._fk_local:
            self.tip_local[...] = local
        elif self.local_subgoals:  # (world-frame sub-goals: transformed with them, in _frame_subgoals)
            maths.to_local(self.bases, self.tips, out=self.tip_local)

    def refresh(self) -> None:
        """Recompute everything derived from the angles and sub-goals after editing them in place."""
        self._kinematics(self.q)
        self._frame_subgoals()
        if self.hazards.checks:
            hazards.check(self, self.points, count=False)

    def _frame_subgoals(self, ids: Array | None = None) -> None:
        """Tips and sub-goals into the frames they are not held in; the errors (sub-goal - tip, goal - end effector);
        with ``ids``, of those arms only (their local tips already known).

        World-frame sub-goals go to the segments' base frames with the tips, in one transform (the two are
        adjacent in the record)."""
        if ids is not None:
            if self.subgoals:
                if self.local_subgoals:
                    self.subgoal_world[ids] = maths.to_world(self.bases[ids], self.subgoal_local[ids])
                else:
                    self.subgoal_local[ids] = maths.to_local(self.bases[ids], self.subgoal_world[ids])
                self.error[ids] = self.subgoal_local[ids] - self.tip_local[ids]
            self.goal_error[ids] = self.goal[ids] - self.tips[ids, -1]
            return
        subtract = np.subtract if self.xp is np else maths.subtract  # (numpy's ufunc itself on the hot path)
        if self.subgoals:
            if self.local_subgoals:
                self.subgoal_world[...] = maths.to_world(self.bases, self.subgoal_local)
            elif self._fk_local:
                maths.to_local(self.bases, self.subgoal_world, out=self.subgoal_local)
            else:  # no local tips from the FK (Pinocchio, numpy): R^T (p - t) of tips and sub-goals, in place
                (world, world_rows, rel, rel_rows, local_rows), (rot, trans) = self._numpy_buffers, self._base_rt
                self.record.take(self.tables["world"], axis=1, out=world)
                np.subtract(world_rows, trans, out=rel)
                np.matmul(rel_rows, rot, out=local_rows)
            subtract(self.subgoal_local, self.tip_local, out=self.error)
        subtract(self.goal, self._end_effector, out=self.goal_error)

    def target_distances(self) -> Array:
        """(B, N + 1): every tip to its sub-goal, then the end effector to the goal ((B, 1) without sub-goals)."""
        return maths.norm(self._errors)

    def _measure_targets(self, ids: Array | None = None) -> None:
        """The baseline of the next progress reward: distances to the targets as they are now (of arms ``ids``)."""
        if ids is None:
            self.prev_dist = self.target_distances()
        else:  # (a copy: prev_dist may be the distances the last step returned)
            self.prev_dist = self.xp.asarray(self.prev_dist, copy=True)
            self.prev_dist[ids] = maths.norm(self._errors[ids])
