"""Compiled (numba) kernels of the per-step obstacle check on the CPU: one pass instead of dozens of array calls.

The step's collision check of :mod:`segmented_arm_env.engine.hazards` (every link capsule against every obstacle sphere,
per segment the nearest ones in its base frame) costs a single env about a dozen small numpy calls and the batched
engine some sixteen passes over B x 6N x M link-obstacle pairs. These kernels do the same maths in one call: on one
arm (numpy, arm-major arrays) and on a batch (torch CPU tensors seen as numpy arrays, component-major: the arm index
innermost and contiguous, so the compiler vectorises over arms). They compute exactly the formulas of
:func:`.geometry.link_obstacle_clearance` (closest point on the link's core ``t = clip((c - a).d /
|d|^2, 0, 1)``, then ``|a + t d - c| - R - r``), IEEE arithmetic without ``fastmath``; the tests hold them equal to
the array code and to MuJoCo's ``mj_geomDistance``.

numba is imported on first use (:func:`available`); without it (or on another device) the array code runs. Kernels
are compiled once per dtype and cached on disk (``cache=True``).
"""

from __future__ import annotations

import os

import numpy as np

_TINY = 1e-30  # as geometry._TINY: a zero-length link's parameter is 0
_kernels = None  # the compiled functions, once built: a namespace of njit dispatchers, or False without numba


def available() -> bool:
    """Whether the compiled kernels can run (numba importable and not disabled by ``SEGARM_NO_NUMBA=1``)."""
    return _load() is not False


def _load():
    global _kernels
    if _kernels is None:
        if os.environ.get("SEGARM_NO_NUMBA", "") not in ("", "0"):
            _kernels = False
            return _kernels
        try:
            import numba
        except ImportError:  # pragma: no cover (numba is a dependency; the array code is the fallback)
            _kernels = False
        else:
            global KERNELS
            _kernels = KERNELS = _build(numba)
    return _kernels


