"""Reach around obstacles: the reach task with one random sphere in the way (near the straight line from the start
end effector to the goal); success needs the goal reached with no collision in the episode."""

from __future__ import annotations

from .reach import ReachTask, register


@register("obstacles")
class ObstacleTask(ReachTask):
    """Reach with ``num_obstacles`` (default 1) random spheres placed on the way."""

    defaults = {"num_obstacles": 1, "obstacle_placement": "path"}
