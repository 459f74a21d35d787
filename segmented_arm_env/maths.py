"""Array maths written once for numpy (single env) and torch (batched engine): frames, distances, joint targets.

Every function takes batched arrays (leading dimension B arms, then N segments) and uses only operators,
indexing and the array-API namespace ``xp`` (numpy >= 2 itself, or ``array_api_compat.torch``), so the same
code serves both libraries. Frames are homogeneous ``(..., 4, 4)`` matrices (or their top rows ``[R | t]``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

try:  # numpy's clip ufunc itself: cheaper on small arrays than minimum(maximum()) or np.clip's wrapper
    from numpy._core.umath import clip as _np_clip
except ImportError:  # pragma: no cover (numpy < 2)
    def _np_clip(x, lo, hi):
        return np.minimum(np.maximum(x, lo), hi)

Array = Any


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


def clip_of(xp):
    """``clip(x, lo, hi)`` of the namespace ``xp`` (numpy's ufunc itself)."""
    return _np_clip if xp is np else xp.clip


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
    """Euclidean norm over the last axis (on the record's strided views this product beats torch's ``vector_norm``)."""
    if isinstance(x, np.ndarray):
        return np.sqrt(np.vecdot(x, x))
    return (x * x).sum(-1) ** 0.5


def distance(a: Array, b: Array) -> Array:
    return norm(a - b)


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
