"""Tasks: one module each, registered by name, run by every view (PettingZoo, AEC, Gymnasium, rsl-rl).

A task is a :class:`~segmented_arm_env.tasks.base.Task` subclass: its default config, its named reward terms with
their scales (summed by the engine and logged by name in the batched views), success, termination and goal
sampling. Select one with ``parallel_env(task=NAME)`` (or ``gymnasium.make(..., task=NAME)``,
``LocalSegmentsVecEnv(..., task=NAME)``): the task's defaults apply to every option not given. A new task is a new
file with a class decorated ``@register("name")``, imported here.
"""

from __future__ import annotations

from .base import TASKS, Task, Term, register, task_class
from .failures import FailureTask
from .local import LocalTask
from .obstacles import ObstacleTask
from .reach import ReachTask

__all__ = ["TASKS", "FailureTask", "LocalTask", "ObstacleTask", "ReachTask", "Task", "Term", "register", "task_class"]
