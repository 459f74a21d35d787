"""The task maths, written once for numpy (single env) and torch (batched engine).

Every function takes batched arrays (leading dimension B arms, then N segments) and uses only operators,
indexing and the array-API namespace ``xp`` (numpy >= 2 itself, or ``array_api_compat.torch``), so the same
code serves both libraries. Frames are homogeneous ``(..., 4, 4)`` matrices. Outputs are written into fresh
buffers by slice assignment: on numpy that is much cheaper than concatenating broadcast pieces.
"""

from __future__ import annotations

from typing import Any

import numpy as np

SLOT_SIZE = 10  # neighbour slot: presence flag, the neighbour's 6 joint angles, its sub-goal error (3)
SEGMENT_CORE = 15  # own joint angles (6), error (3), tip (3), sub-goal (3), all in the segment's base frame
Array = Any


def segment_obs_size(neighbor_depth: int) -> int:
    return SEGMENT_CORE + 2 * neighbor_depth * SLOT_SIZE


def coordinator_obs_size(num_segments: int) -> int:
    """Tips (3N), end effector (3), goal (3), current sub-goals (3N), acting flag (1), window progress (1)."""
    return 6 * num_segments + 8


def state_size(num_segments: int) -> int:
    """q (6N), tips (3N), goal (3), sub-goals (3N), episode progress (1)."""
    return 12 * num_segments + 4


def namespace(x: Array):
    """numpy itself for numpy arrays (fast), else the array-API namespace of ``x``."""
    if isinstance(x, np.ndarray):
        return np
    from array_api_compat import array_namespace

    return array_namespace(x)


def device_of(x: Array):
    return "cpu" if isinstance(x, np.ndarray) else x.device


def clip(xp, x: Array, lo, hi) -> Array:
    return xp.minimum(xp.maximum(x, lo), hi) if xp is np else xp.clip(x, lo, hi)


def to_local(frames: Array, points: Array) -> Array:
    """Points (..., 3) in world coordinates -> coordinates in ``frames`` (..., 4, 4): ``R^T (p - t)``."""
    rel = points - frames[..., :3, 3]
    if isinstance(rel, np.ndarray):  # one small matmul is cheapest on numpy ...
        return (rel[..., None, :] @ frames[..., :3, :3])[..., 0, :]
    return (rel[..., :, None] * frames[..., :3, :3]).sum(-2)  # ... batches of 3x3 matmuls are slow in torch


def to_world(frames: Array, points: Array) -> Array:
    """Points (..., 3) in ``frames`` (..., 4, 4) -> world coordinates: ``R p + t``."""
    if isinstance(points, np.ndarray):
        return (frames[..., :3, :3] @ points[..., :, None])[..., 0] + frames[..., :3, 3]
    return (frames[..., :3, :3] * points[..., None, :]).sum(-1) + frames[..., :3, 3]


def distance(a: Array, b: Array) -> Array:
    diff = a - b
    return (diff * diff).sum(-1) ** 0.5


def reach_reward(dist: Array, tolerance: float, mode: str, bonus: float, prev_dist: Array | None = None,
                 scale: float = 1.0) -> Array:
    """Reward for being ``dist`` from a target, ``bonus`` extra within tolerance.

    dense: ``-distance``; sparse: ``0`` within tolerance, else ``-1``; progress: ``scale * (psi(prev) - psi(d))``
    with ``psi(d) = d + 4 tol log(1 + d / tol)``: the distance gained this step, weighted up to 5x within a few
    tolerances of the target so that precision pays. Potential-based, so a far new target after a reached one
    costs nothing: the mode for targets that are redrawn when reached.
    """
    reached = dist < tolerance
    if mode == "sparse":
        return reached * 1.0 - 1.0
    if mode == "progress":
        gained = progress_potential(prev_dist, tolerance) - progress_potential(dist, tolerance)
        return reached * bonus + scale * gained
    return reached * bonus - dist


def progress_potential(dist: Array, tolerance: float) -> Array:
    """``d + 4 tol log(1 + d / tol)``: grows like d far away, five times faster near the target."""
    xp = namespace(dist)
    return dist + (4.0 * tolerance) * xp.log(1.0 + dist / tolerance)


