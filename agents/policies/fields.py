"""Where each named quantity sits in the PettingZoo observations, from the env's own declarations
(:mod:`segmented_arm_env.record`): the one place agents decode them.

Segment observations: :data:`SEGMENT_FIELDS` (q, tip, sub-goal, error, in the segment's base frame). The coordinator
observation of an arm of N segments: every tip (3N), the end effector (3), the goal (3), the current sub-goals
(3N), the acting flag (1) and the window progress (1), all in the world frame; obstacle slots may follow.
"""

from __future__ import annotations

from segmented_arm_env.record import COORDINATOR, SEGMENT_FIELDS, coordinator_obs_size, field_slices


def coordinator_fields(num_segments: int) -> dict[str, slice]:
    """Named slices of the coordinator observation of an arm of ``num_segments`` segments."""
    return field_slices(COORDINATOR, num_segments)


__all__ = ["SEGMENT_FIELDS", "coordinator_fields", "coordinator_obs_size"]