def _build(numba):
    njit = numba.njit(cache=True, nogil=True)

    @njit
    def check_arms(points, spheres, radius, n, floor, bases, slots, hit, min_clear, block, collided, count):
        """Arm-major (numpy): points (B, L + 1, 3), spheres (B, M, 4) (absent: radius -inf), bases (B, N, 3, 4)
        ``[R | t]`` of every segment; writes hit (B, N + 1) bool (each segment's collision, then the arm's),
        min_clear (B,) and, with ``slots`` k > 0, the segments' k nearest obstacles into block (B, N, >= k, 6):
        [present, centre (base frame), radius, clearance], nearest first, zeros when absent (ties: the lower index
        first); with ``count``, the episode's flags collided (B,) bool too (or-ed with this step's)."""
        b_count, m_count = points.shape[0], spheres.shape[1]
        links = points.shape[1] - 1
        per = links // n
        seg = np.empty(m_count)
        for b in range(b_count):
            arm_min, any_hit = np.inf, False
            for s in range(n):
                for m in range(m_count):
                    seg[m] = np.inf
                floor_hit = False
                for j in range(s * per, (s + 1) * per):
                    ax, ay, az = points[b, j, 0], points[b, j, 1], points[b, j, 2]
                    dx, dy, dz = points[b, j + 1, 0] - ax, points[b, j + 1, 1] - ay, points[b, j + 1, 2] - az
                    inv = 1.0 / max(dx * dx + dy * dy + dz * dz, _TINY)
                    if floor and j > 0 and min(az, points[b, j + 1, 2]) - radius < 0.0:
                        floor_hit = True
                    for m in range(m_count):
                        ex, ey, ez = spheres[b, m, 0] - ax, spheres[b, m, 1] - ay, spheres[b, m, 2] - az
                        t = min(max((ex * dx + ey * dy + ez * dz) * inv, 0.0), 1.0)
                        ex, ey, ez = ex - t * dx, ey - t * dy, ez - t * dz
                        c = ex * ex + ey * ey + ez * ez  # (squared: one sqrt per segment and obstacle below)
                        if c < seg[m]:
                            seg[m] = c
                near = np.inf
                for m in range(m_count):  # sqrt(min d^2) = min sqrt(d^2) exactly (sqrt: correctly rounded, monotonic)
                    seg[m] = np.sqrt(seg[m]) - (spheres[b, m, 3] + radius)
                    if seg[m] < near:
                        near = seg[m]
                hit[b, s] = near < 0.0 or floor_hit
                any_hit = any_hit or near < 0.0 or floor_hit
                if near < arm_min:
                    arm_min = near
                for k in range(slots):  # selection of the k smallest, in order
                    best, pick = np.inf, -1
                    for m in range(m_count):
                        if seg[m] < best:
                            best, pick = seg[m], m
                    if pick < 0:  # (no obstacle left: the slot is empty)
                        for f in range(6):
                            block[b, s, k, f] = 0.0
                        continue
                    seg[pick] = np.inf
                    rx = spheres[b, pick, 0] - bases[b, s, 0, 3]
                    ry = spheres[b, pick, 1] - bases[b, s, 1, 3]
                    rz = spheres[b, pick, 2] - bases[b, s, 2, 3]
                    block[b, s, k, 0] = 1.0
                    for i in range(3):
                        block[b, s, k, 1 + i] = rx * bases[b, s, 0, i] + ry * bases[b, s, 1, i] + rz * bases[b, s, 2, i]
                    block[b, s, k, 4] = spheres[b, pick, 3]
                    block[b, s, k, 5] = best
            min_clear[b] = arm_min
            hit[b, n] = any_hit
            if count:
                collided[b] = collided[b] or any_hit

    @njit
    def check_planes(pts, sph, radius, n, floor, frames, slots, seg_clear, hit_out, min_clear, block, rec):
        """Component-major (torch CPU): pts (3, L + 1, B), sph (4, M, B), frames (>= N, 3, 4, B) the segments' base
        frames; scratch seg_clear (N, M, B); writes hit_out (B, N + 1), min_clear (B,) and the slots as
        :func:`check_arms` does into rec (B, N, >= k, 6) (the record's slots), with scratch block (N, >= k, 6, B).
        The innermost loops run over arms (contiguous: vectorised)."""
        b_count, m_count = pts.shape[2], sph.shape[1]
        links = pts.shape[1] - 1
        per = links // n
        dtype = pts.dtype.type
        inv = np.empty(b_count, dtype=pts.dtype)
        hit = np.zeros((n, b_count), dtype=np.bool_)
        for s in range(n):
            for m in range(m_count):
                row = seg_clear[s, m]
                for b in range(b_count):
                    row[b] = np.inf
            for j in range(s * per, (s + 1) * per):
                ax, ay, az, bx, by, bz = pts[0, j], pts[1, j], pts[2, j], pts[0, j + 1], pts[1, j + 1], pts[2, j + 1]
                for b in range(b_count):
                    dx, dy, dz = bx[b] - ax[b], by[b] - ay[b], bz[b] - az[b]
                    inv[b] = dtype(1.0) / max(dx * dx + dy * dy + dz * dz, dtype(_TINY))
                if floor and j > 0:
                    for b in range(b_count):
                        h, low = hit[s, b], min(az[b], bz[b]) - dtype(radius) < dtype(0.0)
                        hit[s, b] = True if low else h
                for m in range(m_count):
                    cx, cy, cz, cr, row = sph[0, m], sph[1, m], sph[2, m], sph[3, m], seg_clear[s, m]
                    for b in range(b_count):
                        dx, dy, dz = bx[b] - ax[b], by[b] - ay[b], bz[b] - az[b]
                        ex, ey, ez = cx[b] - ax[b], cy[b] - ay[b], cz[b] - az[b]
                        t = min(max((ex * dx + ey * dy + ez * dz) * inv[b], dtype(0.0)), dtype(1.0))
                        ex, ey, ez = ex - t * dx, ey - t * dy, ez - t * dz
                        row[b] = min(row[b], ex * ex + ey * ey + ez * ez)  # (squared: one sqrt per segment below)
            for m in range(m_count):  # sqrt(min d^2) = min sqrt(d^2) exactly (sqrt is correctly rounded, monotonic)
                cr, row = sph[3, m], seg_clear[s, m]
                for b in range(b_count):
                    row[b] = np.sqrt(row[b]) - (cr[b] + dtype(radius))
        for b in range(b_count):
            min_clear[b] = np.inf
        for s in range(n):
            for m in range(m_count):
                row = seg_clear[s, m]
                for b in range(b_count):
                    v, c, h = row[b], min_clear[b], hit[s, b]
                    min_clear[b] = v if v < c else c
                    hit[s, b] = True if v < dtype(0.0) else h
        for b in range(b_count):
            any_hit = False
            for s in range(n):
                hit_out[b, s] = hit[s, b]
                any_hit |= hit[s, b]
            hit_out[b, n] = any_hit
        if slots == 0:
            return
        # the k nearest of each segment by k selection passes, each over all arms at once (branch-free, vectorised):
        # pass k takes the smallest (clearance, index) after the previous pass's, the lower index first on ties
        inf = dtype(np.inf)
        bv, bm = np.empty(b_count, dtype=pts.dtype), np.empty(b_count, dtype=pts.dtype)
        pv, pm = np.empty(b_count, dtype=pts.dtype), np.empty(b_count, dtype=pts.dtype)
        for s in range(n):
            f = frames[s]
            for b in range(b_count):
                pv[b], pm[b] = -np.inf, dtype(-1.0)
            for k in range(slots):
                out = block[s, k]  # (6, B)
                for b in range(b_count):
                    bv[b], bm[b] = np.inf, dtype(-1.0)
                for m in range(m_count):
                    row, fm = seg_clear[s, m], dtype(m)
                    for b in range(b_count):  # (selects of values loaded up front: what the compiler vectorises)
                        v, p, q, c, o = row[b], pv[b], pm[b], bv[b], bm[b]
                        w = v if v > p else inf
                        u = v if fm > q else inf
                        w = u if v == p else w  # (v, m) after (p, q): else +inf
                        take = w < c
                        bv[b] = w if take else c
                        bm[b] = fm if take else o
                for g in range(1, 5):
                    dst = out[g]
                    for b in range(b_count):
                        dst[b] = dtype(0.0)
                for m in range(m_count):  # (the chosen sphere: a select per candidate rather than a gather)
                    fm = dtype(m)
                    for g in range(4):
                        src, dst = sph[g, m], out[g + 1]
                        for b in range(b_count):
                            x, y = src[b], dst[b]
                            dst[b] = x if bm[b] == fm else y
                o1, o2, o3, o4 = out[1], out[2], out[3], out[4]
                r00, r01, r02, t0 = f[0, 0], f[0, 1], f[0, 2], f[0, 3]
                r10, r11, r12, t1 = f[1, 0], f[1, 1], f[1, 2], f[1, 3]
                r20, r21, r22, t2 = f[2, 0], f[2, 1], f[2, 2], f[2, 3]
                zero, one = dtype(0.0), dtype(1.0)
                for b in range(b_count):  # (written straight into the record's slots, arm-major)
                    v, o, rad = bv[b], bm[b], o4[b]
                    here = v < inf
                    rx, ry, rz = o1[b] - t0[b], o2[b] - t1[b], o3[b] - t2[b]
                    lx = rx * r00[b] + ry * r10[b] + rz * r20[b]
                    ly = rx * r01[b] + ry * r11[b] + rz * r21[b]
                    lz = rx * r02[b] + ry * r12[b] + rz * r22[b]
                    slot = rec[b, s, k]
                    slot[0] = one if here else zero
                    slot[1] = lx if here else zero
                    slot[2] = ly if here else zero
                    slot[3] = lz if here else zero
                    slot[4] = rad if here else zero
                    slot[5] = v if here else zero
                    pv[b], pm[b] = v, o

    @njit
    def world_joints(p, frames, out):
        """out[x, 6 s + j, b] = R_s p_j[:, s B + b] + t_s: every joint origin in the world, from its segment's base
        frame frames (N + 1, 3, 4, B) and its position p_j (3, N B) in that frame (a tuple of one array per joint of
        the segment); the last point, out[:, 6N], is the end effector (the translation of frames[N])."""
        joints, n, b_count = len(p), frames.shape[0] - 1, frames.shape[3]
        for x in range(3):
            for s in range(n):
                f0, f1, f2, f3 = frames[s, x, 0], frames[s, x, 1], frames[s, x, 2], frames[s, x, 3]
                for j in range(joints):
                    pj, o, base = p[j], out[x, s * joints + j], s * b_count
                    for b in range(b_count):
                        o[b] = f0[b] * pj[0, base + b] + f1[b] * pj[1, base + b] + f2[b] * pj[2, base + b] + f3[b]
            tip, o = frames[n, x, 3], out[x, n * joints]
            for b in range(b_count):
                o[b] = tip[b]

    class K:
        pass

    k = K()
    k.check_arms, k.check_planes, k.world_joints = check_arms, check_planes, world_joints
    return k


KERNELS = None  # the compiled kernels once loaded (the hot path reads this, :func:`compiled` loads them)


def compiled():
    """The compiled kernels (numba dispatchers), or None without numba."""
    k = _load()
    return None if k is False else k
