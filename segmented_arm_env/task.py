"""The task maths, written once for numpy (single env) and torch (batched engine).

Every function takes batched arrays (leading dimension B arms, then N segments) and uses only operators,
indexing and the array-API namespace ``xp`` (numpy >= 2 itself, or ``array_api_compat.torch``), so the same
code serves both libraries. Frames are homogeneous ``(..., 4, 4)`` matrices. The engine keeps every per-arm
quantity in one flat record (:class:`Record`): the state is a slice of it and each observation one gather, which on
numpy costs one call instead of a dozen small ones.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

try:  # numpy's clip ufunc itself: half the cost of minimum(maximum()) on small arrays, a third of np.clip's wrapper
    from numpy._core.umath import clip as _np_clip
except ImportError:  # pragma: no cover (numpy < 2)
    def _np_clip(x, lo, hi):
        return np.minimum(np.maximum(x, lo), hi)

SLOT_SIZE = 10  # neighbour slot: presence flag, the neighbour's 6 joint angles, its sub-goal error (3)
SEGMENT_CORE = 15  # own joint angles (6), tip (3), sub-goal (3), error (3), all in the segment's base frame
SEGMENT_FIELDS = {"q": slice(0, 6), "tip": slice(6, 9), "subgoal": slice(9, 12), "error": slice(12, 15)}
"""Where a segment's own fields sit in its observation (DESIGN.md's order); the neighbour slots follow."""
SEGMENT_LAYOUT = ",".join(SEGMENT_FIELDS)  # recorded in local-policy checkpoints: what their inputs mean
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
    return _np_clip(x, lo, hi) if xp is np else xp.clip(x, lo, hi)


def to_local(frames: Array, points: Array, out: Array | None = None) -> Array:
    """Points (..., 3) in world coordinates -> coordinates in ``frames`` (..., 4, 4): ``R^T (p - t)``, written into
    ``out`` when given."""
    rel = points - frames[..., :3, 3]
    if isinstance(rel, np.ndarray):  # one small matmul is cheapest on numpy ...
        if out is None:
            return (rel[..., None, :] @ frames[..., :3, :3])[..., 0, :]
        np.matmul(rel[..., None, :], frames[..., :3, :3], out=out[..., None, :])
        return out
    # ... in torch, three broadcast products of rows (the batched FK's frames are strided: no batched matmuls)
    local = frames[..., 0, :3] * rel[..., 0:1] + frames[..., 1, :3] * rel[..., 1:2] + frames[..., 2, :3] * rel[..., 2:3]
    if out is None:
        return local
    out[...] = local
    return out


def subtract(a: Array, b: Array, out: Array) -> Array:
    """``out[...] = a - b`` without a temporary on numpy."""
    if isinstance(out, np.ndarray):
        return np.subtract(a, b, out=out)
    out[...] = a - b
    return out


def to_world(frames: Array, points: Array) -> Array:
    """Points (..., 3) in ``frames`` (..., 4, 4) -> world coordinates: ``R p + t``."""
    if isinstance(points, np.ndarray):
        return (frames[..., :3, :3] @ points[..., :, None])[..., 0] + frames[..., :3, 3]
    return (frames[..., :3, 3] + frames[..., :3, 0] * points[..., 0:1] + frames[..., :3, 1] * points[..., 1:2]
            + frames[..., :3, 2] * points[..., 2:3])


def norm(x: Array) -> Array:
    """Euclidean norm over the last axis, the fastest way measured on each library (on the record's strided views,
    torch's ``vector_norm`` is slower than this product)."""
    if isinstance(x, np.ndarray):
        return np.sqrt(np.vecdot(x, x))
    return (x * x).sum(-1) ** 0.5


def distance(a: Array, b: Array) -> Array:
    return norm(a - b)


def reach_reward(dist: Array, tolerance: float, mode: str, bonus: float, prev_dist: Array | None = None,
                 scale: float = 1.0, reached: Array | None = None) -> Array:
    """Reward for being ``dist`` from a target, ``bonus`` extra within tolerance.

    dense: ``-distance``; sparse: ``0`` within tolerance, else ``-1``; progress: ``scale * (psi(prev) - psi(d))``
    with ``psi(d) = d + 4 tol log(1 + d / tol)``: the distance gained this step, weighted up to 5x within a few
    tolerances of the target so that precision pays. Potential-based, so a far new target after a reached one
    costs nothing: the mode for targets that are redrawn when reached. ``reached``: ``dist < tolerance``, if known.
    """
    reached = dist < tolerance if reached is None else reached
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


class Record:
    """Where every per-arm quantity sits in the engine's flat record (B, K), and the views as index tables into it.

    The record starts with the centralised state (DESIGN.md: q (6N), tips (3N), goal (3), then the world-frame
    sub-goals (3N) and episode progress (1)), so ``state()`` is a slice of it; then every segment's tip, sub-goal
    and error = sub-goal - tip in its own base frame (3N each), the end effector's error to the goal (3, right
    after the segments' errors: one norm gives every distance), the coordinator's acting flag and window progress,
    and the constants 0 and 1. A segment's observation (:attr:`segment`, (N, D)) and the coordinator's
    (:attr:`coordinator`) are each one gather from the record:

    - segment: joint angles (6), tip (3), sub-goal (3), error = sub-goal - tip (3) (:data:`SEGMENT_FIELDS`), then
      ``2 * depth`` neighbour slots (kinematic order i-depth .. i-1, i+1 .. i+depth) ``[present, the neighbour's
      joint angles (6), the neighbour's error in its own base frame (3)]``, zeros when absent. (The neighbour's
      frame relative to this one is a function of the angles in the observation, so nothing is lost by leaving
      its error in its own frame.)
    - coordinator: tips (3N), end effector (3), goal (3), current sub-goals (3N), acting flag (1), window (1).
    """

    def __init__(self, num_segments: int, depth: int):
        n = self.n = num_segments
        sizes = {"q": 6 * n, "tips": 3 * n, "goal": 3, "subgoal_world": 3 * n, "progress": 1, "tip_local": 3 * n,
                 "subgoal_local": 3 * n, "error": 3 * n, "goal_error": 3, "acting": 1, "window": 1, "zero": 1,
                 "one": 1}
        self.slices, start = {}, 0
        for name, size in sizes.items():
            self.slices[name] = slice(start, start + size)
            start += size
        self.size, self.state_size = start, self.slices["progress"].stop
        self.distances = slice(self.slices["error"].start, self.slices["goal_error"].stop)  # (N + 1) x 3
        zero, one = start - 2, start - 1
        index, present = neighbour_tables(n, depth)
        s = 2 * depth
        rows = []
        for i in range(n):
            row = [*self._at("q", 6 * i, 6), *self._at("tip_local", 3 * i, 3), *self._at("subgoal_local", 3 * i, 3),
                   *self._at("error", 3 * i, 3)]
            for j, ok in zip(index[i * s : (i + 1) * s], present[i * s : (i + 1) * s], strict=True):
                row += [one, *self._at("q", 6 * j, 6), *self._at("error", 3 * j, 3)] if ok else [zero] * SLOT_SIZE
            rows.append(row)
        self.segment = np.array(rows, dtype=np.int64).reshape(n, segment_obs_size(depth))
        self.coordinator = np.array([*self._at("tips", 0, 3 * n), *self._at("tips", 3 * n - 3, 3),
                                     *self._at("goal", 0, 3), *self._at("subgoal_world", 0, 3 * n),
                                     *self._at("acting", 0, 1), *self._at("window", 0, 1)], dtype=np.int64)
        assert self.coordinator.shape[0] == coordinator_obs_size(n) and self.state_size == state_size(n)

    def _at(self, name: str, offset: int, size: int) -> range:
        start = self.slices[name].start + offset
        return range(start, start + size)

    def empty(self, xp, batch: int, dtype, device) -> Array:
        """A zeroed record for ``batch`` arms, its constants set."""
        out = xp.zeros((batch, self.size), dtype=dtype, device=device)
        out[:, -1] = 1.0
        return out

    def view(self, record: Array, name: str, *shape: int) -> Array:
        """The field ``name`` of ``record`` as a (B, *shape) view sharing its memory."""
        return record[:, self.slices[name]].reshape(record.shape[0], *shape)


@functools.cache
def record_layout(num_segments: int, depth: int) -> Record:
    """The (shared, read-only) :class:`Record` of N segments and a neighbour depth."""
    return Record(num_segments, depth)


def segment_observations(q: Array, tip_local: Array, sub_local: Array, depth: int) -> Array:
    """(N, D) float32 observations of one arm's segments from their joint angles (N, 6), tips and sub-goals (N, 3)
    in their own base frames (the layout of :class:`Record`; for code that rewrites observations outside an env)."""
    n = q.shape[0]
    rec = record_layout(n, depth)
    row = rec.empty(np, 1, np.float64, "cpu")
    for name, value in (("q", q), ("tip_local", tip_local), ("subgoal_local", sub_local),
                        ("error", sub_local - tip_local)):
        rec.view(row, name, n, value.shape[-1])[0] = value
    return row[0].take(rec.segment).astype(np.float32)


DIRECTIONS = [[0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]]
"""The discrete coordinator's action table: hold, then +-x, +-y, +-z."""


def discrete_subgoals(tips_world: Array, direction: Array, fractions: Array, step: float) -> Array:
    """Shift every tip along ``direction`` (B, 3), segment i by ``step * (i + 1) / N``: the chain bends as one."""
    return tips_world + step * fractions[None, :, None] * direction[:, None, :]


def joint_targets(xp, q: Array, action: Array, lower: Array | float, upper: Array | float, max_step: float,
                  mode: str) -> Array:
    """New commanded angles from the angles ``q``: delta (``q + max_step * a``) or absolute targets, rate-limited
    (at most ``max_step`` from ``q``) and clipped to the joint range."""
    if mode == "delta":
        target = q + max_step * action
    else:
        target = lower + (action + 1.0) * 0.5 * (upper - lower)
        target = q + clip(xp, target - q, -max_step, max_step)
    return clip(xp, target, lower, upper)
