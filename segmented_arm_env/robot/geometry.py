"""Exact clearances between the arm's link capsules, sphere obstacles, the floor and each other.

Link ``j`` is the capsule of radius ``radius`` around the segment ``points[..., j, :] -> points[..., j + 1, :]``
(consecutive joint origins, the last point the arm's tip). A clearance is a surface-to-surface distance: positive
apart, zero touching, negative overlapping (the closest distance between the two cores minus the radii). Obstacles
are spheres ``(x, y, z, R)``; the floor is the plane ``z = 0``.

Like :mod:`segmented_arm_env.maths`, every function takes arrays with any leading batch dimensions (``(B, ...)``
in the engine), numpy or torch alike, and uses only operators, indexing and the array-API namespace. Reduce with the
namespace itself (``xp.min(clearance, axis=-1)``): there are no wrappers for that.

Layout: in :func:`link_obstacle_clearance` numpy (one arm a step: call overhead dominates) keeps coordinates on
the last axis and takes each dot product with one ``np.vecdot``; other libraries (torch, thousands of arms: memory
traffic dominates) work on contiguous coordinate planes ``x, y, z``, dot products as three products, several times
faster there than reductions over a last axis of 3 or broadcasts against it. :func:`link_link_clearance` works on
planes for both.
"""

from __future__ import annotations

import numpy as np

from ..maths import Array, clip, device_of, namespace

_TINY = 1e-30  # floor of a squared length: a zero-length segment's parameter becomes 0 / tiny = 0 (float32-safe)


def _stacked(xp, x: Array) -> Array:
    """(..., n, k) -> (k, ..., n), contiguous where the library has the notion (torch): its k coordinate planes."""
    x = xp.moveaxis(x, -1, 0)
    return x.contiguous() if hasattr(x, "contiguous") else x


def link_obstacle_clearance(points: Array, radius: float, spheres: Array, present: Array | None = None) -> Array:
    """Clearance of every link capsule to every sphere: points (..., L + 1, 3), spheres (..., M, 4) -> (..., L, M).

    ``|closest point on the link's segment - centre| - radius - R``, the closest point at
    ``t = clip((c - a).(b - a) / |b - a|^2, 0, 1)``. ``spheres`` broadcasts against ``points``' leading dimensions
    (one (M, 4) set may serve a whole batch). Absent obstacles: pass ``present`` (..., M) bool and their columns are
    ``+inf`` (a ``min`` over obstacles then ignores them); without it every sphere counts.
    """
    xp = namespace(points)
    if xp is np:
        a = points[..., :-1, None, :]
        d = points[..., 1:, None, :] - a  # (..., L, 1, 3)
        ac = spheres[..., None, :, :3] - a  # (..., L, M, 3): link start -> centre
        t = clip(np, np.vecdot(ac, d) / np.maximum(np.vecdot(d, d), _TINY), 0.0, 1.0)
        ac -= t[..., None] * d  # closest point -> centre
        out = np.sqrt(np.vecdot(ac, ac))
        out -= spheres[..., None, :, 3] + radius
        if present is not None:
            out = np.where(present[..., None, :], out, np.inf)
        return out
    # (..., M, L) inside: the long axis innermost; the result is its transposed view
    x, y, z = _stacked(xp, points)  # (..., L + 1)
    cx, cy, cz, rad = xp.moveaxis(spheres, -1, 0)  # (..., M)
    ax, ay, az = x[..., None, :-1], y[..., None, :-1], z[..., None, :-1]  # (..., 1, L)
    dx, dy, dz = x[..., None, 1:] - ax, y[..., None, 1:] - ay, z[..., None, 1:] - az
    ex, ey, ez = cx[..., None] - ax, cy[..., None] - ay, cz[..., None] - az  # (..., M, L)
    t = clip(xp, (ex * dx + ey * dy + ez * dz) / xp.maximum(dx * dx + dy * dy + dz * dz, _TINY), 0.0, 1.0)
    ex, ey, ez = ex - t * dx, ey - t * dy, ez - t * dz
    out = xp.sqrt(ex * ex + ey * ey + ez * ez) - (rad + radius)[..., None]
    if present is not None:  # a (..., M) penalty added, cheaper than a full-size where with a scalar
        out = out + xp.astype(xp.where(present, 0.0, xp.inf), out.dtype)[..., None]
    return xp.matrix_transpose(out)


