"""The global reach task: bring the end effector within ``goal_tolerance`` of a goal, the tip of a random valid
configuration; every segment is rewarded for its own sub-goal, the coordinator for the goal."""

from __future__ import annotations

from .base import Task, register

__all__ = ["ReachTask", "register"]


@register("reach")
class ReachTask(Task):
    """Reach (the default task): :class:`~segmented_arm_env.tasks.base.Task` as it is."""
