"""Where each named quantity sits in the PettingZoo observations, from the env's own declarations
(:mod:`segmented_arm_env.record`): the one place agents decode them.

Segment observations: :data:`SEGMENT_FIELDS` (q, tip, sub-goal, error, in the segment's base frame). The coordinator
observation of an arm of N segments: every tip (3N), the end effector (3), the goal (3), the current sub-goals
(3N), the acting flag (1) and the window progress (1), all in the world frame; obstacle slots may follow.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from segmented_arm_env.engine.record import (
    COORDINATOR,
    COORDINATOR_OBSTACLE,
    SEGMENT_FIELDS,
    coordinator_obs_size,
    field_slices,
    size,
)
from segmented_arm_env.views.multiagent import COORDINATOR as COORDINATOR_AGENT

OBSTACLE_SLOT = size(COORDINATOR_OBSTACLE, 1)  # one obstacle slot of the coordinator, after its arm's fields


def coordinator_fields(num_segments: int) -> dict[str, slice]:
    """Named slices of the coordinator observation of an arm of ``num_segments`` segments."""
    return field_slices(COORDINATOR, num_segments)


def check_agents(observations, agents: list[str], needs: tuple[str, ...] = ()) -> None:
    """A controller's input check: ``observations`` must be a dict holding every agent of ``agents`` (the segments it
    drives) and of ``needs``, and no agent beyond them and ``coordinator_0`` (a ``TypeError``, or a ``ValueError``
    naming the agents missing or unknown)."""
    if not isinstance(observations, Mapping):
        raise TypeError(f"observations: expected a dict of agent -> observation, got {type(observations).__name__}")
    missing = [a for a in (*needs, *agents) if a not in observations]
    if missing:
        raise ValueError(f"observations: missing {missing} (this controller drives {len(agents)} segments: "
                         f"{agents[0]} .. {agents[-1]})")
    unknown = [a for a in observations if a not in agents and a != COORDINATOR_AGENT]
    if unknown:
        more = [a for a in unknown if str(a).startswith("segment_")]
        hint = f": load it with num_segments={len(agents) + len(more)}" if more and len(more) == len(unknown) else ""
        raise ValueError(f"observations: {unknown} are not agents of the {len(agents)}-segment arm this controller "
                         f"drives{hint}")


def coordinator_observation(observations: Mapping, num_segments: int) -> np.ndarray:
    """``coordinator_0``'s observation, checked: its arm's fields for ``num_segments`` segments, then obstacle slots
    (any number), all finite (a ``ValueError`` naming the shape or the values expected)."""
    obs, expected = np.asarray(observations[COORDINATOR_AGENT]), coordinator_obs_size(num_segments)
    if obs.ndim != 1 or obs.shape[0] < expected or (obs.shape[0] - expected) % OBSTACLE_SLOT:
        raise ValueError(f"observations[{COORDINATOR_AGENT!r}]: expected shape ({expected} + {OBSTACLE_SLOT} per "
                         f"obstacle slot,) for {num_segments} segments, got {obs.shape}")
    if not np.issubdtype(obs.dtype, np.number) or not np.isfinite(obs).all():
        got = "NaN or inf" if np.issubdtype(obs.dtype, np.number) else obs.dtype
        raise ValueError(f"observations[{COORDINATOR_AGENT!r}]: expected finite numbers, got {got}")
    return obs


__all__ = ["OBSTACLE_SLOT", "SEGMENT_FIELDS", "check_agents", "coordinator_fields", "coordinator_obs_size",
           "coordinator_observation"]