def link_floor_clearance(points: Array, radius: float) -> Array:
    """Clearance of every link capsule to the floor z = 0: points (..., L + 1, 3) -> (..., L), ``min(z_a, z_b) - r``."""
    xp = namespace(points)
    z = points[..., 2]
    return xp.minimum(z[..., :-1], z[..., 1:]) - radius


def link_pairs(num_links: int) -> tuple[np.ndarray, np.ndarray]:
    """Index arrays ``(i, j)`` (numpy int64, ``i < j``, row by row) of the non-adjacent link pairs, ``j - i >= 2``.

    Adjacent links share a joint (their clearance is always ``-2 radius``), so they are left out. For torch, convert
    them once (``torch.as_tensor``) rather than per call."""
    return np.triu_indices(num_links, k=2)


def link_link_clearance(points: Array, radius: float, pairs: tuple[Array, Array]) -> Array:
    """Capsule-capsule clearance of the link pairs ``(i, j)`` (e.g. :func:`link_pairs`): points (..., L + 1, 3) ->
    (..., P), the exact distance between the two segments minus ``2 radius``.

    Closest points by Ericson (*Real-Time Collision Detection*, 5.1.9), branch-free: ``s`` on link i from the two
    lines, clamped to [0, 1]; ``t`` on link j the closest for that ``s``, clamped; then ``s`` again the closest for
    that ``t``, clamped. That last step makes the result exact where the first is arbitrary: parallel segments
    (``a e - b^2 <= 0``: any clamped ``s``), and a zero-length segment (zero dot products: its parameter is 0).
    """
    xp = namespace(points)
    i, j = pairs
    if xp is not np:  # index arrays of the points' library, on its device (``take`` wants them so)
        i, j = xp.asarray(i, device=device_of(points)), xp.asarray(j, device=device_of(points))
    # links first, then coordinates (L + 1, 3, ...): a gather along the leading axis copies whole rows
    p = xp.permute_dims(points, (points.ndim - 2, points.ndim - 1, *range(points.ndim - 2)))
    p = p.contiguous() if hasattr(p, "contiguous") else p
    d = p[1:, ...] - p[:-1, ...]  # (L, 3, ...)
    dd = xp.sum(d * d, axis=1)  # (L, ...): squared lengths, per link rather than per pair
    inv = 1.0 / xp.maximum(dd, _TINY)
    u, v = xp.take(d, i, axis=0), xp.take(d, j, axis=0)  # (P, 3, ...): the directions of links i and j
    r = xp.take(p, i, axis=0) - xp.take(p, j, axis=0)  # start of link j -> start of link i
    ux, uy, uz, vx, vy, vz = u[:, 0, ...], u[:, 1, ...], u[:, 2, ...], v[:, 0, ...], v[:, 1, ...], v[:, 2, ...]
    rx, ry, rz = r[:, 0, ...], r[:, 1, ...], r[:, 2, ...]  # (P, ...)
    a, inv_a = xp.take(dd, i, axis=0), xp.take(inv, i, axis=0)
    e, inv_e = xp.take(dd, j, axis=0), xp.take(inv, j, axis=0)
    b, c, f = ux * vx + uy * vy + uz * vz, ux * rx + uy * ry + uz * rz, vx * rx + vy * ry + vz * rz
    s = clip(xp, (b * f - c * e) / xp.maximum(a * e - b * b, _TINY), 0.0, 1.0)
    t = clip(xp, (b * s + f) * inv_e, 0.0, 1.0)
    s = clip(xp, (b * t - c) * inv_a, 0.0, 1.0)
    rx, ry, rz = rx + s * ux - t * vx, ry + s * uy - t * vy, rz + s * uz - t * vz  # closest on j -> closest on i
    return xp.moveaxis(xp.sqrt(rx * rx + ry * ry + rz * rz) - 2.0 * radius, 0, -1)
