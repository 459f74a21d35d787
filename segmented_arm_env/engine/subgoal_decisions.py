"""The engine's sub-goal handling at a decision: the coordinator's action (continuous, or a discrete direction) or the
IK oracle's plan, turned into held sub-goals (a mixin of :class:`~segmented_arm_env.engine.ArmEngine`; the random
sub-goals of the local task are :mod:`..tasks.local`'s)."""

from __future__ import annotations

from typing import Any

from .. import maths
from . import oracle
from .state import EngineState

Array = Any


class SubgoalDecisions(EngineState):
    """Sub-goals from the coordinator's actions or the oracle, in an :class:`~segmented_arm_env.engine.ArmEngine`."""

    def coordinator_subgoals(self, action: Array) -> Array:
        """Sub-goals (B, N, 3) from a continuous (B, N, 3) or discrete (B,) coordinator action: world-frame, or
        in every segment's base frame with ``subgoal_frame="base"`` (the continuous action is then given so)."""
        base = self.cfg.subgoal_frame == "base"
        if self.cfg.coordinator_action == "discrete":
            action = maths.discrete_subgoals(self.tips, self.directions[action], self.fractions, self.cfg.subgoal_step)
            if base:
                action = maths.to_local(self.bases, action)
        reach = self.segment_reach if base else self.reach
        return maths.clip(self.xp, action, -reach, reach)  # targets stay inside the reach box

    def _decided_subgoals(self, coordinator_action: Array | None) -> Array:
        """The sub-goals of a decision: the coordinator's action's, or the IK oracle's (``subgoal_source="ik"``)."""
        if self.oracle is not None:
            return oracle.subgoals(self, self.oracle)
        return self.coordinator_subgoals(coordinator_action)

    def _apply_subgoals(self, new: Array, arms: Array | None = None) -> None:
        """Hold the coordinator's new sub-goals (in the arms where the mask ``arms`` is set; all when None)."""
        held = self.subgoal_local if self.local_subgoals else self.subgoal_world
        held[...] = new if arms is None else self.xp.where(arms[:, None, None], new, held)
        if self.progress:
            self._frame_subgoals()
            self._measure_targets()