def neighbour_tables(num_segments: int, depth: int) -> tuple[list[int], list[float]]:
    """Per slot (N * 2 * depth, kinematic order: i-depth .. i-1, i+1 .. i+depth): neighbour index, presence."""
    index, present = [], []
    for i in range(num_segments):
        for off in [*range(-depth, 0), *range(1, depth + 1)]:
            j = i + off
            ok = 0 <= j < num_segments
            index.append(j if ok else i)
            present.append(1.0 if ok else 0.0)
    return index, present


def segment_observations(xp, q: Array, tip_local: Array, sub_local: Array, slots: tuple[Array, Array],
                         dtype) -> Array:
    """(B, N, D) observation of every segment; every vector is in the segment's own base frame.

    Layout: joint angles (6), error = sub-goal - tip (3), tip (3), sub-goal (3), then ``S`` neighbour slots
    ``[present, the neighbour's joint angles (6), the neighbour's error in its own base frame (3)]``, zeros when
    absent. (The neighbour's frame relative to this one is a function of the angles in the observation, so
    nothing is lost by leaving its error in its own frame.) ``slots`` = (neighbour index (N*S,), presence
    (N*S, 1)) from :func:`neighbour_tables`.
    """
    b, n = q.shape[0], q.shape[1]
    index, present = slots
    s = index.shape[0] // n
    out = xp.empty((b, n, SEGMENT_CORE + s * SLOT_SIZE), dtype=dtype, device=device_of(q))
    out[..., 0:6] = q
    out[..., 6:9] = sub_local - tip_local
    out[..., 9:12] = tip_local
    out[..., 12:15] = sub_local
    if s:
        slot = out[..., SEGMENT_CORE:].reshape(b, n, s, SLOT_SIZE)  # a view (splits the last axis only)
        flags = present.reshape(n, s, 1)
        slot[..., 0:1] = flags
        slot[..., 1:] = xp.take(out[..., 0:9], index, axis=1).reshape(b, n, s, 9) * flags
    return out


def coordinator_observation(xp, tips_world: Array, goal: Array, subgoal_world: Array, acting: Array,
                            window: Array, dtype) -> Array:
    """(B, 6N + 8) sparsified global observation of the coordinator."""
    b, n = tips_world.shape[0], tips_world.shape[1]
    out = xp.empty((b, 6 * n + 8), dtype=dtype, device=device_of(tips_world))
    out[:, : 3 * n] = tips_world.reshape(b, 3 * n)
    out[:, 3 * n : 3 * n + 3] = tips_world[:, -1]
    out[:, 3 * n + 3 : 3 * n + 6] = goal
    out[:, 3 * n + 6 : 6 * n + 6] = subgoal_world.reshape(b, 3 * n)
    out[:, -2] = acting
    out[:, -1] = window
    return out


def global_state(xp, q: Array, tips_world: Array, goal: Array, subgoal_world: Array, progress: Array) -> Array:
    """(B, 12N + 4) centralised state: q, tips, goal first (DESIGN.md), then sub-goals and progress."""
    b, n = q.shape[0], q.shape[1]
    out = xp.empty((b, 12 * n + 4), dtype=q.dtype, device=device_of(q))
    out[:, : 6 * n] = q.reshape(b, 6 * n)
    out[:, 6 * n : 9 * n] = tips_world.reshape(b, 3 * n)
    out[:, 9 * n : 9 * n + 3] = goal
    out[:, 9 * n + 3 : 12 * n + 3] = subgoal_world.reshape(b, 3 * n)
    out[:, -1] = progress
    return out


DIRECTIONS = [[0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]]
"""The discrete coordinator's action table: hold, then +-x, +-y, +-z."""


def discrete_subgoals(tips_world: Array, direction: Array, fractions: Array, step: float) -> Array:
    """Shift every tip along ``direction`` (B, 3), segment i by ``step * (i + 1) / N``: the chain bends as one."""
    return tips_world + step * fractions[None, :, None] * direction[:, None, :]


def joint_targets(xp, q_cmd: Array, action: Array, lower: Array, upper: Array, max_step: float,
                  mode: str) -> Array:
    """New commanded angles: delta (``q_cmd + max_step * a``) or absolute targets, rate-limited and clipped."""
    if mode == "delta":
        target = q_cmd + max_step * action
    else:
        target = lower + (action + 1.0) * 0.5 * (upper - lower)
        target = q_cmd + clip(xp, target - q_cmd, -max_step, max_step)
    return clip(xp, target, lower, upper)
