"""Where each named quantity sits in the PettingZoo observations: the one place agents decode them.

Segment observations: ``segmented_arm_env.task.SEGMENT_FIELDS``. The coordinator observation of an arm of N
segments: every tip (3N), the end effector (3), the goal (3), the current sub-goals (3N), the acting flag (1) and
the window progress (1), all in the world frame.
"""

from __future__ import annotations

from segmented_arm_env.task import SEGMENT_FIELDS, coordinator_obs_size


def coordinator_fields(num_segments: int) -> dict[str, slice]:
    """Named slices of the coordinator observation of an arm of ``num_segments`` segments."""
    n = num_segments
    return {"tips": slice(0, 3 * n), "ee": slice(3 * n, 3 * n + 3), "goal": slice(3 * n + 3, 3 * n + 6),
            "subgoals": slice(3 * n + 6, 6 * n + 6), "acting": slice(6 * n + 6, 6 * n + 7),
            "window": slice(6 * n + 7, 6 * n + 8)}


__all__ = ["SEGMENT_FIELDS", "coordinator_fields", "coordinator_obs_size"]
